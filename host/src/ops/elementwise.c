#include "elementwise.h"

graf_status graf_ew_launch(graf_context *ctx, const graf_ew_call *c, cl_event *event)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", c->kernel);
    size_t n = 0;
    graf_dtype dtype = GRAF_DTYPE_FLOAT32;
    for (int i = 0; i < c->n_tensors; ++i) {
        const graf_tensor *t = c->tensors[i];
        graf_status st = graf_tensor_validate(ctx, t, c->names[i]);
        if (st != GRAF_SUCCESS) return st;
        if (!graf_tensor_is_contiguous(t))
            return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense",
                             c->kernel, c->names[i]);
        if (i == 0) {
            n = graf_tensor_numel(t);
            dtype = t->dtype;
        } else if (graf_tensor_numel(t) != n) {
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                             "%s: tensor '%s' has %zu elements, '%s' has %zu", c->kernel,
                             c->names[i], graf_tensor_numel(t), c->names[0], n);
        } else if (t->dtype != dtype) {
            return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from '%s'",
                             c->kernel, c->names[i], c->names[0]);
        }
    }

    graf_build_options o = graf_build_options_default();
    o.dtype = dtype;
    cl_kernel k;
    graf_status st = graf_get_kernel(ctx, c->family, &o, c->kernel, &k);
    if (st != GRAF_SUCCESS) return st;

    cl_uint arg = 0;
    cl_ulong n64 = (cl_ulong)n;
    st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof n64, &n64);
    for (int s = 0; s < c->n_scalars && st == GRAF_SUCCESS; ++s) {
        if (dtype == GRAF_DTYPE_FLOAT64) {
            cl_double v = c->scalars[s];
            st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof v, &v);
        } else {
            cl_float v = (cl_float)c->scalars[s];
            st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof v, &v);
        }
    }
    for (int i = 0; i < c->n_tensors && st == GRAF_SUCCESS; ++i) {
        cl_ulong off = graf_tensor_elem_offset(c->tensors[i]);
        st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof(cl_mem), &c->tensors[i]->buffer);
        if (st == GRAF_SUCCESS) st = graf_set_arg(ctx, k, c->kernel, arg++, sizeof off, &off);
    }
    if (st != GRAF_SUCCESS) return st;

    size_t local = o.wg_x;
    size_t global = graf_round_up(n, local);
    if (n && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", c->kernel);
    return graf_enqueue(ctx, k, c->kernel, 1, &global, &local, event);
}
