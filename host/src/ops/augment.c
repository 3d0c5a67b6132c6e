/* augment.c — host wrappers of kernels/augment.cl (graf_cl/augment.h). */
#include "../internal.h"

#include <math.h>

void graf_augment_spreads_default(double spread[GRAF_AUGMENT_PARAMS])
{
    static const double authors[GRAF_AUGMENT_PARAMS] = {0.1, 0.1, 0.2, 0.3, 0.1, 0.7, 0.7, 1.5};
    for (int k = 0; k < GRAF_AUGMENT_PARAMS; ++k) spread[k] = authors[k];
}

double graf_augment_schedule(double c0, double c1, double gamma, uint64_t iteration)
{
    return c0 + (c1 - c0) * (2.0 / (1.0 + exp(-gamma * (double)iteration)) - 1.0);
}

graf_status graf_augment_theta(graf_context *ctx, const graf_tensor *u,
                               const double spread[GRAF_AUGMENT_PARAMS], double coeff,
                               const graf_tensor *theta, cl_event *event)
{
    const char *op = "augment_theta";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (!spread) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'spread' is NULL", op);
    graf_status st = graf_check_dense(ctx, u, op, "u");
    if (!st) st = graf_check_dense(ctx, theta, op, "theta");
    if (st) return st;
    if (u->ndim != 2 || u->shape[1] != GRAF_AUGMENT_PARAMS)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'u' must be [B, 8]", op);
    if (theta->ndim != 2 || theta->shape[0] != u->shape[0] || theta->shape[1] != GRAF_AUGMENT_PARAMS)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'theta' must be [%zu, 8] like 'u'", op,
                         u->shape[0]);
    if (theta->dtype != u->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'theta' dtype differs from 'u'", op);
    for (int k = 0; k < GRAF_AUGMENT_PARAMS; ++k)
        if (!(isfinite(spread[k]) && spread[k] >= 0))
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                             "%s: spread[%d] must be finite and >= 0, got %g", op, k, spread[k]);
    if (!(isfinite(coeff) && coeff >= 0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: coeff must be finite and >= 0, got %g",
                         op, coeff);

    graf_build_options o = graf_build_options_default();
    o.dtype = u->dtype;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "augment", &o, op, &k))) return st;
    graf_args a = {ctx, k, op, u->dtype, 0, GRAF_SUCCESS};
    const size_t B = u->shape[0];
    graf_arg_u64(&a, B);
    graf_arg_real(&a, coeff);
    for (int s = 0; s < GRAF_AUGMENT_PARAMS; ++s) graf_arg_real(&a, spread[s]);
    graf_arg_tensor(&a, u, NULL);
    graf_arg_tensor(&a, theta, NULL);
    if (a.st) return a.st;
    return graf_enqueue_1d(ctx, k, op, B, &o, event);
}

/* `count` elements of `esize` bytes at byte `offset` must lie inside buffer. */
static graf_status check_raw(graf_context *ctx, const char *op, const char *name, cl_mem buffer,
                             size_t offset, size_t count, size_t esize)
{
    if (!buffer) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: '%s' is NULL", op, name);
    if (offset % esize)
        return graf_fail(ctx, GRAF_ERROR_MISALIGNED, "%s: '%s' byte offset %zu is not a multiple of %zu",
                         op, name, offset, esize);
    if (count > (SIZE_MAX - offset) / esize)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: '%s' size overflows", op, name);
    size_t mem_size = 0;
    cl_int err = clGetMemObjectInfo(buffer, CL_MEM_SIZE, sizeof mem_size, &mem_size, NULL);
    if (err != CL_SUCCESS)
        return graf_fail(ctx, (graf_status)err, "%s: '%s' is not a valid cl_mem", op, name);
    if (offset + count * esize > mem_size)
        return graf_fail(ctx, GRAF_ERROR_BUFFER_TOO_SMALL,
                         "%s: '%s' needs bytes [%zu, %zu) but its buffer holds %zu", op, name, offset,
                         offset + count * esize, mem_size);
    return GRAF_SUCCESS;
}

/* 1 when two validated dense tensors share bytes of one buffer. */
/* Shared checks and launch; images are (buffer, element offset, nhwc) and,
 * for float images, their tensor (to test overlaps). */
