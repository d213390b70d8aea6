/* A small FMI 2.0 Co-Simulation host in C, for the tests: loads an extracted FMU through the
 * standard C API, sets parameters, steps with constant inputs and prints outputs. It knows
 * nothing of Python: no libpython, no environment set up for it.
 *
 * usage: fmi2_host DIR MODEL_ID GUID NSTEPS STEP [p VR VALUE]... [u VR VALUE]... [o VR]...
 *                  [--quick-exit] [--cycles N]
 *   p VR VALUE    a Real parameter set in initialization mode
 *   u VR VALUE    a Real input set before every step
 *   o VR          a Real output printed after the last step, "VR %.17g"
 *   --quick-exit  after fmi2FreeInstance, flush and _exit(rc): skips the exit handlers and
 *                 library destructors (pythonfmu's stock binary finalizes Python there, which
 *                 can crash once numpy/scipy were imported)
 *   --cycles N    run the whole instantiate ... free sequence N times (default 1) and print
 *                 "rss K KB" (resident set size) after cycle K for K = 1, N/10, N/2 and N;
 *                 if the process then has Python (loaded by the FMU), after a full Python
 *                 garbage collection and emptying the type attribute cache (which holds on
 *                 to attribute names) also "heap K BYTES", the malloc heap in use (glibc
 *                 mallinfo2), and "pyblocks K N", sys.getallocatedblocks() (Python objects
 *                 alive)
 *   --bad-vr      after the steps of each cycle, call fmi2GetReal with value reference
 *                 4000000000 (not a variable: the slave's Python code raises) and print
 *                 "bad vr status S"; the run goes on (terminate, free, next cycle) whatever S
 * It prints "us_per_step X" (wall time per set + doStep, last cycle) before the outputs.
 * Exit codes: 0 ok, 2 load error, 3 an FMI call failed (its status is printed). The last line
 * printed, "done rc N", shows that every FMI call up to fmi2FreeInstance has returned.
 */
#include <dlfcn.h>
#include <malloc.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAXV 64

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    va_start(ap, message);
    fprintf(stderr, "[%s status %d %s] ", instance ? instance : "?", (int)status,
            category ? category : "");
    vfprintf(stderr, message, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static long rss_kb(void) {
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f) return -1;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = -1;
    fclose(f);
    return resident < 0 ? -1 : resident * (sysconf(_SC_PAGESIZE) / 1024);
}

