/* crane-cosim native FMI layer: the worker of an out-of-process FMU instance, installed as
 * binaries/<platform>/<modelIdentifier>-worker (an executable; no Python symbols).
 *
 * usage: <id>-worker crane-cosim-worker-1 LOADER FD
 *
 * Started by the proxy (fmi2_proxy.c) in a host whose Python cannot run the model (another
 * version). It loads the FMU's own loader LOADER (binaries/linux64/<id>.so) in this process,
 * which has no Python, so the loader starts the FMU's embedded runtime in process; then it
 * serves the requests arriving on the socket FD (ccn_wire.h) by calling the loader's fmi2
 * functions, one instance per worker, and forwards the instance's log messages.
 *
 * It never outlives its instance: the parent's death kills it (PR_SET_PDEATHSIG, set by the
 * proxy before exec; checked again here), end of file on FD (the host closed it or died)
 * ends it at once, and fmi2FreeInstance ends it after the reply. It leaves by _exit():
 * Python is never finalized.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "ccn_wire.h"

static int g_fd = -1;
static ccnw_buf g_out;            /* the reply being built */
static ccnw_buf g_log;            /* a log frame */
static fmi2Status g_posted = fmi2OK;   /* worst status of the posted setters since the last
                                          reply */

static void die(int code)
{
    fflush(stdout);
    fflush(stderr);
    _exit(code);
}

static void send_all(const void *p, size_t n)
{
    const unsigned char *c = p;
    while (n) {
        ssize_t k = send(g_fd, c, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) die(0);                     /* the host is gone */
        c += k;
        n -= (size_t)k;
    }
}

static void flush(ccnw_buf *b)
{
    if (b->oom) die(3);
    if (b->n) send_all(b->p, b->n);
    b->n = 0;
}

/* received bytes: [g_in_at, g_in_end) not consumed yet; one recv() usually brings a
 * whole request */
static unsigned char *g_in;
static size_t g_in_at, g_in_end, g_in_cap;

/* make k bytes available at g_in + g_in_at; end of file ends the worker */
static void need(size_t k)
{
    if (g_in_end - g_in_at >= k) return;
    if (g_in_at) {
        memmove(g_in, g_in + g_in_at, g_in_end - g_in_at);
        g_in_end -= g_in_at;
        g_in_at = 0;
    }
    if (k > g_in_cap) {
        size_t cap = g_in_cap ? g_in_cap : 65536;
        while (cap < k) cap *= 2;
        unsigned char *q = realloc(g_in, cap);
        if (!q) die(3);
        g_in = q;
        g_in_cap = cap;
    }
    while (g_in_end < k) {
        ssize_t r = recv(g_fd, g_in + g_in_end, g_in_cap - g_in_end, 0);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) die(0);                     /* EOF: the host closed the socket or died */
        g_in_end += (size_t)r;
    }
}

/* log messages go out at once, before the reply of the call that produced them */
static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    (void)instance;
    char text[16384];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    size_t at = ccnw_begin(&g_log, CCNW_LOG);
    ccnw_i32(&g_log, status);
    ccnw_str(&g_log, category ? category : "");
    ccnw_str(&g_log, text);
    ccnw_end(&g_log, at);
    flush(&g_log);
}

#define FMI(name) name##TYPE *name
static struct {
    FMI(fmi2Instantiate); FMI(fmi2FreeInstance); FMI(fmi2SetDebugLogging);
    FMI(fmi2SetupExperiment); FMI(fmi2EnterInitializationMode);
    FMI(fmi2ExitInitializationMode); FMI(fmi2Terminate); FMI(fmi2Reset);
    FMI(fmi2GetReal); FMI(fmi2GetInteger); FMI(fmi2GetBoolean); FMI(fmi2GetString);
    FMI(fmi2SetReal); FMI(fmi2SetInteger); FMI(fmi2SetBoolean); FMI(fmi2SetString);
    FMI(fmi2GetFMUstate); FMI(fmi2SetFMUstate); FMI(fmi2FreeFMUstate);
    FMI(fmi2SerializedFMUstateSize); FMI(fmi2SerializeFMUstate); FMI(fmi2DeSerializeFMUstate);
    FMI(fmi2GetDirectionalDerivative); FMI(fmi2SetRealInputDerivatives);
    FMI(fmi2GetRealOutputDerivatives); FMI(fmi2DoStep); FMI(fmi2CancelStep);
    FMI(fmi2GetStatus); FMI(fmi2GetRealStatus); FMI(fmi2GetIntegerStatus);
    FMI(fmi2GetBooleanStatus); FMI(fmi2GetStringStatus);
} F;
#undef FMI

