/* sampling.c — host wrappers of kernels/sampling.cl. */
#include "../internal.h"

#include <math.h>

/* Kernel arguments in order; the first failure sticks. */
/* Validates t: not NULL, `dtype`, dense, shape (d0, d1[, d2]) for ndim 2 or 3. */
static graf_status check(graf_context *ctx, const char *op, const graf_tensor *t,
                         const char *name, graf_dtype dtype, int ndim, size_t d0, size_t d1,
                         size_t d2)
{
    if (!t) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, name);
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from the others'",
                         op, name);
    const size_t want[3] = {d0, d1, d2};
    int ok = t->ndim == ndim;
    for (int d = 0; ok && d < ndim; ++d) ok = t->shape[d] == want[d];
    if (!ok) {
        if (ndim == 2)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be [%zu, %zu]", op,
                             name, d0, d1);
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be [%zu, %zu, %zu]", op,
                         name, d0, d1, d2);
    }
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    return GRAF_SUCCESS;
}

/* Like check for a 2-D [rows, cols] input whose rows may be strided {s ≥ cols, 1}. */
static graf_status check_rows(graf_context *ctx, const char *op, const graf_tensor *t,
                              const char *name, graf_dtype dtype, size_t rows, size_t cols,
                              cl_ulong *stride)
{
    if (!t) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, name);
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs", op, name);
    if (t->ndim != 2 || t->shape[0] != rows || t->shape[1] != cols)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be [%zu, %zu]", op, name,
                         rows, cols);
    *stride = cols;
    if (graf_tensor_is_contiguous(t)) return GRAF_SUCCESS;
    if ((cols > 1 && t->strides[1] != 1) || (rows > 1 && t->strides[0] < (ptrdiff_t)cols))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS,
                         "%s: '%s' needs contiguous rows (strides {>= %zu, 1}), has {%td, %td}",
                         op, name, cols, t->strides[0], t->strides[1]);
    if (rows > 1) *stride = (cl_ulong)t->strides[0];
    return GRAF_SUCCESS;
}

static graf_status begin(graf_context *ctx, const graf_build_options *options, graf_dtype dtype,
                         const char *name, graf_args *a, size_t *wg)
{
    graf_build_options o = options ? *options : graf_build_options_default();
    o.dtype = dtype;
    o.features = 0; /* none applies here */
    if (!o.wg_x) o.wg_x = 64;
    *wg = o.wg_x;
    a->ctx = ctx;
    a->name = name;
    a->dtype = dtype;
    a->i = 0;
    a->st = graf_get_kernel(ctx, "sampling", &o, name, &a->k);
    return a->st;
}

static graf_status finish(graf_args *a, size_t rays, size_t wg, cl_event *ev)
{
    if (a->st) return a->st;
    size_t global = graf_round_up(rays, wg);
    if (rays && !global) return graf_fail(a->ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", a->name);
    return graf_enqueue(a->ctx, a->k, a->name, 1, &global, &wg, ev);
}

static graf_status first_2d(graf_context *ctx, const char *op, const graf_tensor *t,
                            const char *name, size_t min_cols)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (!t) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, name);
    if (t->ndim != 2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be 2-D, is %d-D", op, name,
                         t->ndim);
    if (t->shape[1] < min_cols || t->shape[1] > UINT32_MAX / 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' has %zu columns, needs %zu … %u",
                         op, name, t->shape[1], min_cols, UINT32_MAX / 4);
    return GRAF_SUCCESS;
}

graf_status graf_sample_stratified(graf_context *ctx, const graf_build_options *options,
                                   double near, double far, int lindisp, double r_max,
                                   const graf_tensor *rays_o, const graf_tensor *rays_d,
                                   const graf_tensor *u, const graf_tensor *z_vals,
                                   const graf_tensor *pts, const graf_tensor *viewdirs,
                                   cl_event *ev)
{
    const char *op = "sample_stratified";
    graf_status st = first_2d(ctx, op, z_vals, "z_vals", 1);
    if (st) return st;
    if (!isfinite(near) || !isfinite(far) || !isfinite(r_max))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: near, far and r_max must be finite, got %g, %g, %g", op, near, far,
                         r_max);
    const size_t r = z_vals->shape[0], n = z_vals->shape[1];
    const graf_dtype dt = z_vals->dtype;
    st = check(ctx, op, z_vals, "z_vals", dt, 2, r, n, 0);
    if (!st) st = check(ctx, op, rays_o, "rays_o", dt, 2, r, 3, 0);
    if (!st) st = check(ctx, op, rays_d, "rays_d", dt, 2, r, 3, 0);
    if (!st && u) st = check(ctx, op, u, "u", dt, 2, r, n, 0);
    if (!st) st = check(ctx, op, pts, "pts", dt, 3, r, n, 3);
    if (!st) st = check(ctx, op, viewdirs, "viewdirs", dt, 2, r, 3, 0);
    if (st) return st;
    graf_args a;
    size_t wg;
    if (begin(ctx, options, dt, op, &a, &wg)) return a.st;
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)n);
    graf_arg_real(&a, near);
    graf_arg_real(&a, far);
    graf_arg_i32(&a, lindisp != 0);
    graf_arg_real(&a, r_max);
    graf_arg_i32(&a, u != NULL);
    graf_arg_tensor(&a, rays_o, NULL);
    graf_arg_tensor(&a, rays_d, NULL);
    graf_arg_tensor(&a, u, rays_o);
    graf_arg_tensor(&a, z_vals, NULL);
    graf_arg_tensor(&a, pts, NULL);
    graf_arg_tensor(&a, viewdirs, NULL);
    return finish(&a, r, wg, ev);
}

