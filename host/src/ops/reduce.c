/* reduce.c — host wrappers of kernels/reduce.cl. */
#include "../internal.h"

/* Work-group size of reduce_sum_partial; a power of two. */
#define REDUCE_WG 64u
/* Elements summed by one work-group in the first pass. */
#define REDUCE_CHUNK 4096u

size_t graf_reduce_sum_scratch_elements(size_t n)
{
    size_t groups = n / REDUCE_CHUNK + (n % REDUCE_CHUNK != 0);
    return groups ? groups : 1;
}

/* One pass: groups of REDUCE_WG items each sum `chunk` elements of x. */
static graf_status partial_pass(graf_context *ctx, cl_kernel k, const graf_tensor *x, size_t n,
                                size_t chunk, const graf_tensor *out, cl_event *ev)
{
    const char *name = "reduce_sum_partial";
    cl_ulong n64 = n, chunk64 = chunk;
    cl_ulong xo = graf_tensor_elem_offset(x), oo = graf_tensor_elem_offset(out);
    graf_status st = graf_set_arg(ctx, k, name, 0, sizeof n64, &n64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof chunk64, &chunk64);
    if (!st) st = graf_set_arg(ctx, k, name, 2, sizeof(cl_mem), &x->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, 3, sizeof xo, &xo);
    if (!st) st = graf_set_arg(ctx, k, name, 4, sizeof(cl_mem), &out->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, 5, sizeof oo, &oo);
    if (st) return st;
    size_t groups = n / chunk + (n % chunk != 0);
    if (!groups) groups = 1; /* n == 0 still writes 0 */
    size_t local = REDUCE_WG, global = groups * REDUCE_WG;
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}

graf_status graf_reduce_sum(graf_context *ctx, const graf_tensor *x, const graf_tensor *scratch,
                            const graf_tensor *y, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "reduce_sum: context is NULL");
    graf_status st = graf_check_dense(ctx, x, "reduce_sum", "x");
    if (!st) st = graf_check_dense(ctx, scratch, "reduce_sum", "scratch");
    if (!st) st = graf_check_dense(ctx, y, "reduce_sum", "y");
    if (st) return st;
    size_t n = graf_tensor_numel(x);
    size_t groups = graf_reduce_sum_scratch_elements(n);
    if (graf_tensor_numel(y) != 1)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "reduce_sum: y must hold 1 element, has %zu",
                         graf_tensor_numel(y));
    if (graf_tensor_numel(scratch) < groups)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "reduce_sum: scratch needs %zu elements for n=%zu, has %zu", groups, n,
                         graf_tensor_numel(scratch));
    if (scratch->dtype != x->dtype || y->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "reduce_sum: x, scratch, y dtypes differ");

    graf_build_options o = graf_build_options_default();
    o.dtype = x->dtype;
    o.wg_x = REDUCE_WG;
    cl_kernel k;
    st = graf_get_kernel(ctx, "reduce", &o, "reduce_sum_partial", &k);
    if (st) return st;
    st = partial_pass(ctx, k, x, n, REDUCE_CHUNK, scratch, NULL);
    if (st) return st;
    /* Second pass: one group sums the partials (groups ≤ n/4096 + 1). */
    return partial_pass(ctx, k, scratch, groups, groups, y, ev);
}

graf_status graf_reduce_sum_rows(graf_context *ctx, const graf_tensor *x, const graf_tensor *y,
                                 cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "reduce_sum_rows: context is NULL");
    graf_status st = graf_check_dense(ctx, x, "reduce_sum_rows", "x");
    if (!st) st = graf_check_dense(ctx, y, "reduce_sum_rows", "y");
    if (st) return st;
    if (x->ndim != 2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "reduce_sum_rows: x must be 2-D, is %d-D",
                         x->ndim);
    size_t rows = x->shape[0], cols = x->shape[1];
    if (graf_tensor_numel(y) != rows)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "reduce_sum_rows: y has %zu elements, x %zu rows",
                         graf_tensor_numel(y), rows);
    if (y->dtype != x->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "reduce_sum_rows: x and y dtypes differ");

    graf_build_options o = graf_build_options_default();
    o.dtype = x->dtype;
    const char *name = "reduce_sum_rows";
    cl_kernel k;
    st = graf_get_kernel(ctx, "reduce", &o, name, &k);
    if (st) return st;
    cl_ulong r64 = rows, c64 = cols, xo = graf_tensor_elem_offset(x), yo = graf_tensor_elem_offset(y);
    st = graf_set_arg(ctx, k, name, 0, sizeof r64, &r64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof c64, &c64);
    if (!st) st = graf_set_arg(ctx, k, name, 2, sizeof(cl_mem), &x->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, 3, sizeof xo, &xo);
    if (!st) st = graf_set_arg(ctx, k, name, 4, sizeof(cl_mem), &y->buffer);
    if (!st) st = graf_set_arg(ctx, k, name, 5, sizeof yo, &yo);
    if (st) return st;
    size_t local = o.wg_x, global = graf_round_up(rows, local);
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}
