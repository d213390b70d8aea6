/* crane-cosim native FMI layer, part 2 of 2: the FMI 2.0 Co-Simulation calls on a pythonfmu
 * slave object, installed as binaries/linux64/<modelIdentifier>-python.so and loaded by the
 * loader (ccn_loader.c) once Python's symbols are in the process. Written from the FMI 2.0
 * standard; it drives the same slave object pythonfmu's builder packages
 * (resources/slavemodule.txt names the module, the class is the model identifier, created
 * with instance_name=, resources=, visible=).
 *
 * Rules it keeps:
 *   - Compiled against the Python headers, NOT linked to libpython (no DT_NEEDED): in a
 *     Python host it uses the running interpreter (even one linked statically into the
 *     executable), in a C host the one the loader made global.
 *   - Python is initialized here only when the process has none (C host): home and site
 *     directories from the FMU's record (appended to sys.path as they are: no .pth file is
 *     executed), no signal handlers, no user site, the GIL released afterwards. It is NEVER finalized (no atexit, no destructor): extension modules such
 *     as numpy cannot be torn down safely from exit handlers.
 *   - Every call holds the GIL through PyGILState_Ensure/Release, from whatever thread the
 *     host uses (libcosim steps in worker threads, fmpy releases the GIL in ctypes calls). A
 *     thread that has no Python thread state gets one once, kept for the thread's life and
 *     deleted when the thread exits, so a call costs a GIL hand-over, not the creation and
 *     destruction of a thread state.
 *   - Every reference an instance holds (class, slave object) is owned (new reference) and
 *     stays valid whatever happens; a Python exception is logged with its traceback at
 *     fmi2Error and the call returns fmi2Error; terminate, reset and free keep working.
 *   - Return values: do_step True -> fmi2OK, False -> fmi2Discard (StepFailed, fmi2Terminated
 *     true), None (an exception the slave caught and logged) -> fmi2Error; setup_experiment,
 *     enter_initialization_mode, exit_initialization_mode or terminate returning False (the
 *     object False, not None) -> fmi2Error (the slave refused, e.g. a bad parameter).
 *   - Messages: the slave's log_queue (pythonfmu LogMsg: status, category, msg) is drained
 *     after every call, copied, and passed to the host's logger after the GIL is released
 *     (the instance's mutex still held).
 *     Warnings and worse always, the rest when logging is on (and, if fmi2SetDebugLogging
 *     named categories, in one of them). A slave message is a printf format with '%'
 *     escaped as "%%" (pythonfmu's convention): it is unescaped and passed as "%s", so no
 *     message can make the logger read a missing argument.
 *   - FMU state: fmi2FMUstate is a small struct owning the object _get_fmu_state returned;
 *     the class's _fmu_state_to_bytes / _fmu_state_from_bytes (de)serialize it, behind a
 *     header of this layer (its own state-machine state and status values).
 *   - The FMI 2.0 Co-Simulation state machine is enforced here (an allowed-state mask per
 *     function, as the Reference-FMUs do): a call not allowed in the instance's state is
 *     fmi2Error "fmi2X is not allowed in state Y", and changes nothing. Every value
 *     reference of a get/set is checked against the slave's variables (pythonfmu's
 *     `vars`: type, causality, variability, read once at fmi2Instantiate) before anything
 *     is read or written: unknown references, the wrong type, outputs, and fixed parameters
 *     after initialisation are fmi2Error.
 *   - Pointers: live instances and FMU states are kept in registries; a pointer that is not
 *     in them (freed, foreign) is refused without being dereferenced.
 *   - Threads on one instance: a per-instance mutex is held across the whole call,
 *     including the emission of its messages, so concurrent calls are serialized.
 *   - sys.path: an instance puts its resources folder (its FMU's own unzipped folder) at
 *     sys.path[0] if it is not there; the last instance of that folder to be freed takes it
 *     out again. Nothing else is ever added, except the recorded site folders in a C host.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "ccn_api.h"

#define EXPORT __attribute__((visibility("default")))
#define INSTANCE_MAGIC 0x43434e49u /* "CCNI" */
#define STATE_MAGIC 0x43434e53u    /* "CCNS" */

#if PY_VERSION_HEX >= 0x030D0000
#define py_finalizing() Py_IsFinalizing()
#else
#define py_finalizing() _Py_IsFinalizing()
#endif

typedef struct {
    fmi2Status status;
    char *category;
    char *text;
} message;

/* the FMI 2.0 Co-Simulation states (no asynchronous steps: no StepInProgress/Canceled) */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1,            /* initialization mode */
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_FAILED = 1 << 3,     /* a step was refused (fmi2Discard) */
    S_TERMINATED = 1 << 4,
    S_ERROR = 1 << 5,
};
#define S_ANY (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)

static const char *state_name(int s)
{
    switch (s) {
    case S_INSTANTIATED: return "Instantiated";
    case S_INIT: return "InitializationMode";
    case S_STEP_COMPLETE: return "StepComplete";
    case S_STEP_FAILED: return "StepFailed";
    case S_TERMINATED: return "Terminated";
    case S_ERROR: return "Error";
    default: return "?";
    }
}

/* allowed states per function (FMI 2.0 section 4.2.4, Co-Simulation) */
#define MASK_SETUP S_INSTANTIATED
#define MASK_ENTER_INIT S_INSTANTIATED
#define MASK_EXIT_INIT S_INIT
#define MASK_TERMINATE (S_STEP_COMPLETE | S_STEP_FAILED | S_ERROR)
#define MASK_RESET S_ANY
#define MASK_GET (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define MASK_SET (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define MASK_FMU_STATE S_ANY
#define MASK_DO_STEP S_STEP_COMPLETE
#define MASK_STATUS (S_STEP_COMPLETE | S_STEP_FAILED | S_TERMINATED | S_ERROR)

