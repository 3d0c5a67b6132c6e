/* graf_cl/mlp.h — batched fully connected layers (the radiance field's MLP),
 * forward and backward. Include <graf_cl.h>.
 *
 * kernels/mlp.cl · pygraf_cl/mlp.py · tests/test_mlp.py · tests/c/test_mlp.c
 *
 * Layouts. Matrices are 2-D graf_tensors [rows, cols] whose rows are
 * contiguous (strides[1] == 1, or all-zero strides for dense); strides[0]
 * is the leading dimension and may exceed cols, so a column slice of a
 * wider buffer works as an operand (offset = first column, strides[0] = the
 * buffer's width). Vectors (b, db) are dense 1-D tensors. One dtype for all
 * tensors of a call (float32 or float64).
 *   X  [M, K]   layer input, one row per point
 *   W  [N, K]   weight in PyTorch layout (nn.Linear.weight: [out, in])
 *   Wt [K, N]   the same transposed: the layout the forward reads (its inner
 *               loop loads contiguous runs of output columns); make it with
 *               graf_linear_transpose, once per weight update
 *   b  [N]      bias
 *   img_bias [B, N]  per-image bias: row m uses img_bias[m / rows_per_image].
 *               This is how latent codes enter: for an input [X_pts | z_b]
 *               with z constant per image, X·Wᵀ = X_pts·W_ptsᵀ + z_b·W_zᵀ and
 *               the second term (a [B, N] linear of its own) is this bias.
 *   Y  [M, N]   output
 * Outputs must not overlap inputs, except that accumulate reads the output
 * itself.
 *
 * Determinism. Every output element of forward and backward_input is one
 * fused-multiply-add chain over the reduction index in increasing order, so
 * results are bit-identical across tunings and runs. backward_weight sums
 * fixed chunks of GRAF_LINEAR_CHUNK_ROWS rows, then the chunks in order; db
 * and d_img_bias sum each image's rows in segments of 1024 (four interleaved
 * partial sums each), then the segments and the images in order. No atomics:
 * the result depends only on the inputs, M and rows_per_image.
 *
 * Tuning. The kernels are compiled for a register tile of tile_m × tile_n
 * outputs per work-item and a work-group of wg_x × wg_y work-items (wg_x
 * along output columns). Each distinct tuning is a separate build (a few
 * seconds on PoCL, once per context and kernel cache). NULL or zero fields
 * take the device's row of the tuning table (graf_linear_device_tuning). tile_m, tile_n ≤ 64;
 * wg_x·wg_y must not exceed the device's work-group limit.
 */
#ifndef GRAF_CL_MLP_H
#define GRAF_CL_MLP_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* --------------------------------------------------------------- ops: mlp */

typedef struct graf_linear_tuning {
    unsigned tile_m, tile_n; /* outputs per work-item: rows × columns */
    unsigned wg_x, wg_y;     /* work-group: column tiles × row tiles   */
} graf_linear_tuning;

typedef enum graf_linear_op {
    GRAF_LINEAR_OP_FORWARD = 0,
    GRAF_LINEAR_OP_BACKWARD_INPUT = 1,
    GRAF_LINEAR_OP_BACKWARD_WEIGHT = 2
} graf_linear_op;

/* The tuning table. Which tiling is fast depends on the device: on a CPU the
 * register tile's accumulators must fit the vector register file (AVX2: 6×16
 * floats in 12 of its 16 ymm registers; AVX-512: 8×32 in 16 of 32 zmm), a GPU
 * wants small per-item tiles. So the ops pick a row of a small table by the
 * device's type, vendor and native float vector width
 * (CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT); the first matching row wins and the
 * last row, "default", matches every device. Rows (host/src/ops/linear_tuning.c,
 * measurements in docs/performance.md):
 *   cpu-avx512  CPU, width 16    cpu-avx2  CPU, width 8
 *   gpu         any GPU (unmeasured)       default  anything else
 * Environment override, for experiments: GRAF_CL_LINEAR_TUNING = a row name,
 * or "TMxTN,WXxWY" for every op (tile TM×TN, work-group WX×WY). A bad value
 * makes the ops fail with GRAF_ERROR_INVALID_ARGUMENT naming it. */
typedef struct graf_linear_tuning_row {
    const char *name;
    unsigned device_type;    /* CL_DEVICE_TYPE_* bits, 0: any            */
    const char *vendor;      /* substring of CL_DEVICE_VENDOR, NULL: any */
    unsigned vector_width;   /* native float vector width, 0: any        */
    graf_linear_tuning op[3][2]; /* [graf_linear_op][float32, float64]   */
} graf_linear_tuning_row;

GRAF_API const graf_linear_tuning_row *graf_linear_tuning_table(size_t *count);
/* The first row matching these device properties (never NULL). */
GRAF_API const graf_linear_tuning_row *graf_linear_tuning_match(unsigned device_type,
                                                                const char *vendor,
                                                                unsigned vector_width);
/* The row the ops use on ctx's device, after GRAF_CL_LINEAR_TUNING. */
GRAF_API graf_status graf_linear_tuning_row_for(graf_context *ctx,
                                                const graf_linear_tuning_row **row);
