/* crane-cosim native FMI layer: the host side of out-of-process instances (ccn_proxy.h).
 * Compiled into the loader (binaries/linux64/<id>.so); no Python symbols.
 *
 * fmi2Instantiate starts a worker (binaries/linux64/<id>-worker, fmi2_worker.c) with one end
 * of a socketpair, and every FMI call becomes one request and one reply on it (ccn_wire.h);
 * the worker's log messages arrive before the reply and go to the host's logger with their
 * statuses. The worker never outlives its instance:
 *   - it is forked by a thread of this library that lives as long as the process (so the
 *     library is made RTLD_NODELETE then), with
 *     PR_SET_PDEATHSIG = SIGKILL (a host thread that exits would otherwise count as the
 *     parent that died), so the host's death kills it;
 *   - end of file on the socket (the host closed it or died) ends it at once;
 *   - fmi2FreeInstance asks it to free and exit, then reaps it (SIGKILL after 2 s).
 * Waits are bounded: every reply must come within CRANE_COSIM_WORKER_TIMEOUT seconds (default
 * 60; a send or receive timeout on the socket), else the worker is killed and the call
 * returns fmi2Error naming the timeout. A worker that dies makes the call fmi2Error with its
 * exit status or signal, and every later call fmi2Error; free still works.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "ccn_proxy.h"
#include "ccn_wire.h"

#pragma GCC diagnostic ignored "-Wformat-truncation"

#define PROXY_MAGIC 0x43434e50u   /* "CCNP" */
#define PSTATE_MAGIC 0x43434e54u  /* "CCNT" */
#define ELF_INTERP "/lib64/ld-linux-x86-64.so.2"   /* x86-64 psABI */

static char g_worker[PATH_MAX], g_loader[PATH_MAX], g_guid[128], g_why[256];

typedef struct {
    uint32_t magic;
    int fd;
    pid_t pid;
    int dead;                 /* the worker is gone (or was killed): every call fails */
    int reaped;
    char *name;
    fmi2CallbackFunctions cb;
    double timeout;
    int post_sets;            /* CRANE_COSIM_WORKER_POST_SETS: setters without a reply */
    ccnw_buf out;             /* the request */
    unsigned char *in;        /* received bytes: [in_at, in_end) not consumed yet */
    size_t in_at, in_end, in_cap;
    ccnw_rd rep;              /* the reply's payload (after the status) */
    char **strs;              /* fmi2GetString results, valid until the next call */
    size_t nstrs;
    char *status_str;
} proxy;

typedef struct {
    uint32_t magic;
    uint64_t handle;
    proxy *owner;
} pstate;

/* ---- messages ----------------------------------------------------------------------- */

static void say(proxy *p, fmi2Status st, const char *fmt, ...)
{
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (p->cb.logger)
        p->cb.logger(p->cb.componentEnvironment, p->name, st,
                     st >= fmi2Error ? "logStatusError" : "logAll", "%s", msg);
    else
        fprintf(stderr, "[%s] %s\n", p->name, msg);
}

/* ---- the worker process ------------------------------------------------------------- */

static double timeout_s(void)
{
    const char *v = getenv("CRANE_COSIM_WORKER_TIMEOUT");
    double t = v && *v ? strtod(v, NULL) : 60.0;
    return t > 0 ? t : 60.0;
}

/* the spawner thread: forks every worker, and lives as long as the process, so that
 * PR_SET_PDEATHSIG fires when the process dies, not when some host thread ends */
static pthread_mutex_t sp_call = PTHREAD_MUTEX_INITIALIZER;   /* one request at a time */
static pthread_mutex_t sp_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t sp_cond = PTHREAD_COND_INITIALIZER;
static int sp_started, sp_pending, sp_done, sp_fd, sp_errno;
static pid_t sp_pid;
static char *const *sp_argv;
static const char *sp_exe;

static void close_from(int lowest)
{
#ifdef SYS_close_range
    if (syscall(SYS_close_range, (unsigned)lowest, ~0U, 0) == 0) return;
#endif
    long max = sysconf(_SC_OPEN_MAX);
    if (max < 0 || max > 65536) max = 65536;
    for (int fd = lowest; fd < max; fd++) close(fd);
}