/* variable types and pythonfmu's causality / variability enums */
enum { T_NONE = 0, T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
enum { C_PARAMETER = 0, C_CALCULATED = 1, C_INPUT = 2, C_OUTPUT = 3, C_LOCAL = 4 };
enum { V_CONSTANT = 0, V_FIXED = 1, V_TUNABLE = 2, V_DISCRETE = 3, V_CONTINUOUS = 4 };
static const char *const TYPE_NAMES[] = {"unknown", "Real", "Integer", "Boolean", "String"};

typedef struct {
    unsigned char type, causality, variability;
    char *name;
} variable;

typedef struct {
    volatile uint32_t magic;
    pthread_mutex_t mu;         /* held across every call, messages included */
    int users;                  /* calls between the registry look-up and the end (atomic) */
    int state;                  /* S_... */
    int terminated;             /* fmi2Terminated: a step was refused for good */
    variable *vars;             /* by value reference */
    size_t nvars;
    int path_slot;              /* index in g_paths of the sys.path entry it holds, or -1 */
    char *name;
    char *resources;
    char *model_id;
    fmi2CallbackFunctions cb;
    int logging_on;
    char **cats;
    size_t ncats;
    int visible;
    PyObject *cls;              /* owned */
    PyObject *obj;              /* owned, never NULL after instantiate */
    message *msgs;
    size_t nmsgs, capmsgs;
    char **strs;                /* fmi2GetString results, valid until the next call */
    size_t nstrs;
    double start_time;
    double last_ok_time;        /* end of the last successful step */
    fmi2Status last_step;
} instance;

typedef struct {
    volatile uint32_t magic;
    PyObject *state;            /* owned: what _get_fmu_state returned */
    PyObject *bytes;            /* owned cache of the serialized state (header + bytes), or NULL */
    int fsm;                    /* the instance's state machine state, flags and times */
    int terminated;
    fmi2Status last_step;
    double last_ok_time, start_time;
} fmu_state;

/* ---- process-wide state ------------------------------------------------------------- */

static pthread_mutex_t g_boot_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_booted;            /* 1 ok, -1 failed for good */
static char g_boot_error[1024];
static int g_owns_python;       /* we initialized it (C host) */
static PyInterpreterState *g_interp;
static pthread_key_t g_tstate_key;

static PyObject *s_setup_experiment, *s_enter_init, *s_exit_init, *s_terminate, *s_do_step,
    *s_get_real, *s_get_integer, *s_get_boolean, *s_get_string, *s_set_real, *s_set_integer,
    *s_set_boolean, *s_set_string, *s_get_state, *s_set_state, *s_to_bytes, *s_from_bytes,
    *s_log_queue, *s_status, *s_category, *s_msg;

/* a thread with a Python thread state created by us exits: delete that state */
static void thread_gone(void *p)
{
    PyThreadState *ts = (PyThreadState *)p;
    if (!ts || !Py_IsInitialized() || py_finalizing())
        return;
    PyEval_RestoreThread(ts);
    PyThreadState_Clear(ts);
    PyThreadState_DeleteCurrent();
}

static inline PyGILState_STATE gil_acquire(void)
{
    if (PyGILState_GetThisThreadState() == NULL) {
        /* a thread Python has never seen (a C host's or libcosim's worker): give it a thread
         * state of its own for its whole life; PyGILState_Ensure then finds and keeps it */
        PyThreadState *ts = PyThreadState_New(g_interp);
        if (ts)
            pthread_setspecific(g_tstate_key, ts);
    }
    return PyGILState_Ensure();
}

static char *xstrdup(const char *s)
{
    if (!s) s = "";
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* ---- messages ----------------------------------------------------------------------- */

static int wanted(const instance *in, fmi2Status status, const char *category)
{
    if (status >= fmi2Warning) return 1;
    if (!in->logging_on) return 0;
    if (in->ncats == 0) return 1;
    for (size_t i = 0; i < in->ncats; i++)
        if (!strcmp(in->cats[i], category) || !strcmp(in->cats[i], "logAll")) return 1;
    return 0;
}

/* queue a message; `format` texts have pythonfmu's "%%" escapes, which are undone */
static void push(instance *in, fmi2Status status, const char *category, const char *text,
                 int format)
{
    if (!category) category = status >= fmi2Error ? "logStatusError" : "logAll";
    if (!wanted(in, status, category)) return;
    if (in->nmsgs == in->capmsgs) {
        size_t cap = in->capmsgs ? 2 * in->capmsgs : 4;
        message *m = realloc(in->msgs, cap * sizeof *m);
        if (!m) return;
        in->msgs = m;
        in->capmsgs = cap;
    }
    char *t = xstrdup(text);
    char *c = xstrdup(category);
    if (!t || !c) { free(t); free(c); return; }
    if (format) {
        char *w = t;
        for (const char *r = t; *r; r++, w++) {
            *w = *r;
            if (r[0] == '%' && r[1] == '%') r++;
        }
        *w = '\0';
    }
    in->msgs[in->nmsgs++] = (message){status, c, t};
}

static void pushf(instance *in, fmi2Status status, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    push(in, status, NULL, buf, 0);
}

/* after the GIL is released */
static void emit(instance *in)
{
    if (!in->nmsgs) return;
    message *msgs = in->msgs;       /* taken out: a logger may call back into the instance */
    size_t n = in->nmsgs;
    in->msgs = NULL;
    in->nmsgs = in->capmsgs = 0;
    for (size_t i = 0; i < n; i++) {
        message *m = &msgs[i];
        if (in->cb.logger)
            in->cb.logger(in->cb.componentEnvironment, in->name, m->status, m->category,
                          "%s", m->text);
        free(m->text);
        free(m->category);
    }
    free(msgs);
}

static char *utf8_of(PyObject *o)
{
    PyObject *s = o && PyUnicode_Check(o) ? (Py_INCREF(o), o) : (o ? PyObject_Str(o) : NULL);
    char *out = NULL;
    if (s) {
        PyObject *b = PyUnicode_AsEncodedString(s, "utf-8", "backslashreplace");
        if (b) {
            out = xstrdup(PyBytes_AS_STRING(b));
            Py_DECREF(b);
        }
        Py_DECREF(s);
    }
    PyErr_Clear();
    return out;
}

/* move the slave's log_queue into the instance's messages (GIL held) */
static void drain(instance *in)
{
    PyObject *q = PyObject_GetAttr(in->obj, s_log_queue);
    if (!q) { PyErr_Clear(); return; }
    if (PyList_Check(q) && PyList_GET_SIZE(q) > 0) {
        Py_ssize_t n = PyList_GET_SIZE(q);
        for (Py_ssize_t i = 0; i < n; i++) {
            PyObject *item = PyList_GET_ITEM(q, i);
            long status = fmi2OK;
            PyObject *st = PyObject_GetAttr(item, s_status);
            if (st) {
                status = PyLong_AsLong(st);
                Py_DECREF(st);
            }
            if (PyErr_Occurred() || status < fmi2OK || status > fmi2Pending) {
                PyErr_Clear();
                status = fmi2OK;
            }
            PyObject *cat = PyObject_GetAttr(item, s_category);
            if (!cat) PyErr_Clear();
            PyObject *msg = PyObject_GetAttr(item, s_msg);
            if (!msg) PyErr_Clear();
            char *c = cat && cat != Py_None ? utf8_of(cat) : NULL;
            char *m = msg ? utf8_of(msg) : utf8_of(item);
            PyErr_Clear();
            push(in, (fmi2Status)status, c, m ? m : "(unreadable log message)", 1);
            free(c);
            free(m);
            Py_XDECREF(cat);
            Py_XDECREF(msg);
        }
        if (PyList_SetSlice(q, 0, n, NULL) != 0) PyErr_Clear();
    }
    Py_DECREF(q);
}

/* the pending exception as "<what> raised:\n<traceback>", logged; returns fmi2Error */
static fmi2Status py_fail(instance *in, const char *what)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (value && tb) PyException_SetTraceback(value, tb);
    char *text = NULL;
    PyObject *mod = PyImport_ImportModule("traceback");
    if (mod) {
        PyObject *lines = PyObject_CallMethod(mod, "format_exception", "OOO",
                                              type ? type : Py_None, value ? value : Py_None,
                                              tb ? tb : Py_None);
        if (lines) {
            PyObject *sep = PyUnicode_FromString("");
            PyObject *joined = sep ? PyUnicode_Join(sep, lines) : NULL;
            text = joined ? utf8_of(joined) : NULL;
            Py_XDECREF(joined);
            Py_XDECREF(sep);
            Py_DECREF(lines);
        }
        Py_DECREF(mod);
    }
    PyErr_Clear();
    if (!text && value) text = utf8_of(value);
    size_t len = text ? strlen(text) : 0;
    while (len && text[len - 1] == '\n') text[--len] = '\0';
    pushf(in, fmi2Error, "%s raised a Python exception:\n%s", what,
          text ? text : "(no description)");
    free(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return fmi2Error;
}

/* ---- boot --------------------------------------------------------------------------- */

static int intern_names(void)
{
#define NAME(var, s) if (!((var) = PyUnicode_InternFromString(s))) return -1
    NAME(s_setup_experiment, "setup_experiment");
    NAME(s_enter_init, "enter_initialization_mode");
    NAME(s_exit_init, "exit_initialization_mode");
    NAME(s_terminate, "terminate");
    NAME(s_do_step, "do_step");
    NAME(s_get_real, "get_real");
    NAME(s_get_integer, "get_integer");
    NAME(s_get_boolean, "get_boolean");
    NAME(s_get_string, "get_string");
    NAME(s_set_real, "set_real");
    NAME(s_set_integer, "set_integer");
    NAME(s_set_boolean, "set_boolean");
    NAME(s_set_string, "set_string");
    NAME(s_get_state, "_get_fmu_state");
    NAME(s_set_state, "_set_fmu_state");
    NAME(s_to_bytes, "_fmu_state_to_bytes");
    NAME(s_from_bytes, "_fmu_state_from_bytes");
    NAME(s_log_queue, "log_queue");
    NAME(s_status, "status");
    NAME(s_category, "category");
    NAME(s_msg, "msg");
#undef NAME
    return 0;
}

static int python_error(char *err, size_t n, const char *what)
{
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    char *text = value ? utf8_of(value) : NULL;
    snprintf(err, n, "%s: %s", what, text ? text : "unknown Python error");
    free(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
    return -1;
}

static int start_python(const ccn_boot_config *cfg, char *err, size_t n)
{
    const char *home = cfg->home && *cfg->home ? cfg->home : NULL;
    if (home) {
        char probe[PATH_MAX + 64];
        struct stat st;
        snprintf(probe, sizeof probe, "%s/lib/python%d.%d/os.py", home, PY_MAJOR_VERSION,
                 PY_MINOR_VERSION);
        if (stat(probe, &st) != 0) {
            snprintf(err, n, "the Python home '%s' has no standard library (no %s): set "
                     "CRANE_COSIM_PYTHON_HOME to the prefix of a Python %d.%d installation",
                     home, probe, PY_MAJOR_VERSION, PY_MINOR_VERSION);
            return -1;
        }
    }
    PyConfig config;
    PyConfig_InitPythonConfig(&config);
    config.install_signal_handlers = 0;   /* the host owns the signals */
    config.parse_argv = 0;
    config.site_import = 0;               /* only the recorded environment, below */
    config.user_site_directory = 0;
    PyStatus status = PyStatus_Ok();
    if (home) {
        char exe[PATH_MAX + 64];
        snprintf(exe, sizeof exe, "%s/bin/python%d.%d", home, PY_MAJOR_VERSION,
                 PY_MINOR_VERSION);
        status = PyConfig_SetBytesString(&config, &config.home, home);
        if (!PyStatus_Exception(status))
            status = PyConfig_SetBytesString(&config, &config.program_name, exe);
    }
    if (!PyStatus_Exception(status))
        status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    if (PyStatus_Exception(status)) {
        snprintf(err, n, "cannot initialize Python (home '%s'): %s%s%s", home ? home : "",
                 status.func ? status.func : "", status.func ? ": " : "",
                 status.err_msg ? status.err_msg : "unknown error");
        return -1;
    }
    /* this thread holds the GIL with the main thread state */
    /* the recorded site folders go to sys.path as they are: site.addsitedir() would
     * execute the .pth files found there, and these are absolute paths of the build
     * machine, where anyone may have planted one */
    int rc = 0;
    PyObject *sys_path = PySys_GetObject("path");         /* borrowed */
    if (!sys_path || !PyList_Check(sys_path)) {
        snprintf(err, n, "the new interpreter has no sys.path list");
        rc = -1;
    }
    for (size_t i = 0; i < cfg->n_site_dirs && rc == 0; i++) {
        PyObject *d = PyUnicode_DecodeFSDefault(cfg->site_dirs[i]);
        int has = d ? PySequence_Contains(sys_path, d) : -1;
        if (has == 0) has = PyList_Append(sys_path, d) == 0 ? 1 : -1;
        Py_XDECREF(d);
        if (has < 0) rc = python_error(err, n, "cannot extend sys.path");
    }
    if (rc == 0 && intern_names() != 0)
        rc = python_error(err, n, "cannot create names");
    g_interp = PyInterpreterState_Main();
    PyEval_SaveThread();                  /* release the GIL, keep the main thread state */
    return rc;
}

static pthread_once_t g_key_once = PTHREAD_ONCE_INIT;
static int g_key_ok;

static void make_key(void)
{
    g_key_ok = pthread_key_create(&g_tstate_key, thread_gone) == 0;
}

/* Thread-safe and idempotent. Initializing Python (C host) runs under g_boot_lock (and the
 * loader's flock, which serializes the other FMUs' copies); adopting a running interpreter
 * (Python host, or another FMU's copy initialized it) runs under the GIL, never under a
 * lock of ours, so a host thread that holds the GIL cannot deadlock against it. */
static int boot(const ccn_boot_config *cfg, char *err, size_t n)
{
    int rc = 0;
    pthread_once(&g_key_once, make_key);
    if (!g_key_ok) {
        snprintf(err, n, "pthread_key_create failed");
        return -1;
    }
    pthread_mutex_lock(&g_boot_lock);
    if (g_booted == 0 && !Py_IsInitialized()) {
        g_owns_python = 1;
        rc = start_python(cfg, err, n);
        g_booted = rc == 0 ? 1 : -1;
        if (rc != 0) snprintf(g_boot_error, sizeof g_boot_error, "%s", err);
        pthread_mutex_unlock(&g_boot_lock);
        return rc;
    }
    pthread_mutex_unlock(&g_boot_lock);
    if (!Py_IsInitialized()) {               /* our own initialization failed before */
        snprintf(err, n, "%s", g_boot_error);
        return -1;
    }
    g_interp = PyInterpreterState_Main();
    PyGILState_STATE g = gil_acquire();
    if (g_booted == 0) {
        if (intern_names() != 0) rc = python_error(err, n, "cannot create names");
        g_booted = rc == 0 ? 1 : -1;
        if (rc != 0) snprintf(g_boot_error, sizeof g_boot_error, "%s", err);
    } else if (g_booted == -1) {
        snprintf(err, n, "%s", g_boot_error);
        rc = -1;
    }
    PyGILState_Release(g);
    return rc;
}

/* ---- registries of live instances and FMU states -------------------------------------- */

/* a set of pointers (open addressing; 0 empty, 1 deleted), guarded by g_reg */
typedef struct {
    uintptr_t *slots;
    size_t cap, used;           /* used: live + deleted */
} ptrset;

static pthread_mutex_t g_reg = PTHREAD_MUTEX_INITIALIZER;
static ptrset g_instances, g_states;

static size_t ps_hash(uintptr_t p, size_t cap)
{
    uint64_t h = (uint64_t)p * 0x9E3779B97F4A7C15ull;
    return (size_t)(h >> 29) & (cap - 1);
}

static int ps_has(const ptrset *s, const void *p)
{
    uintptr_t k = (uintptr_t)p;
    if (!s->cap || k <= 1) return 0;
    for (size_t i = ps_hash(k, s->cap), j = 0; j < s->cap; i = (i + 1) & (s->cap - 1), j++) {
        if (s->slots[i] == k) return 1;
        if (s->slots[i] == 0) return 0;
    }
    return 0;
}

static int ps_add(ptrset *s, const void *p)
{
    if ((s->used + 1) * 2 > s->cap) {                 /* grow (and drop deleted slots) */
        size_t cap = s->cap ? s->cap * 2 : 64;
        uintptr_t *slots = calloc(cap, sizeof *slots);
        if (!slots) return -1;
        size_t used = 0;
        for (size_t i = 0; i < s->cap; i++) {
            uintptr_t k = s->slots[i];
            if (k <= 1) continue;
            size_t j = ps_hash(k, cap);
            while (slots[j]) j = (j + 1) & (cap - 1);
            slots[j] = k;
            used++;
        }
        free(s->slots);
        s->slots = slots;
        s->cap = cap;
        s->used = used;
    }
    uintptr_t k = (uintptr_t)p;
    size_t i = ps_hash(k, s->cap);
    while (s->slots[i] > 1) i = (i + 1) & (s->cap - 1);
    if (s->slots[i] == 0) s->used++;
    s->slots[i] = k;
    return 0;
}

static void ps_del(ptrset *s, const void *p)
{
    uintptr_t k = (uintptr_t)p;
    if (!s->cap || k <= 1) return;
    for (size_t i = ps_hash(k, s->cap), j = 0; j < s->cap; i = (i + 1) & (s->cap - 1), j++) {
        if (s->slots[i] == k) { s->slots[i] = 1; return; }
        if (s->slots[i] == 0) return;
    }
}

static int registered(ptrset *s, const void *p)
{
    pthread_mutex_lock(&g_reg);
    int ok = ps_has(s, p);
    pthread_mutex_unlock(&g_reg);
    return ok;
}

/* ---- instances ---------------------------------------------------------------------- */

/* the live instance c, its mutex locked; NULL (nothing dereferenced) if c is not one */
static instance *lock_instance(fmi2Component c)
{
    instance *in = (instance *)c;
    pthread_mutex_lock(&g_reg);
    int ok = ps_has(&g_instances, in);
    if (ok) __atomic_add_fetch(&in->users, 1, __ATOMIC_ACQ_REL);
    pthread_mutex_unlock(&g_reg);
    if (!ok) {
        fprintf(stderr, "crane-cosim FMI layer: call with a component that is not a live "
                "instance of this FMU (%p: freed already, or foreign); refused\n", c);
        return NULL;
    }
    pthread_mutex_lock(&in->mu);
    return in;
}

static void unlock_instance(instance *in)
{
    pthread_mutex_unlock(&in->mu);
    __atomic_sub_fetch(&in->users, 1, __ATOMIC_ACQ_REL);
}

/* is the call allowed in the instance's state? If not: the message, unlocked, 0 */
static int allowed(instance *in, const char *fmi_name, int mask)
{
    if (in->state & mask) return 1;
    pushf(in, fmi2Error, "%s is not allowed in state %s", fmi_name, state_name(in->state));
    emit(in);
    unlock_instance(in);
    return 0;
}

#define ENTER(c, fmi_name, mask)                         \
    instance *in = lock_instance(c);                     \
    if (!in) return fmi2Error;                           \
    if (!allowed(in, fmi_name, mask)) return fmi2Error;  \
    PyGILState_STATE gil_ = gil_acquire()

#define LEAVE(status) return leave(in, gil_, (status))

static fmi2Status leave(instance *in, PyGILState_STATE gil, fmi2Status status)
{
    drain(in);
    PyGILState_Release(gil);
    emit(in);
    unlock_instance(in);
    return status;
}

/* a refusal decided without Python (mutex held, GIL not): message, unlock, fmi2Error */
static fmi2Status refuse(instance *in, const char *fmt, ...)
{
    char buf[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    push(in, fmi2Error, NULL, buf, 0);
    emit(in);
    unlock_instance(in);
    return fmi2Error;
}

/* the slave's method `name` called with `args` */
static PyObject *call(instance *in, PyObject *name, PyObject *const *args, size_t nargs)
{
    PyObject *stack[4];
    stack[0] = in->obj;
    for (size_t i = 0; i < nargs; i++) stack[i + 1] = args[i];
    return PyObject_VectorcallMethod(name, stack, nargs + 1, NULL);
}

static PyObject *new_slave(instance *in)
{
    PyObject *args = PyTuple_New(0);
    PyObject *kw = Py_BuildValue("{s:s,s:N,s:O}", "instance_name", in->name, "resources",
                                 PyUnicode_DecodeFSDefault(in->resources), "visible",
                                 in->visible ? Py_True : Py_False);
    PyObject *obj = args && kw ? PyObject_Call(in->cls, args, kw) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kw);
    return obj;
}

static char *read_module_name(instance *in)
{
    char path[PATH_MAX + 32], line[512];
    snprintf(path, sizeof path, "%s/slavemodule.txt", in->resources);
    FILE *f = fopen(path, "r");
    if (!f) {
        pushf(in, fmi2Error, "fmi2Instantiate: cannot read %s", path);
        return NULL;
    }
    char *ok = fgets(line, sizeof line, f);
    fclose(f);
    size_t a = 0, b = ok ? strlen(line) : 0;
    while (a < b && (line[a] == ' ' || line[a] == '\t')) a++;
    while (b > a && strchr(" \t\r\n", line[b - 1])) b--;
    line[b] = '\0';
    if (a == b) {
        pushf(in, fmi2Error, "fmi2Instantiate: %s names no module", path);
        return NULL;
    }
    return xstrdup(line + a);
}

/* ---- sys.path entries of the instances (GIL held for all of these) -------------------- */

typedef struct {
    char *path;
    size_t count;               /* instances holding it */
} path_entry;

static path_entry *g_paths;
static size_t g_npaths;

/* put in->resources at sys.path[0] unless it is there already (then it is not ours to
 * remove); count the instance as one of its holders. 0 on success. */
static int hold_path(instance *in)
{
    for (size_t i = 0; i < g_npaths; i++) {
        if (g_paths[i].path && !strcmp(g_paths[i].path, in->resources)) {
            g_paths[i].count++;
            in->path_slot = (int)i;
            return 0;
        }
    }
    PyObject *sys_path = PySys_GetObject("path");         /* borrowed */
    PyObject *res = PyUnicode_DecodeFSDefault(in->resources);
    if (!res || !sys_path || !PyList_Check(sys_path)) {
        Py_XDECREF(res);
        if (PyErr_Occurred()) return py_fail(in, "fmi2Instantiate"), -1;
        pushf(in, fmi2Error, "fmi2Instantiate: sys.path is not a list");
        return -1;
    }
    int has = PySequence_Contains(sys_path, res);
    if (has == 0 && PyList_Insert(sys_path, 0, res) != 0) has = -1;
    Py_DECREF(res);
    if (has < 0) return py_fail(in, "fmi2Instantiate (sys.path)"), -1;
    if (has == 1) return 0;                               /* someone else's entry */
    size_t slot = g_npaths;
    for (size_t i = 0; i < g_npaths; i++)
        if (!g_paths[i].path) { slot = i; break; }
    if (slot == g_npaths) {
        path_entry *p = realloc(g_paths, (g_npaths + 1) * sizeof *p);
        if (!p) { pushf(in, fmi2Error, "fmi2Instantiate: out of memory"); return -1; }
        g_paths = p;
        g_npaths++;
    }
    g_paths[slot].path = xstrdup(in->resources);
    g_paths[slot].count = 1;
    in->path_slot = (int)slot;
    return 0;
}

/* the instance lets go of its sys.path entry; the last holder removes it (and its cached
 * finder), so a folder deleted and re-created later is never imported from */
static void release_path(instance *in)
{
    if (in->path_slot < 0) return;
    path_entry *e = &g_paths[in->path_slot];
    in->path_slot = -1;
    if (--e->count > 0) return;
    PyObject *sys_path = PySys_GetObject("path");
    PyObject *res = PyUnicode_DecodeFSDefault(e->path);
    if (res && sys_path && PyList_Check(sys_path)) {
        for (Py_ssize_t i = PyList_GET_SIZE(sys_path) - 1; i >= 0; i--) {
            int eq = PyObject_RichCompareBool(PyList_GET_ITEM(sys_path, i), res, Py_EQ);
            if (eq == 1) { PySequence_DelItem(sys_path, i); break; }
        }
        PyObject *cache = PySys_GetObject("path_importer_cache");
        if (cache && PyDict_Check(cache) && PyDict_DelItem(cache, res) != 0) PyErr_Clear();
    }
    Py_XDECREF(res);
    PyErr_Clear();
    free(e->path);
    e->path = NULL;
}

/* ---- the variable table ------------------------------------------------------------- */

static void free_vars(instance *in)
{
    for (size_t i = 0; i < in->nvars; i++) free(in->vars[i].name);
    free(in->vars);
    in->vars = NULL;
    in->nvars = 0;
}

static long enum_value(PyObject *var, const char *attr, long dflt)
{
    PyObject *o = PyObject_GetAttrString(var, attr);
    long v = dflt;
    if (o && o != Py_None) {
        PyObject *val = PyObject_GetAttrString(o, "value");
        if (val) {
            v = PyLong_AsLong(val);
            Py_DECREF(val);
        }
    }
    Py_XDECREF(o);
    if (PyErr_Occurred()) { PyErr_Clear(); v = dflt; }
    return v;
}

/* type, causality and variability of every variable, from the slave's `vars` (pythonfmu:
 * value reference -> ScalarVariable; the same registration writes modelDescription.xml) */
static int read_vars(instance *in)
{
    PyObject *vars = PyObject_GetAttrString(in->obj, "vars");
    if (!vars || !PyDict_Check(vars)) {
        Py_XDECREF(vars);
        PyErr_Clear();
        pushf(in, fmi2Error, "fmi2Instantiate: the slave has no variable table (vars)");
        return -1;
    }
    Py_ssize_t pos = 0, n = 0;
    PyObject *k, *v;
    long max_vr = -1;
    while (PyDict_Next(vars, &pos, &k, &v)) {
        long vr = PyLong_AsLong(k);
        if (vr == -1 && PyErr_Occurred()) { PyErr_Clear(); continue; }
        if (vr > max_vr && vr < (1L << 24)) max_vr = vr;
        n++;
    }
    in->nvars = (size_t)(max_vr + 1);
    in->vars = calloc(in->nvars ? in->nvars : 1, sizeof *in->vars);
    if (!in->vars) { Py_DECREF(vars); pushf(in, fmi2Error, "fmi2Instantiate: out of memory"); return -1; }
    pos = 0;
    while (PyDict_Next(vars, &pos, &k, &v)) {
        long vr = PyLong_AsLong(k);
        if (vr < 0 || vr > max_vr) { PyErr_Clear(); continue; }
        const char *tn = Py_TYPE(v)->tp_name;
        variable *x = &in->vars[vr];
        x->type = !strcmp(tn, "Real") ? T_REAL : !strcmp(tn, "Integer") ? T_INTEGER
                : !strcmp(tn, "Boolean") ? T_BOOLEAN : !strcmp(tn, "String") ? T_STRING
                : T_NONE;
        x->causality = (unsigned char)enum_value(v, "causality", C_LOCAL);
        x->variability = (unsigned char)enum_value(v, "variability", V_CONTINUOUS);
        PyObject *name = PyObject_GetAttrString(v, "name");
        x->name = name ? utf8_of(name) : NULL;
        Py_XDECREF(name);
        PyErr_Clear();
        if (!x->name) x->name = xstrdup("?");
    }
    Py_DECREF(vars);
    return 0;
}

/* every reference of a get (set = 0) or set (set = 1) of type `type` valid in the current
 * state? Else the first problem as the message and 0. Mutex held, no GIL needed. */
static int check_refs(instance *in, const char *fmi_name, int type, int set,
                      const fmi2ValueReference vr[], size_t n, const void *values)
{
    if (n && (!vr || !values)) {
        pushf(in, fmi2Error, "%s: %zu values but no %s array", fmi_name, n,
              vr ? "value" : "value reference");
        return 0;
    }
    for (size_t i = 0; i < n; i++) {
        fmi2ValueReference r = vr[i];
        if (r >= in->nvars || in->vars[r].type == T_NONE) {
            pushf(in, fmi2Error, "%s: value reference %u is not a variable of this FMU%s",
                  fmi_name, (unsigned)r, set ? " (nothing was set)" : "");
            return 0;
        }
        const variable *x = &in->vars[r];
        if (x->type != type) {
            pushf(in, fmi2Error, "%s: %s (value reference %u) is a%s %s variable%s", fmi_name,
                  x->name, (unsigned)r, x->type == T_INTEGER ? "n" : "", TYPE_NAMES[x->type],
                  set ? " (nothing was set)" : "");
            return 0;
        }
        if (!set) continue;
        const char *why = NULL;
        if (x->causality == C_OUTPUT) why = "is an output: it cannot be set";
        else if (x->causality == C_CALCULATED) why = "is a calculated parameter: it cannot be set";
        else if (x->causality == C_LOCAL) why = "is a local variable: it cannot be set";
        else if (x->variability == V_CONSTANT) why = "is a constant: it cannot be set";
        else if (x->causality == C_PARAMETER && x->variability == V_FIXED
                 && !(in->state & (S_INSTANTIATED | S_INIT)))
            why = "is a fixed parameter: it can be set only before fmi2ExitInitializationMode";
        if (why) {
            pushf(in, fmi2Error, "%s: %s (value reference %u) %s (state %s; nothing was set)",
                  fmi_name, x->name, (unsigned)r, why, state_name(in->state));
            return 0;
        }
    }
    return 1;
}

/* import the slave class and create the slave (GIL held); 0 on success */
static int create(instance *in)
{
    if (hold_path(in) != 0) return -1;
    char *module_name = read_module_name(in);
    if (!module_name) return -1;
    PyObject *mod = PyImport_ImportModule(module_name);
    if (!mod) {
        char what[600];
        snprintf(what, sizeof what, "fmi2Instantiate: import %s", module_name);
        free(module_name);
        return py_fail(in, what), -1;
    }
    in->cls = PyObject_GetAttrString(mod, in->model_id);
    Py_DECREF(mod);
    if (!in->cls) {
        PyErr_Clear();
        pushf(in, fmi2Error, "fmi2Instantiate: module %s has no class %s (the model "
              "identifier)", module_name, in->model_id);
        free(module_name);
        return -1;
    }
    free(module_name);
    in->obj = new_slave(in);
    if (!in->obj) return py_fail(in, "fmi2Instantiate: creating the slave"), -1;
    return read_vars(in);
}

static void free_strings(instance *in)
{
    for (size_t i = 0; i < in->nstrs; i++) free(in->strs[i]);
    free(in->strs);
    in->strs = NULL;
    in->nstrs = 0;
}

static void free_memory(instance *in)
{
    free_strings(in);
    free_vars(in);
    for (size_t i = 0; i < in->ncats; i++) free(in->cats[i]);
    free(in->cats);
    for (size_t i = 0; i < in->nmsgs; i++) { free(in->msgs[i].text); free(in->msgs[i].category); }
    free(in->msgs);
    free(in->name);
    free(in->resources);
    free(in->model_id);
    pthread_mutex_destroy(&in->mu);
    in->magic = 0;              /* volatile: the store is not optimised away */
    free(in);
}

static fmi2Component instantiate(fmi2String instanceName, fmi2Type fmuType,
                                 const char *resources_dir, const char *model_identifier,
                                 const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                 fmi2Boolean loggingOn)
{
    instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    pthread_mutexattr_t attr;
    pthread_mutexattr_init(&attr);
    pthread_mutexattr_settype(&attr, PTHREAD_MUTEX_RECURSIVE);   /* a logger may call back */
    pthread_mutex_init(&in->mu, &attr);
    pthread_mutexattr_destroy(&attr);
    in->magic = INSTANCE_MAGIC;
    in->state = S_INSTANTIATED;
    in->path_slot = -1;
    in->name = xstrdup(instanceName ? instanceName : "");
    in->resources = xstrdup(resources_dir);
    in->model_id = xstrdup(model_identifier);
    if (functions) in->cb = *functions;
    in->logging_on = loggingOn != fmi2False;
    in->visible = visible != fmi2False;
    in->last_step = fmi2OK;
    if (!in->name || !in->resources || !in->model_id) {
        free_memory(in);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        pushf(in, fmi2Error, "fmi2Instantiate: this FMU supports Co-Simulation only");
        emit(in);
        free_memory(in);
        return NULL;
    }
    PyGILState_STATE g = gil_acquire();
    int rc = create(in);
    if (in->obj) drain(in);
    if (rc != 0) {
        Py_CLEAR(in->obj);
        Py_CLEAR(in->cls);
        release_path(in);
    }
    PyGILState_Release(g);
    emit(in);
    if (rc == 0) {
        pthread_mutex_lock(&g_reg);
        if (ps_add(&g_instances, in) != 0) rc = -1;
        pthread_mutex_unlock(&g_reg);
        if (rc != 0) {
            g = gil_acquire();
            Py_CLEAR(in->obj);
            Py_CLEAR(in->cls);
            release_path(in);
            PyGILState_Release(g);
        }
    }
    if (rc != 0) {
        free_memory(in);
        return NULL;
    }
    return in;
}

static void freeInstance(fmi2Component c)
{
    instance *in = (instance *)c;
    pthread_mutex_lock(&g_reg);
    int ok = ps_has(&g_instances, in);
    if (ok) ps_del(&g_instances, in);         /* from now on every call on it is refused */
    pthread_mutex_unlock(&g_reg);
    if (!ok) {
        fprintf(stderr, "crane-cosim FMI layer: fmi2FreeInstance of a component that is not a "
                "live instance of this FMU (%p: freed already, or foreign); ignored\n", c);
        return;
    }
    for (;;) {                                /* wait for calls still under way on it */
        pthread_mutex_lock(&in->mu);
        if (__atomic_load_n(&in->users, __ATOMIC_ACQUIRE) == 0) break;
        pthread_mutex_unlock(&in->mu);
        sched_yield();
    }
    PyGILState_STATE g = gil_acquire();
    drain(in);
    Py_CLEAR(in->obj);
    Py_CLEAR(in->cls);
    release_path(in);
    if (g_owns_python) {            /* nobody else flushes Python's buffers: we never finalize */
        const char *streams[] = {"stdout", "stderr"};
        for (int i = 0; i < 2; i++) {
            PyObject *s = PySys_GetObject(streams[i]);
            PyObject *r = s && s != Py_None ? PyObject_CallMethod(s, "flush", NULL) : NULL;
            Py_XDECREF(r);
        }
        PyErr_Clear();
    }
    PyGILState_Release(g);
    emit(in);
    pthread_mutex_unlock(&in->mu);
    free_memory(in);
}

static fmi2Status setDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                  const fmi2String cats[])
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    for (size_t i = 0; i < in->ncats; i++) free(in->cats[i]);
    free(in->cats);
    in->cats = NULL;
    in->ncats = 0;
    in->logging_on = on != fmi2False;
    fmi2Status st = fmi2OK;
    if (n && cats) {
        in->cats = calloc(n, sizeof *in->cats);
        if (!in->cats) st = fmi2Error;
        for (size_t i = 0; st == fmi2OK && i < n; i++)
            if (cats[i]) in->cats[in->ncats++] = xstrdup(cats[i]);
    }
    unlock_instance(in);
    return st;
}

/* a lifecycle method: False refuses (fmi2Error), an exception is an error */
static fmi2Status lifecycle(instance *in, PyObject *name, const char *fmi_name,
                            PyObject *const *args, size_t nargs)
{
    PyObject *r = call(in, name, args, nargs);
    if (!r) return py_fail(in, fmi_name);
    fmi2Status st = fmi2OK;
    if (r == Py_False) {
        pushf(in, fmi2Error, "%s: the slave refused (%s returned False)", fmi_name,
              PyUnicode_AsUTF8(name));
        st = fmi2Error;
    }
    Py_DECREF(r);
    return st;
}

static fmi2Status setupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                                  fmi2Real start, fmi2Boolean stopDef, fmi2Real stop)
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetupExperiment", MASK_SETUP)) return fmi2Error;
    if (!isfinite(start) || (stopDef && !(stop >= start)) || (tolDef && !(tol >= 0.0)))
        return refuse(in, "fmi2SetupExperiment: startTime = %g s must be finite, stopTime "
                      "(%g s, if defined) not before it and the tolerance (%g, if defined) "
                      ">= 0", start, stopDef ? stop : NAN, tolDef ? tol : NAN);
    PyGILState_STATE gil_ = gil_acquire();
    PyObject *a[3] = {PyFloat_FromDouble(start),
                      stopDef ? PyFloat_FromDouble(stop) : (Py_INCREF(Py_None), Py_None),
                      tolDef ? PyFloat_FromDouble(tol) : (Py_INCREF(Py_None), Py_None)};
    fmi2Status st = a[0] && a[1] && a[2]
        ? lifecycle(in, s_setup_experiment, "fmi2SetupExperiment", a, 3)
        : py_fail(in, "fmi2SetupExperiment");
    for (int i = 0; i < 3; i++) Py_XDECREF(a[i]);
    if (st == fmi2OK) in->start_time = in->last_ok_time = start;
    LEAVE(st);
}

