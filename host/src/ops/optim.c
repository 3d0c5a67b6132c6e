/* optim.c — host wrappers of kernels/optim.cl. */
#include "../internal.h"

#include <math.h>

#define MAX_UINTS 3
#define MAX_REALS 7
#define MAX_TENSORS 4

/* Kernel arguments in the order every optim.cl kernel takes them:
 * n, uint flags..., real scalars..., (buffer, offset) per tensor.
 * tensors[0] is the parameter tensor; a NULL entry (an unused state buffer)
 * is passed as tensors[0]'s buffer, which the kernel then never touches. */
typedef struct optim_call {
    const char *kernel;
    int n_uints, n_reals, n_tensors;
    cl_uint uints[MAX_UINTS];
    double reals[MAX_REALS];
    const graf_tensor *tensors[MAX_TENSORS];
    const char *names[MAX_TENSORS];
} optim_call;

static graf_status launch(graf_context *ctx, const optim_call *c, cl_event *ev)
{
    const char *op = c->kernel;
    const graf_tensor *p = c->tensors[0];
    for (int i = 0; i < c->n_tensors; ++i) {
        const graf_tensor *t = c->tensors[i];
        if (!t) continue;
        graf_status st = graf_tensor_validate(ctx, t, c->names[i]);
        if (st) return st;
        if (!graf_tensor_is_contiguous(t))
            return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op,
                             c->names[i]);
        if (graf_tensor_numel(t) != graf_tensor_numel(p))
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' has %zu elements, '%s' has %zu",
                             op, c->names[i], graf_tensor_numel(t), c->names[0], graf_tensor_numel(p));
        if (t->dtype != p->dtype)
            return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from '%s'",
                             op, c->names[i], c->names[0]);
    }

    graf_build_options o = graf_build_options_default();
    o.dtype = p->dtype;
    cl_kernel k;
    graf_status st = graf_get_kernel(ctx, "optim", &o, op, &k);
    if (st) return st;

    const size_t n = graf_tensor_numel(p);
    cl_ulong n64 = n;
    cl_uint arg = 0;
    st = graf_set_arg(ctx, k, op, arg++, sizeof n64, &n64);
    for (int i = 0; i < c->n_uints && !st; ++i)
        st = graf_set_arg(ctx, k, op, arg++, sizeof(cl_uint), &c->uints[i]);
    for (int i = 0; i < c->n_reals && !st; ++i) {
        if (p->dtype == GRAF_DTYPE_FLOAT64) {
            cl_double v = c->reals[i];
            st = graf_set_arg(ctx, k, op, arg++, sizeof v, &v);
        } else {
            cl_float v = (cl_float)c->reals[i];
            st = graf_set_arg(ctx, k, op, arg++, sizeof v, &v);
        }
    }
    for (int i = 0; i < c->n_tensors && !st; ++i) {
        const graf_tensor *t = c->tensors[i] ? c->tensors[i] : p;
        cl_ulong off = c->tensors[i] ? graf_tensor_elem_offset(t) : 0;
        st = graf_set_arg(ctx, k, op, arg++, sizeof(cl_mem), &t->buffer);
        if (!st) st = graf_set_arg(ctx, k, op, arg++, sizeof off, &off);
    }
    if (st) return st;

    size_t local = o.wg_x, global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", op);
    return graf_enqueue(ctx, k, op, 1, &global, &local, ev);
}

/* A hyperparameter that must be ≥ 0 (NaN fails too), as torch's constructors check. */
static graf_status non_negative(graf_context *ctx, const char *op, const char *name, double v)
{
    if (!(v >= 0.0) || isinf(v))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: %s must be finite and >= 0, got %g",
                         op, name, v);
    return GRAF_SUCCESS;
}

static graf_status required(graf_context *ctx, const char *op, const char *name, const void *p)
{
    return p ? GRAF_SUCCESS
             : graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: '%s' is NULL", op, name);
}

graf_rmsprop_params graf_rmsprop_params_default(void)
{
    graf_rmsprop_params hp = {1e-2, 0.99, 1e-8, 0.0, 0.0};
    return hp;
}

graf_status graf_rmsprop_step(graf_context *ctx, const graf_rmsprop_params *hp,
                              const graf_tensor *param, const graf_tensor *grad,
                              const graf_tensor *square_avg, const graf_tensor *momentum_buffer,
                              cl_event *ev)
{
    const char *op = "rmsprop_step";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = required(ctx, op, "hp", hp);
    if (!st) st = required(ctx, op, "param", param);
    if (!st) st = required(ctx, op, "grad", grad);
    if (!st) st = required(ctx, op, "square_avg", square_avg);
    if (!st) st = non_negative(ctx, op, "lr", hp->lr);
    if (!st) st = non_negative(ctx, op, "alpha", hp->alpha);
    if (!st) st = non_negative(ctx, op, "eps", hp->eps);
    if (!st) st = non_negative(ctx, op, "weight_decay", hp->weight_decay);
    if (!st) st = non_negative(ctx, op, "momentum", hp->momentum);
    const int use_momentum = !st && hp->momentum > 0.0;
    if (!st && use_momentum) st = required(ctx, op, "momentum_buffer", momentum_buffer);
    if (st) return st;
    optim_call c = {op, 1, 6, 4, {(cl_uint)use_momentum},
                    {hp->lr, hp->alpha, 1.0 - hp->alpha, hp->eps, hp->weight_decay, hp->momentum},
                    {param, grad, square_avg, use_momentum ? momentum_buffer : NULL},
                    {"param", "grad", "square_avg", "momentum_buffer"}};
    return launch(ctx, &c, ev);
}

