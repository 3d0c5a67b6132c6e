/* encoding.c — host wrapper of kernels/encoding.cl. */
#include "../internal.h"

#define POSENC_MAX_FREQS 64u

/* Validates a 2-D [rows, cols] tensor whose rows are contiguous and do not
 * overlap, and gives its row stride in elements. */
static graf_status rows_of(graf_context *ctx, const graf_tensor *t, const char *name,
                           size_t rows, size_t cols, cl_ulong *stride)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (t->ndim != 2 || t->shape[0] != rows || t->shape[1] != cols)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "posenc_forward: '%s' must be [%zu, %zu], is %d-D [%zu, %zu]", name, rows,
                         cols, t->ndim, t->ndim > 0 ? t->shape[0] : 0,
                         t->ndim > 1 ? t->shape[1] : 0);
    if (graf_tensor_is_contiguous(t)) {
        *stride = cols;
        return GRAF_SUCCESS;
    }
    if ((t->strides[1] != 1 && cols > 1) || (rows > 1 && t->strides[0] < (ptrdiff_t)cols))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS,
                         "posenc_forward: '%s' needs contiguous, non-overlapping rows "
                         "(strides {>= %zu, 1}), has {%td, %td}",
                         name, cols, t->strides[0], t->strides[1]);
    *stride = rows > 1 ? (cl_ulong)t->strides[0] : cols;
    return GRAF_SUCCESS;
}

graf_status graf_posenc_forward(graf_context *ctx, const graf_build_options *options,
                                unsigned n_freqs, const graf_tensor *x, const graf_tensor *out,
                                cl_event *ev)
{
    const char *name = "posenc_forward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    if (!x) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor 'x' is NULL", name);
    if (!out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor 'out' is NULL", name);
    if (n_freqs > POSENC_MAX_FREQS)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: n_freqs must be <= %u, got %u",
                         name, POSENC_MAX_FREQS, n_freqs);
    if (x->ndim != 2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'x' must be [M, 3], is %d-D", name,
                         x->ndim);
    const size_t m = x->shape[0], width = 3 + 6 * (size_t)n_freqs;
    cl_ulong x_stride, out_stride;
    graf_status st = rows_of(ctx, x, "x", m, 3, &x_stride);
    if (!st) st = rows_of(ctx, out, "out", m, width, &out_stride);
    if (st) return st;
    if (out->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'out' dtype differs from 'x'", name);

    graf_build_options o = options ? *options : graf_build_options_default();
    o.dtype = x->dtype;
    o.features = 0; /* none applies: one program whatever the caller's features */
    if (!o.wg_x) o.wg_x = 64;
    cl_kernel k;
    st = graf_get_kernel(ctx, "encoding", &o, name, &k);
    if (st) return st;

    cl_ulong m64 = m, x_off = graf_tensor_elem_offset(x), out_off = graf_tensor_elem_offset(out);
    cl_uint nf = n_freqs, arg = 0;
    st = graf_set_arg(ctx, k, name, arg++, sizeof m64, &m64);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof nf, &nf);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &x->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof x_off, &x_off);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof x_stride, &x_stride);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof(cl_mem), &out->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof out_off, &out_off);
    if (!st) st = graf_set_arg(ctx, k, name, arg++, sizeof out_stride, &out_stride);
    if (st) return st;
    size_t local = o.wg_x, global = graf_round_up(m, local);
    if (m && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", name);
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}