static fmi2Status enterInitializationMode(fmi2Component c)
{
    ENTER(c, "fmi2EnterInitializationMode", MASK_ENTER_INIT);
    fmi2Status st = lifecycle(in, s_enter_init, "fmi2EnterInitializationMode", NULL, 0);
    if (st == fmi2OK) in->state = S_INIT;
    LEAVE(st);
}

/* refused (a bad parameter or input): fmi2Error and the Error state, from which the
 * instance can be terminated, reset or freed */
static fmi2Status exitInitializationMode(fmi2Component c)
{
    ENTER(c, "fmi2ExitInitializationMode", MASK_EXIT_INIT);
    fmi2Status st = lifecycle(in, s_exit_init, "fmi2ExitInitializationMode", NULL, 0);
    in->state = st == fmi2OK ? S_STEP_COMPLETE : S_ERROR;
    LEAVE(st);
}

static fmi2Status terminate(fmi2Component c)
{
    ENTER(c, "fmi2Terminate", MASK_TERMINATE);
    fmi2Status st = lifecycle(in, s_terminate, "fmi2Terminate", NULL, 0);
    in->state = st == fmi2OK ? S_TERMINATED : S_ERROR;
    LEAVE(st);
}

static fmi2Status reset(fmi2Component c)
{
    ENTER(c, "fmi2Reset", MASK_RESET);
    drain(in);                              /* the old slave's last words */
    PyObject *obj = new_slave(in);
    fmi2Status st = fmi2OK;
    if (!obj) {
        st = py_fail(in, "fmi2Reset: creating a new slave");   /* the old one stays */
    } else {
        PyObject *old = in->obj;
        in->obj = obj;
        Py_DECREF(old);
        in->last_ok_time = in->start_time = 0.0;
        in->last_step = fmi2OK;
        in->state = S_INSTANTIATED;
        in->terminated = 0;
    }
    LEAVE(st);
}

