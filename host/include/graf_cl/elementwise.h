/* graf_cl/elementwise.h — whole-tensor utilities: a scaled add, the
 * per-image horizontal flip and the rays ↔ NCHW layout transposes. Include <graf_cl.h>. */
#ifndef GRAF_CL_ELEMENTWISE_H
#define GRAF_CL_ELEMENTWISE_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------- ops: elementwise */
/* kernels/elementwise.cl · pygraf_cl/elementwise.py · tests/test_elementwise.py
 * Scalars (alpha, beta, p) are rounded to the tensors' dtype, in which the
 * kernels compute. Zero elements: nothing runs (the event, if asked for, is a
 * marker). */

/* y = alpha * x + beta * y over all elements (x, y dense, same dtype and element count; y may not alias x).
 * beta == 0 does not read y (NaN/poison in y is overwritten), as BLAS.
 * x is always read (alpha == 0 with an Inf/NaN x gives NaN, as 0 * Inf). alpha and beta must be
 * finite in the dtype (GRAF_ERROR_INVALID_ARGUMENT otherwise). */
GRAF_API graf_status graf_axpby(graf_context *ctx, double alpha, const graf_tensor *x, double beta,
                                const graf_tensor *y, cl_event *event);

/* y[b] = x[b] mirrored along the last axis (width) where u[b] < p, copied otherwise; x, y dense
 * [B][...][W] (≥ 2-D; y may not alias x); u dense with B elements of the same dtype (e.g. uniforms from
 * graf_rng_uniform: p = 0.5 is GRAF's random horizontal flip; or 0/1 values). The flip is its own inverse
 * and its own transpose (the backward of a flip is the same flip).
 * y needs x's element count (it is laid out as x; its own shape is not read). p must not be NaN
 * (p > 1 flips every image of uniforms, p <= 0 none); a NaN u[b] copies image b. */
GRAF_API graf_status graf_image_hflip(graf_context *ctx, const graf_tensor *x, const graf_tensor *u,
                                      double p, const graf_tensor *y, cl_event *event);

/* Per-image layout transposes between the generator's rays and the
 * discriminator's images (GRAF's rgb.view(B, K, K, 3).permute(0, 3, 1, 2)):
 *   graf_rays_to_nchw: y[b][c][p] = alpha · x[b][p][c] + beta   (GRAF: alpha 2, beta −1)
 *   graf_nchw_to_rays: x[b][p][c] = alpha · y[b][c][p]          (its backward: alpha 2)
 * x [B][P][C] and y [B][C][P] dense, B·P·C elements each (their own shapes
 * are not read), same dtype, not overlapping; P, C ≥ 1; alpha, beta finite. */
GRAF_API graf_status graf_rays_to_nchw(graf_context *ctx, size_t B, size_t P, size_t C, double alpha,
                                       double beta, const graf_tensor *x, const graf_tensor *y,
                                       cl_event *event);
GRAF_API graf_status graf_nchw_to_rays(graf_context *ctx, size_t B, size_t P, size_t C, double alpha,
                                       const graf_tensor *y, const graf_tensor *x, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
