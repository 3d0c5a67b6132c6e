/* compositing.c — host wrappers of kernels/compositing.cl. */
#include "../internal.h"

/* Bits as in kernels/compositing.cl. */
#define OUT_DEPTH 1u
#define OUT_ACC 2u
#define OUT_DISP 4u
#define OUT_WEIGHTS 8u
#define GRAD_RGB 1u
#define GRAD_DEPTH 2u
#define GRAD_ACC 4u
#define GRAD_DISP 8u

#define USED_FEATURES \
    (GRAF_FEATURE_STABLE_COMPOSITING | GRAF_FEATURE_WHITE_BACKGROUND | GRAF_FEATURE_DENSITY_NOISE)

/* Validates t (if present, or always when required): dtype, dense, and shape
 * [d0, d1, d2][:ndim]; ndim 1 accepts any dense tensor of d0 elements. */
static graf_status check(graf_context *ctx, const char *op, const graf_tensor *t,
                         const char *name, int required, graf_dtype dtype, int ndim, size_t d0,
                         size_t d1, size_t d2)
{
    if (!t) {
        if (!required) return GRAF_SUCCESS;
        return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, name);
    }
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from 'raw'", op,
                         name);
    const size_t want[3] = {d0, d1, d2};
    int ok = ndim == 1 ? graf_tensor_numel(t) == d0 : t->ndim == ndim;
    for (int d = 0; ok && ndim > 1 && d < ndim; ++d) ok = t->shape[d] == want[d];
    if (!ok) {
        if (ndim == 1)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must hold %zu elements, has %zu",
                             op, name, d0, graf_tensor_numel(t));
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

/* The shared inputs: raw [R,N,4], z_vals [R,N], rays_d [R,3], noise [R,N]. */
static graf_status check_inputs(graf_context *ctx, const char *op, const graf_build_options *o,
                                const graf_tensor *raw, const graf_tensor *z_vals,
                                const graf_tensor *rays_d, const graf_tensor *noise, size_t *r,
                                size_t *n)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (!raw) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor 'raw' is NULL", op);
    if (raw->ndim != 3 || raw->shape[2] != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'raw' must be [R, N, 4]", op);
    *r = raw->shape[0];
    *n = raw->shape[1];
    if (*n < 1 || *n > UINT32_MAX / 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'raw' has N = %zu samples, needs 1 … %u",
                         op, *n, UINT32_MAX / 4);
    const int has_noise_feature = (o->features & GRAF_FEATURE_DENSITY_NOISE) != 0;
    if (noise && !has_noise_feature)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: 'noise' given but the density_noise feature is not set", op);
    const graf_dtype dt = raw->dtype;
    graf_status st = check(ctx, op, raw, "raw", 1, dt, 3, *r, *n, 4);
    if (!st) st = check(ctx, op, z_vals, "z_vals", 1, dt, 2, *r, *n, 0);
    if (!st) st = check(ctx, op, rays_d, "rays_d", 1, dt, 2, *r, 3, 0);
    if (!st) st = check(ctx, op, noise, "noise", has_noise_feature, dt, 2, *r, *n, 0);
    return st;
}

static graf_build_options resolve(const graf_build_options *options, graf_dtype dtype)
{
    graf_build_options o = options ? *options : graf_build_options_default();
    o.dtype = dtype;
    o.features &= USED_FEATURES;
    if (!o.wg_x) o.wg_x = 64;
    return o;
}

/* Both kernels take (R, N, raw, z_vals, rays_d, noise, mask, four optional
 * per-ray tensors, last): the forward's outputs rgb/depth/acc/disp and weights,
 * the backward's upstream gradients d_rgb/d_depth/d_acc/d_disp and its output
 * d_raw. Absent optional tensors are bound to raw as a dummy (the mask says
 * which are real). */
static graf_status launch_composite(graf_context *ctx, const graf_build_options *o,
                                    const char *op, size_t r, size_t n, const graf_tensor *raw,
                                    const graf_tensor *z_vals, const graf_tensor *rays_d,
                                    const graf_tensor *noise, cl_uint mask,
                                    const graf_tensor *const per_ray[4], const graf_tensor *last,
                                    cl_event *ev)
{
    graf_args a = {ctx, NULL, op, GRAF_DTYPE_FLOAT32, 0, GRAF_SUCCESS};
    a.st = graf_get_kernel(ctx, "compositing", o, op, &a.k);
    graf_arg_u64(&a, r);
    graf_arg_u32(&a, (cl_uint)n);
    graf_arg_tensor(&a, raw, NULL);
    graf_arg_tensor(&a, z_vals, NULL);
    graf_arg_tensor(&a, rays_d, NULL);
    graf_arg_tensor(&a, noise, raw);
    graf_arg_u32(&a, mask);
    for (int i = 0; i < 4; ++i) graf_arg_tensor(&a, per_ray[i], raw); /* absent: a dummy */
    graf_arg_tensor(&a, last, raw);
    if (a.st) return a.st;
    return graf_enqueue_1d(ctx, a.k, op, r, o, ev);
}

