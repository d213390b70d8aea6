/* The loader core of crane-cosim's native FMI layer (ccn_loader.c) and its two API faces
 * (see README.md, "One core, two faces"):
 *
 *   FMI 2.0 FMU: binaries/linux64/<id>.so = ccn_loader.c + fmi2_face.c + fmi2_proxy.c
 *   FMI 3.0 FMU: binaries/x86_64-linux/<id>.so = ccn_loader.c + fmi3_face.c + fmi2_proxy.c
 *                + fmi2_face.c under the private prefix "crane_cosim_" (CCN_FMI == 3), which
 *                the out-of-process worker (fmi2_worker.c) calls in its own process
 *
 * The core is everything an instance is: finding and booting the Python that runs the model
 * (in process, or out of process through the proxy), then the instance itself behind the
 * ccn_api table (fmi2_python.c: lifecycle and state machine, variable table and type
 * checks, values, FMU state, logging; fmi2_proxy.c: the same over a socket). A face only
 * translates its standard's signatures, types and vocabulary into ccn_api calls, so FMI 2.0
 * and FMI 3.0 instances cannot drift apart.
 */
#ifndef CCN_LOADER_H
#define CCN_LOADER_H

#include <stddef.h>

#include "ccn_api.h"

#ifndef CCN_FMI
#define CCN_FMI 2
#endif

#if CCN_FMI == 3
#define CCN_PLATFORM "x86_64-linux"        /* FMI 3.0 platform tuple */
#define CCN_GUID_NAME "instantiation token"
#else
#define CCN_PLATFORM "linux64"
#define CCN_GUID_NAME "GUID"
#endif

/* the implementation's table once booted (NULL before the first instantiation) */
extern const ccn_api *ccn_g_api;

/* Check the GUID / instantiation token `guid` against the one recorded in `resources`, and
 * load and boot the implementation on the first call of the process: the table, or NULL
 * with a message in err (prefixed by fn, the calling function's name). */
const ccn_api *ccn_core_open(const char *resources, const char *guid, const char *fn,
                             char *err, size_t n);

/* the folder of this library and its model identifier (file name without ".so"); 0 ok */
int ccn_locate_self(char *dir, size_t ndir, char *id, size_t nid);

/* a file URI ("file:///p", "file://localhost/p", "file:/p") or a plain absolute path to a
 * path without trailing slash; -1 if it is neither */
int ccn_uri_to_path(const char *uri, char *out, size_t n);

#define CCN_ERRLEN 4096

#endif
