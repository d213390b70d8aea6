/* Starting the FMU's embedded Python runtime (see README.md, "Portable FMUs").
 *
 * fmi2_embed.c is compiled into binaries/linux64/<id>-embed.so (against the Python headers,
 * not linked to libpython) and exports only CCN_EMBED_SYMBOL. In a process without Python, once the loader
 * has made the embedded libpython global, it calls that function: Python starts isolated
 * (PyConfig_InitIsolatedConfig: no environment variables, no user site, no current folder on
 * sys.path, home and module search path set explicitly), and the GIL is released. The
 * implementation's boot() then adopts the running interpreter as in a Python host.
 */
#ifndef CCN_EMBED_H
#define CCN_EMBED_H

#include <stddef.h>

#define CCN_EMBED_SYMBOL "crane_cosim_start_embedded"
#define CCN_EMBED_SUFFIX "-embed.so"

typedef struct {
    const char *home;                 /* sys.prefix of the runtime (resources/python) */
    const char *const *paths;         /* sys.path, in order: standard library, site folders */
    size_t n_paths;
} ccn_embed_config;

/* 0 on success, else -1 with a message in err */
typedef int (*ccn_start_embedded_fn)(const ccn_embed_config *cfg, char *err, size_t errlen);

#endif
