/* crane-cosim native FMI layer: the FMI 3.0 face of the loader core (ccn_loader.h),
 * compiled into binaries/x86_64-linux/<modelIdentifier>.so of an FMI 3.0 Co-Simulation FMU.
 * Written from the FMI 3.0 standard and its headers (fmi3Functions.h).
 *
 * Everything an instance does is the core's (the ccn_api table: state machine, variable
 * table and its checks, values, FMU state, logging, in process or through the
 * out-of-process worker); this face only translates:
 *
 *   - instances: an fmi3Instance is a small struct of this face (registered: a pointer that
 *     is not a live instance is refused without being dereferenced) around the core's
 *     instance; fmi3FreeInstance waits for calls under way;
 *   - types: the FMI 3.0 type of every variable comes from resources/crane_cosim_fmi3.cfg
 *     (written by the build from the variable table: "VR TYPE NAME" lines); a getter or
 *     setter of another type is fmi3Error naming the variable, before the core is called.
 *     Float64 is the core's Real and Int32 its Integer, passed through without a copy;
 *     UInt64 (the wind seed) is the core's Integer (a value above 2^31 - 1 is fmi3Error),
 *     Boolean (C bool) the core's fmi2Boolean (int);
 *   - the lifecycle: fmi3EnterInitializationMode = the core's setupExperiment + enter;
 *     fmi3DoStep: a step the model refuses (the core's fmi2Discard, the instance's state
 *     unchanged) returns fmi3OK with terminateSimulation = true and lastSuccessfulTime = the
 *     end of the last successful step (with earlyReturn = true when the importer allowed
 *     early returns), so every importer ends its run at the refusal time;
 *   - logging: the core's messages go to fmi3LogMessageCallback, their FMI 2.0 vocabulary
 *     (function and state names) said in FMI 3.0's;
 *   - what the FMU does not have (Model Exchange, Scheduled Execution, event mode, clocks,
 *     configuration mode, derivatives, variable dependencies, other types) is fmi3Error
 *     with a message, and changes nothing.
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <limits.h>
#include <pthread.h>
#include <sched.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ccn_loader.h"
#include "fmi3Functions.h"

#pragma GCC diagnostic ignored "-Wformat-truncation"

#define FACE_MAGIC 0x43434e33u      /* "CCN3" */
#define TYPES_FILE "crane_cosim_fmi3.cfg"
#define STACK_VALUES 64

/* T_INDEPENDENT: FMI 3.0's independent variable (time), which this FMU does not return */
enum { T_NONE = 0, T_FLOAT32, T_FLOAT64, T_INT8, T_UINT8, T_INT16, T_UINT16, T_INT32,
       T_UINT32, T_INT64, T_UINT64, T_BOOLEAN, T_STRING, T_BINARY, T_CLOCK, T_INDEPENDENT,
       T_COUNT };
static const char *const TYPE_NAMES[T_COUNT] = {
    "unknown", "Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
    "Int64", "UInt64", "Boolean", "String", "Binary", "Clock", "Independent"};

typedef struct face {
    volatile uint32_t magic;
    fmi2Component core;
    const ccn_api *api;
    fmi2CallbackFunctions cb;           /* given to the core: its logger is face_logger */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char *name;
    unsigned char *types;               /* FMI 3.0 type by value reference */
    char **names;
    size_t ntypes;
    int early_return_allowed;
    int users;                          /* calls under way (atomic) */
    /* the fmi3 function under way: names the core's getters and setters in its messages
     * (fmi2GetInteger is fmi3GetInt32 or fmi3GetUInt64); calls on one instance from
     * several threads at once could only mislabel a message */
    const char *calling;
} face;

/* ---- the registry of live instances ---- */
static pthread_mutex_t g_reg = PTHREAD_MUTEX_INITIALIZER;
static face **g_faces;
static size_t g_nfaces, g_capfaces;

static int reg_add(face *f)
{
    pthread_mutex_lock(&g_reg);
    if (g_nfaces == g_capfaces) {
        size_t cap = g_capfaces ? 2 * g_capfaces : 8;
        face **p = realloc(g_faces, cap * sizeof *p);
        if (!p) { pthread_mutex_unlock(&g_reg); return -1; }
        g_faces = p;
        g_capfaces = cap;
    }
    g_faces[g_nfaces++] = f;
    pthread_mutex_unlock(&g_reg);
    return 0;
}

