/* bench/fmi3_step.py's C host: one process holding an FMI 2.0 and an FMI 3.0 instance of
 * the same model (the FMI 2.0 and FMI 3.0 headers), stepping them in alternating blocks of
 * set inputs + doStep + get outputs and timing each block in CPU time of the thread.
 *
 * usage: fmi_pair DIR2 DIR3 MODEL_ID GUID BLOCKS STEPS [u VR VALUE]... [o VR]...
 * prints "fmi2 US" and "fmi3 US" per block (microseconds per step), in pairs.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAXV 64

static double cpu(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void logger2(fmi2ComponentEnvironment e, fmi2String i, fmi2Status s, fmi2String c,
                 fmi2String m, ...) {
    (void)e; (void)i; (void)c;
    if (s > fmi2Warning) fprintf(stderr, "fmi2: %s\n", m);
}

static void logger3(fmi3InstanceEnvironment e, fmi3Status s, fmi3String c, fmi3String m) {
    (void)e; (void)c;
    if (s > fmi3Warning) fprintf(stderr, "fmi3: %s\n", m);
}

#define SYM(lib, name)                                                      \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char **argv) {
    if (argc < 7) { fprintf(stderr, "usage: see the source\n"); return 2; }
    const char *d2 = argv[1], *d3 = argv[2], *id = argv[3], *guid = argv[4];
    int blocks = atoi(argv[5]), steps = atoi(argv[6]);
    unsigned uv[MAXV], ov[MAXV];
    double uval[MAXV], y[MAXV];
    size_t nu = 0, no = 0;
    for (int i = 7; i < argc; i++) {
        if (!strcmp(argv[i], "u") && i + 2 < argc && nu < MAXV) {
            uv[nu] = (unsigned)atoi(argv[i + 1]); uval[nu++] = atof(argv[i + 2]); i += 2;
        } else if (!strcmp(argv[i], "o") && i + 1 < argc && no < MAXV) {
            ov[no++] = (unsigned)atoi(argv[++i]);
        } else { fprintf(stderr, "bad argument %s\n", argv[i]); return 2; }
    }
    char p2[4096], p3[4096], r2[4096], r3[4096];
    snprintf(p2, sizeof p2, "%s/binaries/linux64/%s.so", d2, id);
    snprintf(p3, sizeof p3, "%s/binaries/x86_64-linux/%s.so", d3, id);
    snprintf(r2, sizeof r2, "file://%s/resources", d2);
    snprintf(r3, sizeof r3, "%s/resources/", d3);
    void *l2 = dlopen(p2, RTLD_NOW | RTLD_LOCAL), *l3 = dlopen(p3, RTLD_NOW | RTLD_LOCAL);
    if (!l2 || !l3) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    SYM(l2, fmi2Instantiate) SYM(l2, fmi2SetupExperiment) SYM(l2, fmi2EnterInitializationMode)
    SYM(l2, fmi2ExitInitializationMode) SYM(l2, fmi2SetReal) SYM(l2, fmi2GetReal)
    SYM(l2, fmi2DoStep)
    SYM(l3, fmi3InstantiateCoSimulation) SYM(l3, fmi3EnterInitializationMode)
    SYM(l3, fmi3ExitInitializationMode) SYM(l3, fmi3SetFloat64) SYM(l3, fmi3GetFloat64)
    SYM(l3, fmi3DoStep)
    fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    fmi2Component c2 = fmi2Instantiate("fmi2", fmi2CoSimulation, guid, r2, &cb, 0, 0);
    fmi3Instance c3 = fmi3InstantiateCoSimulation("fmi3", guid, r3, 0, 0, 0, 0, NULL, 0, NULL,
                                                  logger3, NULL);
    if (!c2 || !c3) { fprintf(stderr, "instantiate failed\n"); return 3; }
    if (fmi2SetupExperiment(c2, 0, 0, 0, 0, 0) || fmi2EnterInitializationMode(c2) ||
        fmi2ExitInitializationMode(c2) || fmi3EnterInitializationMode(c3, 0, 0, 0, 0, 0) ||
        fmi3ExitInitializationMode(c3)) { fprintf(stderr, "initialisation failed\n"); return 3; }
    long k2 = 0, k3 = 0;
    fmi3Boolean ev, term, early;
    double last, h = 0.01;
    for (int b = -1; b < blocks; b++) {                  /* block -1: warm-up */
        double t2 = 0, t3 = 0;
        for (int half = 0; half < 2; half++) {
            int three = (half == 0) == (b % 2 != 0);
            double t0 = cpu();
            for (int i = 0; i < steps; i++) {
                if (three) {
                    fmi3SetFloat64(c3, uv, nu, uval, nu);
                    if (fmi3DoStep(c3, k3 * h, h, 1, &ev, &term, &early, &last) || term)
                        return 3;
                    fmi3GetFloat64(c3, ov, no, y, no);
                    k3++;
                } else {
                    fmi2SetReal(c2, uv, nu, uval);
                    if (fmi2DoStep(c2, k2 * h, h, 1)) return 3;
                    fmi2GetReal(c2, ov, no, y);
                    k2++;
                }
            }
            double t = (cpu() - t0) / steps * 1e6;
            if (three) t3 = t; else t2 = t;
        }
        if (b >= 0) printf("fmi2 %.4f\nfmi3 %.4f\n", t2, t3);
    }
    return 0;
}
