/* crane-cosim native FMI layer: start the FMU's embedded Python runtime, isolated (see
 * ccn_embed.h). Compiled into binaries/linux64/<modelIdentifier>-embed.so against the
 * Python headers of the build, not linked to libpython.
 *
 * The configuration ignores the process's environment (PYTHONPATH, PYTHONHOME, PYTHONSTARTUP
 * ...), imports no site module, adds neither the user site nor the current folder to
 * sys.path, installs no signal handlers, writes no .pyc files (the unzipped FMU may be
 * read-only) and leaves stdout/stderr unbuffered (Python is never finalized, so nothing would
 * flush them at exit). sys.path is exactly the given list.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdio.h>
#include <string.h>

#include "ccn_embed.h"

#define EXPORT __attribute__((visibility("default")))

static int fail(char *err, size_t n, const char *what, PyStatus st)
{
    snprintf(err, n, "cannot start the FMU's embedded Python %d.%d (%s): %s%s%s",
             PY_MAJOR_VERSION, PY_MINOR_VERSION, what, st.func ? st.func : "",
             st.func ? ": " : "", st.err_msg ? st.err_msg : "unknown error");
    return -1;
}

EXPORT int crane_cosim_start_embedded(const ccn_embed_config *cfg, char *err, size_t n)
{
    if (Py_IsInitialized()) {
        snprintf(err, n, "Python is already initialized in this process");
        return -1;
    }
    PyConfig c;
    PyConfig_InitIsolatedConfig(&c);
    c.install_signal_handlers = 0;
    c.parse_argv = 0;
    c.site_import = 0;
    c.user_site_directory = 0;
    c.write_bytecode = 0;
    c.buffered_stdio = 0;
    c.pathconfig_warnings = 0;
#if PY_VERSION_HEX >= 0x030B0000
    c.safe_path = 1;
#endif
    PyStatus st = PyConfig_SetBytesString(&c, &c.home, cfg->home);
    char exe[4096];
    snprintf(exe, sizeof exe, "%s/bin/python%d.%d", cfg->home, PY_MAJOR_VERSION,
             PY_MINOR_VERSION);
    if (!PyStatus_Exception(st))
        st = PyConfig_SetBytesString(&c, &c.program_name, exe);
    if (!PyStatus_Exception(st))
        st = PyConfig_SetBytesString(&c, &c.executable, exe);
    c.module_search_paths_set = 1;
    for (size_t i = 0; i < cfg->n_paths && !PyStatus_Exception(st); i++) {
        wchar_t *w = Py_DecodeLocale(cfg->paths[i], NULL);
        if (!w) {
            st = PyStatus_Error("cannot decode a module search path");
            break;
        }
        st = PyWideStringList_Append(&c.module_search_paths, w);
        PyMem_RawFree(w);
    }
    if (PyStatus_Exception(st)) {
        PyConfig_Clear(&c);
        return fail(err, n, "configuration", st);
    }
    st = Py_InitializeFromConfig(&c);
    PyConfig_Clear(&c);
    if (PyStatus_Exception(st))
        return fail(err, n, cfg->home, st);
    PyEval_SaveThread();      /* release the GIL, keep the main thread state */
    return 0;
}