static void *spawner(void *arg)
{
    (void)arg;
    sigset_t all;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, NULL);    /* the host's signals are not for this thread */
    pid_t parent = getpid();
    pthread_mutex_lock(&sp_lock);
    for (;;) {
        while (!sp_pending) pthread_cond_wait(&sp_cond, &sp_lock);
        pid_t pid = fork();
        if (pid == 0) {                        /* the child: async-signal-safe calls only */
            prctl(PR_SET_PDEATHSIG, SIGKILL);
            if (getppid() != parent) _exit(127);
            if (sp_fd != 3) {
                if (dup2(sp_fd, 3) < 0) _exit(127);
            } else {
                fcntl(3, F_SETFD, 0);
            }
            close_from(4);
            sigset_t none;
            sigemptyset(&none);
            sigprocmask(SIG_SETMASK, &none, NULL);
            execv(sp_exe, sp_argv);
            _exit(127);
        }
        sp_pid = pid;
        sp_errno = pid < 0 ? errno : 0;
        sp_pending = 0;
        sp_done = 1;
        pthread_cond_broadcast(&sp_cond);
    }
    return NULL;
}

/* fork + exec exe with argv, the child's end of the socket as fd 3; -1 with errno */
static pid_t spawn(const char *exe, char *const argv[], int child_fd)
{
    pthread_mutex_lock(&sp_call);
    pthread_mutex_lock(&sp_lock);
    if (!sp_started) {
        /* the thread runs this library's code for the life of the process: the library must
         * never be unmapped (hosts such as fmpy dlclose() it after fmi2FreeInstance) */
        Dl_info self;
        if (!dladdr((void *)&spawner, &self) || !self.dli_fname ||
            !dlopen(self.dli_fname, RTLD_LAZY | RTLD_NOLOAD | RTLD_NODELETE)) {
            pthread_mutex_unlock(&sp_lock);
            pthread_mutex_unlock(&sp_call);
            errno = ELIBACC;
            return -1;
        }
        pthread_t t;
        pthread_attr_t a;
        pthread_attr_init(&a);
        pthread_attr_setdetachstate(&a, PTHREAD_CREATE_DETACHED);
        pthread_attr_setstacksize(&a, 256 * 1024);
        int rc = pthread_create(&t, &a, spawner, NULL);
        pthread_attr_destroy(&a);
        if (rc != 0) {
            pthread_mutex_unlock(&sp_lock);
            pthread_mutex_unlock(&sp_call);
            errno = rc;
            return -1;
        }
        sp_started = 1;
    }
    sp_exe = exe;
    sp_argv = argv;
    sp_fd = child_fd;
    sp_done = 0;
    sp_pending = 1;
    pthread_cond_broadcast(&sp_cond);
    while (!sp_done) pthread_cond_wait(&sp_cond, &sp_lock);
    pid_t pid = sp_pid;
    int e = sp_errno;
    pthread_mutex_unlock(&sp_lock);
    pthread_mutex_unlock(&sp_call);
    errno = e;
    return pid;
}

/* "exit status N" / "killed by signal N" of the worker, reaping it; waits up to `wait_s` */
static void reap(proxy *p, double wait_s, char *how, size_t n)
{
    if (how && n) snprintf(how, n, "its end is not known");
    if (p->reaped || p->pid <= 0) return;
    struct timespec d = {0, 1000000};
    int status = 0;
    for (double waited = 0;; waited += 0.001) {
        pid_t r = waitpid(p->pid, &status, WNOHANG);
        if (r == p->pid) break;
        if (r < 0) {                           /* ECHILD: the host reaps its children */
            p->reaped = 1;
            return;
        }
        if (waited >= wait_s) {
            kill(p->pid, SIGKILL);
            while (waitpid(p->pid, &status, 0) < 0 && errno == EINTR) {}
            break;
        }
        nanosleep(&d, NULL);
    }
    p->reaped = 1;
    if (how && n) {
        if (WIFEXITED(status))
            snprintf(how, n, "it exited with status %d", WEXITSTATUS(status));
        else if (WIFSIGNALED(status))
            snprintf(how, n, "it was killed by signal %d (%s)", WTERMSIG(status),
                     strsignal(WTERMSIG(status)));
    }
}

