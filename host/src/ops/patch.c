/* patch.c — host wrappers of kernels/patch.cl. */
#include "../internal.h"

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

/* Shared checks and launch; images are described by (buffer, element
 * offset, nhwc) whatever their element type. */
static graf_status extract(graf_context *ctx, const char *name, cl_mem images,
                           cl_ulong images_elem_offset, const size_t nhwc[4],
                           const graf_tensor *params, cl_mem indices, size_t indices_offset,
                           const graf_tensor *out, cl_event *ev)
{
    graf_status st = graf_check_dense(ctx, params, name, "params");
    if (!st) st = graf_check_dense(ctx, out, name, "out");
    if (st) return st;
    size_t N = nhwc[0], H = nhwc[1], W = nhwc[2], C = nhwc[3];
    if (params->ndim != 2 || params->shape[1] != 3)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'params' must be [B, 3]", name);
    size_t B = params->shape[0];
    if (out->ndim != 4 || out->shape[0] != B || out->shape[1] != C ||
        out->shape[2] != out->shape[3] || out->shape[2] < 1)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: 'out' must be [%zu, %zu, K, K] with K >= 1 (B from 'params', C from "
                         "'images')", name, B, C);
    if (out->dtype != params->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'out' dtype differs from 'params'", name);
    if (indices) {
        st = check_raw(ctx, name, "indices", indices, indices_offset, B, sizeof(cl_uint));
        if (st) return st;
    } else if (B > N) {
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: without 'indices' patch b reads image b, but B=%zu > N=%zu", name, B, N);
    }
    size_t K = out->shape[2];

    graf_build_options o = graf_build_options_default();
    o.dtype = params->dtype;
    cl_kernel k;
    st = graf_get_kernel(ctx, "patch", &o, name, &k);
    if (st) return st;
    const cl_ulong sizes[6] = {B, N, H, W, C, K};
    cl_uint arg = 0;
    for (int i = 0; i < 6 && !st; ++i) st = graf_set_arg(ctx, k, name, arg++, sizeof sizes[i], &sizes[i]);
    cl_ulong po = graf_tensor_elem_offset(params), oo = graf_tensor_elem_offset(out);
    cl_ulong io = indices_offset / sizeof(cl_uint);
    cl_uint use = indices != NULL;
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &images);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof images_elem_offset, &images_elem_offset);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &params->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof po, &po);
    /* A NULL cl_mem is a valid __global argument (OpenCL 1.2 §5.7.2); unread then. */
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &indices);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof io, &io);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof use, &use);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &out->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof oo, &oo);
    if (st) return st;
    size_t n = graf_tensor_numel(out);
    size_t local = o.wg_x, global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", name);
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}

graf_status graf_patch_extract(graf_context *ctx, const graf_tensor *images,
                               const graf_tensor *params, cl_mem indices, size_t indices_offset,
                               const graf_tensor *out, cl_event *ev)
{
    const char *name = "patch_extract";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    graf_status st = graf_check_dense(ctx, images, name, "images");
    if (!st) st = graf_check_dense(ctx, params, name, "params");
    if (st) return st;
    if (images->ndim != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' must be [N, H, W, C]", name);
    if (images->dtype != params->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'images' dtype differs from 'params'",
                         name);
    for (int d = 0; d < 4; ++d)
        if (images->shape[d] < 1)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' has an empty dimension",
                             name);
    return extract(ctx, name, images->buffer, graf_tensor_elem_offset(images), images->shape, params,
                   indices, indices_offset, out, ev);
}

graf_status graf_patch_extract_u8(graf_context *ctx, cl_mem images_buffer, size_t images_offset,
                                  const size_t nhwc[4], const graf_tensor *params, cl_mem indices,
                                  size_t indices_offset, const graf_tensor *out, cl_event *ev)
{
    const char *name = "patch_extract_u8";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    if (!nhwc) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'nhwc' is NULL", name);
    size_t count = 1;
    for (int d = 0; d < 4; ++d) {
        if (nhwc[d] < 1)
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'images' has an empty dimension",
                             name);
        if (count > SIZE_MAX / nhwc[d])
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: 'images' size overflows", name);
        count *= nhwc[d];
    }
    graf_status st = check_raw(ctx, name, "images", images_buffer, images_offset, count, 1);
    if (st) return st;
    return extract(ctx, name, images_buffer, (cl_ulong)images_offset, nhwc, params, indices,
                   indices_offset, out, ev);
}
