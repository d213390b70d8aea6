/* crane-cosim native FMI layer, part 2 of 2: the FMI 2.0 Co-Simulation calls on a pythonfmu
 * slave object, installed as binaries/linux64/<modelIdentifier>-python.so and loaded by the
 * loader (fmi2_loader.c) once Python's symbols are in the process. Written from the FMI 2.0
 * standard; it drives the same slave object pythonfmu's builder packages
 * (resources/slavemodule.txt names the module, the class is the model identifier, created
 * with instance_name=, resources=, visible=).
 *
 * Rules it keeps:
 *   - Compiled against the Python headers, NOT linked to libpython (no DT_NEEDED): in a
 *     Python host it uses the running interpreter (even one linked statically into the
 *     executable), in a C host the one the loader made global.
 *   - Python is initialized here only when the process has none (C host): home and site
 *     directories from the FMU's record, no signal handlers, no user site, the GIL released
 *     afterwards. It is NEVER finalized (no atexit, no destructor): extension modules such
 *     as numpy cannot be torn down safely from exit handlers.
 *   - Every call holds the GIL through PyGILState_Ensure/Release, from whatever thread the
 *     host uses (libcosim steps in worker threads, fmpy releases the GIL in ctypes calls). A
 *     thread that has no Python thread state gets one once, kept for the thread's life and
 *     deleted when the thread exits, so a call costs a GIL hand-over, not the creation and
 *     destruction of a thread state.
 *   - Every reference an instance holds (class, slave object) is owned (new reference) and
 *     stays valid whatever happens; a Python exception is logged with its traceback at
 *     fmi2Error and the call returns fmi2Error; terminate, reset and free keep working.
 *   - Return values: do_step false -> fmi2Discard; setup_experiment,
 *     enter_initialization_mode, exit_initialization_mode or terminate returning False (the
 *     object False, not None) -> fmi2Error (the slave refused, e.g. a bad parameter).
 *   - Messages: the slave's log_queue (pythonfmu LogMsg: status, category, msg) is drained
 *     after every call, copied, and passed to the host's logger after the GIL is released.
 *     Warnings and worse always, the rest when logging is on (and, if fmi2SetDebugLogging
 *     named categories, in one of them). A slave message is a printf format with '%'
 *     escaped as "%%" (pythonfmu's convention): it is unescaped and passed as "%s", so no
 *     message can make the logger read a missing argument.
 *   - FMU state: fmi2FMUstate is a small struct owning the object _get_fmu_state returned;
 *     the class's _fmu_state_to_bytes / _fmu_state_from_bytes (de)serialize it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <limits.h>
#include <pthread.h>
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

typedef struct {
    uint32_t magic;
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
    uint32_t magic;
    PyObject *state;            /* owned: what _get_fmu_state returned */
    PyObject *bytes;            /* owned cache of _fmu_state_to_bytes(state), or NULL */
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
    for (size_t i = 0; i < in->nmsgs; i++) {
        message *m = &in->msgs[i];
        if (in->cb.logger)
            in->cb.logger(in->cb.componentEnvironment, in->name, m->status, m->category,
                          "%s", m->text);
        free(m->text);
        free(m->category);
    }
    in->nmsgs = 0;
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
    int rc = 0;
    PyObject *site = PyImport_ImportModule("site");
    if (!site) {
        rc = python_error(err, n, "cannot import site");
    } else {
        for (size_t i = 0; i < cfg->n_site_dirs && rc == 0; i++) {
            PyObject *r = PyObject_CallMethod(site, "addsitedir", "s", cfg->site_dirs[i]);
            if (!r) rc = python_error(err, n, "site.addsitedir failed");
            Py_XDECREF(r);
        }
        Py_DECREF(site);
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

/* ---- instances ---------------------------------------------------------------------- */

static instance *as_instance(fmi2Component c)
{
    instance *in = (instance *)c;
    if (!in || in->magic != INSTANCE_MAGIC) {
        fprintf(stderr, "crane-cosim FMI layer: call with an invalid component %p\n", c);
        return NULL;
    }
    return in;
}

#define ENTER(c)                                   \
    instance *in = as_instance(c);                 \
    if (!in) return fmi2Error;                     \
    PyGILState_STATE gil_ = gil_acquire()

#define LEAVE(status) return leave(in, gil_, (status))

static fmi2Status leave(instance *in, PyGILState_STATE gil, fmi2Status status)
{
    drain(in);
    PyGILState_Release(gil);
    if (in->nmsgs) emit(in);
    return status;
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

/* import the slave class and create the slave (GIL held); 0 on success */
static int create(instance *in)
{
    PyObject *sys_path = PySys_GetObject("path");         /* borrowed */
    PyObject *res = PyUnicode_DecodeFSDefault(in->resources);
    if (!res || !sys_path || !PyList_Check(sys_path)) {
        Py_XDECREF(res);
        if (PyErr_Occurred()) return py_fail(in, "fmi2Instantiate"), -1;
        pushf(in, fmi2Error, "fmi2Instantiate: sys.path is not a list");
        return -1;
    }
    int has = PySequence_Contains(sys_path, res);
    if (has == 0) has = PyList_Insert(sys_path, 0, res) == 0 ? 1 : -1;
    Py_DECREF(res);
    if (has < 0) return py_fail(in, "fmi2Instantiate (sys.path)"), -1;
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
    return 0;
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
    for (size_t i = 0; i < in->ncats; i++) free(in->cats[i]);
    free(in->cats);
    free(in->msgs);
    free(in->name);
    free(in->resources);
    free(in->model_id);
    in->magic = 0;
    free(in);
}

static fmi2Component instantiate(fmi2String instanceName, fmi2Type fmuType,
                                 const char *resources_dir, const char *model_identifier,
                                 const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                 fmi2Boolean loggingOn)
{
    instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->magic = INSTANCE_MAGIC;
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
    }
    PyGILState_Release(g);
    emit(in);
    if (rc != 0) {
        free_memory(in);
        return NULL;
    }
    return in;
}

static void freeInstance(fmi2Component c)
{
    instance *in = as_instance(c);
    if (!in) return;
    PyGILState_STATE g = gil_acquire();
    drain(in);
    Py_CLEAR(in->obj);
    Py_CLEAR(in->cls);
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
    free_memory(in);
}

static fmi2Status setDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                  const fmi2String cats[])
{
    instance *in = as_instance(c);
    if (!in) return fmi2Error;
    for (size_t i = 0; i < in->ncats; i++) free(in->cats[i]);
    free(in->cats);
    in->cats = NULL;
    in->ncats = 0;
    in->logging_on = on != fmi2False;
    if (n && cats) {
        in->cats = calloc(n, sizeof *in->cats);
        if (!in->cats) return fmi2Error;
        for (size_t i = 0; i < n; i++)
            if (cats[i]) in->cats[in->ncats++] = xstrdup(cats[i]);
    }
    return fmi2OK;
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
    ENTER(c);
    in->start_time = in->last_ok_time = start;
    PyObject *a[3] = {PyFloat_FromDouble(start),
                      stopDef ? PyFloat_FromDouble(stop) : (Py_INCREF(Py_None), Py_None),
                      tolDef ? PyFloat_FromDouble(tol) : (Py_INCREF(Py_None), Py_None)};
    fmi2Status st = a[0] && a[1] && a[2]
        ? lifecycle(in, s_setup_experiment, "fmi2SetupExperiment", a, 3)
        : py_fail(in, "fmi2SetupExperiment");
    for (int i = 0; i < 3; i++) Py_XDECREF(a[i]);
    LEAVE(st);
}