static int bind_all(void *lib)
{
/* an FMI 2.0 FMU's loader exports the fmi2 functions; an FMI 3.0 FMU's carries them under
 * the private prefix "crane_cosim_" (its FMI 2.0 face, for this worker: ccn_loader.h) */
#define B(name) if (!(F.name = (name##TYPE *)dlsym(lib, #name)) &&                  \
                   !(F.name = (name##TYPE *)dlsym(lib, "crane_cosim_" #name))) return -1
    B(fmi2Instantiate); B(fmi2FreeInstance); B(fmi2SetDebugLogging); B(fmi2SetupExperiment);
    B(fmi2EnterInitializationMode); B(fmi2ExitInitializationMode); B(fmi2Terminate);
    B(fmi2Reset); B(fmi2GetReal); B(fmi2GetInteger); B(fmi2GetBoolean); B(fmi2GetString);
    B(fmi2SetReal); B(fmi2SetInteger); B(fmi2SetBoolean); B(fmi2SetString);
    B(fmi2GetFMUstate); B(fmi2SetFMUstate); B(fmi2FreeFMUstate);
    B(fmi2SerializedFMUstateSize); B(fmi2SerializeFMUstate); B(fmi2DeSerializeFMUstate);
    B(fmi2GetDirectionalDerivative); B(fmi2SetRealInputDerivatives);
    B(fmi2GetRealOutputDerivatives); B(fmi2DoStep); B(fmi2CancelStep); B(fmi2GetStatus);
    B(fmi2GetRealStatus); B(fmi2GetIntegerStatus); B(fmi2GetBooleanStatus);
    B(fmi2GetStringStatus);
#undef B
    return 0;
}

/* FMU states of the instance, by handle (index + 1) */
static fmi2FMUstate *g_states;
static size_t g_nstates;

static fmi2FMUstate *state_slot(uint64_t h)
{
    return h >= 1 && h <= g_nstates ? &g_states[h - 1] : NULL;
}

static uint64_t new_handle(void)
{
    for (size_t i = 0; i < g_nstates; i++)
        if (!g_states[i]) return i + 1;
    fmi2FMUstate *s = realloc(g_states, (g_nstates + 1) * sizeof *s);
    if (!s) return 0;
    g_states = s;
    g_states[g_nstates++] = NULL;
    return g_nstates;
}

int main(int argc, char **argv)
{
    if (argc != 4 || strcmp(argv[1], CCNW_MAGIC_ARG) != 0) {
        fprintf(stderr, "%s: the worker of a crane-cosim FMU, started by the FMU itself\n",
                argv[0]);
        return 2;
    }
    g_fd = atoi(argv[3]);
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    signal(SIGINT, SIG_IGN);                   /* the host decides about Ctrl-C */
    signal(SIGPIPE, SIG_IGN);
    setenv("CRANE_COSIM_IN_WORKER", "1", 1);   /* the loader: run here, never spawn again */
    unsetenv("CRANE_COSIM_OUT_OF_PROCESS");

    void *lib = dlopen(argv[2], RTLD_NOW | RTLD_LOCAL);
    const char *load_error = lib ? NULL : dlerror();
    if (lib && bind_all(lib) != 0) {        /* never call what is not bound */
        load_error = "it lacks FMI 2.0 functions";
        lib = NULL;
    }

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    for (;;) {
        ccnw_header h;
        need(sizeof h);
        memcpy(&h, g_in + g_in_at, sizeof h);
        g_in_at += sizeof h;
        need(h.len);
        ccnw_rd r = {g_in + g_in_at, h.len, 0, 0};  /* valid until the next need() */
        g_in_at += h.len;
        int posted = (h.op & CCNW_POSTED) != 0;
        h.op &= ~CCNW_POSTED;
        g_out.n = 0;
        size_t at = ccnw_begin(&g_out, CCNW_REPLY);
        size_t status_at = g_out.n;
        ccnw_i32(&g_out, fmi2Error);
        fmi2Status st = fmi2Error;
#define REPLY_STATUS(s) memcpy(g_out.p + status_at, &(int32_t){(int32_t)(s)}, 4)
        if (h.op != CCNW_INSTANTIATE && !c) {
            logger(NULL, "", fmi2Error, "logStatusError", "worker: no instance");
        } else switch (h.op) {
        case CCNW_INSTANTIATE: {
            const char *name = ccnw_get_str(&r), *guid = ccnw_get_str(&r),
                       *res = ccnw_get_str(&r);
            int32_t type = ccnw_get_i32(&r), vis = ccnw_get_i32(&r), logon = ccnw_get_i32(&r);
            if (r.bad || c) break;
            if (!lib) {
                logger(NULL, name, fmi2Error, "logStatusError",
                       "fmi2Instantiate (worker): cannot load the FMU's library %s: %s",
                       argv[2], load_error ? load_error : "unknown error");
                break;
            }
            c = F.fmi2Instantiate(name, (fmi2Type)type, guid, res, &cb, vis, logon);
            st = c ? fmi2OK : fmi2Error;
            break;
        }
        case CCNW_FREE:
            F.fmi2FreeInstance(c);
            c = NULL;
            REPLY_STATUS(fmi2OK);
            ccnw_end(&g_out, at);
            flush(&g_out);
            die(0);
            break;
        case CCNW_SET_DEBUG_LOGGING: {
            int32_t on = ccnw_get_i32(&r);
            uint32_t n = ccnw_get_u32(&r);
            const char **cats = n ? calloc(n, sizeof *cats) : NULL;
            for (uint32_t i = 0; i < n && cats; i++) cats[i] = ccnw_get_str(&r);
            if (!r.bad && (cats || !n)) st = F.fmi2SetDebugLogging(c, on, n, cats);
            free(cats);
            break;
        }
        case CCNW_SETUP_EXPERIMENT: {
            int32_t tdef = ccnw_get_i32(&r);
            double tol = ccnw_get_f64(&r), start = ccnw_get_f64(&r);
            int32_t sdef = ccnw_get_i32(&r);
            double stop = ccnw_get_f64(&r);
            if (!r.bad) st = F.fmi2SetupExperiment(c, tdef, tol, start, sdef, stop);
            break;
        }
        case CCNW_ENTER_INIT: st = F.fmi2EnterInitializationMode(c); break;
        case CCNW_EXIT_INIT: st = F.fmi2ExitInitializationMode(c); break;
        case CCNW_TERMINATE: st = F.fmi2Terminate(c); break;
        case CCNW_RESET: st = F.fmi2Reset(c); break;
        case CCNW_CANCEL_STEP: st = F.fmi2CancelStep(c); break;
        case CCNW_DO_STEP: {
            double t = ccnw_get_f64(&r), hh = ccnw_get_f64(&r);
            int32_t nsp = ccnw_get_i32(&r);
            if (!r.bad) st = F.fmi2DoStep(c, t, hh, nsp);
            break;
        }
        case CCNW_GET_REAL: case CCNW_GET_INTEGER: case CCNW_GET_BOOLEAN:
        case CCNW_GET_STRING: {
            uint32_t n = ccnw_get_u32(&r);
            const fmi2ValueReference *vr = ccnw_take(&r, (size_t)n * 4);
            if (r.bad) break;
            size_t w = h.op == CCNW_GET_REAL ? 8 : h.op == CCNW_GET_STRING ? sizeof(char *) : 4;
            void *out = calloc(n ? n : 1, w);
            if (!out) break;
            if (h.op == CCNW_GET_REAL) st = F.fmi2GetReal(c, vr, n, out);
            else if (h.op == CCNW_GET_INTEGER) st = F.fmi2GetInteger(c, vr, n, out);
            else if (h.op == CCNW_GET_BOOLEAN) st = F.fmi2GetBoolean(c, vr, n, out);
            else st = F.fmi2GetString(c, vr, n, out);
            if (st <= fmi2Warning) {
                if (h.op == CCNW_GET_STRING)
                    for (uint32_t i = 0; i < n; i++) ccnw_str(&g_out, ((fmi2String *)out)[i]);
                else
                    ccnw_put(&g_out, out, (size_t)n * w);
            }
            free(out);
            break;
        }
        case CCNW_SET_REAL: case CCNW_SET_INTEGER: case CCNW_SET_BOOLEAN: {
            uint32_t n = ccnw_get_u32(&r);
            const fmi2ValueReference *vr = ccnw_take(&r, (size_t)n * 4);
            const void *v = ccnw_take(&r, (size_t)n * (h.op == CCNW_SET_REAL ? 8 : 4));
            if (r.bad) break;
            if (h.op == CCNW_SET_REAL) st = F.fmi2SetReal(c, vr, n, v);
            else if (h.op == CCNW_SET_INTEGER) st = F.fmi2SetInteger(c, vr, n, v);
            else st = F.fmi2SetBoolean(c, vr, n, v);
            break;
        }
        case CCNW_SET_STRING: {
            uint32_t n = ccnw_get_u32(&r);
            const fmi2ValueReference *vr = ccnw_take(&r, (size_t)n * 4);
            fmi2String *v = calloc(n ? n : 1, sizeof *v);
            for (uint32_t i = 0; i < n && v; i++) v[i] = ccnw_get_str(&r);
            if (!r.bad && v) st = F.fmi2SetString(c, vr, n, v);
            free(v);
            break;
        }
        case CCNW_GET_STATE: {
            uint64_t hnd = ccnw_get_u64(&r);          /* 0: a new state */
            if (r.bad) break;
            if (!hnd) hnd = new_handle();
            fmi2FMUstate *slot = state_slot(hnd);
            if (!slot) break;
            st = F.fmi2GetFMUstate(c, slot);
            if (st <= fmi2Warning) ccnw_u64(&g_out, hnd);
            break;
        }
        case CCNW_SET_STATE: case CCNW_FREE_STATE: case CCNW_STATE_SIZE:
        case CCNW_SERIALIZE: {
            fmi2FMUstate *slot = state_slot(ccnw_get_u64(&r));
            if (r.bad || !slot || !*slot) {
                logger(NULL, "", fmi2Error, "logStatusError",
                       "worker: no such FMU state");
                break;
            }
            if (h.op == CCNW_SET_STATE) {
                st = F.fmi2SetFMUstate(c, *slot);
            } else if (h.op == CCNW_FREE_STATE) {
                st = F.fmi2FreeFMUstate(c, slot);
                *slot = NULL;
            } else {
                size_t size = 0;
                st = F.fmi2SerializedFMUstateSize(c, *slot, &size);
                if (st <= fmi2Warning && h.op == CCNW_STATE_SIZE) {
                    ccnw_u64(&g_out, size);
                } else if (st <= fmi2Warning) {
                    fmi2Byte *b = malloc(size ? size : 1);
                    if (!b) { st = fmi2Error; break; }
                    st = F.fmi2SerializeFMUstate(c, *slot, b, size);
                    if (st <= fmi2Warning) {
                        ccnw_u64(&g_out, size);
                        ccnw_put(&g_out, b, size);
                    }
                    free(b);
                }
            }
            break;
        }
        case CCNW_DESERIALIZE: {
            uint64_t size = ccnw_get_u64(&r);
            const fmi2Byte *b = ccnw_take(&r, size);
            if (r.bad) break;
            uint64_t hnd = new_handle();
            fmi2FMUstate *slot = state_slot(hnd);
            if (!slot) break;
            st = F.fmi2DeSerializeFMUstate(c, b, size, slot);
            if (st <= fmi2Warning) ccnw_u64(&g_out, hnd);
            break;
        }
        case CCNW_DIRECTIONAL: {
            uint32_t nu = ccnw_get_u32(&r);
            const fmi2ValueReference *u = ccnw_take(&r, (size_t)nu * 4);
            uint32_t nz = ccnw_get_u32(&r);
            const fmi2ValueReference *z = ccnw_take(&r, (size_t)nz * 4);
            const fmi2Real *dv = ccnw_take(&r, (size_t)nu * 8);
            fmi2Real *dz = calloc(nz ? nz : 1, sizeof *dz);
            if (!r.bad && dz) {
                st = F.fmi2GetDirectionalDerivative(c, u, nu, z, nz, dv, dz);
                if (st <= fmi2Warning) ccnw_put(&g_out, dz, (size_t)nz * 8);
            }
            free(dz);
            break;
        }
        case CCNW_SET_INPUT_DERIV: case CCNW_GET_OUTPUT_DERIV: {
            uint32_t n = ccnw_get_u32(&r);
            const fmi2ValueReference *vr = ccnw_take(&r, (size_t)n * 4);
            const fmi2Integer *order = ccnw_take(&r, (size_t)n * 4);
            if (r.bad) break;
            if (h.op == CCNW_SET_INPUT_DERIV) {
                const fmi2Real *v = ccnw_take(&r, (size_t)n * 8);
                if (!r.bad) st = F.fmi2SetRealInputDerivatives(c, vr, n, order, v);
            } else {
                fmi2Real *v = calloc(n ? n : 1, sizeof *v);
                if (!v) break;
                st = F.fmi2GetRealOutputDerivatives(c, vr, n, order, v);
                if (st <= fmi2Warning) ccnw_put(&g_out, v, (size_t)n * 8);
                free(v);
            }
            break;
        }
        case CCNW_GET_STATUS: case CCNW_GET_REAL_STATUS: case CCNW_GET_INTEGER_STATUS:
        case CCNW_GET_BOOLEAN_STATUS: case CCNW_GET_STRING_STATUS: {
            int32_t kind = ccnw_get_i32(&r);
            if (r.bad) break;
            if (h.op == CCNW_GET_STATUS) {
                fmi2Status v = fmi2OK;
                st = F.fmi2GetStatus(c, (fmi2StatusKind)kind, &v);
                ccnw_i32(&g_out, v);
            } else if (h.op == CCNW_GET_REAL_STATUS) {
                fmi2Real v = 0;
                st = F.fmi2GetRealStatus(c, (fmi2StatusKind)kind, &v);
                ccnw_f64(&g_out, v);
            } else if (h.op == CCNW_GET_INTEGER_STATUS) {
                fmi2Integer v = 0;
                st = F.fmi2GetIntegerStatus(c, (fmi2StatusKind)kind, &v);
                ccnw_i32(&g_out, v);
            } else if (h.op == CCNW_GET_BOOLEAN_STATUS) {
                fmi2Boolean v = 0;
                st = F.fmi2GetBooleanStatus(c, (fmi2StatusKind)kind, &v);
                ccnw_i32(&g_out, v);
            } else {
                fmi2String v = NULL;
                st = F.fmi2GetStringStatus(c, (fmi2StatusKind)kind, &v);
                ccnw_str(&g_out, v);
            }
            break;
        }
        default:
            logger(NULL, "", fmi2Error, "logStatusError", "worker: unknown request %u",
                   (unsigned)h.op);
        }
        /* the log frames went out as they came; the reply follows them */
        if (posted) {                          /* a posted setter: no reply of its own */
            if (st > g_posted) g_posted = st;
            continue;
        }
        if (g_posted > st) st = g_posted;
        g_posted = fmi2OK;
        REPLY_STATUS(st);
        ccnw_end(&g_out, at);
        flush(&g_out);
#undef REPLY_STATUS
    }
}