/* the heap in use after Python's garbage is collected; -1 if the process has no Python */
static long long heap_bytes(int cycle) {
    char set_cycle[64];
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!ensure || !release || !run) return -1;
    int g = ensure();
    snprintf(set_cycle, sizeof set_cycle, "cycle = %d\n", cycle);
    run(set_cycle);
    fflush(stdout);
    run("import gc, sys\nsys._clear_type_cache()\ngc.collect()\n"
        "sys.stdout.write('pyblocks %d %d\\n' % (cycle, sys.getallocatedblocks()))\n"
        "sys.stdout.flush()\n");
    release(g);
    struct mallinfo2 mi = mallinfo2();
    return (long long)(mi.uordblks + mi.hblkhd);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define SYM(T, name)                                                        \
    T *name = (T *)dlsym(lib, #name);                                       \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 2; }

#define CALL(expr)                                                          \
    do {                                                                    \
        fmi2Status s_ = (expr);                                             \
        if (s_ > fmi2Warning) {                                             \
            fprintf(stderr, "%s returned status %d\n", #expr, (int)s_);     \
            rc = 3;                                                         \
            goto out;                                                       \
        }                                                                   \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s DIR MODEL_ID GUID NSTEPS STEP [p VR V]... [u VR V]... [o VR]...\n"
                        "       [--quick-exit]\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    int nsteps = atoi(argv[4]);
    double h = atof(argv[5]);
    fmi2ValueReference pv[MAXV], uv[MAXV], ov[MAXV];
    fmi2Real pval[MAXV], uval[MAXV], oval[MAXV];
    size_t np = 0, nu = 0, no = 0;
    int fast_exit = 0, cycles = 1, bad_vr = 0;
    for (int i = 6; i < argc; i++) {
        if (!strcmp(argv[i], "--quick-exit")) {
            fast_exit = 1;
        } else if (!strcmp(argv[i], "--bad-vr")) {
            bad_vr = 1;
        } else if (!strcmp(argv[i], "--cycles") && i + 1 < argc) {
            cycles = atoi(argv[++i]);
        } else if (!strcmp(argv[i], "p") && i + 2 < argc && np < MAXV) {
            pv[np] = (fmi2ValueReference)atoi(argv[i + 1]); pval[np++] = atof(argv[i + 2]); i += 2;
        } else if (!strcmp(argv[i], "u") && i + 2 < argc && nu < MAXV) {
            uv[nu] = (fmi2ValueReference)atoi(argv[i + 1]); uval[nu++] = atof(argv[i + 2]); i += 2;
        } else if (!strcmp(argv[i], "o") && i + 1 < argc && no < MAXV) {
            ov[no++] = (fmi2ValueReference)atoi(argv[i + 1]); i += 1;
        } else {
            fprintf(stderr, "bad argument %s\n", argv[i]);
            return 2;
        }
    }
    char so[4096], resources[4096];
    snprintf(so, sizeof so, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    SYM(fmi2InstantiateTYPE, fmi2Instantiate)
    SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    SYM(fmi2SetRealTYPE, fmi2SetReal)
    SYM(fmi2GetRealTYPE, fmi2GetReal)
    SYM(fmi2DoStepTYPE, fmi2DoStep)
    SYM(fmi2TerminateTYPE, fmi2Terminate)
    SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    SYM(fmi2GetVersionTYPE, fmi2GetVersion)
    printf("fmi version %s\n", fmi2GetVersion());

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    int rc = 0;
    fmi2Component c = NULL;
    for (int cycle = 1; cycle <= cycles; cycle++) {
        c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks, fmi2False,
                            fmi2True);
        if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
        CALL(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, nsteps * h));
        CALL(fmi2EnterInitializationMode(c));
        if (np) CALL(fmi2SetReal(c, pv, np, pval));
        CALL(fmi2ExitInitializationMode(c));
        double t0 = now();
        for (int k = 0; k < nsteps; k++) {
            if (nu) CALL(fmi2SetReal(c, uv, nu, uval));
            CALL(fmi2DoStep(c, k * h, h, fmi2True));   /* time from the integer step count */
        }
        double t1 = now();
        if (no) CALL(fmi2GetReal(c, ov, no, oval));
        if (bad_vr) {
            fmi2ValueReference bad = 4000000000u;
            fmi2Real x = 0.0;
            printf("bad vr status %d\n", (int)fmi2GetReal(c, &bad, 1, &x));
        }
        CALL(fmi2Terminate(c));
        fmi2FreeInstance(c);
        c = NULL;
        if (cycles > 1 && (cycle == 1 || cycle == cycles / 10 || cycle == cycles / 2 ||
                           cycle == cycles)) {                  /* after fmi2FreeInstance */
            long long heap = heap_bytes(cycle);
            printf("rss %d %ld KB\n", cycle, rss_kb());
            if (heap >= 0) printf("heap %d %lld BYTES\n", cycle, heap);
        }
        if (cycle == cycles) {
            if (nsteps) printf("us_per_step %.3f\n", 1e6 * (t1 - t0) / nsteps);
            for (size_t i = 0; i < no; i++) printf("%u %.17g\n", (unsigned)ov[i], oval[i]);
        }
    }
out:
    if (c) fmi2FreeInstance(c);
    printf("done rc %d\n", rc);
    fflush(stdout);
    fflush(stderr);
    if (fast_exit) _exit(rc);
    return rc;
}