/* remove f; 1 if it was there */
static int reg_remove(face *f)
{
    int found = 0;
    pthread_mutex_lock(&g_reg);
    for (size_t i = 0; i < g_nfaces; i++)
        if (g_faces[i] == f) {
            g_faces[i] = g_faces[--g_nfaces];
            found = 1;
            break;
        }
    pthread_mutex_unlock(&g_reg);
    return found;
}

/* the live instance `instance` with its call counted, or NULL (nothing dereferenced) */
static face *enter(fmi3Instance instance, const char *fn)
{
    face *f = (face *)instance;
    int ok = 0;
    pthread_mutex_lock(&g_reg);
    for (size_t i = 0; i < g_nfaces; i++)
        if (g_faces[i] == f) { ok = 1; break; }
    if (ok) __atomic_add_fetch(&f->users, 1, __ATOMIC_ACQ_REL);
    pthread_mutex_unlock(&g_reg);
    if (!ok) {
        fprintf(stderr, "crane-cosim FMI layer: %s with an instance that is not a live "
                "instance of this FMU (%p: freed already, or foreign); refused\n", fn,
                instance);
        return NULL;
    }
    f->calling = fn;
    return f;
}

static void leave(face *f)
{
    __atomic_sub_fetch(&f->users, 1, __ATOMIC_ACQ_REL);
}

/* ---- messages ---- */

static const struct { const char *fmi2, *fmi3; } NAMES[] = {
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2FreeInstance", "fmi3FreeInstance"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"},
    {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2FMUstate", "fmi3FMUState"},
    {"fmi2Terminated", "terminateSimulation"},
    {"fmi2LastSuccessfulTime", "lastSuccessfulTime"},
    {"fmi2GetReal", "fmi3GetFloat64"},
    {"fmi2SetReal", "fmi3SetFloat64"},
};
static const struct { const char *fmi2, *fmi3; } STATES[] = {
    {"StepComplete", "StepMode"},
    {"StepFailed", "StepMode after a refused step (terminateSimulation)"},
};

/* the core's message in FMI 3.0's words: fmi2 function names (a getter's or setter's by
 * the function under way), status and state names */
static void translate(const char *t_calling, const char *in, char *out, size_t n)
{
    size_t k = 0;
    const char *p = in;
#define PUT(s, len) do { size_t l_ = (len); if (k + l_ >= n) l_ = n - 1 - k;                \
                         memcpy(out + k, (s), l_); k += l_; } while (0)
    while (*p && k + 1 < n) {
        int boundary = p == in || !(isalnum((unsigned char)p[-1]) || p[-1] == '_');
        if (boundary && strncmp(p, "fmi2", 4) == 0) {
            size_t len = 4;
            while (isalnum((unsigned char)p[len]) || p[len] == '_') len++;
            const char *rep = NULL;
            if (t_calling && (strncmp(p, "fmi2Get", 7) == 0 || strncmp(p, "fmi2Set", 7) == 0)
                && (len == 11 || len == 14 || len == 13 || len == 12)) {
                /* fmi2GetReal/Integer/Boolean/String under way: the fmi3 getter called */
                static const char *const VALUE_FNS[] = {"Real", "Integer", "Boolean",
                                                        "String"};
                for (size_t i = 0; i < 4; i++)
                    if (len == 7 + strlen(VALUE_FNS[i]) && !strncmp(p + 7, VALUE_FNS[i],
                                                                     len - 7)
                        && !strncmp(p + 4, t_calling + 4, 3))
                        rep = t_calling;
            }
            for (size_t i = 0; !rep && i < sizeof NAMES / sizeof NAMES[0]; i++)
                if (strlen(NAMES[i].fmi2) == len && !strncmp(p, NAMES[i].fmi2, len))
                    rep = NAMES[i].fmi3;
            if (rep) {
                PUT(rep, strlen(rep));
            } else {
                PUT("fmi3", 4);
                PUT(p + 4, len - 4);
            }
            p += len;
            continue;
        }
        int done = 0;
        for (size_t i = 0; boundary && i < sizeof STATES / sizeof STATES[0]; i++) {
            size_t len = strlen(STATES[i].fmi2);
            if (!strncmp(p, STATES[i].fmi2, len) &&
                !(isalnum((unsigned char)p[len]) || p[len] == '_')) {
                PUT(STATES[i].fmi3, strlen(STATES[i].fmi3));
                p += len;
                done = 1;
                break;
            }
        }
        if (!done) out[k++] = *p++;
    }
