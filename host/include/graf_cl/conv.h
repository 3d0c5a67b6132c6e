/* graf_cl/conv.h — 2-D convolution, forward and both backward passes. Include <graf_cl.h>. */
#ifndef GRAF_CL_CONV_H
#define GRAF_CL_CONV_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* -------------------------------------------------------------- ops: conv */
/* kernels/conv.cl · pygraf_cl/conv.py · tests/test_conv.py · bench/bench_conv.py
 *
 * Layouts as PyTorch, every tensor dense (row-major) and of one dtype:
 *   x  [N][Cin][H][W]           weight [Cout][Cin][KH][KW]     bias [Cout]
 *   y  [N][Cout][OH][OW]        OH = (H + 2*pad_h - KH) / stride_h + 1 (floor),
 *                               OW likewise; the kernel must fit the padded input.
 * Zero padding on every side; no dilation, no groups. The same semantics as
 * torch.nn.functional.conv2d, torch.nn.grad.conv2d_input / conv2d_weight.
 *
 * Each op first packs its operands into the caller's workspace (zero-padded
 * channel-last copies of the activations and weight panels, or for the
 * weight gradient the patch matrix of x; see kernels/conv.cl), then runs one
 * register-tiled kernel. Sums are sequential per output element
 * inside one work-item: deterministic, no atomics. The workspace is a dense
 * 1-D tensor of the op's dtype with at least graf_conv2d_workspace_elements()
 * elements; it may be shared between calls that do not overlap on the queue.
 * All index arithmetic is 32-bit: tensors and workspaces must hold < 2^32
 * elements (GRAF_ERROR_SIZE_OVERFLOW otherwise). */

typedef struct graf_conv2d_params {
    unsigned stride_h, stride_w; /* >= 1 */
    unsigned pad_h, pad_w;       /* zeros added before and after each spatial dim */
    /* Compile-time tiling (GRAF_TILE_M/N, GRAF_WG_X); 0 takes the default.
     * tile_m: vector lanes per work-item (Cout for the forward, Cin for the
     * input gradient, weight columns k = (ci, kh, kw) for the weight
     * gradient), a multiple of the vector width VW (16 for float32, 8 for
     * float64), at most 64; tile_n: pixels (for the weight gradient: output
     * channels) per work-item, 1..64; wg_x: work-group size, 1..1024.
     * Defaults: tile_m = VW * min(4, ceil(lanes / VW)), tile_n = 8, 8, 6, 5
     * for 1..4 vectors (for a forward with Cin*KH*KW < 128 at most 2 vectors
     * x 8 pixels), wg_x = 4. Few input channels (Cin < VW) switch the input
     * gradient to lanes over VW pixels of an input row, with tile_m/VW rows
     * and tile_n input channels per work-item (defaults 4 and min(Cin, 8)).
     * Each distinct tiling is one more program build. */
    unsigned tile_m, tile_n, wg_x;
} graf_conv2d_params;

/* Square stride and padding, default tiling. */
GRAF_API graf_conv2d_params graf_conv2d_params_make(unsigned stride, unsigned pad);

typedef enum graf_conv2d_op {
    GRAF_CONV2D_FORWARD = 0,
    GRAF_CONV2D_BACKWARD_INPUT = 1,
    GRAF_CONV2D_BACKWARD_WEIGHT = 2
} graf_conv2d_op;

/* Workspace elements `op` needs for x [N][Cin][H][W] and weight
 * [Cout][Cin][KH][KW] (shapes as 4 sizes each) in `dtype`, into *elements. */
GRAF_API graf_status graf_conv2d_workspace_elements(graf_conv2d_op op, graf_dtype dtype,
                                                    const size_t x_shape[4],
                                                    const size_t w_shape[4],
                                                    const graf_conv2d_params *params,
                                                    size_t *elements);

/* y = conv2d(x, weight) + bias. bias may be NULL (no bias). */
GRAF_API graf_status graf_conv2d_forward(graf_context *ctx, const graf_tensor *x,
                                         const graf_tensor *weight, const graf_tensor *bias,
                                         const graf_tensor *y, const graf_conv2d_params *params,
                                         const graf_tensor *workspace, cl_event *event);

/* dx [N][Cin][H][W] from dy [N][Cout][OH][OW] and weight (the transposed
 * convolution). dx's shape supplies H and W. */
GRAF_API graf_status graf_conv2d_backward_input(graf_context *ctx, const graf_tensor *dy,
                                                const graf_tensor *weight, const graf_tensor *dx,
                                                const graf_conv2d_params *params,
                                                const graf_tensor *workspace, cl_event *event);