/* the worker stopped answering during `fn`: mark it dead, say why; fmi2Error */
static fmi2Status lost(proxy *p, const char *fn, int timed_out)
{
    char how[160];
    p->dead = 1;
    if (timed_out) {
        kill(p->pid, SIGKILL);
        reap(p, 2.0, how, sizeof how);
        say(p, fmi2Error, "%s: the model's worker process (pid %d) did not answer within "
            "%g s (CRANE_COSIM_WORKER_TIMEOUT); it was stopped", fn, (int)p->pid, p->timeout);
    } else {
        reap(p, 1.0, how, sizeof how);
        say(p, fmi2Error, "%s: the model's worker process (pid %d) ended unexpectedly (%s); "
            "this instance cannot continue (free it)", fn, (int)p->pid, how);
    }
    return fmi2Error;
}

/* ---- requests ----------------------------------------------------------------------- */

static int send_all(proxy *p, const void *buf, size_t n, int *timed_out)
{
    const unsigned char *c = buf;
    while (n) {
        ssize_t k = send(p->fd, c, n, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        if (k < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) { *timed_out = 1; return -1; }
        if (k <= 0) return -1;
        c += k;
        n -= (size_t)k;
    }
    return 0;
}

/* make k received bytes available at p->in + p->in_at */
static int need(proxy *p, size_t k, int *timed_out)
{
    if (p->in_end - p->in_at >= k) return 0;
    if (p->in_at) {
        memmove(p->in, p->in + p->in_at, p->in_end - p->in_at);
        p->in_end -= p->in_at;
        p->in_at = 0;
    }
    if (k > p->in_cap) {
        size_t cap = p->in_cap ? p->in_cap : 65536;
        while (cap < k) cap *= 2;
        unsigned char *q = realloc(p->in, cap);
        if (!q) return -1;
        p->in = q;
        p->in_cap = cap;
    }
    while (p->in_end < k) {
        ssize_t r = recv(p->fd, p->in + p->in_end, p->in_cap - p->in_end, 0);
        if (r < 0 && errno == EINTR) continue;
        if (r < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) { *timed_out = 1; return -1; }
        if (r <= 0) return -1;
        p->in_end += (size_t)r;
    }
    return 0;
}

static size_t begin(proxy *p, uint32_t op)
{
    p->out.n = 0;
    return ccnw_begin(&p->out, op);
}

/* send the request in p->out (begun at `at`), forward log frames, read the reply; its
 * payload after the status is left in p->rep */
static fmi2Status rpc(proxy *p, size_t at, const char *fn)
{
    if (p->dead) {
        say(p, fmi2Error, "%s: the model's worker process has ended (see the earlier "
            "message); only fmi2FreeInstance is possible", fn);
        return fmi2Error;
    }
    ccnw_end(&p->out, at);
    if (p->out.oom) {
        say(p, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    int timed_out = 0;
    if (send_all(p, p->out.p, p->out.n, &timed_out) != 0) return lost(p, fn, timed_out);
    for (;;) {
        ccnw_header h;
        if (need(p, sizeof h, &timed_out) != 0) return lost(p, fn, timed_out);
        memcpy(&h, p->in + p->in_at, sizeof h);
        p->in_at += sizeof h;
        if (need(p, h.len, &timed_out) != 0) return lost(p, fn, timed_out);
        ccnw_rd r = {p->in + p->in_at, h.len, 0, 0};
        p->in_at += h.len;
        if (h.op == CCNW_LOG) {
            fmi2Status st = (fmi2Status)ccnw_get_i32(&r);
            const char *cat = ccnw_get_str(&r), *msg = ccnw_get_str(&r);
            if (!r.bad && p->cb.logger)
                p->cb.logger(p->cb.componentEnvironment, p->name, st, cat ? cat : "",
                             "%s", msg ? msg : "");
            continue;
        }
        if (h.op != CCNW_REPLY) {
            kill(p->pid, SIGKILL);
            say(p, fmi2Error, "%s: garbled reply from the model's worker process", fn);
            return lost(p, fn, 0);
        }
        fmi2Status st = (fmi2Status)ccnw_get_i32(&r);
        p->rep = r;
        return r.bad ? fmi2Error : st;
    }
}

/* a setter without waiting for its reply (p->post_sets): sent, fmi2OK; the worker folds its
 * status into the next reply */
static fmi2Status post(proxy *p, size_t at, const char *fn)
{
    if (p->dead) return rpc(p, at, fn);
    ccnw_end(&p->out, at);
    if (p->out.oom) {
        say(p, fmi2Error, "%s: out of memory", fn);
        return fmi2Error;
    }
    ((ccnw_header *)(p->out.p + at))->op |= CCNW_POSTED;
    int timed_out = 0;
    if (send_all(p, p->out.p, p->out.n, &timed_out) != 0) return lost(p, fn, timed_out);
    return fmi2OK;
}

/* ---- the table ---------------------------------------------------------------------- */

static proxy *as_proxy(fmi2Component c)
{
    proxy *p = (proxy *)c;
    if (!p || p->magic != PROXY_MAGIC) {
        fprintf(stderr, "crane-cosim FMI layer: call with an invalid component %p\n", c);
        return NULL;
    }
    return p;
}

#define ENTER(op) proxy *p = as_proxy(c); if (!p) return fmi2Error; size_t at_ = begin(p, op)
#define CALL(fn) rpc(p, at_, fn)

static int proxy_boot(const ccn_boot_config *cfg, char *err, size_t n)
{
    (void)cfg; (void)err; (void)n;
    return 0;
}

static void free_strings(proxy *p)
{
    for (size_t i = 0; i < p->nstrs; i++) free(p->strs[i]);
    free(p->strs);
    p->strs = NULL;
    p->nstrs = 0;
}

static void destroy(proxy *p)
{
    if (p->fd >= 0) close(p->fd);
    p->fd = -1;
    reap(p, 2.0, NULL, 0);
    free_strings(p);
    free(p->status_str);
    free(p->out.p);
    free(p->in);
    free(p->name);
    p->magic = 0;
    free(p);
}

/* percent-encode a path into a file: URI */
static void file_uri(const char *path, char *out, size_t n)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t k = snprintf(out, n, "file://");
    for (const unsigned char *s = (const unsigned char *)path; *s && k + 4 < n; s++) {
        if ((*s >= 'a' && *s <= 'z') || (*s >= 'A' && *s <= 'Z') || (*s >= '0' && *s <= '9')
            || strchr("/-._~", *s)) {
            out[k++] = (char)*s;
        } else {
            out[k++] = '%';
            out[k++] = hex[*s >> 4];
            out[k++] = hex[*s & 15];
        }
    }
    out[k] = '\0';
}

static fmi2Component instantiate(fmi2String instanceName, fmi2Type fmuType,
                                 const char *resources_dir, const char *model_identifier,
                                 const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                 fmi2Boolean loggingOn)
{
    (void)model_identifier;
    proxy *p = calloc(1, sizeof *p);
    if (!p) return NULL;
    p->magic = PROXY_MAGIC;
    p->fd = -1;
    p->name = strdup(instanceName ? instanceName : "");
    if (functions) p->cb = *functions;
    p->timeout = timeout_s();
    const char *post = getenv("CRANE_COSIM_WORKER_POST_SETS");
    p->post_sets = post && *post && strcmp(post, "0") != 0;
    if (!p->name) { free(p); return NULL; }

    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        say(p, fmi2Error, "fmi2Instantiate: cannot create the socket to the model's worker "
            "process: %s", strerror(errno));
        p->reaped = 1;
        destroy(p);
        return NULL;
    }
    p->fd = sv[0];
    struct timeval tv = {(time_t)p->timeout,
                         (suseconds_t)((p->timeout - (double)(time_t)p->timeout) * 1e6)};
    setsockopt(p->fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    setsockopt(p->fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);

    /* the worker: executable as unzipped, else made so, else run by the ELF interpreter
     * (hosts such as fmpy unzip without file modes) */
    char fdarg[16];
    snprintf(fdarg, sizeof fdarg, "3");
    char *argv_direct[] = {g_worker, (char *)CCNW_MAGIC_ARG, g_loader, fdarg, NULL};
    char *argv_interp[] = {(char *)ELF_INTERP, g_worker, (char *)CCNW_MAGIC_ARG, g_loader,
                           fdarg, NULL};
    const char *exe = g_worker;
    char *const *argv = argv_direct;
    if (access(g_worker, X_OK) != 0) {
        chmod(g_worker, 0755);
        if (access(g_worker, X_OK) != 0) {
            exe = ELF_INTERP;
            argv = argv_interp;
        }
    }
    p->pid = spawn(exe, argv, sv[1]);
    int e = errno;
    close(sv[1]);
    if (p->pid < 0) {
        say(p, fmi2Error, "fmi2Instantiate: cannot start the model's worker process %s: %s",
            g_worker, strerror(e));
        p->reaped = 1;
        destroy(p);
        return NULL;
    }
    size_t at = begin(p, CCNW_INSTANTIATE);
    char uri[PATH_MAX * 3 + 16];
    file_uri(resources_dir, uri, sizeof uri);
    ccnw_str(&p->out, p->name);
    ccnw_str(&p->out, g_guid);
    ccnw_str(&p->out, uri);
    ccnw_i32(&p->out, fmuType);
    ccnw_i32(&p->out, visible);
    ccnw_i32(&p->out, loggingOn);
    fmi2Status st = rpc(p, at, "fmi2Instantiate");
    if (st > fmi2Warning) {
        if (!p->dead)
            say(p, fmi2Error, "fmi2Instantiate: the model's worker process (%s) could not "
                "instantiate the model", g_why);
        destroy(p);
        return NULL;
    }
    if (loggingOn)
        say(p, fmi2OK, "fmi2Instantiate: the model runs out of process (worker pid %d): %s",
            (int)p->pid, g_why);
    return p;
}

static void freeInstance(fmi2Component c)
{
    proxy *p = as_proxy(c);
    if (!p) return;
    if (!p->dead) {
        size_t at = begin(p, CCNW_FREE);
        double keep = p->timeout;
        struct timeval tv = {5, 0};           /* freeing: 5 s at most, then SIGKILL */
        setsockopt(p->fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
        p->timeout = 5;
        rpc(p, at, "fmi2FreeInstance");
        p->timeout = keep;
    }
    destroy(p);
}

static fmi2Status setDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                  const fmi2String cats[])
{
    ENTER(CCNW_SET_DEBUG_LOGGING);
    ccnw_i32(&p->out, on);
    ccnw_u32(&p->out, (uint32_t)(cats ? n : 0));
    for (size_t i = 0; cats && i < n; i++) ccnw_str(&p->out, cats[i]);
    return CALL("fmi2SetDebugLogging");
}

static fmi2Status setupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                                  fmi2Real start, fmi2Boolean stopDef, fmi2Real stop)
{
    ENTER(CCNW_SETUP_EXPERIMENT);
    ccnw_i32(&p->out, tolDef);
    ccnw_f64(&p->out, tol);
    ccnw_f64(&p->out, start);
    ccnw_i32(&p->out, stopDef);
    ccnw_f64(&p->out, stop);
    return CALL("fmi2SetupExperiment");
}

#define SIMPLE(fname, op, label)                                                          \
    static fmi2Status fname(fmi2Component c)                                               \
    {                                                                                      \
        ENTER(op);                                                                         \
        return CALL(label);                                                                \
    }
SIMPLE(enterInitializationMode, CCNW_ENTER_INIT, "fmi2EnterInitializationMode")
SIMPLE(exitInitializationMode, CCNW_EXIT_INIT, "fmi2ExitInitializationMode")
SIMPLE(terminate, CCNW_TERMINATE, "fmi2Terminate")
SIMPLE(reset, CCNW_RESET, "fmi2Reset")
SIMPLE(cancelStep, CCNW_CANCEL_STEP, "fmi2CancelStep")

static int bad_args(proxy *p, const void *vr, const void *v, size_t n, const char *fn)
{
    if (n && (!vr || !v)) {
        say(p, fmi2Error, "%s: NULL value references or values for %zu variables", fn, n);
        return 1;
    }
    return 0;
}

static fmi2Status get_values(fmi2Component c, uint32_t op, const fmi2ValueReference vr[],
                             size_t n, void *v, size_t w, const char *fn)
{
    ENTER(op);
    if (bad_args(p, vr, v, n, fn)) return fmi2Error;
    ccnw_u32(&p->out, (uint32_t)n);
    ccnw_put(&p->out, vr, n * sizeof *vr);
    fmi2Status st = CALL(fn);
    if (st <= fmi2Warning) {
        const void *src = ccnw_take(&p->rep, n * w);
        if (!src) {
            say(p, fmi2Error, "%s: short reply from the model's worker process", fn);
            return fmi2Error;
        }
        memcpy(v, src, n * w);
    }
    return st;
}

static fmi2Status getReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Real v[])
{
    return get_values(c, CCNW_GET_REAL, vr, n, v, sizeof *v, "fmi2GetReal");
}