static fmi2Status enterInitializationMode(fmi2Component c)
{
    ENTER(c);
    LEAVE(lifecycle(in, s_enter_init, "fmi2EnterInitializationMode", NULL, 0));
}

static fmi2Status exitInitializationMode(fmi2Component c)
{
    ENTER(c);
    LEAVE(lifecycle(in, s_exit_init, "fmi2ExitInitializationMode", NULL, 0));
}

static fmi2Status terminate(fmi2Component c)
{
    ENTER(c);
    LEAVE(lifecycle(in, s_terminate, "fmi2Terminate", NULL, 0));
}

static fmi2Status reset(fmi2Component c)
{
    ENTER(c);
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

static fmi2Status getReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Real v[])
{
    if (n == 0) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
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
    if (n == 0) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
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
    if (n == 0) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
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
    if (n == 0) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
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

static fmi2Status set_values(fmi2Component c, PyObject *name, const char *fmi_name,
                             const fmi2ValueReference vr[], size_t n, const void *values,
                             boxer box)
{
    if (n == 0) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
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
    return set_values(c, s_set_real, "fmi2SetReal", vr, n, v, box_real);
}

static fmi2Status setInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Integer v[])
{
    return set_values(c, s_set_integer, "fmi2SetInteger", vr, n, v, box_int);
}

static fmi2Status setBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                             const fmi2Boolean v[])
{
    return set_values(c, s_set_boolean, "fmi2SetBoolean", vr, n, v, box_bool);
}

static fmi2Status setString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                            const fmi2String v[])
{
    return set_values(c, s_set_string, "fmi2SetString", vr, n, v, box_str);
}

/* ---- stepping ----------------------------------------------------------------------- */

static fmi2Status doStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    (void)noSetPrior;
    ENTER(c);
    fmi2Status st;
    PyObject *a[2] = {PyFloat_FromDouble(t), PyFloat_FromDouble(h)};
    PyObject *r = a[0] && a[1] ? call(in, s_do_step, a, 2) : NULL;
    Py_XDECREF(a[0]);
    Py_XDECREF(a[1]);
    if (!r) {
        st = py_fail(in, "fmi2DoStep");
    } else {
        int ok = PyObject_IsTrue(r);
        Py_DECREF(r);
        st = ok < 0 ? py_fail(in, "fmi2DoStep") : ok ? fmi2OK : fmi2Discard;
    }
    if (st == fmi2OK) in->last_ok_time = t + h;
    in->last_step = st;
    LEAVE(st);
}

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    instance *in = as_instance(c);
    if (!in) return fmi2Error;
    pushf(in, fmi2Error, "%s", what);
    emit(in);
    return fmi2Error;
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