/* ---- values ------------------------------------------------------------------------- */

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n)
{
    PyObject *l = PyList_New((Py_ssize_t)n);
    if (!l) return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject *o = PyLong_FromUnsignedLong(vr[i]);
        if (!o) { Py_DECREF(l); return NULL; }
        PyList_SET_ITEM(l, (Py_ssize_t)i, o);
    }
    return l;
}

/* call getter `name` and return its result as a fast sequence of n items, or NULL */
static PyObject *get_values(instance *in, PyObject *name, const char *fmi_name,
                            const fmi2ValueReference vr[], size_t n)
{
    PyObject *vrs = vr_list(vr, n);
    if (!vrs) return py_fail(in, fmi_name), NULL;
    PyObject *r = call(in, name, &vrs, 1);
    Py_DECREF(vrs);
    if (!r) return py_fail(in, fmi_name), NULL;
    PyObject *seq = PySequence_Fast(r, "the getter must return a sequence");
    Py_DECREF(r);
    if (!seq) return py_fail(in, fmi_name), NULL;
    if ((size_t)PySequence_Fast_GET_SIZE(seq) != n) {
        pushf(in, fmi2Error, "%s: %s returned %zd values for %zu value references", fmi_name,
              PyUnicode_AsUTF8(name), PySequence_Fast_GET_SIZE(seq), n);
        Py_DECREF(seq);
        return NULL;
    }
    return seq;
}

