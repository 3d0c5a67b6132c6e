/* poses.c — host wrappers of kernels/poses.cl. */
#include "../internal.h"

#include <math.h>

static graf_status check_dense(graf_context *ctx, const graf_tensor *t, const char *op,
                               const char *name)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    return GRAF_SUCCESS;
}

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
    graf_status st = check_dense(ctx, c2w, op, "c2w");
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

static graf_status set_real(graf_context *ctx, cl_kernel k, const char *name, cl_uint i,
                            graf_dtype dtype, double v)
{
    if (dtype == GRAF_DTYPE_FLOAT64) {
        cl_double d = v;
        return graf_set_arg(ctx, k, name, i, sizeof d, &d);
    }
    cl_float f = (cl_float)v;
    return graf_set_arg(ctx, k, name, i, sizeof f, &f);
}

static graf_status set_tensor(graf_context *ctx, cl_kernel k, const char *name, cl_uint i,
                              const graf_tensor *t)
{
    cl_ulong off = graf_tensor_elem_offset(t);
    graf_status st = graf_set_arg(ctx, k, name, i, sizeof(cl_mem), &t->buffer);
    return st ? st : graf_set_arg(ctx, k, name, i + 1, sizeof off, &off);
}

static graf_status enqueue_poses(graf_context *ctx, cl_kernel k, const char *name, size_t B,
                                 const graf_build_options *o, cl_event *ev)
{
    size_t local = o->wg_x, global = graf_round_up(B, local);
    if (B && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", name);
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}

/* Everything graf_poses_from_uniforms checks; *rows receives c2w's row count. */
static graf_status check_from_uniforms(graf_context *ctx, const char *op,
                                       const graf_pose_ranges *ranges, const graf_tensor *uniforms,
                                       const graf_tensor *c2w, cl_uint *rows)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = check_ranges(ctx, op, ranges);
    if (!st) st = check_dense(ctx, uniforms, op, "uniforms");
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
    for (cl_uint i = 0; i < 6 && !st; ++i) st = set_real(ctx, k, name, 2 + i, o.dtype, scalars[i]);
    if (!st) st = set_tensor(ctx, k, name, 8, uniforms);
    if (!st) st = set_tensor(ctx, k, name, 10, c2w);
    if (st) return st;
    return enqueue_poses(ctx, k, name, (size_t)B, &o, ev);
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
        graf_status st = check_dense(ctx, in[i], name, names[i]);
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
    for (cl_uint i = 0; i < 3 && !st; ++i) st = set_tensor(ctx, k, name, 2 + 2 * i, in[i]);
    if (!st) st = set_tensor(ctx, k, name, 8, c2w);
    if (st) return st;
    return enqueue_poses(ctx, k, name, B, &o, ev);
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