static graf_status target(graf_context *ctx, const char *op, cl_mem images, cl_ulong images_elem_off,
                          const size_t nhwc[4], const graf_tensor *images_t, cl_mem indices,
                          size_t indices_offset, const graf_tensor *theta,
                          graf_augment_background background, const graf_tensor *rgb,
                          const graf_tensor *mask, cl_event *ev)
{
    graf_status st = graf_check_dense(ctx, theta, op, "theta");
    if (!st) st = graf_check_dense(ctx, rgb, op, "rgb");
    if (!st) st = graf_check_dense(ctx, mask, op, "mask");
    if (st) return st;
    const size_t N = nhwc[0], H = nhwc[1];
    if (nhwc[2] != H || nhwc[3] != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: 'images' must be [N, H, H, 4] (square RGB + mask), is [%zu, %zu, %zu, %zu]",
                         op, nhwc[0], nhwc[1], nhwc[2], nhwc[3]);
    if (theta->ndim != 2 || theta->shape[1] != GRAF_AUGMENT_PARAMS)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'theta' must be [B, 8]", op);
    const size_t B = theta->shape[0];
    if (rgb->ndim != 4 || rgb->shape[0] != B || rgb->shape[1] != 3 || rgb->shape[2] != rgb->shape[3] ||
        rgb->shape[2] < 1)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: 'rgb' must be [%zu, 3, S, S] with S >= 1 (B from 'theta')", op, B);
    const size_t S = rgb->shape[2];
    if (mask->ndim != 4 || mask->shape[0] != B || (mask->shape[1] != 1 && mask->shape[1] != 3) ||
        mask->shape[2] != S || mask->shape[3] != S)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'mask' must be [%zu, 1 or 3, %zu, %zu]",
                         op, B, S, S);
    if (rgb->dtype != theta->dtype || mask->dtype != theta->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'rgb' and 'mask' must have theta's dtype",
                         op);
    if (background != GRAF_AUGMENT_BLACK && background != GRAF_AUGMENT_WHITE)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: background %d is neither black (0) nor "
                         "white (1)", op, (int)background);
    if (indices) {
        if ((st = check_raw(ctx, op, "indices", indices, indices_offset, B, sizeof(cl_uint)))) return st;
    } else if (B > N) {
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: without 'indices' target b reads image b, but B=%zu > N=%zu", op, B, N);
    }
    const graf_tensor *outs[2] = {rgb, mask};
    const graf_tensor *ins[2] = {theta, images_t};
    if (graf_tensors_overlap(rgb, mask))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: 'rgb' overlaps 'mask'", op);
    for (int i = 0; i < 2; ++i)
        for (int j = 0; j < 2; ++j)
            if (ins[j] && graf_tensors_overlap(outs[i], ins[j]))
                return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: '%s' overlaps '%s'", op,
                                 i ? "mask" : "rgb", j ? "images" : "theta");

    graf_build_options o = graf_build_options_default();
    o.dtype = theta->dtype;
    cl_kernel k;
    if ((st = graf_get_kernel(ctx, "augment", &o, op, &k))) return st;
    graf_args a = {ctx, k, op, theta->dtype, 0, GRAF_SUCCESS};
    graf_arg_u64(&a, B);
    graf_arg_u64(&a, N);
    graf_arg_u64(&a, H);
    graf_arg_u64(&a, S);
    graf_arg_u64(&a, mask->shape[1]);
    graf_arg_u32(&a, (cl_uint)background);
    graf_arg_raw(&a, sizeof(cl_mem), &images);
    graf_arg_u64(&a, images_elem_off);
    /* A NULL cl_mem is a valid __global argument (OpenCL 1.2 §5.7.2); unread then. */
    graf_arg_raw(&a, sizeof(cl_mem), &indices);
    graf_arg_u64(&a, indices_offset / sizeof(cl_uint));
    graf_arg_u32(&a, indices != NULL);
    graf_arg_tensor(&a, theta, NULL);
    graf_arg_tensor(&a, rgb, NULL);
    graf_arg_tensor(&a, mask, NULL);
    if (a.st) return a.st;
    return graf_enqueue_1d(ctx, k, op, B * S * S, &o, ev);
}

graf_status graf_augment_target(graf_context *ctx, const graf_tensor *images, cl_mem indices,
                                size_t indices_offset, const graf_tensor *theta,
                                graf_augment_background background, const graf_tensor *rgb,
                                const graf_tensor *mask, cl_event *ev)
{
    const char *op = "augment_target";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_check_dense(ctx, images, op, "images");
    if (!st) st = graf_check_dense(ctx, theta, op, "theta");
    if (st) return st;
    if (images->ndim != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' must be [N, H, H, 4]", op);
    if (images->dtype != theta->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'images' dtype differs from 'theta'", op);
    for (int d = 0; d < 4; ++d)
        if (images->shape[d] < 1)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' has an empty dimension", op);
    return target(ctx, op, images->buffer, graf_tensor_elem_offset(images), images->shape, images,
                  indices, indices_offset, theta, background, rgb, mask, ev);
}

graf_status graf_augment_target_u8(graf_context *ctx, cl_mem images_buffer, size_t images_offset,
                                   const size_t nhwc[4], cl_mem indices, size_t indices_offset,
                                   const graf_tensor *theta, graf_augment_background background,
                                   const graf_tensor *rgb, const graf_tensor *mask, cl_event *ev)
{
    const char *op = "augment_target_u8";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (!nhwc) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'nhwc' is NULL", op);
    size_t count = 1;
    for (int d = 0; d < 4; ++d) {
        if (nhwc[d] < 1)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' has an empty dimension", op);
        if (count > SIZE_MAX / nhwc[d])
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: 'images' size overflows", op);
        count *= nhwc[d];
    }
    graf_status st = check_raw(ctx, op, "images", images_buffer, images_offset, count, 1);
    if (st) return st;
    return target(ctx, op, images_buffer, (cl_ulong)images_offset, nhwc, NULL, indices,
                  indices_offset, theta, background, rgb, mask, ev);
}
