/* options.c — the one place build options become OpenCL compiler flags.
 * pygraf_cl/options.py mirrors this byte for byte; keep them in step. */
#include "internal.h"

#include <stdio.h>
#include <string.h>

static const char *const feature_names[GRAF_FEATURE_COUNT] = {
    "stable_compositing", "white_background", "density_noise",
    "shading_lambert",    "shading_specular", "shadows",
    "ambient",            "antialias",        "background_colour",
};

const char *graf_feature_name(unsigned bit_index)
{
    return bit_index < GRAF_FEATURE_COUNT ? feature_names[bit_index] : NULL;
}

size_t graf_dtype_size(graf_dtype dtype)
{
    switch (dtype) {
    case GRAF_DTYPE_FLOAT32: return 4;
    case GRAF_DTYPE_FLOAT64: return 8;
    }
    return 0;
}

graf_build_options graf_build_options_default(void)
{
    graf_build_options o;
    memset(&o, 0, sizeof o);
    o.dtype = GRAF_DTYPE_FLOAT32;
    o.wg_x = 64;
    o.wg_y = 1;
    return o;
}

#define MAX_WG_EDGE 1024u
#define MAX_TILE 64u

/* Appends to buf without overflowing it while still counting the length. */
typedef struct sink {
    char *buf;
    size_t len, used;
} sink;

static void put(sink *s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void put(sink *s, const char *fmt, ...)
{
    char piece[128];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(piece, sizeof piece, fmt, ap);
    va_end(ap);
    if (n <= 0) return;
    for (int i = 0; i < n; ++i, ++s->used)
        if (s->buf && s->used + 1 < s->len) s->buf[s->used] = piece[i];
    if (s->buf && s->len) s->buf[s->used < s->len ? s->used : s->len - 1] = '\0';
}

graf_status graf_build_options_string(const graf_build_options *o, char *buf, size_t len,
                                      size_t *needed)
{
    if (!o) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "graf_build_options_string: options");
    if (graf_dtype_size(o->dtype) == 0)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "build options: unknown dtype %d",
                         (int)o->dtype);
    unsigned wg_x = o->wg_x ? o->wg_x : 64, wg_y = o->wg_y ? o->wg_y : 1;
    if (wg_x > MAX_WG_EDGE || wg_y > MAX_WG_EDGE)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT,
                         "build options: work-group %ux%u exceeds %u per edge", wg_x, wg_y,
                         MAX_WG_EDGE);
    if (o->tile_m > MAX_TILE || o->tile_n > MAX_TILE)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT,
                         "build options: tile %ux%u exceeds %u", o->tile_m, o->tile_n, MAX_TILE);
    if (o->features >> GRAF_FEATURE_COUNT)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT,
                         "build options: unknown feature bits 0x%x",
                         (unsigned)(o->features >> GRAF_FEATURE_COUNT << GRAF_FEATURE_COUNT));

    sink s = {buf, len, 0};
    if (buf && len) buf[0] = '\0';
    put(&s, "-cl-std=CL1.2 -DGRAF_DTYPE=%d -DGRAF_WG_X=%u -DGRAF_WG_Y=%u", (int)o->dtype, wg_x,
        wg_y);
    if (o->tile_m) put(&s, " -DGRAF_TILE_M=%u", o->tile_m);
    if (o->tile_n) put(&s, " -DGRAF_TILE_N=%u", o->tile_n);
    if (o->fast_math) put(&s, " -DGRAF_FAST_MATH=1 -cl-fast-relaxed-math");
    for (unsigned b = 0; b < GRAF_FEATURE_COUNT; ++b) {
        if (!(o->features & (1u << b))) continue;
        char upper[64];
        size_t k = 0;
        for (const char *c = feature_names[b]; *c && k + 1 < sizeof upper; ++c, ++k)
            upper[k] = (*c >= 'a' && *c <= 'z') ? (char)(*c - 'a' + 'A') : *c;
        upper[k] = '\0';
        put(&s, " -DGRAF_FEATURE_%s=1", upper);
    }
    if (needed) *needed = s.used;
    return GRAF_SUCCESS;
}