static fmi2Status getStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{
    instance *in = as_instance(c);
    if (!in) return fmi2Error;
    if (k == fmi2DoStepStatus && v) {
        *v = in->last_step;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetStatus: only fmi2DoStepStatus is available");
}

static fmi2Status getRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{
    instance *in = as_instance(c);
    if (!in) return fmi2Error;
    if (k == fmi2LastSuccessfulTime && v) {
        *v = in->last_ok_time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus: only fmi2LastSuccessfulTime is available");
}

static fmi2Status getIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{
    (void)k; (void)v;
    return unsupported(c, "fmi2GetIntegerStatus: no integer status is available");
}

static fmi2Status getBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{
    instance *in = as_instance(c);
    if (!in) return fmi2Error;
    if (k == fmi2Terminated && v) {
        *v = fmi2False;                 /* a refused step can be retried or rewound */
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetBooleanStatus: only fmi2Terminated is available");
}

static fmi2Status getStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{
    (void)k; (void)v;
    return unsupported(c, "fmi2GetStringStatus: no step is pending");
}

/* ---- FMU state ---------------------------------------------------------------------- */

static fmu_state *as_state(instance *in, fmi2FMUstate s, const char *fmi_name)
{
    fmu_state *st = (fmu_state *)s;
    if (!st || st->magic != STATE_MAGIC) {
        pushf(in, fmi2Error, "%s: not an FMU state of this FMU", fmi_name);
        return NULL;
    }
    return st;
}

/* store `obj` (a new reference) in *s, a new state if *s is NULL */
static fmi2Status put_state(instance *in, fmi2FMUstate *s, PyObject *obj, const char *fmi_name)
{
    if (*s) {
        fmu_state *st = as_state(in, *s, fmi_name);
        if (!st) { Py_DECREF(obj); return fmi2Error; }
        Py_XSETREF(st->state, obj);
        Py_CLEAR(st->bytes);
        return fmi2OK;
    }
    fmu_state *st = calloc(1, sizeof *st);
    if (!st) { Py_DECREF(obj); pushf(in, fmi2Error, "%s: out of memory", fmi_name); return fmi2Error; }
    st->magic = STATE_MAGIC;
    st->state = obj;
    *s = st;
    return fmi2OK;
}

static fmi2Status getFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    ENTER(c);
    fmi2Status st = fmi2Error;
    if (!s) {
        pushf(in, fmi2Error, "fmi2GetFMUstate: no place for the state");
    } else {
        PyObject *obj = call(in, s_get_state, NULL, 0);
        st = obj ? put_state(in, s, obj, "fmi2GetFMUstate") : py_fail(in, "fmi2GetFMUstate");
    }
    LEAVE(st);
}

static fmi2Status setFMUstate(fmi2Component c, fmi2FMUstate s)
{
    ENTER(c);
    fmi2Status st = fmi2Error;
    fmu_state *fs = as_state(in, s, "fmi2SetFMUstate");
    if (fs) {
        PyObject *r = call(in, s_set_state, &fs->state, 1);
        /* the slave returns False when it could not restore the state (it logged why) */
        st = r ? (r == Py_False ? fmi2Error : fmi2OK) : py_fail(in, "fmi2SetFMUstate");
        Py_XDECREF(r);
    }
    LEAVE(st);
}

static fmi2Status freeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    if (!s || !*s) return as_instance(c) ? fmi2OK : fmi2Error;
    ENTER(c);
    fmi2Status st = fmi2Error;
    fmu_state *fs = as_state(in, *s, "fmi2FreeFMUstate");
    if (fs) {
        Py_CLEAR(fs->state);
        Py_CLEAR(fs->bytes);
        fs->magic = 0;
        free(fs);
        *s = NULL;
        st = fmi2OK;
    }
    LEAVE(st);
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
        fs->bytes = b;
    }
    return fs->bytes;
}

static fmi2Status serializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    ENTER(c);
    PyObject *b = state_bytes(in, s, "fmi2SerializedFMUstateSize");
    if (b && size) *size = (size_t)PyBytes_GET_SIZE(b);
    LEAVE(b && size ? fmi2OK : fmi2Error);
}

static fmi2Status serializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte buf[],
                                    size_t size)
{
    ENTER(c);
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

static fmi2Status deSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size,
                                      fmi2FMUstate *s)
{
    ENTER(c);
    fmi2Status st = fmi2Error;
    if (!s || (!buf && size)) {
        pushf(in, fmi2Error, "fmi2DeSerializeFMUstate: no data or no place for the state");
    } else {
        PyObject *b = PyBytes_FromStringAndSize(buf, (Py_ssize_t)size);
        PyObject *obj = b ? PyObject_CallMethodOneArg(in->cls, s_from_bytes, b) : NULL;
        Py_XDECREF(b);
        st = obj ? put_state(in, s, obj, "fmi2DeSerializeFMUstate")
                 : py_fail(in, "fmi2DeSerializeFMUstate");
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
