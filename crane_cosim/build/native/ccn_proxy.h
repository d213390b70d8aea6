/* The out-of-process implementation of the ccn_api table (fmi2_proxy.c, compiled into the
 * loader): every instance is a worker process (fmi2_worker.c) running the FMU's embedded
 * runtime, driven over a socket (ccn_wire.h). See README.md, "Out of process". */
#ifndef CCN_PROXY_H
#define CCN_PROXY_H

#include <stddef.h>

#include "ccn_api.h"

#define CCN_WORKER_SUFFIX "-worker"

/* The table, once the worker binary beside the loader (bindir/<id>-worker) is found; NULL
 * with a message in err otherwise. guid: the FMU's, passed on to the worker. */
const ccn_api *ccn_proxy_setup(const char *bindir, const char *model_identifier,
                               const char *guid, const char *why, char *err, size_t n);

#endif
