/* poses.c — host wrappers of kernels/poses.cl. */
#include "../internal.h"

#include <math.h>

static graf_status check_ranges(graf_context *ctx, const char *op, const graf_pose_ranges *r)
{
    if (!r) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'ranges' is NULL", op);
    const double v[6] = {r->umin, r->umax, r->vmin, r->vmax, r->rmin, r->rmax};
    for (int i = 0; i < 6; ++i)
        if (!isfinite(v[i]))
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'ranges' must be finite", op);
    if (!(r->umin <= r->umax))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: ranges.umin %g > umax %g", op,
                         r->umin, r->umax);
    if (!(0.0 <= r->vmin && r->vmin <= r->vmax && r->vmax <= 1.0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: ranges need 0 <= vmin <= vmax <= 1, got [%g, %g]", op, r->vmin,
                         r->vmax);
    if (!(0.0 < r->rmin && r->rmin <= r->rmax))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: ranges need 0 < rmin <= rmax, got [%g, %g]", op, r->rmin, r->rmax);
    return GRAF_SUCCESS;
}

/* c2w must be [B, 3, 4] or [B, 4, 4]; *rows receives 3 or 4. */
static graf_status check_c2w(graf_context *ctx, const char *op, const graf_tensor *c2w, size_t B,
                             graf_dtype dtype, cl_uint *rows)
{
    graf_status st = graf_check_dense(ctx, c2w, op, "c2w");
    if (st) return st;
    if (c2w->ndim != 3 || c2w->shape[0] != B || (c2w->shape[1] != 3 && c2w->shape[1] != 4) ||
        c2w->shape[2] != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: 'c2w' must be [%zu, 3, 4] or [%zu, 4, 4]", op, B, B);
    if (c2w->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'c2w' dtype differs from the inputs'",
                         op);
    *rows = (cl_uint)c2w->shape[1];
    return GRAF_SUCCESS;
}


/* Everything graf_poses_from_uniforms checks; *rows receives c2w's row count. */
static graf_status check_from_uniforms(graf_context *ctx, const char *op,
                                       const graf_pose_ranges *ranges, const graf_tensor *uniforms,
                                       const graf_tensor *c2w, cl_uint *rows)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = check_ranges(ctx, op, ranges);
    if (!st) st = graf_check_dense(ctx, uniforms, op, "uniforms");
    if (st) return st;
    if (uniforms->ndim != 2 || uniforms->shape[1] != 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'uniforms' must be [B, 3]", op);
    return check_c2w(ctx, op, c2w, uniforms->shape[0], uniforms->dtype, rows);
}

graf_status graf_poses_from_uniforms(graf_context *ctx, const graf_pose_ranges *ranges,
                                     const graf_tensor *uniforms, const graf_tensor *c2w,
                                     cl_event *ev)
{
    const char *name = "poses_from_uniforms";
    cl_uint rows = 3;
    graf_status st = check_from_uniforms(ctx, name, ranges, uniforms, c2w, &rows);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = uniforms->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "poses", &o, name, &k);
    if (st) return st;
    cl_ulong B = uniforms->shape[0];
    const double scalars[6] = {ranges->umin, ranges->umax, ranges->vmin,
                               ranges->vmax, ranges->rmin, ranges->rmax};
    st = graf_set_arg(ctx, k, name, 0, sizeof B, &B);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof rows, &rows);
    for (cl_uint i = 0; i < 6 && !st; ++i) st = graf_set_real_arg(ctx, k, name, 2 + i, o.dtype, scalars[i]);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 8, uniforms);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 10, c2w);
    if (st) return st;
    return graf_enqueue_1d(ctx, k, name, (size_t)B, &o, ev);
}

graf_status graf_poses_from_angles(graf_context *ctx, const graf_tensor *azimuth_deg,
                                   const graf_tensor *polar_deg, const graf_tensor *radius,
                                   const graf_tensor *c2w, cl_event *ev)
{
    const char *name = "poses_from_angles";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    const graf_tensor *in[3] = {azimuth_deg, polar_deg, radius};
    const char *names[3] = {"azimuth_deg", "polar_deg", "radius"};
    for (int i = 0; i < 3; ++i) {
        graf_status st = graf_check_dense(ctx, in[i], name, names[i]);
        if (st) return st;
        if (in[i]->ndim != 1 || in[i]->shape[0] != azimuth_deg->shape[0])
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be [B] like 'azimuth_deg'",
                             name, names[i]);
        if (in[i]->dtype != azimuth_deg->dtype)
            return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from 'azimuth_deg'",
                             name, names[i]);
    }
    size_t B = azimuth_deg->shape[0];
    cl_uint rows = 3;
    graf_status st = check_c2w(ctx, name, c2w, B, azimuth_deg->dtype, &rows);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = azimuth_deg->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "poses", &o, name, &k);
    if (st) return st;
    cl_ulong B64 = B;
    st = graf_set_arg(ctx, k, name, 0, sizeof B64, &B64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof rows, &rows);
    for (cl_uint i = 0; i < 3 && !st; ++i) st = graf_set_tensor_arg(ctx, k, name, 2 + 2 * i, in[i]);
    if (!st) st = graf_set_tensor_arg(ctx, k, name, 8, c2w);
    if (st) return st;
    return graf_enqueue_1d(ctx, k, name, B, &o, ev);
}

graf_status graf_poses_sample(graf_context *ctx, uint64_t seed, uint32_t stream, uint64_t counter,
                              const graf_pose_ranges *ranges, const graf_tensor *scratch,
                              const graf_tensor *c2w, cl_event *ev)
{
    cl_uint rows = 3;
    /* Validate it all first: a failure must not leave a half-done draw. */
    graf_status st = check_from_uniforms(ctx, "poses_sample", ranges, scratch, c2w, &rows);
    if (st) return st;
    st = graf_rng_uniform(ctx, seed, stream, counter, scratch, NULL);
    if (st) return st;
    return graf_poses_from_uniforms(ctx, ranges, scratch, c2w, ev);
}
