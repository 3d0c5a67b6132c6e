/* rays.c — host wrappers of kernels/rays.cl, and GRAF's patch-scale schedule. */
#include "../internal.h"

#include <math.h>

/* t must be dense [d0, d1, d2] of the given dtype. */
static graf_status check_shape3(graf_context *ctx, const char *op, const graf_tensor *t,
                                const char *name, size_t d0, size_t d1, size_t d2, graf_dtype dtype)
{
    graf_status st = graf_check_dense(ctx, t, op, name);
    if (st) return st;
    if (t->ndim != 3 || t->shape[0] != d0 || t->shape[1] != d1 || t->shape[2] != d2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be [%zu, %zu, %zu]", op, name,
                         d0, d1, d2);
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from 'c2w'", op,
                         name);
    return GRAF_SUCCESS;
}

static graf_status check_camera(graf_context *ctx, const char *op, const graf_tensor *c2w,
                                size_t H, size_t W, double focal)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_check_dense(ctx, c2w, op, "c2w");
    if (st) return st;
    if (c2w->ndim != 3 || (c2w->shape[1] != 3 && c2w->shape[1] != 4) || c2w->shape[2] != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'c2w' must be [B, 3, 4] or [B, 4, 4]",
                         op);
    if (H < 1 || W < 1)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'H' and 'W' must be >= 1, got %zu, %zu",
                         op, H, W);
    if (!(isfinite(focal) && focal > 0.0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'focal' must be finite and > 0, got %g",
                         op, focal);
    return GRAF_SUCCESS;
}

static graf_status check_scales(graf_context *ctx, const char *op, double lo, double hi)
{
    if (!(isfinite(lo) && isfinite(hi) && 0.0 < lo && lo <= hi && hi <= 1.0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: need 0 < min_scale <= max_scale <= 1, got min_scale=%g max_scale=%g", op,
                         lo, hi);
    return GRAF_SUCCESS;
}

/* a·b ≤ SIZE_MAX, else 0 (a, b ≥ 1 here). */
static size_t mul_or_zero(size_t a, size_t b)
{
    return (b && a > SIZE_MAX / b) ? 0 : a * b;
}


graf_status graf_rays_full(graf_context *ctx, const graf_tensor *c2w, size_t H, size_t W,
                           double focal, const graf_tensor *rays_o, const graf_tensor *rays_d,
                           cl_event *ev)
{
    const char *name = "rays_full";
    graf_status st = check_camera(ctx, name, c2w, H, W, focal);
    if (st) return st;
    size_t B = c2w->shape[0], HW = mul_or_zero(H, W), n = mul_or_zero(B, HW);
    if (!HW || (B && !n) || !mul_or_zero(n ? n : 1, 3))
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: B·H·W·3 overflows", name);
    st = check_shape3(ctx, name, rays_o, "rays_o", B, HW, 3, c2w->dtype);
    if (!st) st = check_shape3(ctx, name, rays_d, "rays_d", B, HW, 3, c2w->dtype);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = c2w->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "rays", &o, name, &k);
    if (st) return st;
    cl_ulong B64 = B, H64 = H, W64 = W;
    cl_uint rows = (cl_uint)c2w->shape[1];
    st = graf_set_arg(ctx, k, name, 0, sizeof B64, &B64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof H64, &H64);
    if (!st) st = graf_set_arg(ctx, k, name, 2, sizeof W64, &W64);
    if (!st) st = graf_set_arg(ctx, k, name, 3, sizeof rows, &rows);
    if (!st) st = graf_set_real_arg(ctx, k, name, 4, o.dtype, focal);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 5, c2w);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 7, rays_o);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 9, rays_d);
    if (st) return st;
    return graf_enqueue_1d(ctx, k, name, n, &o, ev);
}

