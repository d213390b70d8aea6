/* crane-cosim native FMI layer: the loader core, compiled with one API face (fmi2_face.c or
 * fmi3_face.c, see ccn_loader.h) into binaries/<platform>/<modelIdentifier>.so.
 *
 * It has no Python symbols, so any C host can dlopen() it. On the first instantiation (of
 * either face: ccn_core_open) it reads resources/crane_cosim_python.cfg
 * (the record of the Python that runs the model: for a portable FMU the embedded runtime in
 * resources/python, by relative paths; for a --host-python FMU the build's Python; the
 * environment variables below override it) and decides where the model runs:
 *
 *   - the process runs another Python than the record's, or CRANE_COSIM_OUT_OF_PROCESS=1:
 *     out of process, through the proxy (fmi2_proxy.c, compiled into this library; one
 *     worker process per instance, see README.md "Out of process");
 *   - no Python in the process (dlsym(RTLD_DEFAULT, "Py_IsInitialized") fails: a C host):
 *     check the embedded runtime, preload its bundled libraries, dlopen() its libpython
 *     with RTLD_NOW | RTLD_GLOBAL (so that the implementation and Python's extension modules
 *     find its symbols; libpython is never a DT_NEEDED), start it isolated through
 *     <id>-embed.so (fmi2_embed.c); a --host-python FMU loads the recorded libpython and
 *     the implementation initializes it as before;
 *   - a Python of the record's major.minor (a Python host): use it, with the host's numpy;
 *     only a host without numpy gets the FMU's site-packages at the end of sys.path;
 *
 * then dlopen()s binaries/linux64/<modelIdentifier>-python.so (RTLD_LOCAL; compiled against
 * that Python's headers, not linked to libpython), calls its boot() and forwards every call
 * to it. Nothing is ever unloaded: the implementation and Python stay for the life of the
 * process, and Python is never finalized.
 *
 * Environment variables (override the recorded values):
 *   CRANE_COSIM_PYTHON_LIB    path of the libpython to load in a C host
 *   CRANE_COSIM_PYTHON_HOME   Python home (the base installation's sys.prefix)
 *   CRANE_COSIM_PYTHON_PATH   ':'-separated site directories (replace the recorded ones)
 *   CRANE_COSIM_OUT_OF_PROCESS=1   run the model out of process in any host
 *   CRANE_COSIM_WORKER_TIMEOUT     seconds a worker may take to answer (default 60)
 *
 * Failures to find or load Python are logged through the host's logger at fmi2Error and
 * fmi2Instantiate returns NULL.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ccn_loader.h"
#include "ccn_embed.h"
#include "ccn_proxy.h"

/* messages and paths are cut at their buffer sizes on purpose */
#pragma GCC diagnostic ignored "-Wformat-truncation"

#define MAX_DIRS 16
#define MAX_FILES 1024             /* manifest entries of an embedded runtime */
#define ERRLEN 4096

typedef struct {
    char kind[32];                 /* "portable" (embedded runtime) or "" (the build's Python) */
    char version[32];
    char libpython[PATH_MAX];
    char home[PATH_MAX];
    char guid[128];
    char *site_dirs[MAX_DIRS];     /* site folders: site.addsitedir (host-python kind) or the
                                      end of sys.path (portable kind) */
    size_t n_site_dirs;
    char *stdlib_dirs[MAX_DIRS];   /* the embedded standard library (portable kind) */
    size_t n_stdlib_dirs;
    char *preload[MAX_DIRS];       /* bundled libraries to load before libpython */
    size_t n_preload;
    char *files[MAX_FILES];        /* the runtime's manifest: "SIZE HASH PATH" (PATH relative
                                      to the resources folder), checked before it is used */
    size_t n_files;
    int lib_env, home_env, path_env;   /* set by CRANE_COSIM_PYTHON_LIB, _HOME, _PATH */
} config;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;    /* guards ccn_g_api */
const ccn_api *ccn_g_api;           /* set once the implementation has booted */

static void anchor(void) {}