/* the opening of every get: state, then the references (before any Python) */
#define ENTER_GET(c, fmi_name, type, vr, n, v)                                      \
    instance *in = lock_instance(c);                                               \
    if (!in) return fmi2Error;                                                     \
    if (!allowed(in, fmi_name, MASK_GET)) return fmi2Error;                        \
    if (!check_refs(in, fmi_name, type, 0, vr, n, v)) {                            \
        emit(in);                                                                  \
        unlock_instance(in);                                                       \
        return fmi2Error;                                                          \
    }                                                                              \
    if (n == 0) { unlock_instance(in); return fmi2OK; }                            \
    PyGILState_STATE gil_ = gil_acquire()

static fmi2Status getReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Real v[])
{
    ENTER_GET(c, "fmi2GetReal", T_REAL, vr, n, v);
    fmi2Status st = fmi2Error;
    PyObject *seq = get_values(in, s_get_real, "fmi2GetReal", vr, n);
    if (seq) {
        PyObject **items = PySequence_Fast_ITEMS(seq);
        st = fmi2OK;
        for (size_t i = 0; i < n; i++) {
            double d = PyFloat_AsDouble(items[i]);
            if (d == -1.0 && PyErr_Occurred()) { st = py_fail(in, "fmi2GetReal"); break; }
            v[i] = d;
        }
        Py_DECREF(seq);
    }
    LEAVE(st);
}