static fmi2Status getInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             fmi2Integer v[])
{
    return get_values(c, CCNW_GET_INTEGER, vr, n, v, sizeof *v, "fmi2GetInteger");
}

static fmi2Status getBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             fmi2Boolean v[])
{
    return get_values(c, CCNW_GET_BOOLEAN, vr, n, v, sizeof *v, "fmi2GetBoolean");
}

static fmi2Status getString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                            fmi2String v[])
{
    ENTER(CCNW_GET_STRING);
    if (bad_args(p, vr, v, n, "fmi2GetString")) return fmi2Error;
    ccnw_u32(&p->out, (uint32_t)n);
    ccnw_put(&p->out, vr, n * sizeof *vr);
    fmi2Status st = CALL("fmi2GetString");
    if (st > fmi2Warning) return st;
    free_strings(p);
    p->strs = calloc(n ? n : 1, sizeof *p->strs);
    if (!p->strs) return fmi2Error;
    p->nstrs = n;
    for (size_t i = 0; i < n; i++) {
        const char *s = ccnw_get_str(&p->rep);
        p->strs[i] = strdup(s ? s : "");
        v[i] = p->strs[i];
    }
    return p->rep.bad ? fmi2Error : st;
}

static fmi2Status set_values(fmi2Component c, uint32_t op, const fmi2ValueReference vr[],
                             size_t n, const void *v, size_t w, const char *fn)
{
    ENTER(op);
    if (bad_args(p, vr, v, n, fn)) return fmi2Error;
    ccnw_u32(&p->out, (uint32_t)n);
    ccnw_put(&p->out, vr, n * sizeof *vr);
    ccnw_put(&p->out, v, n * w);
    return p->post_sets ? post(p, at_, fn) : CALL(fn);
}