#undef PUT
    out[k] = '\0';
}

static void emit(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *name,
                 const char *calling, fmi3Status status, const char *category,
                 const char *text)
{
    char msg[2 * CCN_ERRLEN];
    translate(calling, text, msg, sizeof msg);
    if (log)
        log(env, status, category ? category : "logStatusError", msg);
    else if (status >= fmi3Warning)
        fprintf(stderr, "[%s] %s\n", name ? name : "?", msg);
}

/* the core's logger (fmi2CallbackLogger): componentEnvironment is the face */
static void face_logger(fmi2ComponentEnvironment env, fmi2String instanceName,
                        fmi2Status status, fmi2String category, fmi2String message, ...)
{
    face *f = (face *)env;
    char text[2 * CCN_ERRLEN];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    emit(f ? f->log : NULL, f ? f->env : NULL, instanceName, f ? f->calling : NULL,
         (fmi3Status)status, category, text);
}

static void say(face *f, fmi3Status status, const char *fmt, ...)
{
    char text[2 * CCN_ERRLEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(f->log, f->env, f->name, f->calling, status,
         status >= fmi3Error ? "logStatusError" : "logStatusWarning", text);
}

/* ---- the type record ---- */

static int type_of(const char *s)
{
    for (int t = 1; t < T_COUNT; t++)
        if (!strcmp(s, TYPE_NAMES[t])) return t;
    return T_NONE;
}

static void free_types(face *f)
{
    for (size_t i = 0; i < f->ntypes; i++) free(f->names[i]);
    free(f->names);
    free(f->types);
    f->names = NULL;
    f->types = NULL;
    f->ntypes = 0;
}

static int read_types(face *f, const char *resources, char *err, size_t n)
{
    char path[PATH_MAX + 64], line[1024];
    snprintf(path, sizeof path, "%s/%s", resources, TYPES_FILE);
    FILE *fp = fopen(path, "r");
    if (!fp) {
        snprintf(err, n, "cannot read %s: an FMI 3.0 build of this FMU records its "
                 "variables' types there", path);
        return -1;
    }
    while (fgets(line, sizeof line, fp)) {
        unsigned long vr;
        char type[32], name[900];
        if (line[0] == '#' || sscanf(line, "%lu %31s %899s", &vr, type, name) != 3)
            continue;
        if (vr > 1000000) continue;
        if (vr >= f->ntypes) {
            size_t m = vr + 1;
            unsigned char *t = realloc(f->types, m);
            char **nm = realloc(f->names, m * sizeof *nm);
            if (t) f->types = t;
            if (nm) f->names = nm;
            if (!t || !nm) { fclose(fp); snprintf(err, n, "out of memory"); return -1; }
            for (size_t i = f->ntypes; i < m; i++) { f->types[i] = T_NONE; f->names[i] = NULL; }
            f->ntypes = m;
        }
        f->types[vr] = (unsigned char)type_of(type);
        free(f->names[vr]);
        f->names[vr] = strdup(name);
    }
    fclose(fp);
    return 0;
}

/* every reference of a get/set of `want` is a variable of that type (the record lists every
 * variable), and there is one value per reference; else a message and 0 */
static int check_types(face *f, const char *fn, const fmi3ValueReference vr[], size_t n,
                       int want, size_t nvalues, int set)
{
    if (n && !vr) {
        say(f, fmi3Error, "%s: NULL value references", fn);
        return 0;
    }
    if (nvalues != n) {
        say(f, fmi3Error, "%s: %zu values for %zu value references (every variable of this "
            "FMU is a scalar)%s", fn, nvalues, n, set ? "; nothing was set" : "");
        return 0;
    }
    for (size_t i = 0; i < n; i++) {
        fmi3ValueReference r = vr[i];
        int t = r < f->ntypes ? f->types[r] : T_NONE;
        if (t == want) continue;
        if (t == T_INDEPENDENT)
            say(f, fmi3Error, "%s: %s (value reference %u) is the independent variable: this "
                "FMU neither returns nor takes it (the importer has the time of its calls)%s",
                fn, f->names[r] ? f->names[r] : "time", (unsigned)r,
                set ? " (nothing was set)" : "");
        else if (t == T_NONE)
            say(f, fmi3Error, "%s: value reference %u is not a variable of this FMU%s", fn,
                (unsigned)r, set ? " (nothing was set)" : "");
        else
            say(f, fmi3Error, "%s: %s (value reference %u) is a %s variable, not %s%s", fn,
                f->names[r] ? f->names[r] : "?", (unsigned)r, TYPE_NAMES[t],
                TYPE_NAMES[want], set ? " (nothing was set)" : "");
        return 0;
    }
    return 1;
}

/* ---- common functions ---- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[])
{
    face *f = enter(instance, "fmi3SetDebugLogging");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->setDebugLogging(f->core, loggingOn ? fmi2True : fmi2False,
                                           nCategories, categories);
    leave(f);
    return (fmi3Status)s;
}

static fmi3Instance refuse_kind(fmi3String instanceName, fmi3InstanceEnvironment env,
                                fmi3LogMessageCallback log, const char *fn)
{
    char text[256];
    snprintf(text, sizeof text, "%s: this FMU supports Co-Simulation only", fn);
    emit(log, env, instanceName, NULL, fmi3Error, "logStatusError", text);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    return refuse_kind(instanceName, instanceEnvironment, logMessage,
                       "fmi3InstantiateModelExchange");
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    return refuse_kind(instanceName, instanceEnvironment, logMessage,
                       "fmi3InstantiateScheduledExecution");
}

static void free_face(face *f)
{
    free_types(f);
    free(f->name);
    f->magic = 0;               /* volatile: the store is not optimised away */
    free(f);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    /* no intermediate update is ever made (providesIntermediateUpdate="false") */
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    static const char FN[] = "fmi3InstantiateCoSimulation";
    face *f = calloc(1, sizeof *f);
    if (!f) return NULL;
    f->magic = FACE_MAGIC;
    f->env = instanceEnvironment;
    f->log = logMessage;
    f->name = strdup(instanceName ? instanceName : "");
    f->early_return_allowed = earlyReturnAllowed;
    f->cb.logger = face_logger;
    f->cb.componentEnvironment = f;
    if (!f->name) { free_face(f); return NULL; }
    if (eventModeUsed) {
        say(f, fmi3Error, "%s: this FMU has no event mode (hasEventMode=\"false\"): "
            "eventModeUsed must be false", FN);
        free_face(f);
        return NULL;
    }
    char resources[PATH_MAX], err[CCN_ERRLEN] = "", id[256], bindir[PATH_MAX];
    if (ccn_locate_self(bindir, sizeof bindir, id, sizeof id) != 0) {
        say(f, fmi3Error, "%s: cannot locate the FMU's library", FN);
        free_face(f);
        return NULL;
    }
    if (resourcePath && *resourcePath) {
        if (ccn_uri_to_path(resourcePath, resources, sizeof resources) != 0) {
            say(f, fmi3Error, "%s: cannot use the resource path '%s' (an absolute path is "
                "needed)", FN, resourcePath);
            free_face(f);
            return NULL;
        }
    } else {
        snprintf(resources, sizeof resources, "%s/../../resources", bindir);
    }
    const ccn_api *api = ccn_core_open(resources, instantiationToken, FN, err, sizeof err);
    if (!api || read_types(f, resources, err, sizeof err) != 0) {
        say(f, fmi3Error, "%s", err);
        free_face(f);
        return NULL;
    }
    f->api = api;
    f->calling = FN;
    f->core = api->instantiate(instanceName, fmi2CoSimulation, resources, id, &f->cb,
                               visible ? fmi2True : fmi2False,
                               loggingOn ? fmi2True : fmi2False);
    if (!f->core || reg_add(f) != 0) {
        if (f->core) api->freeInstance(f->core);
        free_face(f);
        return NULL;
    }
    return f;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    face *f = (face *)instance;
    if (!f) return;
    if (!reg_remove(f)) {
        fprintf(stderr, "crane-cosim FMI layer: fmi3FreeInstance with an instance that is "
                "not a live instance of this FMU (%p: freed already, or foreign); "
                "refused\n", instance);
        return;
    }
    while (__atomic_load_n(&f->users, __ATOMIC_ACQUIRE) > 0)    /* calls under way */
        sched_yield();
    f->calling = "fmi3FreeInstance";
    f->api->freeInstance(f->core);
    free_face(f);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    face *f = enter(instance, "fmi3EnterInitializationMode");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->setupExperiment(f->core, toleranceDefined ? fmi2True : fmi2False,
                                           tolerance, startTime,
                                           stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (s <= fmi2Warning) {
        fmi2Status e = f->api->enterInitializationMode(f->core);
        if (e > s) s = e;
    }
    leave(f);
    return (fmi3Status)s;
}

#define SIMPLE(name, member)                                                            \
    fmi3Status name(fmi3Instance instance)                                              \
    {                                                                                   \
        face *f = enter(instance, #name);                                               \
        if (!f) return fmi3Error;                                                       \
        fmi2Status s = f->api->member(f->core);                                         \
        leave(f);                                                                       \
        return (fmi3Status)s;                                                           \
    }

SIMPLE(fmi3ExitInitializationMode, exitInitializationMode)
SIMPLE(fmi3Terminate, terminate)
SIMPLE(fmi3Reset, reset)

/* a function of FMI 3.0 this FMU does not have (its modelDescription.xml says so) */
static fmi3Status lacks(fmi3Instance instance, const char *fn, const char *why)
{
    face *f = enter(instance, fn);
    if (!f) return fmi3Error;
    say(f, fmi3Error, "%s: %s", fn, why);
    leave(f);
    return fmi3Error;
}

#define NO_EVENTS "this FMU has no event mode (hasEventMode=\"false\")"
#define NO_CLOCKS "this FMU has no clocks"
#define CS_ONLY "this FMU supports Co-Simulation only (no Model Exchange)"

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    return lacks(instance, "fmi3EnterEventMode", NO_EVENTS);
}

/* ---- values ---- */

/* the core's Real and Integer arrays are the FMI 3.0 Float64 and Int32 ones */
_Static_assert(sizeof(fmi3Float64) == sizeof(fmi2Real), "Float64 is fmi2Real");
_Static_assert(sizeof(fmi3Int32) == sizeof(fmi2Integer), "Int32 is fmi2Integer");

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues)
{
    face *f = enter(instance, "fmi3GetFloat64");
    if (!f) return fmi3Error;
    fmi2Status s = check_types(f, "fmi3GetFloat64", vr, nvr, T_FLOAT64, nValues, 0)
        ? f->api->getReal(f->core, vr, nvr, values) : fmi2Error;
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues)
{
    face *f = enter(instance, "fmi3SetFloat64");
    if (!f) return fmi3Error;
    fmi2Status s = check_types(f, "fmi3SetFloat64", vr, nvr, T_FLOAT64, nValues, 1)
        ? f->api->setReal(f->core, vr, nvr, values) : fmi2Error;
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues)
{
    face *f = enter(instance, "fmi3GetInt32");
    if (!f) return fmi3Error;
    fmi2Status s = check_types(f, "fmi3GetInt32", vr, nvr, T_INT32, nValues, 0)
        ? f->api->getInteger(f->core, vr, nvr, (fmi2Integer *)values) : fmi2Error;
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues)
{
    face *f = enter(instance, "fmi3SetInt32");
    if (!f) return fmi3Error;
    fmi2Status s = check_types(f, "fmi3SetInt32", vr, nvr, T_INT32, nValues, 1)
        ? f->api->setInteger(f->core, vr, nvr, (const fmi2Integer *)values) : fmi2Error;
    leave(f);
    return (fmi3Status)s;
}

