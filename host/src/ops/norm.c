/* norm.c — host wrappers of kernels/norm.cl (pygraf_cl/norm.py mirrors this). */
#include "../internal.h"

#define NORM_WG 8u /* local size of every kernel: one plane per work-item */

/* t dense, of dtype, with numel elements; errors name t and `ref`, the tensor
 * whose geometry the op takes. */
static graf_status check_like(graf_context *ctx, const char *op, const graf_tensor *t,
                              const char *name, const char *ref, graf_dtype dtype, size_t numel)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from %s's",
                         op, name, ref);
    if (graf_tensor_numel(t) != numel)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' has %zu elements, expected %zu",
                         op, name, graf_tensor_numel(t), numel);
    return GRAF_SUCCESS;
}

static graf_status check(graf_context *ctx, const char *op, const graf_tensor *t, const char *name,
                         graf_dtype dtype, size_t numel)
{
    return check_like(ctx, op, t, name, "x", dtype, numel);
}

/* planes = N*C, hw = the rest, from x (named `name`); x itself validated. */
static graf_status planes_of_named(graf_context *ctx, const char *op, const graf_tensor *x,
                                   const char *name, size_t *planes, size_t *hw)
{
    graf_status st = graf_tensor_validate(ctx, x, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(x))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (x->ndim < 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: %s must be [N][C][...], is %d-D", op,
                         name, x->ndim);
    size_t n = graf_tensor_numel(x);
    *planes = x->shape[0] * x->shape[1];
    if (!n)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: %s is empty", op, name);
    if (n > 0xffffffffu)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: %s exceeds 2^32 elements", op, name);
    *hw = n / *planes;
    return GRAF_SUCCESS;
}

static graf_status planes_of(graf_context *ctx, const char *op, const graf_tensor *x,
                             size_t *planes, size_t *hw)
{
    return planes_of_named(ctx, op, x, "x", planes, hw);
}

static graf_status set_mem(graf_context *ctx, cl_kernel k, const char *name, cl_uint *i,
                           const graf_tensor *t)
{
    cl_ulong off = graf_tensor_elem_offset(t);
    graf_status st = graf_set_arg(ctx, k, name, (*i)++, sizeof(cl_mem), &t->buffer);
    return st ? st : graf_set_arg(ctx, k, name, (*i)++, sizeof off, &off);
}

graf_status graf_instance_norm_forward(graf_context *ctx, double eps, const graf_tensor *x,
                                       const graf_tensor *y, const graf_tensor *mean,
                                       const graf_tensor *rstd, cl_event *ev)
{
    const char *op = "instance_norm_forward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    size_t planes, hw;
    graf_status st = planes_of(ctx, op, x, &planes, &hw);
    if (st) return st;
    if (!(eps > 0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: eps must be > 0, got %g", op, eps);
    if ((st = check(ctx, op, y, "y", x->dtype, planes * hw)) ||
        (st = check(ctx, op, mean, "mean", x->dtype, planes)) ||
        (st = check(ctx, op, rstd, "rstd", x->dtype, planes)))
        return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = x->dtype;
    o.wg_x = NORM_WG;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "norm", &o, op, &k))) return st;
    cl_uint i = 0, p32 = (cl_uint)planes, hw32 = (cl_uint)hw;
    cl_float e32 = (cl_float)eps;
    cl_double e64 = eps;
    st = graf_set_arg(ctx, k, op, i++, sizeof p32, &p32);
    if (!st) st = graf_set_arg(ctx, k, op, i++, sizeof hw32, &hw32);
    if (!st) st = x->dtype == GRAF_DTYPE_FLOAT64 ? graf_set_arg(ctx, k, op, i++, sizeof e64, &e64)
                                                 : graf_set_arg(ctx, k, op, i++, sizeof e32, &e32);
    if (!st) st = set_mem(ctx, k, op, &i, x);
    if (!st) st = set_mem(ctx, k, op, &i, y);
    if (!st) st = set_mem(ctx, k, op, &i, mean);
    if (!st) st = set_mem(ctx, k, op, &i, rstd);
    if (st) return st;
    size_t local = NORM_WG, global = graf_round_up(planes, local);
    return graf_enqueue(ctx, k, op, 1, &global, &local, ev);
}