graf_status graf_sample_points(graf_context *ctx, const graf_build_options *options,
                               const graf_tensor *rays_o, const graf_tensor *rays_d,
                               const graf_tensor *z_vals, const graf_tensor *pts, cl_event *ev)
{
    const char *op = "sample_points";
    graf_status st = first_2d(ctx, op, z_vals, "z_vals", 0);
    if (st) return st;
    const size_t r = z_vals->shape[0], n = z_vals->shape[1];
    const graf_dtype dt = z_vals->dtype;
    st = check(ctx, op, z_vals, "z_vals", dt, 2, r, n, 0);
    if (!st) st = check(ctx, op, rays_o, "rays_o", dt, 2, r, 3, 0);
    if (!st) st = check(ctx, op, rays_d, "rays_d", dt, 2, r, 3, 0);
    if (!st) st = check(ctx, op, pts, "pts", dt, 3, r, n, 3);
    if (st) return st;
    graf_args a;
    size_t wg;
    if (begin(ctx, options, dt, op, &a, &wg)) return a.st;
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)n);
    graf_arg_tensor(&a, rays_o, NULL);
    graf_arg_tensor(&a, rays_d, NULL);
    graf_arg_tensor(&a, z_vals, NULL);
    graf_arg_tensor(&a, pts, NULL);
    return finish(&a, r, wg, ev);
}

graf_status graf_sample_midpoints(graf_context *ctx, const graf_build_options *options,
                                  const graf_tensor *z_vals, const graf_tensor *mids,
                                  cl_event *ev)
{
    const char *op = "sample_midpoints";
    graf_status st = first_2d(ctx, op, z_vals, "z_vals", 2);
    if (st) return st;
    const size_t r = z_vals->shape[0], n = z_vals->shape[1];
    const graf_dtype dt = z_vals->dtype;
    st = check(ctx, op, z_vals, "z_vals", dt, 2, r, n, 0);
    if (!st) st = check(ctx, op, mids, "mids", dt, 2, r, n - 1, 0);
    if (st) return st;
    graf_args a;
    size_t wg;
    if (begin(ctx, options, dt, op, &a, &wg)) return a.st;
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)n);
    graf_arg_tensor(&a, z_vals, NULL);
    graf_arg_tensor(&a, mids, NULL);
    return finish(&a, r, wg, ev);
}

graf_status graf_sample_pdf(graf_context *ctx, const graf_build_options *options,
                            const graf_tensor *bins, const graf_tensor *weights,
                            const graf_tensor *u, const graf_tensor *samples, cl_event *ev)
{
    const char *op = "sample_pdf";
    graf_status st = first_2d(ctx, op, weights, "weights", 1);
    if (!st) st = first_2d(ctx, op, samples, "samples", 1);
    if (st) return st;
    const size_t r = weights->shape[0], nb = weights->shape[1], ni = samples->shape[1];
    const graf_dtype dt = weights->dtype;
    cl_ulong w_stride, b_stride;
    st = check_rows(ctx, op, weights, "weights", dt, r, nb, &w_stride);
    if (!st) st = check_rows(ctx, op, bins, "bins", dt, r, nb + 1, &b_stride);
    if (!st && u) st = check(ctx, op, u, "u", dt, 2, r, ni, 0);
    if (!st) st = check(ctx, op, samples, "samples", dt, 2, r, ni, 0);
    if (st) return st;
    graf_args a;
    size_t wg;
    if (begin(ctx, options, dt, op, &a, &wg)) return a.st;
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)nb);
    graf_arg_u32(&a, (cl_uint)ni);
    graf_arg_i32(&a, u != NULL);
    graf_arg_tensor(&a, bins, NULL);
    graf_arg_u64(&a, b_stride);
    graf_arg_tensor(&a, weights, NULL);
    graf_arg_u64(&a, w_stride);
    graf_arg_tensor(&a, u, weights);
    graf_arg_tensor(&a, samples, NULL);
    return finish(&a, r, wg, ev);
}

graf_status graf_sample_merge(graf_context *ctx, const graf_build_options *options,
                              const graf_tensor *a_in, const graf_tensor *b_in,
                              const graf_tensor *out, cl_event *ev)
{
    const char *op = "sample_merge";
    graf_status st = first_2d(ctx, op, a_in, "a", 0);
    if (!st) st = first_2d(ctx, op, b_in, "b", 0);
    if (st) return st;
    const size_t r = a_in->shape[0], na = a_in->shape[1], nb = b_in->shape[1];
    const graf_dtype dt = a_in->dtype;
    st = check(ctx, op, a_in, "a", dt, 2, r, na, 0);
    if (!st) st = check(ctx, op, b_in, "b", dt, 2, r, nb, 0);
    if (!st) st = check(ctx, op, out, "out", dt, 2, r, na + nb, 0);
    if (st) return st;
    graf_args a;
    size_t wg;
    if (begin(ctx, options, dt, op, &a, &wg)) return a.st;
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)na);
    graf_arg_u32(&a, (cl_uint)nb);
    graf_arg_tensor(&a, a_in, NULL);
    graf_arg_tensor(&a, b_in, NULL);
    graf_arg_tensor(&a, out, NULL);
    return finish(&a, r, wg, ev);
}