/* a scratch array of n core values: on the stack up to STACK_VALUES, else malloc'ed */
typedef struct { int small[STACK_VALUES]; int *p; } scratch;

static int *scratch_get(scratch *b, size_t n)
{
    b->p = n <= STACK_VALUES ? b->small : malloc(n * sizeof(int));
    return b->p;
}

static void scratch_free(scratch *b)
{
    if (b->p && b->p != b->small) free(b->p);
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3UInt64 values[], size_t nValues)
{
    static const char FN[] = "fmi3GetUInt64";
    face *f = enter(instance, FN);
    if (!f) return fmi3Error;
    fmi2Status s = fmi2Error;
    scratch b = {.p = NULL};
    if (check_types(f, FN, vr, nvr, T_UINT64, nValues, 0)) {
        int *v = scratch_get(&b, nvr);
        if (nvr && (!v || !values)) {
            say(f, fmi3Error, "%s: %s", FN, values ? "out of memory" : "NULL values");
        } else {
            s = f->api->getInteger(f->core, vr, nvr, v);
            for (size_t i = 0; s <= fmi2Warning && i < nvr; i++) {
                if (v[i] < 0) {
                    say(f, fmi3Error, "%s: %s (value reference %u) is %d, not a UInt64",
                        FN, f->names[vr[i]], (unsigned)vr[i], v[i]);
                    s = fmi2Error;
                    break;
                }
                values[i] = (fmi3UInt64)v[i];
            }
        }
    }
    scratch_free(&b);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3UInt64 values[], size_t nValues)
{
    static const char FN[] = "fmi3SetUInt64";
    face *f = enter(instance, FN);
    if (!f) return fmi3Error;
    fmi2Status s = fmi2Error;
    scratch b = {.p = NULL};
    if (check_types(f, FN, vr, nvr, T_UINT64, nValues, 1)) {
        int *v = scratch_get(&b, nvr);
        if (nvr && (!v || !values)) {
            say(f, fmi3Error, "%s: %s", FN, values ? "out of memory" : "NULL values");
        } else {
            size_t i = 0;
            for (; i < nvr; i++) {
                if (values[i] > (fmi3UInt64)INT32_MAX) {
                    say(f, fmi3Error, "%s: %s (value reference %u) = %llu is above its "
                        "declared max %d (nothing was set)", FN, f->names[vr[i]],
                        (unsigned)vr[i], (unsigned long long)values[i], INT32_MAX);
                    break;
                }
                v[i] = (int)values[i];
            }
            if (i == nvr) s = f->api->setInteger(f->core, vr, nvr, v);
        }
    }
    scratch_free(&b);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues)
{
    static const char FN[] = "fmi3GetBoolean";
    face *f = enter(instance, FN);
    if (!f) return fmi3Error;
    fmi2Status s = fmi2Error;
    scratch b = {.p = NULL};
    if (check_types(f, FN, vr, nvr, T_BOOLEAN, nValues, 0)) {
        int *v = scratch_get(&b, nvr);
        if (nvr && (!v || !values)) {
            say(f, fmi3Error, "%s: %s", FN, values ? "out of memory" : "NULL values");
        } else {
            s = f->api->getBoolean(f->core, vr, nvr, v);
            for (size_t i = 0; s <= fmi2Warning && i < nvr; i++) values[i] = v[i] != 0;
        }
    }
    scratch_free(&b);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues)
{
    static const char FN[] = "fmi3SetBoolean";
    face *f = enter(instance, FN);
    if (!f) return fmi3Error;
    fmi2Status s = fmi2Error;
    scratch b = {.p = NULL};
    if (check_types(f, FN, vr, nvr, T_BOOLEAN, nValues, 1)) {
        int *v = scratch_get(&b, nvr);
        if (nvr && (!v || !values)) {
            say(f, fmi3Error, "%s: %s", FN, values ? "out of memory" : "NULL values");
        } else {
            for (size_t i = 0; i < nvr; i++) v[i] = values[i] ? fmi2True : fmi2False;
            s = f->api->setBoolean(f->core, vr, nvr, v);
        }
    }
    scratch_free(&b);
    leave(f);
    return (fmi3Status)s;
}