graf_status graf_rays_patch(graf_context *ctx, const graf_tensor *c2w, const graf_tensor *params,
                            size_t H, size_t W, double focal, size_t K, const graf_tensor *rays_o,
                            const graf_tensor *rays_d, cl_event *ev)
{
    const char *name = "rays_patch";
    graf_status st = check_camera(ctx, name, c2w, H, W, focal);
    if (st) return st;
    if (K < 1)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'K' must be >= 1, got %zu", name, K);
    size_t B = c2w->shape[0], KK = mul_or_zero(K, K), n = mul_or_zero(B, KK);
    if (!KK || (B && !n) || !mul_or_zero(n ? n : 1, 3) || !mul_or_zero(H, W))
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: sizes overflow", name);
    st = graf_check_dense(ctx, params, name, "params");
    if (st) return st;
    if (params->ndim != 2 || params->shape[0] != B || params->shape[1] != 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'params' must be [%zu, 3]", name, B);
    if (params->dtype != c2w->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'params' dtype differs from 'c2w'",
                         name);
    st = check_shape3(ctx, name, rays_o, "rays_o", B, KK, 3, c2w->dtype);
    if (!st) st = check_shape3(ctx, name, rays_d, "rays_d", B, KK, 3, c2w->dtype);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = c2w->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "rays", &o, name, &k);
    if (st) return st;
    cl_ulong B64 = B, K64 = K, H64 = H, W64 = W;
    cl_uint rows = (cl_uint)c2w->shape[1];
    st = graf_set_arg(ctx, k, name, 0, sizeof B64, &B64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof K64, &K64);
    if (!st) st = graf_set_arg(ctx, k, name, 2, sizeof H64, &H64);
    if (!st) st = graf_set_arg(ctx, k, name, 3, sizeof W64, &W64);
    if (!st) st = graf_set_arg(ctx, k, name, 4, sizeof rows, &rows);
    if (!st) st = graf_set_real_arg(ctx, k, name, 5, o.dtype, focal);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 6, c2w);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 8, params);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 10, rays_o);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 12, rays_d);
    if (st) return st;
    return graf_enqueue_1d(ctx, k, name, n, &o, ev);
}

graf_status graf_patch_params(graf_context *ctx, double min_scale, double max_scale,
                              const graf_tensor *uniforms, const graf_tensor *params, cl_event *ev)
{
    const char *name = "patch_params";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    graf_status st = check_scales(ctx, name, min_scale, max_scale);
    if (!st) st = graf_check_dense(ctx, uniforms, name, "uniforms");
    if (!st) st = graf_check_dense(ctx, params, name, "params");
    if (st) return st;
    if (uniforms->ndim != 2 || uniforms->shape[1] != 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'uniforms' must be [B, 3]", name);
    if (params->ndim != 2 || params->shape[0] != uniforms->shape[0] || params->shape[1] != 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'params' must be [%zu, 3] like 'uniforms'",
                         name, uniforms->shape[0]);
    if (params->dtype != uniforms->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'params' dtype differs from 'uniforms'",
                         name);
    graf_build_options o = graf_build_options_default();
    o.dtype = uniforms->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "rays", &o, name, &k);
    if (st) return st;
    cl_ulong B = uniforms->shape[0];
    st = graf_set_arg(ctx, k, name, 0, sizeof B, &B);
    if (!st) st = graf_set_real_arg(ctx, k, name, 1, o.dtype, min_scale);
    if (!st) st = graf_set_real_arg(ctx, k, name, 2, o.dtype, max_scale);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 3, uniforms);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 5, params);
    if (st) return st;
    return graf_enqueue_1d(ctx, k, name, (size_t)B, &o, ev);
}

graf_status graf_patch_min_scale(uint64_t iteration, double min_scale, double max_scale,
                                 double scale_anneal, double *out)
{
    const char *name = "patch_min_scale";
    if (!out) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: 'out' is NULL", name);
    graf_status st = check_scales(NULL, name, min_scale, max_scale);
    if (st) return st;
    if (!isfinite(scale_anneal))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'scale_anneal' must be finite", name);
    if (scale_anneal <= 0.0) {
        *out = min_scale;
        return GRAF_SUCCESS;
    }
    double k = 3.0 * (double)(iteration / 1000); /* GRAF: it // 1000 * 3 */
    double m = fmax(min_scale, max_scale * exp(-k * scale_anneal));
    *out = fmin(0.9, m);
    return GRAF_SUCCESS;
}
