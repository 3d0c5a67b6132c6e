/* linear_tuning.c — the per-device tuning table of the linear-layer GEMMs
 * (graf_cl/mlp.h "Tuning"; mirrored by pygraf_cl/tuning.py, which
 * tests/test_mlp.py checks against this file).
 *
 * Rows are tried in order; the first whose device type, vendor and native
 * float vector width all match wins, and the last row matches everything.
 * The register tile is what matters on CPUs: its accumulators must fit the
 * vector register file (AVX2: 16 ymm, AVX-512: 32 zmm), so 6×16 floats
 * (12 ymm + 2 for B + 1 broadcast) on AVX2 and 8×32 (16 zmm) on AVX-512.
 * Measurements: docs/performance.md. */
#include "../internal.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define T(tm, tn, wx, wy) {tm, tn, wx, wy}

/* Per row: {forward, backward_input, backward_weight} × {float32, float64}.
 * backward_weight's work-group covers a whole 256×256 dW (its block walk
 * shares X and G among the group's work-items, see kernels/mlp.cl). */
static const graf_linear_tuning_row table[] = {
    {"cpu-avx512", CL_DEVICE_TYPE_CPU, NULL, 16, /* measured 2026-12-13, Xeon (Emerald Rapids) */
     {{T(8, 32, 8, 4), T(8, 16, 8, 4)},
      {T(8, 32, 8, 4), T(8, 16, 8, 4)},
      {T(8, 32, 8, 32), T(8, 16, 16, 16)}}},
    {"cpu-avx2", CL_DEVICE_TYPE_CPU, NULL, 8, /* measured 2026-12-17, EPYC (Zen 3) */
     {{T(6, 16, 8, 4), T(6, 8, 8, 4)},
      {T(6, 16, 8, 4), T(6, 8, 8, 4)},
      {T(6, 16, 16, 43), T(6, 8, 32, 43)}}},
    {"gpu", CL_DEVICE_TYPE_GPU, NULL, 0, /* unmeasured: small per-item tiles, 128-item groups */
     {{T(4, 4, 16, 8), T(2, 4, 16, 8)},
      {T(4, 4, 16, 8), T(2, 4, 16, 8)},
      {T(4, 4, 16, 16), T(2, 4, 16, 16)}}},
    {"default", 0, NULL, 0, /* anything else (e.g. SSE-class CPUs): 4×16 fits 16 registers */
     {{T(4, 16, 8, 4), T(4, 8, 8, 4)},
      {T(4, 16, 8, 4), T(4, 8, 8, 4)},
      {T(4, 16, 16, 64), T(4, 8, 32, 64)}}},
};
#define ROWS (sizeof table / sizeof table[0])

const graf_linear_tuning_row *graf_linear_tuning_table(size_t *count)
{
    if (count) *count = ROWS;
    return table;
}

static int contains_nocase(const char *hay, const char *needle)
{
    for (; *hay; ++hay) {
        size_t i = 0;
        while (needle[i] && hay[i] &&
               tolower((unsigned char)hay[i]) == tolower((unsigned char)needle[i]))
            ++i;
        if (!needle[i]) return 1;
    }
    return !*needle;
}

const graf_linear_tuning_row *graf_linear_tuning_match(unsigned device_type, const char *vendor,
                                                       unsigned vector_width)
{
    for (size_t i = 0; i < ROWS; ++i) {
        const graf_linear_tuning_row *r = &table[i];
        if (r->device_type && !(r->device_type & device_type)) continue;
        if (r->vendor && !(vendor && contains_nocase(vendor, r->vendor))) continue;
        if (r->vector_width && r->vector_width != vector_width) continue;
        return r;
    }
    return &table[ROWS - 1];
}