static int is_file(const char *p)
{
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

static int exists(const char *p)
{
    struct stat st;
    return p && *p && stat(p, &st) == 0;
}

/* the folder of this library and its model identifier (file name without ".so") */
int ccn_locate_self(char *dir, size_t ndir, char *id, size_t nid)
{
    Dl_info info;
    char real[PATH_MAX];
    if (!dladdr((void *)&anchor, &info) || !info.dli_fname)
        return -1;
    if (!realpath(info.dli_fname, real))
        snprintf(real, sizeof real, "%s", info.dli_fname);
    char *slash = strrchr(real, '/');
    const char *base = slash ? slash + 1 : real;
    size_t len = strlen(base);
    if (len < 4 || strcmp(base + len - 3, ".so") != 0 || len - 3 >= nid)
        return -1;
    memcpy(id, base, len - 3);
    id[len - 3] = '\0';
    if (slash) {
        *slash = '\0';
        snprintf(dir, ndir, "%s", real);
    } else {
        snprintf(dir, ndir, ".");
    }
    return 0;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* a file URI ("file:///p", "file://localhost/p", "file:/p") or a plain absolute path to a
 * path without trailing slash; -1 if it is neither */
int ccn_uri_to_path(const char *uri, char *out, size_t n)
{
    const char *p = uri;
    if (!uri || !*uri) return -1;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            if (*p != '/') {                         /* authority: only localhost */
                if (strncmp(p, "localhost/", 10) != 0) return -1;
                p += 9;
            }
        }
    }
    if (*p != '/') return -1;
    size_t k = 0;
    for (; *p && k + 1 < n; p++) {
        if (*p == '%' && hexval(p[1]) >= 0 && hexval(p[2]) >= 0) {
            out[k++] = (char)(hexval(p[1]) * 16 + hexval(p[2]));
            p += 2;
        } else {
            out[k++] = *p;
        }
    }
    if (*p) return -1;                               /* too long */
    while (k > 1 && out[k - 1] == '/') k--;
    out[k] = '\0';
    return 0;
}

static void free_list(char **list, size_t *n)
{
    for (size_t i = 0; i < *n; i++) free(list[i]);
    *n = 0;
}

static void free_config(config *cfg)
{
    free_list(cfg->site_dirs, &cfg->n_site_dirs);
    free_list(cfg->stdlib_dirs, &cfg->n_stdlib_dirs);
    free_list(cfg->preload, &cfg->n_preload);
    free_list(cfg->files, &cfg->n_files);
}

/* append d[0:len] to list, relative to base unless absolute (base NULL: as is) */
static void add_path(char **list, size_t *n, const char *base, const char *d, size_t len)
{
    if (len == 0 || *n >= MAX_DIRS) return;
    size_t nb = base && d[0] != '/' ? strlen(base) + 1 : 0;
    char *s = malloc(nb + len + 1);
    if (!s) return;
    if (nb) {
        memcpy(s, base, nb - 1);
        s[nb - 1] = '/';
    }
    memcpy(s + nb, d, len);
    s[nb + len] = '\0';
    list[(*n)++] = s;
}

static void set_path(char *dst, size_t n, const char *base, const char *val)
{
    if (val[0] && val[0] != '/' && base)
        snprintf(dst, n, "%s/%s", base, val);
    else
        snprintf(dst, n, "%s", val);
}

/* key=value lines; '#' starts a comment line; "site=", "stdlib=", "preload=" may repeat;
 * paths that are not absolute are relative to the resources folder */