/* The types this FMU has no variable of: every reference is refused by check_types (a
 * variable of another type, or none); no references at all still go through the core's
 * state machine (a zero-length get or set of Reals). */
static fmi3Status absent_type(fmi3Instance instance, const char *fn, int type,
                              const fmi3ValueReference vr[], size_t nvr, size_t nValues,
                              int set)
{
    face *f = enter(instance, fn);
    if (!f) return fmi3Error;
    fmi2Status s = fmi2Error;
    if (check_types(f, fn, vr, nvr, type, nValues, set)) {      /* only when nvr == 0 */
        fmi2ValueReference none = 0;
        fmi2Real dummy = 0;
        s = set ? f->api->setReal(f->core, &none, 0, &dummy)
                : f->api->getReal(f->core, &none, 0, &dummy);
    }
    leave(f);
    return (fmi3Status)s;
}

#define ABSENT(T, CT, TYPE)                                                               \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[],          \
                          size_t nvr, CT values[], size_t nValues)                        \
    {                                                                                     \
        (void)values;                                                                     \
        return absent_type(instance, "fmi3Get" #T, TYPE, vr, nvr, nValues, 0);            \
    }                                                                                     \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[],          \
                          size_t nvr, const CT values[], size_t nValues)                  \
    {                                                                                     \
        (void)values;                                                                     \
        return absent_type(instance, "fmi3Set" #T, TYPE, vr, nvr, nValues, 1);            \
    }

ABSENT(Float32, fmi3Float32, T_FLOAT32)
ABSENT(Int8, fmi3Int8, T_INT8)
ABSENT(UInt8, fmi3UInt8, T_UINT8)
ABSENT(Int16, fmi3Int16, T_INT16)
ABSENT(UInt16, fmi3UInt16, T_UINT16)
ABSENT(UInt32, fmi3UInt32, T_UINT32)
ABSENT(Int64, fmi3Int64, T_INT64)
ABSENT(String, fmi3String, T_STRING)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes; (void)values;
    return absent_type(instance, "fmi3GetBinary", T_BINARY, vr, nvr, nValues, 0);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes; (void)values;
    return absent_type(instance, "fmi3SetBinary", T_BINARY, vr, nvr, nValues, 1);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[])
{
    (void)values;
    return absent_type(instance, "fmi3GetClock", T_CLOCK, vr, nvr, nvr, 0);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[])
{
    (void)values;
    return absent_type(instance, "fmi3SetClock", T_CLOCK, vr, nvr, nvr, 1);
}

