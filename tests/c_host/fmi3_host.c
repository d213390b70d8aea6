/* A small FMI 3.0 Co-Simulation host in C, for the tests, written against the FMI 3.0
 * headers (fmi3Functions.h): loads an extracted FMU through the standard C API, sets
 * parameters, steps with constant inputs and prints outputs. It knows nothing of Python.
 *
 * usage: fmi3_host DIR MODEL_ID TOKEN NSTEPS STEP [p VR VALUE]... [s VR VALUE]...
 *                  [u VR VALUE]... [o VR]... [--misuse] [--state] [--early-return]
 *   p VR VALUE    a Float64 parameter set in initialization mode
 *   s VR VALUE    a UInt64 parameter (the wind's seed) set in initialization mode
 *   u VR VALUE    a Float64 input set before every step
 *   o VR          a Float64 output printed after the last step, "VR %.17g"
 *   --misuse      before and after initialisation, calls out of order, with an unknown
 *                 value reference, of the wrong type and with a wrong value count: prints
 *                 "misuse NAME STATUS" for each, then runs as usual
 *   --state       after half the steps, takes and serializes the FMU state; at the end
 *                 restores it into the instance from the serialized bytes, runs the second
 *                 half again and prints "state bitwise 1" when every output is bitwise what
 *                 the first pass gave (else "state bitwise 0")
 *   --early-return  instantiate with earlyReturnAllowed
 * A step ending with terminateSimulation prints "terminated T EARLY" (T = lastSuccessfulTime,
 * %.17g) and ends the stepping there, as the standard asks (then fmi3Terminate).
 * It prints "us_per_step X" (wall time per set + doStep) before the outputs. Exit codes: 0
 * ok, 2 load error, 3 an FMI call failed (its status is printed). The last line printed,
 * "done rc N", shows that every FMI call up to fmi3FreeInstance has returned.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi3Functions.h"

#define MAXV 64

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    (void)env;
    fprintf(stderr, "[status %d %s] %s\n", (int)status, category ? category : "",
            message ? message : "");
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define SYM(name)                                                           \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 2; }

#define CALL(expr)                                                          \
    do {                                                                    \
        fmi3Status s_ = (expr);                                             \
        if (s_ > fmi3Warning) {                                             \
            fprintf(stderr, "%s returned status %d\n", #expr, (int)s_);     \
            rc = 3;                                                         \
            goto out;                                                       \
        }                                                                   \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s DIR MODEL_ID TOKEN NSTEPS STEP [p VR V]... [s VR V]... "
                        "[u VR V]... [o VR]... [--misuse] [--state] [--early-return]\n",
                argv[0]);
        return 2;
    }
    const char *dir = argv[1], *id = argv[2], *token = argv[3];
    int nsteps = atoi(argv[4]);
    double h = atof(argv[5]);
    fmi3ValueReference pv[MAXV], sv[MAXV], uv[MAXV], ov[MAXV];
    fmi3Float64 pval[MAXV], uval[MAXV], oval[MAXV], oval2[MAXV];
    fmi3UInt64 sval[MAXV];
    size_t np = 0, ns = 0, nu = 0, no = 0;
    int misuse = 0, state = 0, early_ok = 0;
    for (int i = 6; i < argc; i++) {
        if (!strcmp(argv[i], "--misuse")) {
            misuse = 1;
        } else if (!strcmp(argv[i], "--state")) {
            state = 1;
        } else if (!strcmp(argv[i], "--early-return")) {
            early_ok = 1;
        } else if (!strcmp(argv[i], "p") && i + 2 < argc && np < MAXV) {
            pv[np] = (fmi3ValueReference)atoi(argv[i + 1]); pval[np++] = atof(argv[i + 2]); i += 2;
        } else if (!strcmp(argv[i], "s") && i + 2 < argc && ns < MAXV) {
            sv[ns] = (fmi3ValueReference)atoi(argv[i + 1]);
            sval[ns++] = strtoull(argv[i + 2], NULL, 10); i += 2;
        } else if (!strcmp(argv[i], "u") && i + 2 < argc && nu < MAXV) {
            uv[nu] = (fmi3ValueReference)atoi(argv[i + 1]); uval[nu++] = atof(argv[i + 2]); i += 2;
        } else if (!strcmp(argv[i], "o") && i + 1 < argc && no < MAXV) {
            ov[no++] = (fmi3ValueReference)atoi(argv[i + 1]); i += 1;
        } else {
            fprintf(stderr, "bad argument %s\n", argv[i]);
            return 2;
        }
    }
    char so[4096], resources[4096];
    snprintf(so, sizeof so, "%s/binaries/x86_64-linux/%s.so", dir, id);
    snprintf(resources, sizeof resources, "%s/resources/", dir);    /* a path, FMI 3.0 */
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    SYM(fmi3GetVersion)
    SYM(fmi3InstantiateCoSimulation)
    SYM(fmi3EnterInitializationMode)
    SYM(fmi3ExitInitializationMode)
    SYM(fmi3SetFloat64)
    SYM(fmi3GetFloat64)
    SYM(fmi3SetUInt64)
    SYM(fmi3GetUInt64)
    SYM(fmi3GetInt32)
    SYM(fmi3DoStep)
    SYM(fmi3Terminate)
    SYM(fmi3FreeInstance)
    SYM(fmi3GetFMUState)
    SYM(fmi3SetFMUState)
    SYM(fmi3FreeFMUState)
    SYM(fmi3SerializedFMUStateSize)
    SYM(fmi3SerializeFMUState)
    SYM(fmi3DeserializeFMUState)
    printf("fmi version %s\n", fmi3GetVersion());

    int rc = 0;
    fmi3FMUState half = NULL;
    fmi3Byte *bytes = NULL;
    size_t size = 0;
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = 0.0;
    fmi3Instance c = fmi3InstantiateCoSimulation("c_host", token, resources, fmi3False,
                                                 fmi3True, fmi3False, early_ok, NULL, 0,
                                                 NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 3; }
    if (misuse) {
        fmi3ValueReference bad = 4000000000u, first = ov[0];
        fmi3Float64 x = 0.0;
        fmi3Int32 i32 = 0;
        printf("misuse doStep-before-init %d\n",
               (int)fmi3DoStep(c, 0.0, h, fmi3True, &event, &terminate, &early, &last));
        printf("misuse exit-before-enter %d\n", (int)fmi3ExitInitializationMode(c));
        printf("misuse get-before-init %d\n", (int)fmi3GetFloat64(c, &first, 1, &x, 1));
        printf("misuse unknown-vr %d\n", (int)fmi3SetFloat64(c, &bad, 1, &x, 1));
        printf("misuse wrong-type %d\n", (int)fmi3SetUInt64(c, pv, np ? 1 : 0,
                                                             (fmi3UInt64[]){1}, np ? 1 : 0));
        printf("misuse wrong-count %d\n", (int)fmi3SetFloat64(c, pv, np ? 1 : 0, pval, 2));
        (void)i32;
    }
    CALL(fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, nsteps * h));
    if (np) CALL(fmi3SetFloat64(c, pv, np, pval, np));
    if (ns) CALL(fmi3SetUInt64(c, sv, ns, sval, ns));
    CALL(fmi3ExitInitializationMode(c));
    if (misuse) {
        fmi3ValueReference bad = 4000000000u;
        fmi3Float64 x = 0.0;
        fmi3Int32 i32 = 0;
        printf("misuse enter-twice %d\n",
               (int)fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
        printf("misuse get-unknown-vr %d\n", (int)fmi3GetFloat64(c, &bad, 1, &x, 1));
        printf("misuse get-wrong-type %d\n", (int)fmi3GetInt32(c, ov, 1, &i32, 1));
        printf("misuse step-nan %d\n",
               (int)fmi3DoStep(c, 0.0, NAN, fmi3True, &event, &terminate, &early, &last));
    }
    int kstop = nsteps;
    double t0 = now();
    for (int k = 0; k < nsteps; k++) {
        if (state && k == nsteps / 2) {
            CALL(fmi3GetFMUState(c, &half));
            CALL(fmi3SerializedFMUStateSize(c, half, &size));
            bytes = malloc(size);
            CALL(fmi3SerializeFMUState(c, half, bytes, size));
            CALL(fmi3FreeFMUState(c, &half));
        }
        if (nu) CALL(fmi3SetFloat64(c, uv, nu, uval, nu));
        CALL(fmi3DoStep(c, k * h, h, fmi3True, &event, &terminate, &early, &last));
        if (terminate) {
            printf("terminated %.17g %d\n", last, (int)early);
            kstop = k;
            break;
        }
    }
    double t1 = now();
    if (no) CALL(fmi3GetFloat64(c, ov, no, oval, no));
    if (state && bytes) {
        fmi3FMUState back = NULL;
        CALL(fmi3DeserializeFMUState(c, bytes, size, &back));
        CALL(fmi3SetFMUState(c, back));
        CALL(fmi3FreeFMUState(c, &back));
        for (int k = nsteps / 2; k < kstop; k++) {
            if (nu) CALL(fmi3SetFloat64(c, uv, nu, uval, nu));
            CALL(fmi3DoStep(c, k * h, h, fmi3True, &event, &terminate, &early, &last));
        }
        CALL(fmi3GetFloat64(c, ov, no, oval2, no));
        printf("state bitwise %d\n", !memcmp(oval, oval2, no * sizeof *oval));
    }
    CALL(fmi3Terminate(c));
    if (nsteps) printf("us_per_step %.3f\n", 1e6 * (t1 - t0) / nsteps);
    for (size_t i = 0; i < no; i++) printf("%u %.17g\n", (unsigned)ov[i], oval[i]);
out:
    free(bytes);
    fmi3FreeInstance(c);
    printf("done rc %d\n", rc);
    fflush(stdout);
    fflush(stderr);
    return rc;
}