graf_adam_params graf_adam_params_default(void)
{
    graf_adam_params hp = {1e-3, 0.9, 0.999, 1e-8, 0.0};
    return hp;
}

static graf_status check_beta(graf_context *ctx, const char *op, const char *name, double b)
{
    if (!(b >= 0.0 && b < 1.0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: %s must be in [0, 1), got %g", op,
                         name, b);
    return GRAF_SUCCESS;
}

graf_status graf_adam_step(graf_context *ctx, const graf_adam_params *hp, uint64_t step,
                           const graf_tensor *param, const graf_tensor *grad,
                           const graf_tensor *exp_avg, const graf_tensor *exp_avg_sq, cl_event *ev)
{
    const char *op = "adam_step";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = required(ctx, op, "hp", hp);
    if (!st) st = required(ctx, op, "param", param);
    if (!st) st = required(ctx, op, "grad", grad);
    if (!st) st = required(ctx, op, "exp_avg", exp_avg);
    if (!st) st = required(ctx, op, "exp_avg_sq", exp_avg_sq);
    if (!st) st = non_negative(ctx, op, "lr", hp->lr);
    if (!st) st = non_negative(ctx, op, "eps", hp->eps);
    if (!st) st = non_negative(ctx, op, "weight_decay", hp->weight_decay);
    if (!st) st = check_beta(ctx, op, "beta1", hp->beta1);
    if (!st) st = check_beta(ctx, op, "beta2", hp->beta2);
    if (!st && step == 0)
        st = graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: step must be >= 1 (count including this step)", op);
    if (st) return st;
    /* As torch: bias_correction = 1 − β**t, step_size = lr / bc1, bc2 ** 0.5. */
    const double t = (double)step;
    const double bc1 = 1.0 - pow(hp->beta1, t), bc2 = 1.0 - pow(hp->beta2, t);
    if (!(bc1 > 0.0) || !(bc2 > 0.0)) /* β = 0 is fine (bc = 1); only underflow of 1 − β^t */
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: bias correction 1 - beta^%llu is 0",
                         op, (unsigned long long)step);
    optim_call c = {op, 0, 7, 4, {0},
                    {1.0 - hp->beta1, hp->beta2, 1.0 - hp->beta2, hp->lr / bc1, pow(bc2, 0.5),
                     hp->eps, hp->weight_decay},
                    {param, grad, exp_avg, exp_avg_sq},
                    {"param", "grad", "exp_avg", "exp_avg_sq"}};
    return launch(ctx, &c, ev);
}

graf_sgd_params graf_sgd_params_default(void)
{
    graf_sgd_params hp = {1e-3, 0.0, 0.0, 0.0, 0};
    return hp;
}

graf_status graf_sgd_step(graf_context *ctx, const graf_sgd_params *hp, int first_step,
                          const graf_tensor *param, const graf_tensor *grad,
                          const graf_tensor *momentum_buffer, cl_event *ev)
{
    const char *op = "sgd_step";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = required(ctx, op, "hp", hp);
    if (!st) st = required(ctx, op, "param", param);
    if (!st) st = required(ctx, op, "grad", grad);
    if (!st) st = non_negative(ctx, op, "lr", hp->lr);
    if (!st) st = non_negative(ctx, op, "momentum", hp->momentum);
    if (!st) st = non_negative(ctx, op, "weight_decay", hp->weight_decay);
    if (!st && !isfinite(hp->dampening))
        st = graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: dampening must be finite, got %g", op,
                       hp->dampening);
    if (!st && hp->nesterov && (hp->momentum <= 0.0 || hp->dampening != 0.0))
        st = graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                       "%s: nesterov requires momentum > 0 and dampening 0 (got %g, %g)", op,
                       hp->momentum, hp->dampening);
    const int use_momentum = !st && hp->momentum != 0.0;
    if (!st && use_momentum) st = required(ctx, op, "momentum_buffer", momentum_buffer);
    if (st) return st;
    optim_call c = {op, 3, 4, 3,
                    {(cl_uint)use_momentum, (cl_uint)(first_step != 0), (cl_uint)(hp->nesterov != 0)},
                    {hp->lr, hp->momentum, 1.0 - hp->dampening, hp->weight_decay},
                    {param, grad, use_momentum ? momentum_buffer : NULL},
                    {"param", "grad", "momentum_buffer"}};
    return launch(ctx, &c, ev);
}

graf_status graf_ema_update(graf_context *ctx, double beta, const graf_tensor *param_ema,
                            const graf_tensor *param, cl_event *ev)
{
    const char *op = "ema_update";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = required(ctx, op, "param_ema", param_ema);
    if (!st) st = required(ctx, op, "param", param);
    if (!st && !(beta >= 0.0 && beta <= 1.0))
        st = graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: beta must be in [0, 1], got %g", op, beta);
    if (st) return st;
    optim_call c = {op, 0, 2, 2, {0}, {beta, 1.0 - beta}, {param_ema, param}, {"param_ema", "param"}};
    return launch(ctx, &c, ev);
}
