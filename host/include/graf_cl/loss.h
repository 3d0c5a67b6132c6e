/* graf_cl/loss.h — BCE-with-logits and squared-error losses, per element,
 * and their gradients. Include <graf_cl.h>. */
#ifndef GRAF_CL_LOSS_H
#define GRAF_CL_LOSS_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* -------------------------------------------------------------- ops: loss */
/* kernels/loss.cl · pygraf_cl/loss.py · tests/test_loss.py
 *
 * x (logits or prediction), target, dy, y and dx are dense tensors of one
 * dtype and one element count N (any shape; treated as flat).
 *
 * target: a tensor of N values, or NULL to use target_value for every
 *         element (the GAN case: 1 for real, 0 for fake).
 * Forward writes the per-element loss times `scale` into y [N]:
 *   reduction "none": scale 1;  "mean": scale 1/N;  "sum": scale 1;
 *   then graf_reduce_sum(y) gives the mean or sum (all terms are ≥ 0 for
 *   targets in [0, 1], so the pairwise sum keeps ~log2(N)·eps relative error).
 * Backward writes dx = ∂ℓ/∂x · g with g = dy_scale · (dy ? dy[i] : 1):
 *   reduction "none": dy = upstream gradient, dy_scale 1;
 *   "mean": dy = NULL, dy_scale = upstream scalar / N;  "sum": upstream scalar.
 *
 * GRAF (graf.md §5, gan_type standard):
 *   D loss = mean BCE(D(real), 1) + mean BCE(D(fake), 0);
 *   G loss = mean BCE(D(G(z)), 1) (non-saturating).
 * Chairs (chairs.md A.3): Caffe EuclideanLoss, coefficient c, batch B, is
 *   graf_mse_forward with scale c/(2B), summed (loss = c/(2B)·Σ(x−t)²) and
 *   graf_mse_backward with dy_scale c/(2B) (dx = c/B·(x−t)); the authors use
 *   c = 10 for RGB (target image×mask) and c = 1 for the mask. The NYU
 *   re-implementation's mean MSE is scale 1/N, and its sigmoid+BCE mask loss
 *   is graf_bce_with_logits_* on the pre-sigmoid logits with the mask as
 *   target (the stable form of BCE(sigmoid(x), m)). */

/* ℓ = max(x,0) − x·t + log1p(exp(−|x|)) (torch's
 * binary_cross_entropy_with_logits without weights), finite for any finite x;
 * full relative precision for t ∈ [0, 1]. */
GRAF_API graf_status graf_bce_with_logits_forward(graf_context *ctx, const graf_tensor *x,
                                                  const graf_tensor *target, double target_value,
                                                  double scale, const graf_tensor *y,
                                                  cl_event *event);
/* dx = (sigmoid(x) − t)·g, computed without cancellation for t ∈ {0, 1}. */
GRAF_API graf_status graf_bce_with_logits_backward(graf_context *ctx, const graf_tensor *x,
                                                   const graf_tensor *target, double target_value,
                                                   const graf_tensor *dy, double dy_scale,
                                                   const graf_tensor *dx, cl_event *event);

/* ℓ = scale·(x − t)² (torch's mse_loss for scale 1/N or 1). */
GRAF_API graf_status graf_mse_forward(graf_context *ctx, const graf_tensor *x,
                                      const graf_tensor *target, double target_value,
                                      double scale, const graf_tensor *y, cl_event *event);
/* dx = 2·(x − t)·g. */
GRAF_API graf_status graf_mse_backward(graf_context *ctx, const graf_tensor *x,
                                       const graf_tensor *target, double target_value,
                                       const graf_tensor *dy, double dy_scale,
                                       const graf_tensor *dx, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