/* What `op` uses on ctx's device for `cols` output columns of its GEMM
 * (forward: N; backward_input: K; backward_weight: N) when no tuning is
 * given. Narrow outputs (cols ≤ 4: the density and colour heads) get a
 * 4-wide tile whatever the row. */
GRAF_API graf_status graf_linear_device_tuning(graf_context *ctx, graf_linear_op op,
                                               graf_dtype dtype, size_t cols,
                                               graf_linear_tuning *out);
/* The same from the "default" row, for no particular device. */
GRAF_API graf_linear_tuning graf_linear_default_tuning(graf_linear_op op, graf_dtype dtype,
                                                       size_t cols);

enum {
    GRAF_LINEAR_ACCUMULATE = 1u, /* output += result instead of = */
    GRAF_LINEAR_RELU = 2u        /* forward: ReLU; backward: G = dY ⊙ 1[Y > 0] */
};

/* Rows per chunk of backward_weight's deterministic reduction over M. */
#define GRAF_LINEAR_CHUNK_ROWS 4096u

/* wt [K, N] = w [N, K]ᵀ. */
GRAF_API graf_status graf_linear_transpose(graf_context *ctx, const graf_tensor *w,
                                           const graf_tensor *wt, cl_event *event);

/* y = act(prev + x·wt + b + img_bias[m / rows_per_image]), x·wt = x·Wᵀ, i.e.
 *   Y[m, n] = act(prev[m, n] + Σ_k X[m, k]·Wt[k, n] + b[n] + img_bias[m / rows_per_image, n])
 * x [M, K], wt [K, N] (see graf_linear_transpose), y [M, N].
 * b [N] or NULL. img_bias [B, N] or NULL, B ≥ ceil(M / rows_per_image);
 * rows_per_image ≥ 1 when img_bias is given (ignored otherwise).
 * flags: GRAF_LINEAR_ACCUMULATE: prev = y's current contents, else 0 (so an
 * input split into column blocks is two calls, the last with the bias and
 * ReLU); GRAF_LINEAR_RELU: act = ReLU of the whole sum, else identity. */
GRAF_API graf_status graf_linear_forward(graf_context *ctx, const graf_tensor *x,
                                         const graf_tensor *wt, const graf_tensor *b,
                                         const graf_tensor *img_bias, size_t rows_per_image,
                                         unsigned flags, const graf_tensor *y,
                                         const graf_linear_tuning *tuning, cl_event *event);

/* dx = mask ⊙ (prev + G·W):  dX[m, k] = mask[m, k]·(prev[m, k] + Σ_n G[m, n]·W[n, k])
 * dy [M, N], w [N, K] (PyTorch layout), dx [M, K].
 * G = dy, or with GRAF_LINEAR_RELU G = dy ⊙ 1[y > 0], y [M, N] being the
 * layer's forward output (then required; else ignored, may be NULL).
 * x_mask [M, K] or NULL: mask = 1[x_mask > 0], else 1. Pass the layer's
 * input when it is itself a ReLU output: dx is then that layer's G.
 * GRAF_LINEAR_ACCUMULATE: prev = dx's contents (the skip connection), else 0. */
GRAF_API graf_status graf_linear_backward_input(graf_context *ctx, const graf_tensor *dy,
                                                const graf_tensor *y, const graf_tensor *w,
                                                const graf_tensor *x_mask, unsigned flags,
                                                const graf_tensor *dx,
                                                const graf_linear_tuning *tuning,
                                                cl_event *event);

/* Elements of scratch graf_linear_backward_weight needs for these sizes. */
GRAF_API size_t graf_linear_backward_weight_scratch_elements(size_t M, size_t N, size_t K,
                                                             size_t rows_per_image);

/* Parameter gradients of the layer, G as in backward_input:
 *   dw [N, K]         (= or +=)  Gᵀ·X
 *   db [N]            (= or +=)  Σ_m G[m, ·]
 *   d_img_bias [B, N] (= or +=)  Σ_{m in image b} G[m, ·],  B = ceil(M / rows_per_image)
 * x [M, K], dy [M, N]. Each output may be NULL (not computed); dw needs x
 * (else x may be NULL). rows_per_image: 0 means all M rows are one image.
 * The latent part of a split weight is then d_img_biasᵀ·Z: this same op with
 * x = Z [B, Zdim] and dy = d_img_bias.
 * scratch: dense, same dtype, ≥ graf_linear_backward_weight_scratch_elements.
 * GRAF_LINEAR_ACCUMULATE applies to all three outputs. */
GRAF_API graf_status graf_linear_backward_weight(graf_context *ctx, const graf_tensor *x,
                                                 const graf_tensor *dy, const graf_tensor *y,
                                                 unsigned flags, const graf_tensor *dw,
                                                 const graf_tensor *db,
                                                 const graf_tensor *d_img_bias,
                                                 size_t rows_per_image,
                                                 const graf_tensor *scratch,
                                                 const graf_linear_tuning *tuning,
                                                 cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