static int read_config(const char *path, const char *resources, config *cfg, char *err,
                       size_t n)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, n, "cannot read %s (%s): the FMU's native FMI layer records there which "
                 "Python runs the model", path, strerror(errno));
        return -1;
    }
    char line[PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        size_t len = strcspn(line, "\r\n");
        line[len] = '\0';
        if (line[0] == '#' || line[0] == '\0') continue;
        char *eq = strchr(line, '=');
        if (!eq) continue;
        *eq = '\0';
        const char *key = line, *val = eq + 1;
        if (!strcmp(key, "version")) snprintf(cfg->version, sizeof cfg->version, "%s", val);
        else if (!strcmp(key, "kind")) snprintf(cfg->kind, sizeof cfg->kind, "%s", val);
        else if (!strcmp(key, "libpython"))
            set_path(cfg->libpython, sizeof cfg->libpython, resources, val);
        else if (!strcmp(key, "home")) set_path(cfg->home, sizeof cfg->home, resources, val);
        else if (!strcmp(key, "guid")) snprintf(cfg->guid, sizeof cfg->guid, "%s", val);
        else if (!strcmp(key, "site"))
            add_path(cfg->site_dirs, &cfg->n_site_dirs, resources, val, strlen(val));
        else if (!strcmp(key, "stdlib"))
            add_path(cfg->stdlib_dirs, &cfg->n_stdlib_dirs, resources, val, strlen(val));
        else if (!strcmp(key, "preload"))
            add_path(cfg->preload, &cfg->n_preload, resources, val, strlen(val));
        else if (!strcmp(key, "file") && cfg->n_files < MAX_FILES) {
            char *s = strdup(val);
            if (s) cfg->files[cfg->n_files++] = s;
        }
    }
    fclose(f);
    if (!cfg->version[0]) {
        snprintf(err, n, "%s names no Python version", path);
        return -1;
    }
    return 0;
}

static int portable(const config *cfg) { return strcmp(cfg->kind, "portable") == 0; }

/* the documented overrides; for a portable FMU, CRANE_COSIM_PYTHON_HOME also replaces the
 * embedded standard library by that installation's */
static void apply_environment(config *cfg)
{
    const char *v;
    if ((v = getenv("CRANE_COSIM_PYTHON_LIB")) && *v) {
        snprintf(cfg->libpython, sizeof cfg->libpython, "%s", v);
        free_list(cfg->preload, &cfg->n_preload);
        cfg->lib_env = 1;
    }
    if ((v = getenv("CRANE_COSIM_PYTHON_HOME")) && *v) {
        snprintf(cfg->home, sizeof cfg->home, "%s", v);
        cfg->home_env = 1;
        if (portable(cfg)) {
            char d[PATH_MAX + 64];
            char compact[16];
            size_t k = 0;
            for (const char *c = cfg->version; *c && k + 1 < sizeof compact; c++)
                if (*c != '.') compact[k++] = *c;
            compact[k] = '\0';
            free_list(cfg->stdlib_dirs, &cfg->n_stdlib_dirs);
            snprintf(d, sizeof d, "%s/lib/python%s.zip", v, compact);
            add_path(cfg->stdlib_dirs, &cfg->n_stdlib_dirs, NULL, d, strlen(d));
            snprintf(d, sizeof d, "%s/lib/python%s", v, cfg->version);
            add_path(cfg->stdlib_dirs, &cfg->n_stdlib_dirs, NULL, d, strlen(d));
            snprintf(d, sizeof d, "%s/lib/python%s/lib-dynload", v, cfg->version);
            add_path(cfg->stdlib_dirs, &cfg->n_stdlib_dirs, NULL, d, strlen(d));
        }
    }
    if ((v = getenv("CRANE_COSIM_PYTHON_PATH")) && *v) {
        free_list(cfg->site_dirs, &cfg->n_site_dirs);
        cfg->path_env = 1;
        while (*v) {
            size_t len = strcspn(v, ":");
            add_path(cfg->site_dirs, &cfg->n_site_dirs, NULL, v, len);
            v += len;
            if (*v == ':') v++;
        }
    }
}

/* "3.11" of "3.11.7 (main, ...)" */
static void major_minor(const char *full, char *out, size_t n)
{
    size_t k = 0;
    int dots = 0;
    for (; full && full[k] && k + 1 < n; k++) {
        if (full[k] == '.' && ++dots == 2) break;
        if (full[k] != '.' && (full[k] < '0' || full[k] > '9')) break;
    }
    memcpy(out, full ? full : "", k);
    out[k] = '\0';
}

/* 1 initialized, 0 loaded but not initialized, -1 no Python in the process */
static int python_state(void)
{
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    return initialized ? (initialized() ? 1 : 0) : -1;
}

