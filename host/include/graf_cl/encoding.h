/* graf_cl/encoding.h — NeRF/GRAF positional encoding. Include <graf_cl.h>. */
#ifndef GRAF_CL_ENCODING_H
#define GRAF_CL_ENCODING_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* --------------------------------------------------------- ops: encoding */
/* kernels/encoding.cl · pygraf_cl/encoding.py · tests/test_encoding.py
 *
 * out[m] = [x, sin(2^0·x), cos(2^0·x), …, sin(2^(L−1)·x), cos(2^(L−1)·x)]
 * for each point x = x[m] (3 values; sin and cos each cover all 3 coordinates):
 * GRAF/nerf-pytorch's order, include_input, log sampling, no π (graf.md §1.2).
 * Width 3 + 6L: L = 10 for positions (63), L = 4 for view directions (27).
 *
 *   x    [M, 3]       row-major; rows may be strided (strides {sx, 1}, sx ≥ 3)
 *   out  [M, 3 + 6L]  row-major; rows may be strided (strides {so, 1},
 *                     so ≥ 3 + 6L): point the descriptor's byte offset at the
 *                     first column of a column range inside a wider buffer
 *                     (the concatenated MLP input [PE(x) | z_s | PE(d) | z_a])
 *                     and set so to that buffer's row length.
 * n_freqs: L, 0 … 64 (L = 0 copies x). Dense tensors (zero strides) are fine.
 *
 * options: NULL for the defaults. The tensors decide the dtype (options->dtype
 * is ignored), wg_x is the work-group size (one work-item per point),
 * fast_math = 1 uses native_sin/native_cos (arguments reach |x|·2^(L−1), i.e.
 * thousands, where those carry no accuracy guarantee; see the test for the
 * error they cost). Features are ignored.
 *
 * No backward: in GRAF neither points nor directions need a gradient. */
GRAF_API graf_status graf_posenc_forward(graf_context *ctx, const graf_build_options *options,
                                         unsigned n_freqs, const graf_tensor *x,
                                         const graf_tensor *out, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
