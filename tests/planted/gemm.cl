/* planted/gemm.cl — a textbook __local-tiled GEMM, C[M,N] = A[M,K]·B[K,N]
 * (row-major, element offsets), and three planted bugs, one per -DPLANT=:
 *   0  correct (the control);
 *   1  edge-tile bound: the K loop runs K / TS tiles, rounded down, so the last,
 *      partial tile of K is dropped;
 *   2  out-of-bounds read: the A tile's guard is k <= K, so the last row reads
 *      one element past the end of A (into the oracle's poisoned guard band;
 *      every other row reads the next row's first element, times a zero);
 *   3  missing barrier between loading a tile and using it: invisible with a
 *      1×1 work-group, wrong at 8×8 and 16×16. The inner loop is unrolled:
 *      PoCL puts an implicit barrier into uniform loops, which hides this bug
 *      when the loop stays a loop (measured: plant 3 then passed at 8×8).
 * tests/test_harness.py checks each with the mlp tests' tolerance
 * (tests/test_mlp.py _tol). Work-group TS × TS, TS = GRAF_WG_X. */
#include "graf_common.clh"

#ifndef PLANT
#define PLANT 0
#endif
#define TS GRAF_WG_X

__kernel __attribute__((reqd_work_group_size(TS, TS, 1)))
void gemm_tiled(const uint M, const uint N, const uint K,
                __global const real *a, const ulong a_off,
                __global const real *b, const ulong b_off,
                __global real *c, const ulong c_off)
{
    __local real ta[TS][TS], tb[TS][TS];
    const uint lx = get_local_id(0), ly = get_local_id(1);
    const uint col = get_global_id(0), row = get_global_id(1);
    real acc = REAL_C(0.0);
#if PLANT == 1
    const uint tiles = K / TS; /* BUG */
#else
    const uint tiles = (K + TS - 1) / TS;
#endif
    for (uint t = 0; t < tiles; ++t) {
        const uint ka = t * TS + lx, kb = t * TS + ly;
#if PLANT == 2
        ta[ly][lx] = row < M && ka <= K ? a[a_off + (ulong)row * K + ka] : REAL_C(0.0); /* BUG */
#else
        ta[ly][lx] = row < M && ka < K ? a[a_off + (ulong)row * K + ka] : REAL_C(0.0);
#endif
        tb[ly][lx] = kb < K && col < N ? b[b_off + (ulong)kb * N + col] : REAL_C(0.0);
#if PLANT != 3 /* BUG when 3: no barrier */
        barrier(CLK_LOCAL_MEM_FENCE);
#endif
        _Pragma("unroll")
        for (uint j = 0; j < TS; ++j) acc = fma(ta[ly][j], tb[j][lx], acc);
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (row < M && col < N) c[c_off + (ulong)row * N + col] = acc;
}