/* GRAF_CL_LINEAR_TUNING: a row name, or "TMxTN,WXxWY" for every op. */
static graf_status parse_override(graf_context *ctx, const char *env,
                                  const graf_linear_tuning_row **row, graf_linear_tuning *all)
{
    *row = NULL;
    for (size_t i = 0; i < ROWS; ++i)
        if (!strcmp(env, table[i].name)) {
            *row = &table[i];
            return GRAF_SUCCESS;
        }
    unsigned tm, tn, wx, wy;
    char end;
    if (sscanf(env, "%ux%u,%ux%u%c", &tm, &tn, &wx, &wy, &end) == 4 && tm && tn && wx && wy &&
        tm <= 64 && tn <= 64) {
        *all = (graf_linear_tuning){tm, tn, wx, wy};
        return GRAF_SUCCESS;
    }
    return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                     "GRAF_CL_LINEAR_TUNING='%s': neither a row name (cpu-avx512, cpu-avx2, gpu, "
                     "default) nor TMxTN,WXxWY (tiles 1..64)",
                     env);
}

graf_status graf_linear_tuning_row_for(graf_context *ctx, const graf_linear_tuning_row **out)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "linear tuning: context is NULL");
    const char *env = getenv("GRAF_CL_LINEAR_TUNING");
    if (env && *env) {
        graf_linear_tuning all;
        graf_status st = parse_override(ctx, env, out, &all);
        if (st || *out) return st;
        /* An explicit tiling names no row: report the device's own. */
    }
    cl_device_type type = 0;
    cl_uint width = 0;
    char vendor[256] = "";
    cl_int e = clGetDeviceInfo(ctx->device, CL_DEVICE_TYPE, sizeof type, &type, NULL);
    if (!e)
        e = clGetDeviceInfo(ctx->device, CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT, sizeof width,
                            &width, NULL);
    if (!e) e = clGetDeviceInfo(ctx->device, CL_DEVICE_VENDOR, sizeof vendor - 1, vendor, NULL);
    if (e) return graf_fail(ctx, (graf_status)e, "linear tuning: clGetDeviceInfo failed (%d)", e);
    *out = graf_linear_tuning_match((unsigned)type, vendor, width);
    return GRAF_SUCCESS;
}

/* The 1- and 3-wide heads: a wide tile would gather clamped columns. */
static void narrow_heads(graf_linear_op op, size_t cols, graf_linear_tuning *t)
{
    if (cols > 4) return;
    t->tile_n = 4;
    t->wg_x = 1;
    t->wg_y = op == GRAF_LINEAR_OP_BACKWARD_WEIGHT ? 32 : 16;
}

graf_status graf_linear_device_tuning(graf_context *ctx, graf_linear_op op, graf_dtype dtype,
                                      size_t cols, graf_linear_tuning *out)
{
    if (!out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "linear tuning: out is NULL");
    if ((unsigned)op > GRAF_LINEAR_OP_BACKWARD_WEIGHT)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "linear tuning: unknown op %d", (int)op);
    const graf_linear_tuning_row *row;
    graf_status st = graf_linear_tuning_row_for(ctx, &row);
    if (st) return st;
    const int wide = dtype == GRAF_DTYPE_FLOAT64;
    *out = row->op[op][wide];
    const char *env = getenv("GRAF_CL_LINEAR_TUNING");
    graf_linear_tuning all;
    const graf_linear_tuning_row *named;
    if (env && *env && !parse_override(ctx, env, &named, &all) && !named) *out = all;
    narrow_heads(op, cols, out);
    return GRAF_SUCCESS;
}

graf_linear_tuning graf_linear_default_tuning(graf_linear_op op, graf_dtype dtype, size_t cols)
{
    const unsigned which = (unsigned)op > GRAF_LINEAR_OP_BACKWARD_WEIGHT ? 0u : (unsigned)op;
    graf_linear_tuning t = table[ROWS - 1].op[which][dtype == GRAF_DTYPE_FLOAT64];
    narrow_heads(op, cols, &t);
    return t;
}
