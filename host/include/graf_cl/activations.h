/* graf_cl/activations.h — element-wise activations, forward and backward. Include <graf_cl.h>. */
#ifndef GRAF_CL_ACTIVATIONS_H
#define GRAF_CL_ACTIVATIONS_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------- ops: activations */
/* kernels/activations.cl · pygraf_cl/activations.py · tests/test_activations.py
 * y and x (and dx, dy) are dense tensors of one dtype and one element count.
 * Backward ops take the forward input x, like torch's autograd formulas. */

GRAF_API graf_status graf_relu_forward(graf_context *ctx, const graf_tensor *x,
                                       const graf_tensor *y, cl_event *event);
GRAF_API graf_status graf_relu_backward(graf_context *ctx, const graf_tensor *x,
                                        const graf_tensor *dy, const graf_tensor *dx,
                                        cl_event *event);
GRAF_API graf_status graf_leaky_relu_forward(graf_context *ctx, double slope,
                                             const graf_tensor *x, const graf_tensor *y,
                                             cl_event *event);
GRAF_API graf_status graf_leaky_relu_backward(graf_context *ctx, double slope,
                                              const graf_tensor *x, const graf_tensor *dy,
                                              const graf_tensor *dx, cl_event *event);
GRAF_API graf_status graf_sigmoid_forward(graf_context *ctx, const graf_tensor *x,
                                          const graf_tensor *y, cl_event *event);
GRAF_API graf_status graf_sigmoid_backward(graf_context *ctx, const graf_tensor *x,
                                           const graf_tensor *dy, const graf_tensor *dx,
                                           cl_event *event);
/* torch.nn.functional.softplus semantics (beta > 0, linear above threshold). */
GRAF_API graf_status graf_softplus_forward(graf_context *ctx, double beta, double threshold,
                                           const graf_tensor *x, const graf_tensor *y,
                                           cl_event *event);
GRAF_API graf_status graf_softplus_backward(graf_context *ctx, double beta, double threshold,
                                            const graf_tensor *x, const graf_tensor *dy,
                                            const graf_tensor *dx, cl_event *event);

/* y = alpha·x + beta (scaling noise by its std; GRAF's rgb·2 − 1); the
 * backward is dx = alpha·dy. In place is allowed. */
GRAF_API graf_status graf_affine_forward(graf_context *ctx, double alpha, double beta,
                                         const graf_tensor *x, const graf_tensor *y,
                                         cl_event *event);
GRAF_API graf_status graf_affine_backward(graf_context *ctx, double alpha, double beta,
                                          const graf_tensor *x, const graf_tensor *dy,
                                          const graf_tensor *dx, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