/* dw [Cout][Cin][KH][KW] = sum over n and output pixels of dy * x-patch, and
 * db [Cout] = sum of dy over n and pixels when db is not NULL. Both are
 * overwritten, not accumulated into. */
GRAF_API graf_status graf_conv2d_backward_weight(graf_context *ctx, const graf_tensor *x,
                                                 const graf_tensor *dy, const graf_tensor *dw,
                                                 const graf_tensor *db,
                                                 const graf_conv2d_params *params,
                                                 const graf_tensor *workspace, cl_event *event);

/* ------------------------------------------------------ ops: conv transpose */
/* Transposed convolution with torch.nn.functional.conv_transpose2d semantics
 * (no dilation, no groups), as the chairs generator's DECONVOLUTION layers:
 *   x [N][C1][H][W]     weight [C1][C2][KH][KW] (torch's layout)     bias [C2]
 *   y [N][C2][OH][OW]   OH = (H - 1)*stride_h - 2*pad_h + KH + output_padding_h
 * (OW likewise; must be >= 1), output_padding < stride as torch requires.
 * No kernels of their own: they run the conv2d kernels with the roles swapped,
 * for the convolution of y-shaped input with the same weight ([Cout = C1]
 * [Cin = C2]), whose output is exactly H x W for any output_padding < stride:
 *   forward          = conv2d_backward_input(dy = x, weight, dx = y), the bias
 *                      added in that kernel's store (an epilogue);
 *   backward_input   = conv2d_forward(x = dy, weight) -> dx [N][C1][H][W];
 *   backward_weight  = conv2d_backward_weight(x = dy, dy = x) -> dw [C1][C2][KH][KW],
 *                      db [C2] = sum of dy over n and pixels (conv2d's bias kernel).
 * Workspaces, tiling, determinism and the 2^32 limit are those of the conv2d op
 * that runs (tile_m's lanes: C2 for the forward, C1 for the input gradient). */

typedef struct graf_conv_transpose2d_params {
    unsigned stride_h, stride_w;                 /* >= 1 */
    unsigned pad_h, pad_w;                       /* rows/columns cropped from each side */
    unsigned output_padding_h, output_padding_w; /* extra rows/columns after; < stride */
    unsigned tile_m, tile_n, wg_x;               /* as graf_conv2d_params; 0 = default */
} graf_conv_transpose2d_params;

/* Square stride, padding and output padding, default tiling. */
GRAF_API graf_conv_transpose2d_params graf_conv_transpose2d_params_make(unsigned stride,
                                                                        unsigned pad,
                                                                        unsigned output_padding);

/* Workspace elements the transposed op `op` (GRAF_CONV2D_FORWARD: the
 * conv-transpose forward, and so on) needs for x [N][C1][H][W] and weight
 * [C1][C2][KH][KW] in `dtype`, into *elements. */
GRAF_API graf_status graf_conv_transpose2d_workspace_elements(
    graf_conv2d_op op, graf_dtype dtype, const size_t x_shape[4], const size_t w_shape[4],
    const graf_conv_transpose2d_params *params, size_t *elements);

/* y = conv_transpose2d(x, weight) + bias. bias may be NULL (no bias). */
GRAF_API graf_status graf_conv_transpose2d_forward(graf_context *ctx, const graf_tensor *x,
                                                   const graf_tensor *weight,
                                                   const graf_tensor *bias, const graf_tensor *y,
                                                   const graf_conv_transpose2d_params *params,
                                                   const graf_tensor *workspace, cl_event *event);

/* dx [N][C1][H][W] from dy [N][C2][OH][OW] and weight; dx's shape supplies H, W. */
GRAF_API graf_status graf_conv_transpose2d_backward_input(
    graf_context *ctx, const graf_tensor *dy, const graf_tensor *weight, const graf_tensor *dx,
    const graf_conv_transpose2d_params *params, const graf_tensor *workspace, cl_event *event);

/* dw [C1][C2][KH][KW] from x and dy, and db [C2] = sum of dy over n and
 * pixels when db is not NULL. Both overwritten, not accumulated into. */
GRAF_API graf_status graf_conv_transpose2d_backward_weight(
    graf_context *ctx, const graf_tensor *x, const graf_tensor *dy, const graf_tensor *dw,
    const graf_tensor *db, const graf_conv_transpose2d_params *params,
    const graf_tensor *workspace, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