static fmi2Status getInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             fmi2Integer v[])
{
    ENTER_GET(c, "fmi2GetInteger", T_INTEGER, vr, n, v);
    fmi2Status st = fmi2Error;
    PyObject *seq = get_values(in, s_get_integer, "fmi2GetInteger", vr, n);
    if (seq) {
        PyObject **items = PySequence_Fast_ITEMS(seq);
        st = fmi2OK;
        for (size_t i = 0; i < n; i++) {
            long x = PyLong_AsLong(items[i]);
            if (x == -1 && PyErr_Occurred()) { st = py_fail(in, "fmi2GetInteger"); break; }
            if (x < INT_MIN || x > INT_MAX) {
                pushf(in, fmi2Error, "fmi2GetInteger: value %ld of reference %u does not fit "
                      "an fmi2Integer", x, (unsigned)vr[i]);
                st = fmi2Error;
                break;
            }
            v[i] = (fmi2Integer)x;
        }
        Py_DECREF(seq);
    }
    LEAVE(st);
}

static fmi2Status getBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             fmi2Boolean v[])
{
    ENTER_GET(c, "fmi2GetBoolean", T_BOOLEAN, vr, n, v);
    fmi2Status st = fmi2Error;
    PyObject *seq = get_values(in, s_get_boolean, "fmi2GetBoolean", vr, n);
    if (seq) {
        PyObject **items = PySequence_Fast_ITEMS(seq);
        st = fmi2OK;
        for (size_t i = 0; i < n; i++) {
            int x = PyObject_IsTrue(items[i]);
            if (x < 0) { st = py_fail(in, "fmi2GetBoolean"); break; }
            v[i] = x ? fmi2True : fmi2False;
        }
        Py_DECREF(seq);
    }
    LEAVE(st);
}

static fmi2Status getString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                            fmi2String v[])
{
    ENTER_GET(c, "fmi2GetString", T_STRING, vr, n, v);
    fmi2Status st = fmi2Error;
    PyObject *seq = get_values(in, s_get_string, "fmi2GetString", vr, n);
    if (seq) {
        free_strings(in);
        in->strs = calloc(n, sizeof *in->strs);
        st = in->strs ? fmi2OK : fmi2Error;
        PyObject **items = PySequence_Fast_ITEMS(seq);
        for (size_t i = 0; st == fmi2OK && i < n; i++) {
            char *s = utf8_of(items[i]);
            if (!s) { pushf(in, fmi2Error, "fmi2GetString: unreadable value"); st = fmi2Error; }
            in->strs[in->nstrs++] = s;
            v[i] = s;
        }
        Py_DECREF(seq);
    }
    LEAVE(st);
}

typedef PyObject *(*boxer)(const void *values, size_t i);
static PyObject *box_real(const void *v, size_t i) { return PyFloat_FromDouble(((const fmi2Real *)v)[i]); }
static PyObject *box_int(const void *v, size_t i) { return PyLong_FromLong(((const fmi2Integer *)v)[i]); }
static PyObject *box_bool(const void *v, size_t i) { return PyBool_FromLong(((const fmi2Boolean *)v)[i]); }
static PyObject *box_str(const void *v, size_t i)
{
    const char *s = ((const fmi2String *)v)[i];
    return PyUnicode_FromString(s ? s : "");
}

/* every reference is checked before anything is written; the values are boxed before the
 * slave's setter runs, so a failure there writes nothing either */