static fmi2Status setReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Real v[])
{
    return set_values(c, CCNW_SET_REAL, vr, n, v, sizeof *v, "fmi2SetReal");
}

static fmi2Status setInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Integer v[])
{
    return set_values(c, CCNW_SET_INTEGER, vr, n, v, sizeof *v, "fmi2SetInteger");
}

static fmi2Status setBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Boolean v[])
{
    return set_values(c, CCNW_SET_BOOLEAN, vr, n, v, sizeof *v, "fmi2SetBoolean");
}

static fmi2Status setString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                            const fmi2String v[])
{
    ENTER(CCNW_SET_STRING);
    if (bad_args(p, vr, v, n, "fmi2SetString")) return fmi2Error;
    ccnw_u32(&p->out, (uint32_t)n);
    ccnw_put(&p->out, vr, n * sizeof *vr);
    for (size_t i = 0; i < n; i++) ccnw_str(&p->out, v[i]);
    return CALL("fmi2SetString");
}

static pstate *as_state(proxy *p, fmi2FMUstate s, const char *fn)
{
    pstate *ps = (pstate *)s;
    if (!ps || ps->magic != PSTATE_MAGIC || ps->owner != p) {
        say(p, fmi2Error, "%s: not an FMU state of this instance", fn);
        return NULL;
    }
    return ps;
}

