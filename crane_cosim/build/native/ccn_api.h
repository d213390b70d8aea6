/* The private interface between the two halves of crane-cosim's native FMI layer
 * (see README.md in this folder):
 *
 *   binaries/linux64/<modelIdentifier>.so         ccn_loader.c + fmi2_face.c (or fmi3_face.c
 *                                                 in binaries/x86_64-linux/ of an FMI 3.0 FMU,
 *                                                 ccn_loader.h): no Python symbols, exports
 *                                                 the FMI 2.0 Co-Simulation API
 *   binaries/linux64/<modelIdentifier>-python.so  fmi2_python.c: the FMI calls on the Python
 *                                                 slave; exports only CCN_API_SYMBOL
 *
 * The loader dlopen()s the implementation once Python's symbols are in the process's global
 * scope, looks up CCN_API_SYMBOL, calls boot() and forwards every fmi2 call through the
 * table. Both halves come from one build, so the table needs no compatibility beyond
 * CCN_API_VERSION.
 */
#ifndef CCN_API_H
#define CCN_API_H

#include <stddef.h>

#include "fmi2FunctionTypes.h"

#define CCN_API_VERSION 1
#define CCN_API_SYMBOL "crane_cosim_fmi2_api"
#define CCN_IMPL_SUFFIX "-python.so"
#define CCN_CONFIG_FILE "crane_cosim_python.cfg"

typedef struct {
    /* Python home (sys.prefix of the base installation) used when the implementation
     * initializes Python itself; NULL or "" for the compiled-in default */
    const char *home;
    /* directories added with site.addsitedir() when it initializes Python itself (the
     * build environment's purelib and platlib) */
    const char *const *site_dirs;
    size_t n_site_dirs;
    /* where the libpython loaded by the loader came from ("" when the process had one) */
    const char *libpython;
} ccn_boot_config;

typedef struct {
    int api_version;
    /* PY_VERSION of the headers the implementation was compiled with */
    const char *python_version;
    /* initialize (C host) or adopt (Python host) the interpreter; once per process and
     * implementation copy. 0 on success, else -1 with a message in err. */
    int (*boot)(const ccn_boot_config *cfg, char *err, size_t errlen);
    fmi2Component (*instantiate)(fmi2String instanceName, fmi2Type fmuType,
                                 const char *resources_dir, const char *model_identifier,
                                 const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                 fmi2Boolean loggingOn);
    fmi2SetDebugLoggingTYPE *setDebugLogging;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *getReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2GetStringTYPE *getString;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *getDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *setRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *getRealOutputDerivatives;
    fmi2DoStepTYPE *doStep;
    fmi2CancelStepTYPE *cancelStep;
    fmi2GetStatusTYPE *getStatus;
    fmi2GetRealStatusTYPE *getRealStatus;
    fmi2GetIntegerStatusTYPE *getIntegerStatus;
    fmi2GetBooleanStatusTYPE *getBooleanStatus;
    fmi2GetStringStatusTYPE *getStringStatus;
} ccn_api;

#endif
