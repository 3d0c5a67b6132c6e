/* graf_cl/compositing.h — volume rendering along rays (NeRF's raw2outputs),
 * forward and backward. Include <graf_cl.h>. */
#ifndef GRAF_CL_COMPOSITING_H
#define GRAF_CL_COMPOSITING_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------ ops: compositing */
/* kernels/compositing.cl · pygraf_cl/compositing.py · tests/test_compositing.py
 *
 * Dense row-major tensors of one dtype; R rays of N ≥ 1 samples each:
 *   raw     [R,N,4]  per sample 3 rgb logits and σ_raw (the MLP's output)
 *   z_vals  [R,N]    sample depths, non-decreasing along each ray
 *   rays_d  [R,3]    ray directions, not normalised (intervals are scaled by |d|)
 *   noise   [R,N]    already scaled density noise (std·N(0,1)), added to σ_raw
 *                    before the ReLU; required with GRAF_FEATURE_DENSITY_NOISE
 *                    and refused without it (NULL there)
 *   rgb [R,3], depth [R], acc [R], disp [R], weights [R,N]
 *
 * GRAF mode (default; graf.md §3, torch's raw2outputs):
 *   δ_k = (z_{k+1} − z_k)·|d|, last δ = 1e10·|d|;  σ_k = ReLU(σ_raw_k + noise_k)
 *   α_k = 1 − exp(−σ_k δ_k);  T_k = Π_{j<k} (1 − α_j + 1e−10);  w_k = α_k T_k
 *   rgb = Σ w_k sigmoid(logits_k);  depth = Σ w_k z_k;  acc = Σ w_k
 *   disp = 1 / max(1e−10, depth / (acc + 1e−10))    (GRAF's guarded form: finite
 *   on empty rays, where it is 1e10)
 * GRAF_FEATURE_STABLE_COMPOSITING: T_k = exp(−Σ_{j<k} σ_j δ_j) (log space, no
 *   1e−10 terms) and the last interval is infinite: α_last = 1 if σ_last > 0,
 *   else 0. The forward equals GRAF mode to rounding unless 0 < σ_last·1e10·|d|
 *   < ~17 (float32); the gradient has no 1e10 spike at σ_last ≈ 0 (GRAF's
 *   ∂α_last/∂σ = 1e10·|d|·exp(−σ·1e10·|d|), which torch also gives).
 * Overflow: σ = +Inf, or σ·δ overflowing, makes a sample opaque (α = 1, zero
 *   ∂α/∂σ); in stable mode T is then 0 exactly and the later samples add
 *   nothing. Both modes' outputs and gradients stay finite.
 * GRAF_FEATURE_WHITE_BACKGROUND: rgb += 1 − acc (after compositing).
 *
 * options: NULL for the defaults. The tensors decide the dtype
 * (options->dtype is ignored); wg_x is the work-group size (one work-item per
 * ray); of the features only stable_compositing, white_background and
 * density_noise apply (the others are dropped, so they cost no rebuild).
 *
 * Forward: rgb is required; depth, acc, disp and weights may be NULL (not
 * written). weights are what hierarchical sampling needs (graf_sample_pdf).
 * Backward: d_raw [R,N,4] = ∂L/∂raw given the upstream gradients d_rgb [R,3],
 * d_depth, d_acc, d_disp [R] (each may be NULL = zero), recomputing the
 * forward from raw/z_vals/rays_d/noise (O(N) per ray, a reverse scan). No
 * gradient for z_vals, rays_d, noise or the weights output (NeRF detaches the
 * samples; GRAF's rays carry no gradient). d_raw must not overlap the inputs. */
GRAF_API graf_status graf_composite_forward(graf_context *ctx, const graf_build_options *options,
                                            const graf_tensor *raw, const graf_tensor *z_vals,
                                            const graf_tensor *rays_d, const graf_tensor *noise,
                                            const graf_tensor *rgb, const graf_tensor *depth,
                                            const graf_tensor *acc, const graf_tensor *disp,
                                            const graf_tensor *weights, cl_event *event);

GRAF_API graf_status graf_composite_backward(graf_context *ctx, const graf_build_options *options,
                                             const graf_tensor *raw, const graf_tensor *z_vals,
                                             const graf_tensor *rays_d, const graf_tensor *noise,
                                             const graf_tensor *d_rgb, const graf_tensor *d_depth,
                                             const graf_tensor *d_acc, const graf_tensor *d_disp,
                                             const graf_tensor *d_raw, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
