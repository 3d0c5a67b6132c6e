/* launch.c — the steps every op shares: find the kernel, set arguments,
 * enqueue, each failure named after the kernel it happened in. */
#include "internal.h"

graf_status graf_get_kernel(graf_context *ctx, const char *family, const graf_build_options *o,
                            const char *kernel_name, cl_kernel *out)
{
    graf_program *p = NULL;
    graf_status st = graf_program_get(ctx, family, o, &p);
    if (st != GRAF_SUCCESS) return st;
    return graf_program_kernel(p, kernel_name, out);
}

graf_status graf_set_arg(graf_context *ctx, cl_kernel k, const char *kname, cl_uint index,
                         size_t size, const void *value)
{
    cl_int err = clSetKernelArg(k, index, size, value);
    if (err != CL_SUCCESS)
        return graf_fail(ctx, (graf_status)err, "kernel '%s': setting argument %u", kname, index);
    return GRAF_SUCCESS;
}

graf_status graf_enqueue(graf_context *ctx, cl_kernel k, const char *kname, cl_uint dims,
                         const size_t *global, const size_t *local, cl_event *event)
{
    for (cl_uint d = 0; d < dims; ++d)
        if (global[d] == 0) { /* nothing to do: an empty tensor */
            if (event) {
                cl_int err = clEnqueueMarkerWithWaitList(ctx->queue, 0, NULL, event);
                if (err != CL_SUCCESS) return graf_fail(ctx, (graf_status)err, "marker");
            }
            return GRAF_SUCCESS;
        }
    cl_int err = clEnqueueNDRangeKernel(ctx->queue, k, dims, NULL, global, local, 0, NULL, event);
    if (err != CL_SUCCESS)
        return graf_fail(ctx, (graf_status)err, "kernel '%s': enqueue", kname);
    return GRAF_SUCCESS;
}

graf_status graf_set_real_arg(graf_context *ctx, cl_kernel k, const char *kname, cl_uint index,
                              graf_dtype dtype, double value)
{
    if (dtype == GRAF_DTYPE_FLOAT64) {
        cl_double d = value;
        return graf_set_arg(ctx, k, kname, index, sizeof d, &d);
    }
    cl_float f = (cl_float)value;
    return graf_set_arg(ctx, k, kname, index, sizeof f, &f);
}

graf_status graf_set_tensor_arg(graf_context *ctx, cl_kernel k, const char *kname, cl_uint index,
                                const graf_tensor *t)
{
    cl_ulong off = graf_tensor_elem_offset(t);
    graf_status st = graf_set_arg(ctx, k, kname, index, sizeof(cl_mem), &t->buffer);
    return st ? st : graf_set_arg(ctx, k, kname, index + 1, sizeof off, &off);
}

graf_status graf_enqueue_1d(graf_context *ctx, cl_kernel k, const char *kname, size_t n,
                            const graf_build_options *o, cl_event *event)
{
    size_t local = o->wg_x ? o->wg_x : 64, global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", kname);
    return graf_enqueue(ctx, k, kname, 1, &global, &local, event);
}

graf_status graf_check_dense(graf_context *ctx, const graf_tensor *t, const char *op, const char *name)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    return GRAF_SUCCESS;
}

void graf_arg_raw(graf_args *a, size_t size, const void *v)
{
    if (!a->st) a->st = graf_set_arg(a->ctx, a->k, a->name, a->i++, size, v);
}
void graf_arg_u64(graf_args *a, cl_ulong v) { graf_arg_raw(a, sizeof v, &v); }
void graf_arg_u32(graf_args *a, cl_uint v) { graf_arg_raw(a, sizeof v, &v); }
void graf_arg_i32(graf_args *a, cl_int v) { graf_arg_raw(a, sizeof v, &v); }

void graf_arg_real(graf_args *a, double v)
{
    cl_float f = (cl_float)v;
    if (a->dtype == GRAF_DTYPE_FLOAT64) graf_arg_raw(a, sizeof v, &v);
    else graf_arg_raw(a, sizeof f, &f);
}

void graf_arg_tensor(graf_args *a, const graf_tensor *t, const graf_tensor *stand_in)
{
    const graf_tensor *u = t ? t : stand_in;
    graf_arg_raw(a, sizeof(cl_mem), &u->buffer);
    graf_arg_u64(a, t ? graf_tensor_elem_offset(t) : 0);
}
