/* crane-cosim native FMI layer: the FMI 2.0 face of the loader core (ccn_loader.h).
 * Written from the FMI 2.0 standard.
 *
 * In an FMI 2.0 FMU it exports the FMI 2.0 Co-Simulation API (and the common functions):
 * fmi2GetTypesPlatform and fmi2GetVersion are answered here, fmi2Instantiate finds the
 * resources folder and opens the core (ccn_core_open), every other call goes straight to
 * the core's table. Compiled with CCN_FMI == 3 (into an FMI 3.0 FMU's library) the same
 * functions carry the private prefix "crane_cosim_", for the out-of-process worker only.
 */
#define _GNU_SOURCE
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "ccn_loader.h"

#include "fmi2Functions.h"

#define EXPORT __attribute__((visibility("default")))
#if CCN_FMI == 3      /* the private names for the worker (the headers' prefix mechanism) */
#undef fmi2FullName
#define fmi2FullName(name) crane_cosim_##name
#endif

#pragma GCC diagnostic ignored "-Wformat-truncation"

static void report(const fmi2CallbackFunctions *cb, fmi2String instance, const char *fmt, ...)
{
    char msg[CCN_ERRLEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, instance ? instance : "?", fmi2Error,
                   "logStatusError", "%s", msg);
    else
        fprintf(stderr, "[%s] %s\n", instance ? instance : "?", msg);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

EXPORT const char *fmi2GetVersion(void) { return fmi2Version; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    char resources[PATH_MAX], err[CCN_ERRLEN] = "", id[256], bindir[PATH_MAX];
    if (ccn_uri_to_path(fmuResourceLocation, resources, sizeof resources) != 0) {
        if (fmuResourceLocation && *fmuResourceLocation) {
            report(functions, instanceName, "fmi2Instantiate: cannot use the resource "
                   "location '%s' (a file: URI is needed)", fmuResourceLocation);
            return NULL;
        }
        if (ccn_locate_self(bindir, sizeof bindir, id, sizeof id) != 0) {
            report(functions, instanceName, "fmi2Instantiate: no resource location given");
            return NULL;
        }
        snprintf(resources, sizeof resources, "%s/../../resources", bindir);
    }
    const ccn_api *api = ccn_core_open(resources, fmuGUID, "fmi2Instantiate", err,
                                       sizeof err);
    if (!api) {
        report(functions, instanceName, "%s", err);
        return NULL;
    }
    if (ccn_locate_self(bindir, sizeof bindir, id, sizeof id) != 0) {
        report(functions, instanceName, "fmi2Instantiate: cannot locate the FMU's library");
        return NULL;
    }
    return api->instantiate(instanceName, fmuType, resources, id, functions, visible,
                            loggingOn);
}

/* every other call goes to the implementation; without one there can be no component */
#define FORWARD(name, member, params, args)                                              \
    EXPORT fmi2Status name params                                                        \
    {                                                                                    \
        const ccn_api *api = ccn_g_api;                                                      \
        if (!api || !c) return fmi2Error;                                                \
        return api->member args;                                                         \
    }

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    const ccn_api *api = ccn_g_api;
    if (api && c) api->freeInstance(c);      /* refuses what is not a live instance */
}

FORWARD(fmi2SetDebugLogging, setDebugLogging,
        (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (c, on, n, cats))
FORWARD(fmi2SetupExperiment, setupExperiment,
        (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
         fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, start, stopDef, stop))
FORWARD(fmi2EnterInitializationMode, enterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, exitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, reset, (fmi2Component c), (c))
FORWARD(fmi2GetReal, getReal,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2GetInteger, getInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(fmi2GetBoolean, getBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(fmi2GetString, getString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (c, vr, n, v))
FORWARD(fmi2SetReal, setReal,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]),
        (c, vr, n, v))
FORWARD(fmi2SetInteger, setInteger,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(fmi2SetBoolean, setBoolean,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(fmi2SetString, setString,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (c, vr, n, v))
FORWARD(fmi2GetFMUstate, getFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, setFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, freeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, serializedFMUstateSize,
        (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))
FORWARD(fmi2SerializeFMUstate, serializeFMUstate,
        (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (c, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, deSerializeFMUstate,
        (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (c, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, getDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu,
         const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (c, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, setRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         const fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, getRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[],
         fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2DoStep, doStep,
        (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior), (c, t, h, noSetPrior))
FORWARD(fmi2CancelStep, cancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, getStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v),
        (c, k, v))
FORWARD(fmi2GetRealStatus, getRealStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FORWARD(fmi2GetIntegerStatus, getIntegerStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))
FORWARD(fmi2GetBooleanStatus, getBooleanStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))
FORWARD(fmi2GetStringStatus, getStringStatus,
        (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))
