/* tensor.c — descriptors of buffer views, checked before any enqueue. */
#include "internal.h"

#include <string.h>

graf_tensor graf_tensor_1d(cl_mem buffer, size_t offset, graf_dtype dtype, size_t n)
{
    graf_tensor t;
    memset(&t, 0, sizeof t);
    t.buffer = buffer;
    t.offset = offset;
    t.dtype = dtype;
    t.ndim = 1;
    t.shape[0] = n;
    return t;
}

graf_tensor graf_tensor_2d(cl_mem buffer, size_t offset, graf_dtype dtype, size_t rows, size_t cols)
{
    graf_tensor t = graf_tensor_1d(buffer, offset, dtype, rows);
    t.ndim = 2;
    t.shape[1] = cols;
    return t;
}

static int all_strides_zero(const graf_tensor *t)
{
    for (int d = 0; d < t->ndim; ++d)
        if (t->strides[d] != 0) return 0;
    return 1;
}

size_t graf_tensor_numel(const graf_tensor *t)
{
    if (!t) return 0;
    size_t n = 1;
    for (int d = 0; d < t->ndim && d < GRAF_MAX_DIMS; ++d) n *= t->shape[d];
    return n;
}

int graf_tensor_is_contiguous(const graf_tensor *t)
{
    if (!t) return 0;
    if (all_strides_zero(t)) return 1;
    ptrdiff_t expect = 1;
    for (int d = t->ndim - 1; d >= 0; --d) {
        if (t->shape[d] != 1 && t->strides[d] != expect) return 0;
        expect *= (ptrdiff_t)t->shape[d];
    }
    return 1;
}

graf_status graf_tensor_validate(graf_context *ctx, const graf_tensor *t, const char *name)
{
    if (!name) name = "tensor";
    if (!t) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "tensor '%s' is NULL", name);
    if (!t->buffer)
        return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "tensor '%s' has no cl_mem", name);
    size_t esize = graf_dtype_size(t->dtype);
    if (!esize)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "tensor '%s': unknown dtype %d", name,
                         (int)t->dtype);
    if (t->ndim < 0 || t->ndim > GRAF_MAX_DIMS)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "tensor '%s': ndim %d not in 0..%d", name,
                         t->ndim, GRAF_MAX_DIMS);
    if (t->offset % esize)
        return graf_fail(ctx, GRAF_ERROR_MISALIGNED,
                         "tensor '%s': byte offset %zu is not a multiple of %zu", name, t->offset,
                         esize);

    /* Largest element index addressed, with every product checked. */
    int dense = all_strides_zero(t);
    size_t numel = 1, last = 0, span = 1;
    for (int d = t->ndim - 1; d >= 0; --d) {
        size_t extent = t->shape[d];
        if (extent == 0) numel = 0;
        else if (numel && numel > SIZE_MAX / extent)
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': element count overflows",
                             name);
        else numel *= extent;
        size_t stride;
        if (dense) {
            stride = span;
            if (extent && span > SIZE_MAX / extent)
                return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': size overflows", name);
            span *= extent ? extent : 1;
        } else {
            if (t->strides[d] < 0)
                return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                                 "tensor '%s': negative stride in dim %d", name, d);
            stride = (size_t)t->strides[d];
        }
        if (extent > 1) {
            if (stride && extent - 1 > SIZE_MAX / stride)
                return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': extent overflows",
                                 name);
            size_t reach = (extent - 1) * stride;
            if (last > SIZE_MAX - reach)
                return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': extent overflows",
                                 name);
            last += reach;
        }
    }
    if (numel == 0) return GRAF_SUCCESS; /* nothing is addressed */

    if (last >= SIZE_MAX / esize - 1)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': byte size overflows", name);
    size_t bytes = (last + 1) * esize;
    if (t->offset > SIZE_MAX - bytes)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "tensor '%s': offset + size overflows", name);

    size_t mem_size = 0;
    cl_int err = clGetMemObjectInfo(t->buffer, CL_MEM_SIZE, sizeof mem_size, &mem_size, NULL);
    if (err != CL_SUCCESS)
        return graf_fail(ctx, (graf_status)err, "tensor '%s': not a valid cl_mem", name);
    if (t->offset + bytes > mem_size)
        return graf_fail(ctx, GRAF_ERROR_BUFFER_TOO_SMALL,
                         "tensor '%s': needs bytes [%zu, %zu) but its buffer holds %zu", name,
                         t->offset, t->offset + bytes, mem_size);
    return GRAF_SUCCESS;
}

cl_ulong graf_tensor_elem_offset(const graf_tensor *t)
{
    return (cl_ulong)(t->offset / graf_dtype_size(t->dtype));
}

size_t graf_round_up(size_t n, size_t m)
{
    size_t r = n % m;
    if (r == 0) return n;
    if (n > SIZE_MAX - (m - r)) return 0;
    return n + (m - r);
}