static fmi2Status getFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    ENTER(CCNW_GET_STATE);
    if (!s) {
        say(p, fmi2Error, "fmi2GetFMUstate: no place for the state");
        return fmi2Error;
    }
    pstate *old = NULL;
    if (*s) {
        old = as_state(p, *s, "fmi2GetFMUstate");
        if (!old) return fmi2Error;
    }
    ccnw_u64(&p->out, old ? old->handle : 0);
    fmi2Status st = CALL("fmi2GetFMUstate");
    if (st > fmi2Warning) return st;
    uint64_t h = ccnw_get_u64(&p->rep);
    if (p->rep.bad) return fmi2Error;
    if (!old) {
        old = calloc(1, sizeof *old);
        if (!old) return fmi2Error;
        old->magic = PSTATE_MAGIC;
        old->owner = p;
        *s = old;
    }
    old->handle = h;
    return st;
}

static fmi2Status setFMUstate(fmi2Component c, fmi2FMUstate s)
{
    ENTER(CCNW_SET_STATE);
    pstate *ps = as_state(p, s, "fmi2SetFMUstate");
    if (!ps) return fmi2Error;
    ccnw_u64(&p->out, ps->handle);
    return CALL("fmi2SetFMUstate");
}

static fmi2Status freeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    ENTER(CCNW_FREE_STATE);
    if (!s || !*s) return fmi2OK;
    pstate *ps = as_state(p, *s, "fmi2FreeFMUstate");
    if (!ps) return fmi2Error;
    ccnw_u64(&p->out, ps->handle);
    fmi2Status st = p->dead ? fmi2OK : CALL("fmi2FreeFMUstate");
    ps->magic = 0;
    free(ps);
    *s = NULL;
    return st;
}