graf_status graf_composite_forward(graf_context *ctx, const graf_build_options *options,
                                   const graf_tensor *raw, const graf_tensor *z_vals,
                                   const graf_tensor *rays_d, const graf_tensor *noise,
                                   const graf_tensor *rgb, const graf_tensor *depth,
                                   const graf_tensor *acc, const graf_tensor *disp,
                                   const graf_tensor *weights, cl_event *ev)
{
    const char *op = "composite_forward";
    graf_build_options o = resolve(options, raw ? raw->dtype : GRAF_DTYPE_FLOAT32);
    size_t r = 0, n = 0;
    graf_status st = check_inputs(ctx, op, &o, raw, z_vals, rays_d, noise, &r, &n);
    const graf_dtype dt = raw ? raw->dtype : GRAF_DTYPE_FLOAT32;
    if (!st) st = check(ctx, op, rgb, "rgb", 1, dt, 2, r, 3, 0);
    if (!st) st = check(ctx, op, depth, "depth", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, acc, "acc", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, disp, "disp", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, weights, "weights", 0, dt, 2, r, n, 0);
    if (st) return st;
    cl_uint mask = (depth ? OUT_DEPTH : 0) | (acc ? OUT_ACC : 0) | (disp ? OUT_DISP : 0) |
                   (weights ? OUT_WEIGHTS : 0);
    const graf_tensor *const outs[4] = {rgb, depth, acc, disp};
    return launch_composite(ctx, &o, op, r, n, raw, z_vals, rays_d, noise, mask, outs, weights, ev);
}

graf_status graf_composite_backward(graf_context *ctx, const graf_build_options *options,
                                    const graf_tensor *raw, const graf_tensor *z_vals,
                                    const graf_tensor *rays_d, const graf_tensor *noise,
                                    const graf_tensor *d_rgb, const graf_tensor *d_depth,
                                    const graf_tensor *d_acc, const graf_tensor *d_disp,
                                    const graf_tensor *d_raw, cl_event *ev)
{
    const char *op = "composite_backward";
    graf_build_options o = resolve(options, raw ? raw->dtype : GRAF_DTYPE_FLOAT32);
    size_t r = 0, n = 0;
    graf_status st = check_inputs(ctx, op, &o, raw, z_vals, rays_d, noise, &r, &n);
    const graf_dtype dt = raw ? raw->dtype : GRAF_DTYPE_FLOAT32;
    if (!st) st = check(ctx, op, d_rgb, "d_rgb", 0, dt, 2, r, 3, 0);
    if (!st) st = check(ctx, op, d_depth, "d_depth", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, d_acc, "d_acc", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, d_disp, "d_disp", 0, dt, 1, r, 0, 0);
    if (!st) st = check(ctx, op, d_raw, "d_raw", 1, dt, 3, r, n, 4);
    if (st) return st;
    const graf_tensor *ins[8] = {raw, z_vals, rays_d, noise, d_rgb, d_depth, d_acc, d_disp};
    const char *in_names[8] = {"raw", "z_vals", "rays_d", "noise",
                               "d_rgb", "d_depth", "d_acc", "d_disp"};
    for (int i = 0; i < 8; ++i)
        if (graf_tensors_overlap(d_raw, ins[i]))
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                             "%s: 'd_raw' overlaps '%s' (it is scratch between passes)", op,
                             in_names[i]);
    cl_uint mask = (d_rgb ? GRAD_RGB : 0) | (d_depth ? GRAD_DEPTH : 0) | (d_acc ? GRAD_ACC : 0) |
                   (d_disp ? GRAD_DISP : 0);
    const graf_tensor *const grads[4] = {d_rgb, d_depth, d_acc, d_disp};
    return launch_composite(ctx, &o, op, r, n, raw, z_vals, rays_d, noise, mask, grads, d_raw, ev);
}
