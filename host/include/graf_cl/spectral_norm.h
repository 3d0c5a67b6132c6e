/* graf_cl/spectral_norm.h — spectral normalisation of a weight. Include <graf_cl.h>. */
#ifndef GRAF_CL_SPECTRAL_NORM_H
#define GRAF_CL_SPECTRAL_NORM_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ----------------------------------------------------- ops: spectral_norm */
/* kernels/spectral_norm.cl · pygraf_cl/spectral_norm.py · tests/test_spectral_norm.py
 *
 * torch.nn.utils.spectral_norm (dim 0, one power iteration) for a dense
 * weight w of any shape [Cout][...], viewed as the matrix W [Cout][K],
 * K = numel / Cout. u (torch's weight_u) has Cout elements, v (weight_v) K;
 * sigma is a 1-element tensor; w_sn, dw_sn and dw have w's shape; every
 * tensor dense and of one dtype. normalize(t) = t / max(||t||, eps), eps
 * (torch: 1e-12) > 0. Every dot product, norm and matrix-vector product is a
 * pairwise sum: deterministic. The workspace is a dense tensor of the same
 * dtype with at least Cout (forward) or Cout + 1 (backward) elements.
 * Nothing blocks; sigma stays on the device. Tensors hold < 2^32 elements. */

/* TRAINING mode. UPDATES u AND v IN PLACE with one power iteration,
 *     v <- normalize(W^T u),  u <- normalize(W v),
 * then sigma = u . (W v) and w_sn = w / sigma, with the new u, v. */
GRAF_API graf_status graf_spectral_norm_forward_train(graf_context *ctx, double eps,
                                                      const graf_tensor *w,
                                                      const graf_tensor *u_inout,
                                                      const graf_tensor *v_inout,
                                                      const graf_tensor *w_sn,
                                                      const graf_tensor *sigma,
                                                      const graf_tensor *workspace,
                                                      cl_event *event);

/* EVALUATION mode: u and v are only read; sigma = u . (W v), w_sn = w / sigma. */
GRAF_API graf_status graf_spectral_norm_forward_eval(graf_context *ctx, const graf_tensor *w,
                                                     const graf_tensor *u, const graf_tensor *v,
                                                     const graf_tensor *w_sn,
                                                     const graf_tensor *sigma,
                                                     const graf_tensor *workspace,
                                                     cl_event *event);

/* dw (w.r.t. the original weight) from dw_sn (w.r.t. w_sn), with u, v and
 * sigma as the forward left them and held constant (as autograd does):
 *     dw = dw_sn / sigma - (<dw_sn, W> / sigma^2) u v^T. */
GRAF_API graf_status graf_spectral_norm_backward(graf_context *ctx, const graf_tensor *w,
                                                 const graf_tensor *u, const graf_tensor *v,
                                                 const graf_tensor *sigma,
                                                 const graf_tensor *dw_sn, const graf_tensor *dw,
                                                 const graf_tensor *workspace, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
