#include "elementwise.h"

#include <float.h>
#include <math.h>

graf_status graf_ew_launch(graf_context *ctx, const graf_ew_call *c, cl_event *event)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", c->kernel);
    size_t n = 0;
    graf_dtype dtype = GRAF_DTYPE_FLOAT32;
    for (int i = 0; i < c->n_tensors; ++i) {
        const graf_tensor *t = c->tensors[i];
        graf_status st = graf_tensor_validate(ctx, t, c->names[i]);
        if (st != GRAF_SUCCESS) return st;
        if (!graf_tensor_is_contiguous(t))
            return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense",
                             c->kernel, c->names[i]);
        if (i == 0) {
            n = graf_tensor_numel(t);
            dtype = t->dtype;
        } else if (graf_tensor_numel(t) != n) {
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                             "%s: tensor '%s' has %zu elements, '%s' has %zu", c->kernel,
                             c->names[i], graf_tensor_numel(t), c->names[0], n);
        } else if (t->dtype != dtype) {
            return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from '%s'",
                             c->kernel, c->names[i], c->names[0]);
        }
    }

    graf_build_options o = graf_build_options_default();
    o.dtype = dtype;
    cl_kernel k;
    graf_status st = graf_get_kernel(ctx, c->family, &o, c->kernel, &k);
    if (st != GRAF_SUCCESS) return st;

    cl_uint arg = 0;
    cl_ulong n64 = (cl_ulong)n;
    st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof n64, &n64);
    for (int s = 0; s < c->n_scalars && st == GRAF_SUCCESS; ++s) {
        if (dtype == GRAF_DTYPE_FLOAT64) {
            cl_double v = c->scalars[s];
            st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof v, &v);
        } else {
            cl_float v = (cl_float)c->scalars[s];
            st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof v, &v);
        }
    }
    for (int i = 0; i < c->n_tensors && st == GRAF_SUCCESS; ++i) {
        cl_ulong off = graf_tensor_elem_offset(c->tensors[i]);
        st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof(cl_mem), &c->tensors[i]->buffer);
        if (st == GRAF_SUCCESS) st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof off, &off);
    }
    if (st != GRAF_SUCCESS) return st;

    size_t local = o.wg_x;
    size_t global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", c->kernel);
    return graf_enqueue(ctx, k, c->kernel, 1, &global, &local, event);
}

/* ------------------------------------------------------------------------
 * The elementwise family's own ops (kernels/elementwise.cl,
 * graf_cl/elementwise.h): the launcher above serves them too. */
/* A scalar the kernel receives as `real`: finite there (float32 rounds 1e300 to Inf). */
static int ew_finite_in(double v, graf_dtype dtype)
{
    return isfinite(v) && (dtype == GRAF_DTYPE_FLOAT64 || fabs(v) <= FLT_MAX);
}

graf_status graf_axpby(graf_context *ctx, double alpha, const graf_tensor *x, double beta,
                       const graf_tensor *y, cl_event *event)
{
    const char *op = "axpby";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_check_dense(ctx, x, op, "x");
    if (!st) st = graf_check_dense(ctx, y, op, "y");
    if (st) return st;
    if (!ew_finite_in(alpha, x->dtype))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: alpha must be finite in x's dtype, got %g",
                         op, alpha);
    if (!ew_finite_in(beta, x->dtype))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: beta must be finite in x's dtype, got %g",
                         op, beta);
    if (graf_tensors_overlap(x, y))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'y' overlaps 'x' (y may not alias x)", op);
    graf_ew_call c = {"elementwise", op, 2, {alpha, beta}, 2, {x, y}, {"x", "y"}};
    return graf_ew_launch(ctx, &c, event);
}

