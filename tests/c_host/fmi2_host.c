/* A small FMI 2.0 Co-Simulation host in C, for the tests: loads an extracted FMU through the
 * standard C API, sets parameters, steps with constant inputs and prints outputs.
 *
 * usage: fmi2_host DIR MODEL_ID GUID NSTEPS STEP [p VR VALUE]... [u VR VALUE]... [o VR]...
 *                  [--quick-exit]
 *   p VR VALUE    a Real parameter set in initialization mode
 *   u VR VALUE    a Real input set before every step
 *   o VR          a Real output printed after the last step, "VR %.17g"
 *   --quick-exit  after fmi2FreeInstance, flush and _exit(rc): skips the exit handlers and
 *                 library destructors (pythonfmu's stock binary finalizes Python there, which
 *                 can crash once numpy/scipy were imported)
 * Exit codes: 0 ok, 2 load error, 3 an FMI call failed (its status is printed). The last line
 * printed, "done rc N", shows that every FMI call up to fmi2FreeInstance has returned.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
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
    int fast_exit = 0;
    for (int i = 6; i < argc; i++) {
        if (!strcmp(argv[i], "--quick-exit")) {
            fast_exit = 1;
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
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks,
                                      fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    CALL(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, nsteps * h));
    CALL(fmi2EnterInitializationMode(c));
    if (np) CALL(fmi2SetReal(c, pv, np, pval));
    CALL(fmi2ExitInitializationMode(c));
    for (int k = 0; k < nsteps; k++) {
        if (nu) CALL(fmi2SetReal(c, uv, nu, uval));
        CALL(fmi2DoStep(c, k * h, h, fmi2True));   /* time from the integer step count */
    }
    if (no) CALL(fmi2GetReal(c, ov, no, oval));
    for (size_t i = 0; i < no; i++) printf("%u %.17g\n", (unsigned)ov[i], oval[i]);
    CALL(fmi2Terminate(c));
out:
    fmi2FreeInstance(c);
    printf("done rc %d\n", rc);
    fflush(stdout);
    fflush(stderr);
    if (fast_exit) _exit(rc);
    return rc;
}