static void running_version(char *out, size_t n)
{
    const char *(*get_version)(void) =
        (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    major_minor(get_version ? get_version() : "", out, n);
}

static int env_flag(const char *name)
{
    const char *v = getenv(name);
    return v && *v && strcmp(v, "0") != 0;
}

/* CRC-32 (IEEE 802.3, zlib's and a zip's) of a file's bytes: the manifest's check finds a
 * truncated, grown or altered file; it is no defence against a deliberate forgery, which
 * could rewrite the record as well. -1 on a read error */
static int crc32_file(const char *path, unsigned long *out)
{
    static unsigned long table[256];
    static int ready = 0;
    if (!ready) {                    /* (idempotent: a race writes the same values) */
        for (unsigned long i = 0; i < 256; i++) {
            unsigned long c = i;
            for (int k = 0; k < 8; k++) c = c & 1 ? 0xEDB88320UL ^ (c >> 1) : c >> 1;
            table[i] = c;
        }
        ready = 1;
    }
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    unsigned long c = 0xFFFFFFFFUL;
    unsigned char buf[1 << 16];
    ssize_t got;
    while ((got = read(fd, buf, sizeof buf)) > 0)
        for (ssize_t i = 0; i < got; i++) c = table[(c ^ buf[i]) & 0xFF] ^ (c >> 8);
    close(fd);
    if (got < 0) return -1;
    *out = (c ^ 0xFFFFFFFFUL) & 0xFFFFFFFFUL;
    return 0;
}

/* every file of the runtime's manifest present with its recorded size and hash: a damaged
 * file (a truncated extension module would kill the host with SIGBUS once mapped) is
 * named before anything of the runtime is loaded */
static int check_manifest(const config *cfg, const char *resources, char *err, size_t n)
{
    for (size_t i = 0; i < cfg->n_files; i++) {
        unsigned long long size = 0;
        unsigned long hash = 0, got = 0;
        int off = 0;
        if (sscanf(cfg->files[i], "%llu %lx %n", &size, &hash, &off) != 2 || !off) {
            snprintf(err, n, "the FMU's runtime record has a bad file line '%s'",
                     cfg->files[i]);
            return -1;
        }
        char path[PATH_MAX + 64];
        snprintf(path, sizeof path, "%s/%s", resources, cfg->files[i] + off);
        struct stat st;
        if (stat(path, &st) != 0) {
            snprintf(err, n, "the FMU's embedded Python runtime is damaged: %s is missing "
                     "(%s)", path, strerror(errno));
            return -1;
        }
        if ((unsigned long long)st.st_size != size) {
            snprintf(err, n, "the FMU's embedded Python runtime is damaged: %s has %lld "
                     "bytes, the build wrote %llu (unzip the FMU again)", path,
                     (long long)st.st_size, size);
            return -1;
        }
        if (crc32_file(path, &got) != 0 || got != hash) {
            snprintf(err, n, "the FMU's embedded Python runtime is damaged: %s differs from "
                     "what the build wrote (unzip the FMU again)", path);
            return -1;
        }
    }
    return 0;
}

/* a damaged embedded runtime: the first missing piece, named; 0 if complete. What the
 * CRANE_COSIM_PYTHON_* variables name is checked by its own use (a libpython by dlopen, a
 * home for its standard library; a site folder may be missing, as on any sys.path). */
static int check_runtime(const config *cfg, const char *impl, const char *embed, char *err,
                         size_t n)
{
    const char *missing = NULL;
    if (cfg->home_env) {
        char probe[PATH_MAX + 64];
        snprintf(probe, sizeof probe, "%s/lib/python%s/os.py", cfg->home, cfg->version);
        if (!is_file(probe) && !(cfg->n_stdlib_dirs && is_file(cfg->stdlib_dirs[0]))) {
            snprintf(err, n, "the Python home '%s' has no standard library (no %s): set "
                     "CRANE_COSIM_PYTHON_HOME to the prefix of a Python %s installation",
                     cfg->home, probe, cfg->version);
            return -1;
        }
    }
    if (!cfg->lib_env && !is_file(cfg->libpython)) missing = cfg->libpython;
    for (size_t i = 0; !missing && i < cfg->n_preload; i++)
        if (!is_file(cfg->preload[i])) missing = cfg->preload[i];
    for (size_t i = 0; !missing && !cfg->home_env && i < cfg->n_stdlib_dirs; i++)
        if (!exists(cfg->stdlib_dirs[i])) missing = cfg->stdlib_dirs[i];
    for (size_t i = 0; !missing && !cfg->path_env && i < cfg->n_site_dirs; i++)
        if (!exists(cfg->site_dirs[i])) missing = cfg->site_dirs[i];
    if (!missing && !is_file(impl)) missing = impl;
    if (!missing && !is_file(embed)) missing = embed;
    if (!missing) return 0;
    snprintf(err, n, "the FMU's embedded Python runtime is damaged: %s is missing (%s)",
             missing, strerror(ENOENT));
    return -1;
}

/* load the bundled libraries the runtime's extension modules need, unless the process has
 * a library of that name already (dlopen by path registers the soname, which later
 * DT_NEEDED lookups find) */
static int preload(const config *cfg, char *err, size_t n)
{
    for (size_t i = 0; i < cfg->n_preload; i++) {
        const char *base = strrchr(cfg->preload[i], '/');
        base = base ? base + 1 : cfg->preload[i];
        if (dlopen(base, RTLD_NOW | RTLD_NOLOAD)) continue;
        if (!dlopen(cfg->preload[i], RTLD_NOW | RTLD_LOCAL)) {
            const char *e = dlerror();
            snprintf(err, n, "cannot load the FMU's bundled library %s: %s", cfg->preload[i],
                     e ? e : "unknown error");
            return -1;
        }
    }
    return 0;
}

/* a Python host of the FMU's version runs the model in its own interpreter: with the host's
 * numpy when it has one (nothing is added to sys.path), else the FMU's site folders go to
 * the END of sys.path and fill in what the host lacks (for the life of the process) */
static int append_site_dirs(const config *cfg, char *err, size_t n)
{
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!ensure || !release || !run) {
        snprintf(err, n, "the process's Python lacks PyRun_SimpleString");
        return -1;
    }
    int rc = 0;
    for (size_t i = 0; i < cfg->n_site_dirs && rc == 0; i++) {
        static const char hex[] = "0123456789abcdef";
        size_t len = strlen(cfg->site_dirs[i]);
        char *code = malloc(2 * len + 256);
        if (!code) return -1;
        /* only when the host has no numpy of its own: a folder of the unzipped FMU must
         * not stay on sys.path after its instances are gone (the master may delete it and
         * anyone may re-create it), so it is added only where nothing else would serve */
        int k = sprintf(code, "(lambda s, u, p: p in s.path or u.find_spec('numpy') is not "
                              "None or s.path.append(p))(__import__('sys'), "
                              "__import__('importlib.util', fromlist=['util']), "
                              "bytes.fromhex('");
        for (size_t j = 0; j < len; j++) {
            unsigned char c = (unsigned char)cfg->site_dirs[i][j];
            code[k++] = hex[c >> 4];
            code[k++] = hex[c & 15];
        }
        sprintf(code + k, "').decode('utf-8', 'surrogateescape'))\n");
        int g = ensure();
        if (run(code) != 0) {
            snprintf(err, n, "cannot add %s to sys.path", cfg->site_dirs[i]);
            rc = -1;
        }
        release(g);
        free(code);
    }
    return rc;
}