static fmi2Status set_values(fmi2Component c, PyObject *name, const char *fmi_name, int type,
                             const fmi2ValueReference vr[], size_t n, const void *values,
                             boxer box)
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    if (!allowed(in, fmi_name, MASK_SET)) return fmi2Error;
    if (!check_refs(in, fmi_name, type, 1, vr, n, values)) {
        emit(in);
        unlock_instance(in);
        return fmi2Error;
    }
    if (n == 0) { unlock_instance(in); return fmi2OK; }
    PyGILState_STATE gil_ = gil_acquire();
    fmi2Status st = fmi2OK;
    PyObject *a[2] = {vr_list(vr, n), PyList_New((Py_ssize_t)n)};
    if (a[0] && a[1]) {
        for (size_t i = 0; i < n; i++) {
            PyObject *o = box(values, i);
            if (!o) { st = py_fail(in, fmi_name); break; }
            PyList_SET_ITEM(a[1], (Py_ssize_t)i, o);
        }
        if (st == fmi2OK) {
            PyObject *r = call(in, name, a, 2);
            if (!r) st = py_fail(in, fmi_name);
            Py_XDECREF(r);
        }
    } else {
        st = py_fail(in, fmi_name);
    }
    Py_XDECREF(a[0]);
    Py_XDECREF(a[1]);
    LEAVE(st);
}

static fmi2Status setReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Real v[])
{
    return set_values(c, s_set_real, "fmi2SetReal", T_REAL, vr, n, v, box_real);
}

static fmi2Status setInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Integer v[])
{
    return set_values(c, s_set_integer, "fmi2SetInteger", T_INTEGER, vr, n, v, box_int);
}

static fmi2Status setBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Boolean v[])
{
    return set_values(c, s_set_boolean, "fmi2SetBoolean", T_BOOLEAN, vr, n, v, box_bool);
}

static fmi2Status setString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                            const fmi2String v[])
{
    return set_values(c, s_set_string, "fmi2SetString", T_STRING, vr, n, v, box_str);
}

/* ---- stepping ----------------------------------------------------------------------- */

/* do_step's result: True ok; False a refusal of the model (it logged why): fmi2Discard,
 * and the instance is done (fmi2Terminated true, StepFailed: the same step would be
 * refused again; a master may still restore an FMU state or reset); anything else (None:
 * the slave caught an exception and logged it; or a Python exception): fmi2Error, the
 * state unchanged. */
static fmi2Status doStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    (void)noSetPrior;
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2DoStep", MASK_DO_STEP)) return fmi2Error;
    if (!isfinite(t) || !isfinite(h) || !(h > 0.0))
        return refuse(in, "fmi2DoStep: currentCommunicationPoint = %g s and "
                      "communicationStepSize = %g s must be finite, the step size > 0", t, h);
    PyGILState_STATE gil_ = gil_acquire();
    fmi2Status st;
    PyObject *a[2] = {PyFloat_FromDouble(t), PyFloat_FromDouble(h)};
    PyObject *r = a[0] && a[1] ? call(in, s_do_step, a, 2) : NULL;
    Py_XDECREF(a[0]);
    Py_XDECREF(a[1]);
    if (!r) {
        st = py_fail(in, "fmi2DoStep");
    } else {
        st = r == Py_True ? fmi2OK : r == Py_False ? fmi2Discard : fmi2Error;
        if (st == fmi2Error && r != Py_None)
            pushf(in, fmi2Error, "fmi2DoStep: do_step returned %s, not a bool",
                  Py_TYPE(r)->tp_name);
        Py_DECREF(r);
    }
    if (st == fmi2OK) {
        in->last_ok_time = t + h;
    } else if (st == fmi2Discard) {
        in->state = S_STEP_FAILED;
        in->terminated = 1;
    }
    in->last_step = st;
    LEAVE(st);
}

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    return refuse(in, "%s", what);
}

static fmi2Status cancelStep(fmi2Component c)
{
    return unsupported(c, "fmi2CancelStep: no step is pending (fmi2DoStep never returns "
                          "fmi2Pending)");
}

static fmi2Status setRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                          size_t n, const fmi2Integer order[],
                                          const fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    return unsupported(c, "fmi2SetRealInputDerivatives: not supported, the FMU does not "
                          "interpolate inputs (canInterpolateInputs=\"false\")");
}

static fmi2Status getRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                           size_t n, const fmi2Integer order[], fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    return unsupported(c, "fmi2GetRealOutputDerivatives: not supported "
                          "(maxOutputDerivativeOrder=\"0\")");
}

static fmi2Status getDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                           size_t nu, const fmi2ValueReference z[],
                                           size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative: not supported "
                          "(providesDirectionalDerivative=\"false\")");
}

/* ---- status (FMI 2.0 section 4.2.3): a kind a function does not deliver is fmi2Discard */

static const char *kind_name(int k)
{
    switch (k) {
    case fmi2DoStepStatus: return "fmi2DoStepStatus";
    case fmi2PendingStatus: return "fmi2PendingStatus";
    case fmi2LastSuccessfulTime: return "fmi2LastSuccessfulTime";
    case fmi2Terminated: return "fmi2Terminated";
    default: return "an unknown status kind";
    }
}

static instance *enter_status(fmi2Component c, const char *fmi_name, const void *value)
{
    instance *in = lock_instance(c);
    if (!in) return NULL;
    if (!allowed(in, fmi_name, MASK_STATUS)) return NULL;
    if (!value) { refuse(in, "%s: no place for the value", fmi_name); return NULL; }
    return in;
}

static fmi2Status no_such_status(instance *in, const char *fmi_name, int k)
{
    pushf(in, fmi2Warning, "%s: %s is not delivered by this function (the FMU never "
          "returns fmi2Pending)", fmi_name, kind_name(k));
    emit(in);
    unlock_instance(in);
    return fmi2Discard;
}

static fmi2Status getStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    instance *in = enter_status(c, "fmi2GetStatus", v);
    if (!in) return fmi2Error;
    if (k != fmi2DoStepStatus) return no_such_status(in, "fmi2GetStatus", k);
    *v = in->last_step;
    unlock_instance(in);
    return fmi2OK;
}

static fmi2Status getRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    instance *in = enter_status(c, "fmi2GetRealStatus", v);
    if (!in) return fmi2Error;
    if (k != fmi2LastSuccessfulTime) return no_such_status(in, "fmi2GetRealStatus", k);
    *v = in->last_ok_time;
    unlock_instance(in);
    return fmi2OK;
}

static fmi2Status getIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    instance *in = enter_status(c, "fmi2GetIntegerStatus", v);
    if (!in) return fmi2Error;
    return no_such_status(in, "fmi2GetIntegerStatus", k);
}

static fmi2Status getBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    instance *in = enter_status(c, "fmi2GetBooleanStatus", v);
    if (!in) return fmi2Error;
    if (k != fmi2Terminated) return no_such_status(in, "fmi2GetBooleanStatus", k);
    *v = in->terminated ? fmi2True : fmi2False;
    unlock_instance(in);
    return fmi2OK;
}

static fmi2Status getStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    instance *in = enter_status(c, "fmi2GetStringStatus", v);
    if (!in) return fmi2Error;
    return no_such_status(in, "fmi2GetStringStatus", k);
}

/* ---- FMU state ---------------------------------------------------------------------- */

/* the serialized form: this header, then the slave's _fmu_state_to_bytes */
#define STATE_HEADER_MAGIC "CCNFMUS1"
#define STATE_HEADER_SIZE 32

static fmu_state *as_state(instance *in, fmi2FMUstate s, const char *fmi_name)
{
    fmu_state *st = (fmu_state *)s;
    if (!st || !registered(&g_states, st) || st->magic != STATE_MAGIC) {
        pushf(in, fmi2Error, "%s: not an FMU state of this FMU (%p: freed already, or "
              "foreign)", fmi_name, s);
        return NULL;
    }
    return st;
}

static void stamp(fmu_state *st, const instance *in)
{
    st->fsm = in->state;
    st->terminated = in->terminated;
    st->last_step = in->last_step;
    st->last_ok_time = in->last_ok_time;
    st->start_time = in->start_time;
}

/* store `obj` (a new reference) in *s, a new state if *s is NULL; the state-machine
 * fields from `from` */
static fmi2Status put_state(instance *in, fmi2FMUstate *s, PyObject *obj, const char *fmi_name,
                            const fmu_state *from)
{
    if (*s) {
        fmu_state *st = as_state(in, *s, fmi_name);
        if (!st) { Py_DECREF(obj); return fmi2Error; }
        Py_XSETREF(st->state, obj);
        Py_CLEAR(st->bytes);
        if (from) { st->fsm = from->fsm; st->terminated = from->terminated;
                    st->last_step = from->last_step; st->last_ok_time = from->last_ok_time;
                    st->start_time = from->start_time; }
        else stamp(st, in);
        return fmi2OK;
    }
    fmu_state *st = calloc(1, sizeof *st);
    if (!st) { Py_DECREF(obj); pushf(in, fmi2Error, "%s: out of memory", fmi_name); return fmi2Error; }
    st->magic = STATE_MAGIC;
    st->state = obj;
    if (from) { st->fsm = from->fsm; st->terminated = from->terminated;
                st->last_step = from->last_step; st->last_ok_time = from->last_ok_time;
                st->start_time = from->start_time; }
    else stamp(st, in);
    pthread_mutex_lock(&g_reg);
    int rc = ps_add(&g_states, st);
    pthread_mutex_unlock(&g_reg);
    if (rc != 0) {
        Py_DECREF(obj);
        free(st);
        pushf(in, fmi2Error, "%s: out of memory", fmi_name);
        return fmi2Error;
    }
    *s = st;
    return fmi2OK;
}

