/* The wire between an out-of-process FMU instance's proxy (fmi2_proxy.c, in the host) and its
 * worker (fmi2_worker.c, a process of its own); see README.md, "Out of process".
 *
 * One stream socket (socketpair AF_UNIX) per instance. Every message is a frame: a header
 * {uint32 op, uint32 length} and `length` payload bytes, native byte order (both ends run on
 * one machine, built together). The proxy sends one request and reads frames until the
 * reply: the worker sends the instance's log messages as CCNW_LOG frames (int32 status,
 * category NUL, message NUL) as they happen, then one CCNW_REPLY (int32 fmi2Status, then the
 * call's results). Requests carry the call's arguments in the order of the FMI signature;
 * arrays are preceded by their uint32 length, strings are NUL-terminated with a uint32 length
 * before them (0xffffffff for NULL). FMU states live in the worker; the proxy holds their
 * uint64 handles. Arrays are used in place inside the received buffer, possibly unaligned:
 * fine on x86-64, the only platform of the linux64 binaries.
 */
#ifndef CCN_WIRE_H
#define CCN_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define CCNW_MAGIC_ARG "crane-cosim-worker-1"   /* argv[1] of the worker: the protocol */

enum {
    CCNW_INSTANTIATE = 1, CCNW_FREE, CCNW_SET_DEBUG_LOGGING, CCNW_SETUP_EXPERIMENT,
    CCNW_ENTER_INIT, CCNW_EXIT_INIT, CCNW_TERMINATE, CCNW_RESET,
    CCNW_GET_REAL, CCNW_GET_INTEGER, CCNW_GET_BOOLEAN, CCNW_GET_STRING,
    CCNW_SET_REAL, CCNW_SET_INTEGER, CCNW_SET_BOOLEAN, CCNW_SET_STRING,
    CCNW_GET_STATE, CCNW_SET_STATE, CCNW_FREE_STATE, CCNW_STATE_SIZE, CCNW_SERIALIZE,
    CCNW_DESERIALIZE, CCNW_DIRECTIONAL, CCNW_SET_INPUT_DERIV, CCNW_GET_OUTPUT_DERIV,
    CCNW_DO_STEP, CCNW_CANCEL_STEP, CCNW_GET_STATUS, CCNW_GET_REAL_STATUS,
    CCNW_GET_INTEGER_STATUS, CCNW_GET_BOOLEAN_STATUS, CCNW_GET_STRING_STATUS,
    CCNW_LOG = 100, CCNW_REPLY = 101
};
/* or-ed into a setter's op: posted, no reply; its status joins the next reply's (the worst
 * of both), its messages arrive before that reply (CRANE_COSIM_WORKER_POST_SETS=1) */
#define CCNW_POSTED 0x10000u

typedef struct { uint32_t op, len; } ccnw_header;

/* ---- a growable output buffer ---- */
typedef struct { unsigned char *p; size_t n, cap; int oom; } ccnw_buf;

static inline void *ccnw_room(ccnw_buf *b, size_t k)
{
    if (b->oom) return NULL;
    if (b->n + k > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (cap < b->n + k) cap *= 2;
        unsigned char *q = realloc(b->p, cap);
        if (!q) { b->oom = 1; return NULL; }
        b->p = q;
        b->cap = cap;
    }
    void *r = b->p + b->n;
    b->n += k;
    return r;
}
static inline void ccnw_put(ccnw_buf *b, const void *v, size_t k)
{
    void *d = ccnw_room(b, k);
    if (d && k) memcpy(d, v, k);
}
static inline void ccnw_u32(ccnw_buf *b, uint32_t v) { ccnw_put(b, &v, 4); }
static inline void ccnw_i32(ccnw_buf *b, int32_t v) { ccnw_put(b, &v, 4); }
static inline void ccnw_u64(ccnw_buf *b, uint64_t v) { ccnw_put(b, &v, 8); }
static inline void ccnw_f64(ccnw_buf *b, double v) { ccnw_put(b, &v, 8); }
static inline void ccnw_str(ccnw_buf *b, const char *s)
{
    if (!s) { ccnw_u32(b, 0xffffffffu); return; }
    uint32_t k = (uint32_t)strlen(s) + 1;
    ccnw_u32(b, k);
    ccnw_put(b, s, k);
}
/* start a frame: header with the length filled in by ccnw_end */
static inline size_t ccnw_begin(ccnw_buf *b, uint32_t op)
{
    size_t at = b->n;
    ccnw_header h = {op, 0};
    ccnw_put(b, &h, sizeof h);
    return at;
}
static inline void ccnw_end(ccnw_buf *b, size_t at)
{
    if (b->oom) return;
    ccnw_header *h = (ccnw_header *)(b->p + at);
    h->len = (uint32_t)(b->n - at - sizeof *h);
}

/* ---- a reader over a received payload ---- */
typedef struct { const unsigned char *p; size_t n, at; int bad; } ccnw_rd;

static inline const void *ccnw_take(ccnw_rd *r, size_t k)
{
    if (r->bad || r->n - r->at < k) { r->bad = 1; return NULL; }
    const void *v = r->p + r->at;
    r->at += k;
    return v;
}
static inline uint32_t ccnw_get_u32(ccnw_rd *r)
{
    const void *v = ccnw_take(r, 4);
    uint32_t x = 0;
    if (v) memcpy(&x, v, 4);
    return x;
}
static inline int32_t ccnw_get_i32(ccnw_rd *r) { return (int32_t)ccnw_get_u32(r); }
static inline uint64_t ccnw_get_u64(ccnw_rd *r)
{
    const void *v = ccnw_take(r, 8);
    uint64_t x = 0;
    if (v) memcpy(&x, v, 8);
    return x;
}
static inline double ccnw_get_f64(ccnw_rd *r)
{
    const void *v = ccnw_take(r, 8);
    double x = 0;
    if (v) memcpy(&x, v, 8);
    return x;
}
/* a string inside the payload (NULL for a NULL string or a bad payload) */
static inline const char *ccnw_get_str(ccnw_rd *r)
{
    uint32_t k = ccnw_get_u32(r);
    if (k == 0xffffffffu || r->bad) return NULL;
    const char *s = (const char *)ccnw_take(r, k);
    if (!s || k == 0 || s[k - 1] != '\0') { r->bad = 1; return NULL; }
    return s;
}

#endif