/* serializes the boot of every FMU's copy of this code in one process (each FMU has its own
 * loader, and only one may start Python): an flock() of a file that is one per process */
static int boot_lock(void)
{
    if (env_flag("CRANE_COSIM_IN_WORKER")) return -1;       /* one FMU per worker */
    int fd = open("/proc/self/stat", O_RDONLY | O_CLOEXEC);
    if (fd >= 0 && flock(fd, LOCK_EX) != 0) {
        close(fd);
        fd = -1;
    }
    return fd;
}

/* Load libpython if needed, check its version, load and boot the implementation, or set up
 * the out-of-process proxy; the recorded GUID goes to guid. Callable from several threads
 * at once (see boot_lock). */
static const ccn_api *load_implementation(const char *resources, char *guid, size_t nguid,
                                          char *err, size_t n)
{
    char bindir[PATH_MAX], id[256], path[PATH_MAX + 300], impl_path[PATH_MAX + 300],
        embed_path[PATH_MAX + 300];
    config cfg;
    memset(&cfg, 0, sizeof cfg);
    if (ccn_locate_self(bindir, sizeof bindir, id, sizeof id) != 0) {
        snprintf(err, n, "the FMU's native FMI layer cannot locate its own library file");
        return NULL;
    }
    snprintf(path, sizeof path, "%s/%s", resources, CCN_CONFIG_FILE);
    if (read_config(path, resources, &cfg, err, n) != 0)
        return NULL;
    apply_environment(&cfg);
    snprintf(guid, nguid, "%s", cfg.guid);
    const ccn_api *api = NULL;
    char libpython_used[PATH_MAX] = "";
    int lock = -1;
    int in_worker = env_flag("CRANE_COSIM_IN_WORKER");

    snprintf(impl_path, sizeof impl_path, "%s/%s%s", bindir, id, CCN_IMPL_SUFFIX);
    if (!is_file(impl_path))                  /* the host copied the loader elsewhere */
        snprintf(impl_path, sizeof impl_path, "%s/../binaries/" CCN_PLATFORM "/%s%s", resources, id,
                 CCN_IMPL_SUFFIX);
    snprintf(embed_path, sizeof embed_path, "%.*s%s", (int)(strlen(impl_path) -
             strlen(CCN_IMPL_SUFFIX)), impl_path, CCN_EMBED_SUFFIX);

    /* out of process: asked for, or the process runs another Python */
    char running[32] = "", why[200] = "";
    int state = python_state();
    if (state >= 0) running_version(running, sizeof running);
    if (!in_worker && env_flag("CRANE_COSIM_OUT_OF_PROCESS"))
        snprintf(why, sizeof why, "CRANE_COSIM_OUT_OF_PROCESS is set");
    else if (!in_worker && state >= 0 && strcmp(running, cfg.version) != 0)
        snprintf(why, sizeof why, "the model needs Python %s and the process runs Python %s",
                 cfg.version, running[0] ? running : "(unknown)");
    if (why[0]) {
        api = ccn_proxy_setup(bindir, id, cfg.guid, why, err, n);
        free_config(&cfg);
        return api;
    }

    if (state != 1) {
        lock = boot_lock();
        state = python_state();                /* another FMU may have started it meanwhile */
    }
    int start_embedded = 0;
    if (state == -1) {                                       /* no Python in this process */
        if (!cfg.libpython[0]) {
            snprintf(err, n, "the process has no Python and none is recorded for this FMU "
                     "(built with Python %s, which has no shared libpython): set "
                     "CRANE_COSIM_PYTHON_LIB to a libpython%s.so", cfg.version, cfg.version);
            goto out;
        }
        if (portable(&cfg)) {
            if (check_runtime(&cfg, impl_path, embed_path, err, n) != 0 ||
                (!cfg.home_env && check_manifest(&cfg, resources, err, n) != 0) ||
                preload(&cfg, err, n) != 0)
                goto out;
            start_embedded = 1;
        }
        if (!dlopen(cfg.libpython, RTLD_NOW | RTLD_GLOBAL)) {
            const char *e = dlerror();
            if (portable(&cfg) && !cfg.lib_env)
                snprintf(err, n, "cannot load the FMU's embedded Python library '%s' (%s): "
                         "the system may be too old for it (crane-cosim fmu-info prints the "
                         "glibc it needs); CRANE_COSIM_PYTHON_LIB can name another "
                         "libpython%s.so", cfg.libpython, e ? e : "unknown error",
                         cfg.version);
            else
                snprintf(err, n, "cannot load the Python library '%s' (%s). This FMU runs "
                         "its model in Python %s (home '%s'); install that Python or set "
                         "CRANE_COSIM_PYTHON_LIB to its libpython%s.so (and "
                         "CRANE_COSIM_PYTHON_HOME, CRANE_COSIM_PYTHON_PATH)", cfg.libpython,
                         e ? e : "unknown error", cfg.version, cfg.home, cfg.version);
            goto out;
        }
        snprintf(libpython_used, sizeof libpython_used, "%s", cfg.libpython);
        running_version(running, sizeof running);
    } else if (state == 0 && portable(&cfg)) {
        start_embedded = 1;                    /* libpython loaded, nobody started it */
    }
    if (strcmp(running, cfg.version) != 0) {
        snprintf(err, n, "this FMU was built for Python %s but the process runs Python %s%s%s",
                 cfg.version, running[0] ? running : "(unknown)",
                 libpython_used[0] ? ", loaded from " : "", libpython_used);
        goto out;
    }
    void *impl = dlopen(impl_path, RTLD_NOW | RTLD_LOCAL);
    if (!impl) {
        const char *e = dlerror();
        snprintf(err, n, "cannot load the FMU's Python layer %s: %s", impl_path,
                 e ? e : "unknown error");
        goto out;
    }
    const ccn_api *candidate = (const ccn_api *)dlsym(impl, CCN_API_SYMBOL);
    if (!candidate || candidate->api_version != CCN_API_VERSION) {
        snprintf(err, n, "%s is not this FMU's Python layer (no %s version %d)", impl_path,
                 CCN_API_SYMBOL, CCN_API_VERSION);
        goto out;
    }
    if (start_embedded) {
        void *embed = dlopen(embed_path, RTLD_NOW | RTLD_LOCAL);
        if (!embed) {
            const char *e = dlerror();
            snprintf(err, n, "cannot load the FMU's runtime starter %s: %s", embed_path,
                     e ? e : "unknown error");
            goto out;
        }
        ccn_start_embedded_fn start = (ccn_start_embedded_fn)dlsym(embed, CCN_EMBED_SYMBOL);
        const char *paths[2 * MAX_DIRS];
        size_t np = 0;
        for (size_t i = 0; i < cfg.n_stdlib_dirs; i++) paths[np++] = cfg.stdlib_dirs[i];
        for (size_t i = 0; i < cfg.n_site_dirs; i++) paths[np++] = cfg.site_dirs[i];
        ccn_embed_config ec = {cfg.home, paths, np};
        if (!start) {
            snprintf(err, n, "%s cannot start the embedded runtime (no %s)", embed_path,
                     CCN_EMBED_SYMBOL);
            goto out;
        }
        if (start(&ec, err, n) != 0)
            goto out;
    } else if (state == 1 && portable(&cfg)) {
        if (append_site_dirs(&cfg, err, n) != 0)
            goto out;
    }
    ccn_boot_config boot = {cfg.home, (const char *const *)cfg.site_dirs, cfg.n_site_dirs,
                            libpython_used};
    if (candidate->boot(&boot, err, n) != 0)
        goto out;
    api = candidate;
out:
    if (lock >= 0) {
        flock(lock, LOCK_UN);
        close(lock);
    }
    free_config(&cfg);
    return api;
}