graf_status graf_image_hflip(graf_context *ctx, const graf_tensor *x, const graf_tensor *u,
                             double p, const graf_tensor *y, cl_event *event)
{
    const char *op = "image_hflip";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_check_dense(ctx, x, op, "x");
    if (st) return st;
    if (x->ndim < 2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: x must be [B][...][W] (>= 2-D), is %d-D",
                         op, x->ndim);
    const size_t n = graf_tensor_numel(x), images = x->shape[0], w = x->shape[x->ndim - 1];
    if ((st = graf_check_dense(ctx, u, op, "u")) || (st = graf_check_dense(ctx, y, op, "y")))
        return st;
    if (u->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor 'u' dtype differs from x's", op);
    if (y->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor 'y' dtype differs from x's", op);
    if (graf_tensor_numel(u) != images)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: tensor 'u' has %zu elements, expected one per image (%zu)", op,
                         graf_tensor_numel(u), images);
    if (graf_tensor_numel(y) != n)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor 'y' has %zu elements, 'x' has %zu",
                         op, graf_tensor_numel(y), n);
    if (isnan(p)) return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: p is NaN", op);
    if (!ew_finite_in(p, x->dtype)) p = p > 0 ? INFINITY : -INFINITY; /* (float)1e300 is undefined */
    if (graf_tensors_overlap(y, x))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'y' overlaps 'x' (y may not alias x)", op);
    if (graf_tensors_overlap(y, u))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'y' overlaps 'u'", op);

    graf_build_options o = graf_build_options_default();
    o.dtype = x->dtype;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "elementwise", &o, op, &k))) return st;
    graf_args a = {ctx, k, op, x->dtype, 0, GRAF_SUCCESS};
    graf_arg_u64(&a, n);
    graf_arg_u64(&a, n ? n / images : 1); /* per image; n = 0 launches nothing */
    graf_arg_u64(&a, w ? w : 1);
    graf_arg_real(&a, p);
    graf_arg_tensor(&a, x, NULL);
    graf_arg_tensor(&a, u, NULL);
    graf_arg_tensor(&a, y, NULL);
    if (a.st) return a.st;
    return graf_enqueue_1d(ctx, k, op, n, &o, event);
}

/* Shared by the two layout transposes: x [B][P][C] (rays), y [B][C][P] (NCHW). */
static graf_status ew_layout(graf_context *ctx, const char *op, const graf_tensor *src, const char *src_name,
                             const graf_tensor *dst, const char *dst_name, size_t B, size_t P, size_t C,
                             double alpha, const double *beta, cl_event *event)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_check_dense(ctx, src, op, src_name);
    if (!st) st = graf_check_dense(ctx, dst, op, dst_name);
    if (st) return st;
    if (dst->dtype != src->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from '%s'", op, dst_name,
                         src_name);
    if (P == 0 || C == 0)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: P and C must be >= 1 (got %zu, %zu)", op, P, C);
    if (B && P * C > SIZE_MAX / B) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: B*P*C overflows", op);
    const size_t n = B * P * C;
    if (graf_tensor_numel(src) != n || graf_tensor_numel(dst) != n)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: '%s' has %zu and '%s' %zu elements, B*P*C = %zu", op, src_name,
                         graf_tensor_numel(src), dst_name, graf_tensor_numel(dst), n);
    if (!ew_finite_in(alpha, src->dtype) || (beta && !ew_finite_in(*beta, src->dtype)))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: alpha and beta must be finite in the dtype",
                         op);
    if (graf_tensors_overlap(src, dst))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: '%s' overlaps '%s'", op, dst_name, src_name);
    graf_build_options o = graf_build_options_default();
    o.dtype = src->dtype;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "elementwise", &o, op, &k))) return st;
    graf_args a = {ctx, k, op, src->dtype, 0, GRAF_SUCCESS};
    graf_arg_u64(&a, n);
    graf_arg_u64(&a, P);
    graf_arg_u64(&a, C);
    graf_arg_real(&a, alpha);
    if (beta) graf_arg_real(&a, *beta);
    graf_arg_tensor(&a, src, NULL);
    graf_arg_tensor(&a, dst, NULL);
    if (a.st) return a.st;
    return graf_enqueue_1d(ctx, k, op, n, &o, event);
}

graf_status graf_rays_to_nchw(graf_context *ctx, size_t B, size_t P, size_t C, double alpha, double beta,
                              const graf_tensor *x, const graf_tensor *y, cl_event *event)
{
    return ew_layout(ctx, "rays_to_nchw", x, "x", y, "y", B, P, C, alpha, &beta, event);
}

graf_status graf_nchw_to_rays(graf_context *ctx, size_t B, size_t P, size_t C, double alpha,
                              const graf_tensor *y, const graf_tensor *x, cl_event *event)
{
    return ew_layout(ctx, "nchw_to_rays", y, "y", x, "x", B, P, C, alpha, NULL, event);
}
