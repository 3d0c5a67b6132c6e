/* loss.c — host wrappers of kernels/loss.cl. */
#include "../internal.h"

#include <math.h>

/* One kernel call: x, optional target, optional dy, and the output. */
typedef struct loss_call {
    const char *kernel;
    int backward; /* 1: the (g_is_tensor, g_scale, dy) arguments are present */
    const graf_tensor *x, *target, *dy, *out;
    double target_value, scale; /* scale: forward scale or backward dy_scale */
} loss_call;

static graf_status check_tensor(graf_context *ctx, const char *op, const graf_tensor *t,
                                const char *name, const graf_tensor *x)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (t != x && graf_tensor_numel(t) != graf_tensor_numel(x))
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' has %zu elements, 'x' has %zu",
                         op, name, graf_tensor_numel(t), graf_tensor_numel(x));
    if (t->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from 'x'", op,
                         name);
    return GRAF_SUCCESS;
}

static graf_status set_real(graf_context *ctx, cl_kernel k, const char *name, cl_uint index,
                            graf_dtype dtype, double value)
{
    if (dtype == GRAF_DTYPE_FLOAT64) return graf_set_arg(ctx, k, name, index, sizeof value, &value);
    cl_float f = (cl_float)value;
    return graf_set_arg(ctx, k, name, index, sizeof f, &f);
}

static graf_status set_tensor(graf_context *ctx, cl_kernel k, const char *name, cl_uint *arg,
                              const graf_tensor *t)
{
    cl_ulong off = graf_tensor_elem_offset(t);
    graf_status st = graf_set_arg(ctx, k, name, (*arg)++, sizeof(cl_mem), &t->buffer);
    return st ? st : graf_set_arg(ctx, k, name, (*arg)++, sizeof off, &off);
}

static graf_status launch(graf_context *ctx, const loss_call *c, cl_event *ev)
{
    const char *op = c->kernel;
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (!c->x) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor 'x' is NULL", op);
    const char *out_name = c->backward ? "dx" : "y";
    if (!c->out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, out_name);
    if (!isfinite(c->scale))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: %s must be finite, got %g", op,
                         c->backward ? "dy_scale" : "scale", c->scale);
    if (!c->target && !isfinite(c->target_value))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: target_value must be finite, got %g",
                         op, c->target_value);
    graf_status st = check_tensor(ctx, op, c->x, "x", c->x);
    if (!st && c->target) st = check_tensor(ctx, op, c->target, "target", c->x);
    if (!st && c->dy) st = check_tensor(ctx, op, c->dy, "dy", c->x);
    if (!st) st = check_tensor(ctx, op, c->out, out_name, c->x);
    if (st) return st;

    const graf_dtype dtype = c->x->dtype;
    graf_build_options o = graf_build_options_default();
    o.dtype = dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "loss", &o, op, &k);
    if (st) return st;

    const size_t n = graf_tensor_numel(c->x);
    cl_ulong n64 = n;
    cl_uint t_is_tensor = c->target != NULL, g_is_tensor = c->dy != NULL, arg = 0;
    st = graf_set_arg(ctx, k, op, arg++, sizeof n64, &n64);
    if (!st) st = graf_set_arg(ctx, k, op, arg++, sizeof t_is_tensor, &t_is_tensor);
    if (!st) st = set_real(ctx, k, op, arg++, dtype, c->target ? 0.0 : c->target_value);
    if (!st && c->backward) st = graf_set_arg(ctx, k, op, arg++, sizeof g_is_tensor, &g_is_tensor);
    if (!st) st = set_real(ctx, k, op, arg++, dtype, c->scale);
    /* An absent tensor is never read by the kernel: x's buffer stands in. */
    if (!st) st = set_tensor(ctx, k, op, &arg, c->x);
    if (!st) st = set_tensor(ctx, k, op, &arg, c->target ? c->target : c->x);
    if (!st && c->backward) st = set_tensor(ctx, k, op, &arg, c->dy ? c->dy : c->x);
    if (!st) st = set_tensor(ctx, k, op, &arg, c->out);
    if (st) return st;

    size_t local = o.wg_x, global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", op);
    return graf_enqueue(ctx, k, op, 1, &global, &local, ev);
}

graf_status graf_bce_with_logits_forward(graf_context *ctx, const graf_tensor *x,
                                         const graf_tensor *target, double target_value,
                                         double scale, const graf_tensor *y, cl_event *ev)
{
    loss_call c = {"bce_with_logits_forward", 0, x, target, NULL, y, target_value, scale};
    return launch(ctx, &c, ev);
}

graf_status graf_bce_with_logits_backward(graf_context *ctx, const graf_tensor *x,
                                          const graf_tensor *target, double target_value,
                                          const graf_tensor *dy, double dy_scale,
                                          const graf_tensor *dx, cl_event *ev)
{
    loss_call c = {"bce_with_logits_backward", 1, x, target, dy, dx, target_value, dy_scale};
    return launch(ctx, &c, ev);
}

graf_status graf_mse_forward(graf_context *ctx, const graf_tensor *x, const graf_tensor *target,
                             double target_value, double scale, const graf_tensor *y, cl_event *ev)
{
    loss_call c = {"mse_forward", 0, x, target, NULL, y, target_value, scale};
    return launch(ctx, &c, ev);
}

graf_status graf_mse_backward(graf_context *ctx, const graf_tensor *x, const graf_tensor *target,
                              double target_value, const graf_tensor *dy, double dy_scale,
                              const graf_tensor *dx, cl_event *ev)
{
    loss_call c = {"mse_backward", 1, x, target, dy, dx, target_value, dy_scale};
    return launch(ctx, &c, ev);
}
