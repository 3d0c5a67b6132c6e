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
