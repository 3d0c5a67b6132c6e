/* graf_cl/optim.h — optimiser steps (RMSprop, Adam, SGD) and the parameter
 * EMA on flat parameter buffers. Include <graf_cl.h>. */
#ifndef GRAF_CL_OPTIM_H
#define GRAF_CL_OPTIM_H

#include "core.h"

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------- ops: optim */
/* kernels/optim.cl · pygraf_cl/optim.py · tests/test_optim.py
 *
 * Each step is one kernel launch over N elements: param, grad and every
 * state tensor are dense tensors of one dtype and N elements (a model's
 * parameters may be packed into one flat buffer; element i of each tensor
 * belongs together). param and state are updated in place; grad is only
 * read. Semantics are torch.optim's (torch 2.x, single-tensor path,
 * maximize=False, foreach/fused irrelevant): the same update order, so
 * float64 runs agree with torch to rounding. State starts as torch's does:
 * zero-filled square_avg / exp_avg / exp_avg_sq / RMSprop momentum buffer;
 * SGD's momentum buffer is set from the gradient on the first step.
 * Hyperparameters are checked like torch's constructors (lr ≥ 0, eps ≥ 0, …)
 * and rejected with GRAF_ERROR_INVALID_ARGUMENT naming the field. */

/* torch.optim.RMSprop with centered=False. GRAF: alpha 0.99, eps 1e-8,
 * momentum 0, weight_decay 0; lr_g 5e-4, lr_d 1e-4 (graf.md §5). */
typedef struct graf_rmsprop_params {
    double lr, alpha, eps, weight_decay, momentum;
} graf_rmsprop_params;
/* torch's defaults: lr 1e-2, alpha 0.99, eps 1e-8, weight_decay 0, momentum 0. */
GRAF_API graf_rmsprop_params graf_rmsprop_params_default(void);
/* momentum_buffer: required (zero-filled before the first step) when
 * momentum > 0, ignored (may be NULL) when momentum == 0. */
GRAF_API graf_status graf_rmsprop_step(graf_context *ctx, const graf_rmsprop_params *hp,
                                       const graf_tensor *param, const graf_tensor *grad,
                                       const graf_tensor *square_avg,
                                       const graf_tensor *momentum_buffer, cl_event *event);

/* torch.optim.Adam with amsgrad=False; weight_decay is L2 on the gradient
 * (Adam, not AdamW). Chairs (NYU): lr 5e-4, betas (0.9, 0.999), eps 1e-6. */
typedef struct graf_adam_params {
    double lr, beta1, beta2, eps, weight_decay;
} graf_adam_params;
/* torch's defaults: lr 1e-3, betas (0.9, 0.999), eps 1e-8, weight_decay 0. */
GRAF_API graf_adam_params graf_adam_params_default(void);
/* step: the step count t including this step (1 on the first call); the
 * bias corrections 1 − β^t are computed on the host in double. */
GRAF_API graf_status graf_adam_step(graf_context *ctx, const graf_adam_params *hp, uint64_t step,
                                    const graf_tensor *param, const graf_tensor *grad,
                                    const graf_tensor *exp_avg, const graf_tensor *exp_avg_sq,
                                    cl_event *event);

/* torch.optim.SGD. nesterov needs momentum > 0 and dampening 0 (as torch). */
typedef struct graf_sgd_params {
    double lr, momentum, dampening, weight_decay;
    int nesterov;
} graf_sgd_params;
/* torch's defaults: lr 1e-3, momentum 0, dampening 0, weight_decay 0, nesterov 0. */
GRAF_API graf_sgd_params graf_sgd_params_default(void);
/* first_step: 1 on the first step (the buffer is then overwritten with the
 * gradient, whatever it held), 0 afterwards. momentum_buffer: required when
 * momentum ≠ 0, ignored (may be NULL) otherwise. */
GRAF_API graf_status graf_sgd_step(graf_context *ctx, const graf_sgd_params *hp, int first_step,
                                   const graf_tensor *param, const graf_tensor *grad,
                                   const graf_tensor *momentum_buffer, cl_event *event);

/* p_ema ← beta·p_ema + (1 − beta)·p, 0 ≤ beta ≤ 1 (GRAF: 0.999 after every
 * G step, parameters only). */
GRAF_API graf_status graf_ema_update(graf_context *ctx, double beta, const graf_tensor *param_ema,
                                     const graf_tensor *param, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