graf_status graf_instance_norm_backward(graf_context *ctx, const graf_tensor *x,
                                        const graf_tensor *mean, const graf_tensor *rstd,
                                        const graf_tensor *dy, const graf_tensor *dx, cl_event *ev)
{
    const char *op = "instance_norm_backward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    size_t planes, hw;
    graf_status st = planes_of(ctx, op, x, &planes, &hw);
    if (st) return st;
    if ((st = check(ctx, op, mean, "mean", x->dtype, planes)) ||
        (st = check(ctx, op, rstd, "rstd", x->dtype, planes)) ||
        (st = check(ctx, op, dy, "dy", x->dtype, planes * hw)) ||
        (st = check(ctx, op, dx, "dx", x->dtype, planes * hw)))
        return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = x->dtype;
    o.wg_x = NORM_WG;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "norm", &o, op, &k))) return st;
    cl_uint i = 0, p32 = (cl_uint)planes, hw32 = (cl_uint)hw;
    st = graf_set_arg(ctx, k, op, i++, sizeof p32, &p32);
    if (!st) st = graf_set_arg(ctx, k, op, i++, sizeof hw32, &hw32);
    if (!st) st = set_mem(ctx, k, op, &i, x);
    if (!st) st = set_mem(ctx, k, op, &i, mean);
    if (!st) st = set_mem(ctx, k, op, &i, rstd);
    if (!st) st = set_mem(ctx, k, op, &i, dy);
    if (!st) st = set_mem(ctx, k, op, &i, dx);
    if (st) return st;
    size_t local = NORM_WG, global = graf_round_up(planes, local);
    return graf_enqueue(ctx, k, op, 1, &global, &local, ev);
}

graf_status graf_instance_norm_second_order(graf_context *ctx, const graf_tensor *y,
                                            const graf_tensor *rstd, const graf_tensor *hdot,
                                            const graf_tensor *ydot, const graf_tensor *a,
                                            const graf_tensor *abar, int accumulate,
                                            const graf_tensor *out, cl_event *ev)
{
    const char *op = "instance_norm_second_order";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    size_t planes, hw;
    graf_status st = planes_of_named(ctx, op, y, "y", &planes, &hw);
    if (st) return st;
    const graf_tensor *ins[] = {rstd, hdot, ydot, a, abar};
    const char *names[] = {"rstd", "hdot", "ydot", "a", "abar"};
    for (int i = 0; i < 5; ++i)
        if ((st = check_like(ctx, op, ins[i], names[i], "y", y->dtype, i ? planes * hw : planes)))
            return st;
    if ((st = check_like(ctx, op, out, "out", "y", y->dtype, planes * hw))) return st;
    if (accumulate != 0 && accumulate != 1)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: accumulate must be 0 or 1, got %d",
                         op, accumulate);
    if (graf_tensors_overlap(out, y))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'out' overlaps 'y'", op);
    for (int i = 0; i < 5; ++i)
        if (graf_tensors_overlap(out, ins[i]))
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'out' overlaps '%s'", op,
                             names[i]);
    graf_build_options o = graf_build_options_default();
    o.dtype = y->dtype;
    o.wg_x = NORM_WG; /* the forward's and backward's build: one program */
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "norm", &o, op, &k))) return st;
    graf_args g = {ctx, k, op, y->dtype, 0, GRAF_SUCCESS};
    graf_arg_u32(&g, (cl_uint)planes);
    graf_arg_u32(&g, (cl_uint)hw);
    graf_arg_i32(&g, accumulate);
    graf_arg_tensor(&g, y, NULL);
    for (int i = 0; i < 5; ++i) graf_arg_tensor(&g, ins[i], NULL);
    graf_arg_tensor(&g, out, NULL);
    if (g.st) return g.st;
    size_t local = NORM_WG, global = graf_round_up(planes, local);
    return graf_enqueue(ctx, k, op, 1, &global, &local, ev);
}
