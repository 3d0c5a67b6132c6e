/* reduce.cl — sums.
 *
 * reduce_sum_partial: each work-group sums a contiguous run of `chunk`
 *   elements (strided by the group's work-items) and then the group's partial
 *   sums pairwise in __local memory; work-group g writes partial[g].
 *   Called twice by the host: n → groups partials → 1 value.
 * reduce_sum_rows: y[r] = sum_c x[r*cols + c], one work-item per row (the
 *   bias gradient of a [rows, cols] ᵀ layout, the per-image loss sum, ...).
 *
 * Pairwise summation keeps the error near log2(n)·eps·Σ|x| instead of n·eps.
 */
#include "graf_common.clh"

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void reduce_sum_partial(const ulong n, const ulong chunk,
                        __global const real *x, const ulong x_off,
                        __global real *partial, const ulong partial_off)
{
    __local real scratch[GRAF_WG_X];
    const size_t lid = get_local_id(0);
    const size_t group = get_group_id(0);
    const ulong begin = (ulong)group * chunk;
    const ulong end = min(begin + chunk, n);

    real acc = REAL_C(0.0);
    for (ulong k = begin + lid; k < end; k += GRAF_WG_X)
        acc += x[x_off + k];
    scratch[lid] = acc;
    barrier(CLK_LOCAL_MEM_FENCE);

    /* Halving with the odd one out carried: any work-group size, and for
     * powers of two exactly the classic tree. */
    for (uint width = GRAF_WG_X; width > 1;) {
        const uint upper = (width + 1) / 2;
        if (lid + upper < width) scratch[lid] += scratch[lid + upper];
        barrier(CLK_LOCAL_MEM_FENCE);
        width = upper;
    }
    if (lid == 0) partial[partial_off + group] = scratch[0];
}

__kernel void reduce_sum_rows(const ulong rows, const ulong cols,
                              __global const real *x, const ulong x_off,
                              __global real *y, const ulong y_off)
{
    const size_t r = get_global_id(0);
    if (r >= rows) return;
    __global const real *row = x + x_off + (ulong)r * cols;
    /* Pairs then blocks of 8: cheap partial pairwise summation. */
    real total = REAL_C(0.0);
    ulong c = 0;
    for (; c + 8 <= cols; c += 8) {
        const real a = (row[c] + row[c + 1]) + (row[c + 2] + row[c + 3]);
        const real b = (row[c + 4] + row[c + 5]) + (row[c + 6] + row[c + 7]);
        total += a + b;
    }
    for (; c < cols; ++c) total += row[c];
    y[y_off + r] = total;
}