/* ---- the core's entry for the faces ------------------------------------------------ */

const ccn_api *ccn_core_open(const char *resources, const char *guid, const char *fn,
                             char *err, size_t n)
{
    /* the GUID (instantiation token) recorded in the resources named by this call, read at
     * every call: a wrong folder is refused here and leaves nothing behind for later
     * instantiations */
    config rec;
    char cfg_path[PATH_MAX + 64], e[ERRLEN] = "";
    memset(&rec, 0, sizeof rec);
    snprintf(cfg_path, sizeof cfg_path, "%s/%s", resources, CCN_CONFIG_FILE);
    if (read_config(cfg_path, resources, &rec, e, sizeof e) != 0) {
        snprintf(err, n, "%s: %s", fn, e);
        return NULL;
    }
    free_config(&rec);
    if (rec.guid[0] && guid && strcmp(guid, rec.guid) != 0) {
        snprintf(err, n, "%s: %s '%s' does not match this FMU's '%s' (recorded in %s)", fn,
                 CCN_GUID_NAME, guid, rec.guid, cfg_path);
        return NULL;
    }
    char g[128] = "";
    pthread_mutex_lock(&g_lock);
    const ccn_api *api = ccn_g_api;
    pthread_mutex_unlock(&g_lock);
    if (!api) {           /* not under g_lock: boot() may wait for the GIL (Python hosts) */
        api = load_implementation(resources, g, sizeof g, e, sizeof e);
        if (!api) {
            snprintf(err, n, "%s: %s", fn, e);
            return NULL;
        }
        pthread_mutex_lock(&g_lock);
        ccn_g_api = api;
        pthread_mutex_unlock(&g_lock);
    }
    return api;
}