/* ---- dependencies, FMU state, derivatives ---- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference; (void)nDependencies;
    return lacks(instance, "fmi3GetNumberOfVariableDependencies",
                 "this FMU provides no per-element dependencies "
                 "(providesPerElementDependencies=\"false\")");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return lacks(instance, "fmi3GetVariableDependencies",
                 "this FMU provides no per-element dependencies "
                 "(providesPerElementDependencies=\"false\")");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    face *f = enter(instance, "fmi3GetFMUState");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->getFMUstate(f->core, (fmi2FMUstate *)FMUState);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    face *f = enter(instance, "fmi3SetFMUState");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->setFMUstate(f->core, (fmi2FMUstate)FMUState);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    face *f = enter(instance, "fmi3FreeFMUState");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->freeFMUstate(f->core, (fmi2FMUstate *)FMUState);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size)
{
    face *f = enter(instance, "fmi3SerializedFMUStateSize");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->serializedFMUstateSize(f->core, (fmi2FMUstate)FMUState, size);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    face *f = enter(instance, "fmi3SerializeFMUState");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->serializeFMUstate(f->core, (fmi2FMUstate)FMUState,
                                             (fmi2Byte *)serializedState, size);
    leave(f);
    return (fmi3Status)s;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    face *f = enter(instance, "fmi3DeserializeFMUState");
    if (!f) return fmi3Error;
    fmi2Status s = f->api->deSerializeFMUstate(f->core, (const fmi2Byte *)serializedState,
                                               size, (fmi2FMUstate *)FMUState);
    leave(f);
    return (fmi3Status)s;
}

#define NO_DERIVATIVES "this FMU provides no derivatives (providesDirectionalDerivatives, " \
                       "providesAdjointDerivatives and maxOutputDerivativeOrder say so)"

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return lacks(instance, "fmi3GetDirectionalDerivative", NO_DERIVATIVES);
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance,
                                    const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns,
                                    const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return lacks(instance, "fmi3GetAdjointDerivative", NO_DERIVATIVES);
}

/* ---- configuration mode, clocks, discrete states: none ---- */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    return lacks(instance, "fmi3EnterConfigurationMode", "this FMU has no structural "
                 "parameters (no configuration mode)");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    return lacks(instance, "fmi3ExitConfigurationMode", "this FMU has no structural "
                 "parameters (no configuration mode)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return lacks(instance, "fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return lacks(instance, "fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    return lacks(instance, "fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return lacks(instance, "fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[])
{
    (void)vr; (void)nvr; (void)intervals;
    return lacks(instance, "fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return lacks(instance, "fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                               size_t nvr, const fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    return lacks(instance, "fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return lacks(instance, "fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    return lacks(instance, "fmi3EvaluateDiscreteStates", NO_CLOCKS);
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance,
                                    fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    return lacks(instance, "fmi3UpdateDiscreteStates", NO_EVENTS);
}

/* ---- Model Exchange: none ---- */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return lacks(instance, "fmi3EnterContinuousTimeMode", CS_ONLY);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return lacks(instance, "fmi3CompletedIntegratorStep", CS_ONLY);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    return lacks(instance, "fmi3SetTime", CS_ONLY);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx)
{
    (void)x; (void)nx;
    return lacks(instance, "fmi3SetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[],
                                             size_t nx)
{
    (void)dx; (void)nx;
    return lacks(instance, "fmi3GetContinuousStateDerivatives", CS_ONLY);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz)
{
    (void)z; (void)nz;
    return lacks(instance, "fmi3GetEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx)
{
    (void)x; (void)nx;
    return lacks(instance, "fmi3GetContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nx)
{
    (void)nominals; (void)nx;
    return lacks(instance, "fmi3GetNominalsOfContinuousStates", CS_ONLY);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz)
{
    (void)nz;
    return lacks(instance, "fmi3GetNumberOfEventIndicators", CS_ONLY);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx)
{
    (void)nx;
    return lacks(instance, "fmi3GetNumberOfContinuousStates", CS_ONLY);
}

/* ---- Co-Simulation ---- */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return lacks(instance, "fmi3EnterStepMode", "is called in event mode only, and " NO_EVENTS);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return lacks(instance, "fmi3GetOutputDerivatives", NO_DERIVATIVES);
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    face *f = enter(instance, "fmi3DoStep");
    if (!f) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        say(f, fmi3Error, "fmi3DoStep: NULL eventHandlingNeeded, terminateSimulation, "
            "earlyReturn or lastSuccessfulTime");
        leave(f);
        return fmi3Error;
    }
    double t = currentCommunicationPoint, h = communicationStepSize;
    fmi2Status s = f->api->doStep(f->core, t, h, noSetFMUStatePriorToCurrentPoint
                                                     ? fmi2True : fmi2False);
    *eventHandlingNeeded = fmi3False;
    *earlyReturn = fmi3False;
    *terminateSimulation = fmi3False;
    *lastSuccessfulTime = t + h;
    if (s == fmi2Discard) {
        /* the model refused the step; its state is the one before it (the core's
         * StepFailed): the importer must stop, at the end of the last successful step */
        fmi2Real last = t;
        if (f->api->getRealStatus(f->core, fmi2LastSuccessfulTime, &last) > fmi2Warning)
            last = t;
        *terminateSimulation = fmi3True;
        *lastSuccessfulTime = last;
        *earlyReturn = f->early_return_allowed && last < t + h;
        s = fmi2OK;
    } else if (s > fmi2Warning) {
        *lastSuccessfulTime = t;
    }
    leave(f);
    return (fmi3Status)s;
}

/* ---- Scheduled Execution: none ---- */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference; (void)activationTime;
    return lacks(instance, "fmi3ActivateModelPartition", "this FMU supports Co-Simulation "
                 "only (no Scheduled Execution)");
}