static fmi2Status serializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    ENTER(CCNW_STATE_SIZE);
    pstate *ps = as_state(p, s, "fmi2SerializedFMUstateSize");
    if (!ps || !size) return fmi2Error;
    ccnw_u64(&p->out, ps->handle);
    fmi2Status st = CALL("fmi2SerializedFMUstateSize");
    if (st <= fmi2Warning) *size = (size_t)ccnw_get_u64(&p->rep);
    return p->rep.bad ? fmi2Error : st;
}

static fmi2Status serializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte buf[],
                                    size_t size)
{
    ENTER(CCNW_SERIALIZE);
    pstate *ps = as_state(p, s, "fmi2SerializeFMUstate");
    if (!ps) return fmi2Error;
    ccnw_u64(&p->out, ps->handle);
    fmi2Status st = CALL("fmi2SerializeFMUstate");
    if (st > fmi2Warning) return st;
    uint64_t n = ccnw_get_u64(&p->rep);
    const void *src = ccnw_take(&p->rep, n);
    if (!src) return fmi2Error;
    if (!buf || size < n) {
        say(p, fmi2Error, "fmi2SerializeFMUstate: the buffer holds %zu bytes, the state "
            "needs %llu", size, (unsigned long long)n);
        return fmi2Error;
    }
    memcpy(buf, src, n);
    return st;
}

static fmi2Status deSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size,
                                      fmi2FMUstate *s)
{
    ENTER(CCNW_DESERIALIZE);
    if (!s || (!buf && size)) {
        say(p, fmi2Error, "fmi2DeSerializeFMUstate: no data or no place for the state");
        return fmi2Error;
    }
    ccnw_u64(&p->out, size);
    ccnw_put(&p->out, buf, size);
    fmi2Status st = CALL("fmi2DeSerializeFMUstate");
    if (st > fmi2Warning) return st;
    uint64_t h = ccnw_get_u64(&p->rep);
    if (p->rep.bad) return fmi2Error;
    pstate *ps = calloc(1, sizeof *ps);
    if (!ps) return fmi2Error;
    ps->magic = PSTATE_MAGIC;
    ps->owner = p;
    ps->handle = h;
    *s = ps;
    return st;
}

static fmi2Status getDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                           size_t nu, const fmi2ValueReference z[], size_t nz,
                                           const fmi2Real dv[], fmi2Real dz[])
{
    ENTER(CCNW_DIRECTIONAL);
    if ((nu && (!u || !dv)) || (nz && (!z || !dz))) {
        say(p, fmi2Error, "fmi2GetDirectionalDerivative: NULL arrays");
        return fmi2Error;
    }
    ccnw_u32(&p->out, (uint32_t)nu);
    ccnw_put(&p->out, u, nu * sizeof *u);
    ccnw_u32(&p->out, (uint32_t)nz);
    ccnw_put(&p->out, z, nz * sizeof *z);
    ccnw_put(&p->out, dv, nu * sizeof *dv);
    fmi2Status st = CALL("fmi2GetDirectionalDerivative");
    if (st <= fmi2Warning) {
        const void *src = ccnw_take(&p->rep, nz * sizeof *dz);
        if (!src) return fmi2Error;
        memcpy(dz, src, nz * sizeof *dz);
    }
    return st;
}

static fmi2Status input_derivs(fmi2Component c, uint32_t op, const fmi2ValueReference vr[],
                               size_t n, const fmi2Integer order[], const fmi2Real *in,
                               fmi2Real *out, const char *fn)
{
    ENTER(op);
    if (n && (!vr || !order || (!in && !out))) {
        say(p, fmi2Error, "%s: NULL arrays", fn);
        return fmi2Error;
    }
    ccnw_u32(&p->out, (uint32_t)n);
    ccnw_put(&p->out, vr, n * sizeof *vr);
    ccnw_put(&p->out, order, n * sizeof *order);
    if (in) ccnw_put(&p->out, in, n * sizeof *in);
    fmi2Status st = CALL(fn);
    if (out && st <= fmi2Warning) {
        const void *src = ccnw_take(&p->rep, n * sizeof *out);
        if (!src) return fmi2Error;
        memcpy(out, src, n * sizeof *out);
    }
    return st;
}