static fmi2Status getFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    ENTER(c, "fmi2GetFMUstate", MASK_FMU_STATE);
    fmi2Status st = fmi2Error;
    if (!s) {
        pushf(in, fmi2Error, "fmi2GetFMUstate: no place for the state");
    } else {
        PyObject *obj = call(in, s_get_state, NULL, 0);
        st = obj ? put_state(in, s, obj, "fmi2GetFMUstate", NULL)
                 : py_fail(in, "fmi2GetFMUstate");
    }
    LEAVE(st);
}

#define PRE_INIT (S_INSTANTIATED | S_INIT)

static fmi2Status setFMUstate(fmi2Component c, fmi2FMUstate s)
{
    ENTER(c, "fmi2SetFMUstate", MASK_FMU_STATE);
    fmi2Status st = fmi2Error;
    fmu_state *fs = as_state(in, s, "fmi2SetFMUstate");
    if (fs && (fs->fsm & PRE_INIT ? fs->fsm != in->state : (in->state & PRE_INIT) != 0)) {
        /* initialization mode changes how the slave computes its outputs: a state taken
         * before initialisation fits only the same state, one taken after only after */
        pushf(in, fmi2Error, "fmi2SetFMUstate: the state was taken in state %s, it cannot "
              "be restored into an instance in state %s", state_name(fs->fsm),
              state_name(in->state));
    } else if (fs) {
        PyObject *r = call(in, s_set_state, &fs->state, 1);
        /* the slave returns False when it could not restore the state (it logged why) */
        st = r ? (r == Py_False ? fmi2Error : fmi2OK) : py_fail(in, "fmi2SetFMUstate");
        Py_XDECREF(r);
        if (st == fmi2OK) {
            in->state = fs->fsm;
            in->terminated = fs->terminated;
            in->last_step = fs->last_step;
            in->last_ok_time = fs->last_ok_time;
            in->start_time = fs->start_time;
        }
    }
    LEAVE(st);
}

static fmi2Status freeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    if (!s || !*s) { unlock_instance(in); return fmi2OK; }
    fmu_state *fs = (fmu_state *)*s;
    pthread_mutex_lock(&g_reg);
    int ok = ps_has(&g_states, fs);
    if (ok) ps_del(&g_states, fs);
    pthread_mutex_unlock(&g_reg);
    if (!ok)
        return refuse(in, "fmi2FreeFMUstate: not an FMU state of this FMU (%p: freed "
                      "already, or foreign)", *s);
    PyGILState_STATE gil_ = gil_acquire();
    Py_CLEAR(fs->state);
    Py_CLEAR(fs->bytes);
    fs->magic = 0;
    free(fs);
    *s = NULL;
    LEAVE(fmi2OK);
}

/* the serialized state, cached on it (GIL held); NULL after logging */
static PyObject *state_bytes(instance *in, fmi2FMUstate s, const char *fmi_name)
{
    fmu_state *fs = as_state(in, s, fmi_name);
    if (!fs) return NULL;
    if (!fs->bytes) {
        PyObject *b = PyObject_CallMethodOneArg(in->cls, s_to_bytes, fs->state);
        if (!b) return py_fail(in, fmi_name), NULL;
        if (!PyBytes_Check(b)) {
            pushf(in, fmi2Error, "%s: _fmu_state_to_bytes returned %s, not bytes", fmi_name,
                  Py_TYPE(b)->tp_name);
            Py_DECREF(b);
            return NULL;
        }
        Py_ssize_t n = PyBytes_GET_SIZE(b);
        PyObject *full = PyBytes_FromStringAndSize(NULL, STATE_HEADER_SIZE + n);
        if (!full) { Py_DECREF(b); return py_fail(in, fmi_name), NULL; }
        char *p = PyBytes_AS_STRING(full);
        memset(p, 0, STATE_HEADER_SIZE);
        memcpy(p, STATE_HEADER_MAGIC, 8);
        p[8] = (char)fs->fsm;
        p[9] = (char)fs->terminated;
        p[10] = (char)fs->last_step;
        memcpy(p + 16, &fs->last_ok_time, 8);
        memcpy(p + 24, &fs->start_time, 8);
        memcpy(p + STATE_HEADER_SIZE, PyBytes_AS_STRING(b), (size_t)n);
        Py_DECREF(b);
        fs->bytes = full;
    }
    return fs->bytes;
}

static fmi2Status serializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    ENTER(c, "fmi2SerializedFMUstateSize", MASK_FMU_STATE);
    PyObject *b = state_bytes(in, s, "fmi2SerializedFMUstateSize");
    if (b && size) *size = (size_t)PyBytes_GET_SIZE(b);
    if (b && !size) pushf(in, fmi2Error, "fmi2SerializedFMUstateSize: no place for the size");
    LEAVE(b && size ? fmi2OK : fmi2Error);
}

static fmi2Status serializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte buf[],
                                    size_t size)
{
    ENTER(c, "fmi2SerializeFMUstate", MASK_FMU_STATE);
    fmi2Status st = fmi2Error;
    PyObject *b = state_bytes(in, s, "fmi2SerializeFMUstate");
    if (b) {
        size_t n = (size_t)PyBytes_GET_SIZE(b);
        if (size < n || !buf) {
            pushf(in, fmi2Error, "fmi2SerializeFMUstate: the buffer holds %zu bytes, the state "
                  "needs %zu", size, n);
        } else {
            memcpy(buf, PyBytes_AS_STRING(b), n);
            st = fmi2OK;
        }
    }
    LEAVE(st);
}

static int valid_fsm(int s)
{
    return s == S_INSTANTIATED || s == S_INIT || s == S_STEP_COMPLETE || s == S_STEP_FAILED
        || s == S_TERMINATED || s == S_ERROR;
}

static fmi2Status deSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size,
                                      fmi2FMUstate *s)
{
    instance *in = lock_instance(c);
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2DeSerializeFMUstate", MASK_FMU_STATE)) return fmi2Error;
    if (!s || (!buf && size))
        return refuse(in, "fmi2DeSerializeFMUstate: no data or no place for the state");
    fmu_state head;
    memset(&head, 0, sizeof head);
    if (size >= STATE_HEADER_SIZE && !memcmp(buf, STATE_HEADER_MAGIC, 8)) {
        head.fsm = (unsigned char)buf[8];
        head.terminated = (unsigned char)buf[9];
        head.last_step = (fmi2Status)(unsigned char)buf[10];
        memcpy(&head.last_ok_time, buf + 16, 8);
        memcpy(&head.start_time, buf + 24, 8);
    }
    if (size < STATE_HEADER_SIZE || memcmp(buf, STATE_HEADER_MAGIC, 8) != 0
        || !valid_fsm(head.fsm) || head.terminated > 1 || head.last_step > fmi2Error
        || !isfinite(head.last_ok_time) || !isfinite(head.start_time))
        return refuse(in, "fmi2DeSerializeFMUstate: these %zu bytes are not a serialized FMU "
                      "state of this FMU (no valid \"%s\" header)", size, STATE_HEADER_MAGIC);
    PyGILState_STATE gil_ = gil_acquire();
    fmi2Status st = fmi2Error;
    PyObject *b = PyBytes_FromStringAndSize(buf + STATE_HEADER_SIZE,
                                            (Py_ssize_t)(size - STATE_HEADER_SIZE));
    PyObject *obj = b ? PyObject_CallMethodOneArg(in->cls, s_from_bytes, b) : NULL;
    Py_XDECREF(b);
    if (!obj) {
        st = py_fail(in, "fmi2DeSerializeFMUstate");
    } else if (obj == Py_None) {
        Py_DECREF(obj);
        pushf(in, fmi2Error, "fmi2DeSerializeFMUstate: the data has this layer's state header "
              "but its content is not a state of %s (another model's, or damaged)",
              in->model_id);
    } else {
        st = put_state(in, s, obj, "fmi2DeSerializeFMUstate", &head);
    }
    LEAVE(st);
}

/* ---- the table the loader uses ------------------------------------------------------ */

EXPORT const ccn_api crane_cosim_fmi2_api = {
    CCN_API_VERSION,
    PY_VERSION,
    boot,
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
