/* graf_cl/norm.h — instance normalisation, forward and backward. Include <graf_cl.h>. */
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

#ifdef __cplusplus
}
#endif
#endif