static fmi2Status setRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                          size_t n, const fmi2Integer order[],
                                          const fmi2Real v[])
{
    return input_derivs(c, CCNW_SET_INPUT_DERIV, vr, n, order, v, NULL,
                        "fmi2SetRealInputDerivatives");
}

static fmi2Status getRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                           size_t n, const fmi2Integer order[], fmi2Real v[])
{
    return input_derivs(c, CCNW_GET_OUTPUT_DERIV, vr, n, order, NULL, v,
                        "fmi2GetRealOutputDerivatives");
}

static fmi2Status doStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    ENTER(CCNW_DO_STEP);
    ccnw_f64(&p->out, t);
    ccnw_f64(&p->out, h);
    ccnw_i32(&p->out, noSetPrior);
    return CALL("fmi2DoStep");
}

static fmi2Status getStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    ENTER(CCNW_GET_STATUS);
    ccnw_i32(&p->out, k);
    fmi2Status st = CALL("fmi2GetStatus");
    if (st <= fmi2Warning && v) *v = (fmi2Status)ccnw_get_i32(&p->rep);
    return st;
}

static fmi2Status getRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    ENTER(CCNW_GET_REAL_STATUS);
    ccnw_i32(&p->out, k);
    fmi2Status st = CALL("fmi2GetRealStatus");
    if (st <= fmi2Warning && v) *v = ccnw_get_f64(&p->rep);
    return st;
}

static fmi2Status getIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    ENTER(CCNW_GET_INTEGER_STATUS);
    ccnw_i32(&p->out, k);
    fmi2Status st = CALL("fmi2GetIntegerStatus");
    if (st <= fmi2Warning && v) *v = ccnw_get_i32(&p->rep);
    return st;
}

static fmi2Status getBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    ENTER(CCNW_GET_BOOLEAN_STATUS);
    ccnw_i32(&p->out, k);
    fmi2Status st = CALL("fmi2GetBooleanStatus");
    if (st <= fmi2Warning && v) *v = ccnw_get_i32(&p->rep);
    return st;
}

static fmi2Status getStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    ENTER(CCNW_GET_STRING_STATUS);
    ccnw_i32(&p->out, k);
    fmi2Status st = CALL("fmi2GetStringStatus");
    if (st <= fmi2Warning && v) {
        const char *s = ccnw_get_str(&p->rep);
        free(p->status_str);
        p->status_str = strdup(s ? s : "");
        *v = p->status_str;
    }
    return st;
}

static const ccn_api g_proxy_api = {
    CCN_API_VERSION,
    "out of process",
    proxy_boot,
    instantiate,
    setDebugLogging,
    freeInstance,
    setupExperiment,
    enterInitializationMode,
    exitInitializationMode,
    terminate,
    reset,
    getReal,
    getInteger,
    getBoolean,
    getString,
    setReal,
    setInteger,
    setBoolean,
    setString,
    getFMUstate,
    setFMUstate,
    freeFMUstate,
    serializedFMUstateSize,
    serializeFMUstate,
    deSerializeFMUstate,
    getDirectionalDerivative,
    setRealInputDerivatives,
    getRealOutputDerivatives,
    doStep,
    cancelStep,
    getStatus,
    getRealStatus,
    getIntegerStatus,
    getBooleanStatus,
    getStringStatus,
};

const ccn_api *ccn_proxy_setup(const char *bindir, const char *model_identifier,
                               const char *guid, const char *why, char *err, size_t n)
{
    struct stat st;
    snprintf(g_worker, sizeof g_worker, "%s/%s%s", bindir, model_identifier,
             CCN_WORKER_SUFFIX);
    snprintf(g_loader, sizeof g_loader, "%s/%s.so", bindir, model_identifier);
    snprintf(g_guid, sizeof g_guid, "%s", guid ? guid : "");
    snprintf(g_why, sizeof g_why, "%s", why ? why : "");
    if (stat(g_worker, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(err, n, "%s, so the model must run out of process, but the FMU's worker "
                 "program %s is missing (%s)", why, g_worker, strerror(errno ? errno : ENOENT));
        return NULL;
    }
    if (stat(g_loader, &st) != 0) {
        snprintf(err, n, "the FMU's library %s is missing", g_loader);
        return NULL;
    }
    return &g_proxy_api;
}
