/* graf_cl/norm.h — instance normalisation: forward, backward and a second-order term.
 * Include <graf_cl.h>. */
#ifndef GRAF_CL_NORM_H
#define GRAF_CL_NORM_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* -------------------------------------------------------------- ops: norm */
/* kernels/norm.cl · pygraf_cl/norm.py · tests/test_norm.py
 *
 * nn.InstanceNorm2d with its defaults: affine off, no running statistics,
 * biased variance, eps (1e-5 there). x, y, dy, dx are dense [N][C][H][W]
 * (more generally [N][C][...]: everything after dim 1 is one plane of HW
 * contiguous elements), of one dtype; mean and rstd are dense with N*C
 * elements ([N][C]), one per plane:
 *   mean = sum(x)/HW,  rstd = 1/sqrt(sum((x - mean)^2)/HW + eps),
 *   y = (x - mean) * rstd.
 * A constant plane gives variance 0, rstd = 1/sqrt(eps) and y = 0 exactly;
 * HW = 1 is allowed (y = 0, dx = 0). The forward saves mean and rstd for the
 * backward (and for second-order passes). Sums are per plane inside one
 * work-item: deterministic. Tensors must hold < 2^32 elements. */

/* eps > 0. */
GRAF_API graf_status graf_instance_norm_forward(graf_context *ctx, double eps,
                                                const graf_tensor *x, const graf_tensor *y,
                                                const graf_tensor *mean, const graf_tensor *rstd,
                                                cl_event *event);
/* dx = rstd * (dy - mean(dy) - xhat * mean(dy * xhat)), xhat = (x - mean) * rstd,
 * from the forward's input x and its saved mean and rstd. */
GRAF_API graf_status graf_instance_norm_backward(graf_context *ctx, const graf_tensor *x,
                                                 const graf_tensor *mean, const graf_tensor *rstd,
                                                 const graf_tensor *dy, const graf_tensor *dx,
                                                 cl_event *event);

/* The instance norm's term of a second-order (forward-over-reverse) pass:
 *   term = ∂/∂h <a, J(h) ḣ> = −rstd (q ẏ + p ā) − rstd² x̂ (M − p q) per plane, with
 *   p = mean(x̂ ḣ), q = mean(a x̂), M = mean(a ḣ) − mean(a) mean(ḣ) over the plane's HW
 *   pixels and J = J(h) the instance norm's Jacobian at the forward's input h (symmetric).
 * It is what reverse mode through a tangent pass needs: the tangent forward gives
 * ẏ = J ḣ; going back, the tangent's adjoint a maps to ā = J a (the backward kernel) and
 * the primal adjoint of h gains this term (add it to J times the primal adjoint of y).
 * y: the forward's output x̂; rstd: its saved rstd; hdot = ḣ (input tangent); ydot = ẏ = J ḣ;
 * a: adjoint of the output tangent; abar = J a; all [N][C][...] except rstd [N][C].
 * All dense, of y's dtype, with y's element count (rstd: one per plane); they are taken as
 * y's planes (their own shapes are not read). A constant plane (x̂ = 0) gives term = 0
 * exactly; HW = 1 likewise. Sums per plane in one work-item: deterministic; taken about
 * the plane's first a and ḣ, so large means of the tangent and adjoint do not cancel here.
 * accumulate 0: out = term; 1: out += term (other values: GRAF_ERROR_INVALID_ARGUMENT).
 * out may not alias the inputs. ẏ and ā come from graf_instance_norm_backward (J v for any v). */
GRAF_API graf_status graf_instance_norm_second_order(graf_context *ctx, const graf_tensor *y,
                                                     const graf_tensor *rstd, const graf_tensor *hdot,
                                                     const graf_tensor *ydot, const graf_tensor *a,
                                                     const graf_tensor *abar, int accumulate,
                                                     const graf_tensor *out, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
