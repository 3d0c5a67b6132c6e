/* mlp.cl — batched fully connected layers: forward, input gradient, weight
 * gradient. The conditional radiance field's MLP is a chain of these.
 *
 * All three are one register-blocked GEMM core, C[r, p] = Σ_q A(r, q)·B[q, p]:
 *   linear_forward          r = row m, q = k, p = n:  A = X,   B = Wt [K, N] = Wᵀ
 *   linear_backward_input   r = row m, q = n, p = k:  A = G,   B = W  [N, K]
 *   linear_backward_weight  r = k,     q = m, p = n:  A = Xᵀ,  B = G  [M, N]
 *                           (dWᵀ per chunk of rows; a second kernel sums the
 *                           chunks in order and transposes into dW)
 * Each work-item owns a GRAF_TILE_M × GRAF_TILE_N block of C in registers and
 * runs the q loop: per q it loads GRAF_TILE_N/VW contiguous vectors of B and
 * broadcasts GRAF_TILE_M scalars of A (an outer-product update, the K loop
 * innermost over contiguous B rows). Explicit vector types make the code
 * independent of PoCL's work-item-loop vectoriser (which vectorises across
 * work-items and would keep the accumulators in memory); every tile loop is
 * unrolled so the accumulators live in registers. B rows must be contiguous
 * runs of C's columns, hence the forward's transposed weight (made by
 * linear_transpose once per weight update; packing B panels measured no gain).
 * Every output element is one fma chain over q in increasing order, so results
 * do not depend on the tile or work-group settings, bit for bit.
 *
 * Work-items: dim 0 = column tiles of C (fastest in PoCL's work-item loop, so
 * consecutive work-items reuse the same A rows from L1), dim 1 = row tiles;
 * linear_backward_weight adds dim 2 = chunk of rows of M and walks its chunk
 * in barrier-synchronised blocks, so that a work-group covering the whole
 * [K, N] output reads each block of X and G from L2 (2-3× faster than each
 * work-item streaming its whole chunk). Partial tiles at the right edge gather
 * B with clamped column indices and store only valid columns; rows past the
 * end read the last row (valid memory) and store nothing. No __local, no
 * atomics.
 *
 * Tensors are (buffer, element offset[, leading dimension]); row strides
 * allow column slices of wider buffers. Flags (MLP_* below) select optional
 * terms at run time; each is a uniform branch outside the inner loops, or a
 * compile-time specialisation through an always-inline helper.
 */
#include "graf_common.clh"

#ifndef GRAF_TILE_M
#define GRAF_TILE_M 8
#endif
#ifndef GRAF_TILE_N
#if GRAF_DTYPE == 1
#define GRAF_TILE_N 16
#else
#define GRAF_TILE_N 32
#endif
#endif

#define MLP_ACCUMULATE 1u /* C += …  instead of C = …                   */
#define MLP_RELU 2u       /* forward: ReLU; backward: mask G by Y > 0     */
#define MLP_BIAS 4u       /* b[N] present (forward) / db wanted           */
#define MLP_IMG_BIAS 8u   /* img_bias[B, N] present / d_img_bias wanted   */
#define MLP_MASK_OUT 16u  /* backward input: zero dX where XM <= 0        */

/* q steps per trip of the GEMM core's inner loop (1 or 2). */
#ifndef MLP_Q_UNROLL
#define MLP_Q_UNROLL 2
#endif

/* Rows per barrier-synchronised block of linear_backward_weight. */
#ifndef MLP_DW_BLOCK
#define MLP_DW_BLOCK 256
#endif

#define TM GRAF_TILE_M
#define TN GRAF_TILE_N

/* Vector width: the widest of 16/8/4/2/1 that divides TILE_N (16 floats or
 * 8 doubles = one AVX-512 register). */
#if GRAF_DTYPE == 1
#define MLP_VMAX 8
#define MLP_BASE double
#else
#define MLP_VMAX 16
#define MLP_BASE float
#endif
#if TN % 16 == 0 && MLP_VMAX >= 16
#define VW 16
#elif TN % 8 == 0
#define VW 8
#elif TN % 4 == 0
#define VW 4
#elif TN % 2 == 0
#define VW 2
#else
#define VW 1
#endif
#define TNV (TN / VW)

#define MLP_CAT2(a, b) a##b
#define MLP_CAT(a, b) MLP_CAT2(a, b)
#if VW == 1
typedef real realv;
#define VLOAD(p) (*(p))
#define VSTORE(v, p) (*(p) = (v))
#else
typedef MLP_CAT(MLP_BASE, VW) realv;
#define VLOAD(p) MLP_CAT(vload, VW)(0, p)
#define VSTORE(v, p) MLP_CAT(vstore, VW)(v, 0, p)
#endif

#define MLP_INLINE inline __attribute__((always_inline))
#define ZERO REAL_C(0.0)

/* VW elements of row p starting at column c0, columns clamped to cmax. */
MLP_INLINE realv mlp_gather(__global const real *p, const ulong c0, const ulong cmax)
{
    real t[VW];
    _Pragma("unroll")
    for (int e = 0; e < VW; ++e) t[e] = p[min(c0 + (ulong)e, cmax)];
    return VLOAD(t);
}

MLP_INLINE realv mlp_load_b(__global const real *p, const ulong c0, const ulong cmax,
                            const int full)
{
    return full ? VLOAD(p + c0) : mlp_gather(p, c0, cmax);
}

/* acc[i][j] += Σ_q A(i, q) · B[q, j-th vector], q = 0 … Q-1.
 *   a[i]       points at A(row i, 0); A(i, q) = a[i][q·a_cs]; with a_unit the
 *              rows are consecutive elements, a[i] = a[0] + i (one pointer:
 *              fewer registers, broadcasts at constant offsets)
 *   am[i]      the same for the ReLU mask of A (a_masked): A = 0 where am <= 0
 *   b, bm      B row 0 at the tile's first column; row step ldb / ldbm
 *   full       all TN columns valid; else clamp columns to cmax (relative)
 * a_masked, b_masked and full are literal constants at every call site, so
 * each call compiles to its own loop without branches. */
MLP_INLINE void mlp_update(realv acc[TM][TNV], __global const real *a[TM], const ulong a_cs,
                           __global const real *am[TM], const ulong am_cs, const int a_masked,
                           __global const real *b, const ulong ldb, __global const real *bm,
                           const ulong ldbm, const int b_masked, const ulong Q, const int full,
                           const ulong cmax, const int a_unit)
{
    ulong qa = 0, qam = 0;
    __global const real *a0 = a[0];
    /* One q step: load the B vectors (masked), broadcast each A scalar (masked),
     * fma into the tile, advance. */
#define MLP_STEP()                                                                     \
    do {                                                                               \
        realv bv[TNV];                                                                 \
        _Pragma("unroll") for (int j = 0; j < TNV; ++j)                                \
        {                                                                              \
            realv v = mlp_load_b(b, (ulong)j * VW, cmax, full);                        \
            if (b_masked) {                                                            \
                const realv mv = mlp_load_b(bm, (ulong)j * VW, cmax, full);            \
                v = (mv <= (realv)ZERO) ? (realv)ZERO : v;                             \
            }                                                                          \
            bv[j] = v;                                                                 \
        }                                                                              \
        _Pragma("unroll") for (int i = 0; i < TM; ++i)                                 \
        {                                                                              \
            real s = a_unit ? a0[qa + i] : a[i][qa];                                   \
            if (a_masked) s = am[i][qam] <= ZERO ? ZERO : s;                           \
            const realv sv = (realv)s;                                                 \
            _Pragma("unroll") for (int j = 0; j < TNV; ++j) acc[i][j] =                \
                fma(sv, bv[j], acc[i][j]);                                             \
        }                                                                              \
        qa += a_cs;                                                                    \
        qam += am_cs;                                                                  \
        b += ldb;                                                                      \
        if (b_masked) bm += ldbm;                                                      \
    } while (0)
    /* Unrolled by hand (clang's unroll pragma fails on some of the inlined
     * copies): two steps per trip let the scheduler overlap the next loads
     * with this step's fmas, measured ~10 % on the forward. */
    ulong q = 0;
#if MLP_Q_UNROLL >= 2
    for (; q + 2 <= Q; q += 2) {
        MLP_STEP();
        MLP_STEP();
    }
#endif
    for (; q < Q; ++q) MLP_STEP();
#undef MLP_STEP
}

/* The specialisations of the column-edge and A-mask flags forward and
 * backward_input pick from with uniform branches. */
MLP_INLINE void mlp_update_any(realv acc[TM][TNV], __global const real *a[TM], const ulong a_cs,
                               __global const real *am[TM], const ulong am_cs, const int a_masked,
                               __global const real *b, const ulong ldb, const ulong Q,
                               const int full, const ulong cmax)
{
    if (full) {
        if (a_masked) mlp_update(acc, a, a_cs, am, am_cs, 1, b, ldb, b, 0, 0, Q, 1, cmax, 0);
        else mlp_update(acc, a, a_cs, am, am_cs, 0, b, ldb, b, 0, 0, Q, 1, cmax, 0);
    } else {
        if (a_masked) mlp_update(acc, a, a_cs, am, am_cs, 1, b, ldb, b, 0, 0, Q, 0, cmax, 0);
        else mlp_update(acc, a, a_cs, am, am_cs, 0, b, ldb, b, 0, 0, Q, 0, cmax, 0);
    }
}

MLP_INLINE void mlp_zero(realv acc[TM][TNV])
{
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i)
        _Pragma("unroll")
        for (int j = 0; j < TNV; ++j) acc[i][j] = (realv)ZERO;
}

/* Row of C (c points at the tile's first column) ← v, or += when accumulate;
 * then ReLU (relu) or zero where mk <= 0 (masked; mk points like c into the
 * mask tensor). Only columns ≤ cmax when not full. */
MLP_INLINE void mlp_store_row(__global real *c, const realv v[TNV], const int full,
                              const ulong cmax, const int accumulate, const int relu,
                              __global const real *mk, const int masked)
{
    _Pragma("unroll")
    for (int j = 0; j < TNV; ++j) {
        const ulong c0 = (ulong)j * VW;
        realv t = v[j];
        if (full) {
            if (accumulate) t += VLOAD(c + c0);
            if (relu) t = (t < (realv)ZERO) ? (realv)ZERO : t;
            if (masked) t = (VLOAD(mk + c0) <= (realv)ZERO) ? (realv)ZERO : t;
            VSTORE(t, c + c0);
        } else if (c0 <= cmax) {
            real e[VW];
            VSTORE(t, e);
            _Pragma("unroll")
            for (int k = 0; k < VW; ++k) {
                if (c0 + k > cmax) break;
                real r = e[k];
                if (accumulate) r += c[c0 + k];
                if (relu) r = r < ZERO ? ZERO : r;
                if (masked) r = mk[c0 + k] <= ZERO ? ZERO : r;
                c[c0 + k] = r;
            }
        }
    }
}

/* ------------------------------------------------------------------------
 * Y[m, n] = act(acc_term + Σ_k X[m, k]·Wt[k, n] + b[n] + img_bias[m / rows_per_image, n])
 * acc_term = Y_old[m, n] with MLP_ACCUMULATE, else 0; act = ReLU with
 * MLP_RELU (applied to the whole sum). Summation order: the dot product
 * over k, then + b, then + img_bias, then + Y_old.
 */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, GRAF_WG_Y, 1)))
void linear_forward(const ulong M, const ulong N, const ulong K, const uint flags,
                    __global const real *x, const ulong x_off, const ulong ldx,
                    __global const real *wt, const ulong wt_off, const ulong ldwt,
                    __global const real *b, const ulong b_off,
                    __global const real *ib, const ulong ib_off, const ulong ldib,
                    const ulong rows_per_image,
                    __global real *y, const ulong y_off, const ulong ldy)
{
    const ulong p0 = get_global_id(0) * (ulong)TN;
    const ulong m0 = get_global_id(1) * (ulong)TM;
    if (p0 >= N || m0 >= M) return;
    const int full = p0 + TN <= N;
    const ulong cmax = N - 1 - p0;

    __global const real *a[TM];
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) a[i] = x + x_off + min(m0 + i, M - 1) * ldx;
    realv acc[TM][TNV];
    mlp_zero(acc);
    mlp_update_any(acc, a, 1, a, 0, 0, wt + wt_off + p0, ldwt, K, full, cmax);

    realv bias[TNV];
    _Pragma("unroll")
    for (int j = 0; j < TNV; ++j)
        bias[j] = (flags & MLP_BIAS) ? mlp_load_b(b + b_off + p0, (ulong)j * VW, cmax, full)
                                     : (realv)ZERO;
    const int accumulate = (flags & MLP_ACCUMULATE) != 0, relu = (flags & MLP_RELU) != 0;
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) {
        const ulong m = m0 + i;
        if (m >= M) break;
        realv v[TNV];
        _Pragma("unroll")
        for (int j = 0; j < TNV; ++j) v[j] = acc[i][j] + bias[j];
        if (flags & MLP_IMG_BIAS) {
            __global const real *ibr = ib + ib_off + (m / rows_per_image) * ldib + p0;
            _Pragma("unroll")
            for (int j = 0; j < TNV; ++j) v[j] += mlp_load_b(ibr, (ulong)j * VW, cmax, full);
        }
        __global real *yr = y + y_off + m * ldy + p0;
        if (full) { /* the four (accumulate, relu) cases, each branch-free */
            if (accumulate) {
                if (relu) mlp_store_row(yr, v, 1, cmax, 1, 1, yr, 0);
                else mlp_store_row(yr, v, 1, cmax, 1, 0, yr, 0);
            } else {
                if (relu) mlp_store_row(yr, v, 1, cmax, 0, 1, yr, 0);
                else mlp_store_row(yr, v, 1, cmax, 0, 0, yr, 0);
            }
        } else {
            mlp_store_row(yr, v, 0, cmax, accumulate, relu, yr, 0);
        }
    }
}

/* ------------------------------------------------------------------------
 * dX[m, k] = mask_out ⊙ (acc_term + Σ_n G[m, n]·W[n, k])
 *   G = dY, or with MLP_RELU dY where Y > 0 (Y = the layer's ReLU output);
 *   acc_term = dX_old with MLP_ACCUMULATE, else 0;
 *   mask_out = 1[XM > 0] with MLP_MASK_OUT, else 1: XM is the layer's input
 *   when it is itself a ReLU output, so dX is then directly the previous
 *   layer's G and no kernel has to mask it again.
 * W is the PyTorch layout [N, K] with row stride ldw.
 */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, GRAF_WG_Y, 1)))
void linear_backward_input(const ulong M, const ulong N, const ulong K, const uint flags,
                           __global const real *dy, const ulong dy_off, const ulong lddy,
                           __global const real *y, const ulong y_off, const ulong ldy,
                           __global const real *w, const ulong w_off, const ulong ldw,
                           __global const real *xm, const ulong xm_off, const ulong ldxm,
                           __global real *dx, const ulong dx_off, const ulong lddx)
{
    const ulong p0 = get_global_id(0) * (ulong)TN;
    const ulong m0 = get_global_id(1) * (ulong)TM;
    if (p0 >= K || m0 >= M) return;
    const int full = p0 + TN <= K;
    const ulong cmax = K - 1 - p0;
    const int masked = (flags & MLP_RELU) != 0;

    __global const real *a[TM], *am[TM];
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) {
        const ulong m = min(m0 + i, M - 1);
        a[i] = dy + dy_off + m * lddy;
        am[i] = masked ? y + y_off + m * ldy : a[i];
    }
    realv acc[TM][TNV];
    mlp_zero(acc);
    mlp_update_any(acc, a, 1, am, 1, masked, w + w_off + p0, ldw, N, full, cmax);

    const int accumulate = (flags & MLP_ACCUMULATE) != 0;
    const int mask_out = (flags & MLP_MASK_OUT) != 0;
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) {
        const ulong m = m0 + i;
        if (m >= M) break;
        __global real *r = dx + dx_off + m * lddx + p0;
        __global const real *mk = mask_out ? xm + xm_off + m * ldxm + p0 : r;
        if (full) {
            if (accumulate) {
                if (mask_out) mlp_store_row(r, acc[i], 1, cmax, 1, 0, mk, 1);
                else mlp_store_row(r, acc[i], 1, cmax, 1, 0, mk, 0);
            } else {
                if (mask_out) mlp_store_row(r, acc[i], 1, cmax, 0, 0, mk, 1);
                else mlp_store_row(r, acc[i], 1, cmax, 0, 0, mk, 0);
            }
        } else {
            mlp_store_row(r, acc[i], 0, cmax, accumulate, 0, mk, mask_out);
        }
    }
}

/* ------------------------------------------------------------------------
 * Weight gradient, pass 1: for chunk c of `chunk` rows (dim 2),
 *   partial[c][k, n] = Σ_{m in chunk c} X[m, k]·G[m, n]     (dWᵀ, dense [K, N])
 * G as in linear_backward_input. Tile rows are k (the possibly ragged
 * dimension, cheap to clamp) and tile columns n, so G is read as contiguous
 * vectors and its ReLU mask is one vector select per load.
 */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, GRAF_WG_Y, 1)))
void linear_backward_weight(const ulong M, const ulong N, const ulong K, const uint flags,
                            const ulong chunk,
                            __global const real *x, const ulong x_off, const ulong ldx,
                            __global const real *dy, const ulong dy_off, const ulong lddy,
                            __global const real *y, const ulong y_off, const ulong ldy,
                            __global real *partial, const ulong partial_off)
{
    /* No early return: every work-item must reach the barriers. Tiles past
     * the edge compute on clamped (valid) data and store nothing. */
    const ulong p0 = get_global_id(0) * (ulong)TN;
    const ulong k0 = get_global_id(1) * (ulong)TM;
    const ulong c = get_global_id(2);
    const int active = p0 < N && k0 < K;
    const ulong p0c = active ? p0 : 0, k0c = active ? k0 : 0;
    const int full = p0c + TN <= N;
    const int rows_whole = k0c + TM <= K; /* no clamped k: A rows are a[0] + i */
    const ulong cmax = N - 1 - p0c;
    const int masked = (flags & MLP_RELU) != 0;
    const ulong m_begin = c * chunk;
    const ulong rows = min(M - m_begin, chunk);

    __global const real *a[TM];
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) a[i] = x + x_off + m_begin * ldx + min(k0c + i, K - 1);
    __global const real *bp = dy + dy_off + m_begin * lddy + p0c;
    __global const real *bm = masked ? y + y_off + m_begin * ldy + p0c : bp;
    realv acc[TM][TNV];
    mlp_zero(acc);
    /* The work-group walks the chunk in blocks of MLP_DW_BLOCK rows, all its
     * work-items on the same block at a time (the barrier): the block of X
     * and G stays in cache while each of them reads it. */
    for (ulong s = 0; s < rows; s += MLP_DW_BLOCK) {
        const ulong n_rows = min((ulong)MLP_DW_BLOCK, rows - s);
        /* Branches uniform per work-item; each call its own branch-free loop.
         * Inactive work-items only keep the barrier company. */
        if (!active) {
        } else if (full && rows_whole) {
            if (masked) mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 1, n_rows, 1, cmax, 1);
            else mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 0, n_rows, 1, cmax, 1);
        } else if (full) {
            if (masked) mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 1, n_rows, 1, cmax, 0);
            else mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 0, n_rows, 1, cmax, 0);
        } else {
            if (masked) mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 1, n_rows, 0, cmax, 0);
            else mlp_update(acc, a, ldx, a, 0, 0, bp, lddy, bm, ldy, 0, n_rows, 0, cmax, 0);
        }
        _Pragma("unroll")
        for (int i = 0; i < TM; ++i) a[i] += MLP_DW_BLOCK * ldx;
        bp += MLP_DW_BLOCK * lddy;
        bm += MLP_DW_BLOCK * ldy;
        barrier(CLK_GLOBAL_MEM_FENCE);
    }
    if (!active) return;

    __global real *out = partial + partial_off + c * K * N + p0;
    _Pragma("unroll")
    for (int i = 0; i < TM; ++i) {
        const ulong k = k0 + i;
        if (k >= K) break;
        if (full) mlp_store_row(out + k * N, acc[i], 1, cmax, 0, 0, out, 0);
        else mlp_store_row(out + k * N, acc[i], 0, cmax, 0, 0, out, 0);
    }
}

/* Weight gradient, pass 2: dW[n, k] (= or +=) Σ_c partial[c][k, n], c in
 * order. One work-item per element; dim 0 = k so the dW writes are
 * contiguous. */
__kernel void linear_backward_weight_reduce(const ulong N, const ulong K, const ulong chunks,
                                            const uint flags,
                                            __global const real *partial, const ulong partial_off,
                                            __global real *dw, const ulong dw_off, const ulong lddw)
{
    const ulong k = get_global_id(0), n = get_global_id(1);
    if (k >= K || n >= N) return;
    __global const real *p = partial + partial_off + k * N + n;
    real s = p[0];
    for (ulong c = 1; c < chunks; ++c) s += p[c * K * N];
    __global real *o = dw + dw_off + n * lddw + k;
    *o = (flags & MLP_ACCUMULATE) ? *o + s : s;
}

/* Bias gradients, pass 1: partial[s][n] = Σ of G[m, n] over segment s, where
 * each image's rows [b·rpi, min((b+1)·rpi, M)) are cut into segments of at
 * most seg_rows rows, segs_per_image = ceil(rpi / seg_rows) per image
 * (segment s covers image s / segs_per_image). Empty segments write 0.
 * Work-item (j, s) sums columns [j·BV, j·BV + BV) as one vector (BV =
 * MLP_VMAX, an AVX-512 register; the host mirrors it), four interleaved
 * partial sums per column (rows m ≡ u mod 4) to keep the dependency chain
 * and the error short, combined as (t0 + t1) + (t2 + t3). */
#define BV MLP_VMAX
typedef MLP_CAT(MLP_BASE, BV) realbv;
#define BLOAD(p) MLP_CAT(vload, BV)(0, p)
#define BSTORE(v, p) MLP_CAT(vstore, BV)(v, 0, p)

MLP_INLINE realbv mlp_bias_row(__global const real *g, __global const real *y, const int masked,
                               const int full, const ulong cmax)
{
    realbv v, mv;
    if (full) {
        v = BLOAD(g);
        if (masked) mv = BLOAD(y);
    } else {
        real t[BV], u[BV];
        _Pragma("unroll")
        for (int e = 0; e < BV; ++e) {
            t[e] = g[min((ulong)e, cmax)];
            u[e] = masked ? y[min((ulong)e, cmax)] : REAL_C(1.0);
        }
        v = BLOAD(t);
        mv = BLOAD(u);
    }
    return masked ? ((mv <= (realbv)ZERO) ? (realbv)ZERO : v) : v;
}

__kernel void linear_bias_grad_partial(const ulong M, const ulong N, const uint flags,
                                       const ulong rows_per_image, const ulong seg_rows,
                                       const ulong segs_per_image,
                                       __global const real *dy, const ulong dy_off,
                                       const ulong lddy,
                                       __global const real *y, const ulong y_off, const ulong ldy,
                                       __global real *partial, const ulong partial_off)
{
    const ulong n0 = get_global_id(0) * (ulong)BV, s = get_global_id(1);
    if (n0 >= N) return;
    const int full = n0 + BV <= N;
    const ulong cmax = N - 1 - n0;
    const ulong img = s / segs_per_image, piece = s % segs_per_image;
    const ulong img_end = min(M, (img + 1) * rows_per_image);
    const ulong begin = img * rows_per_image + piece * seg_rows;
    const ulong end = begin < img_end ? min(img_end, begin + seg_rows) : begin;
    const int masked = (flags & MLP_RELU) != 0;
    __global const real *g = dy + dy_off + n0;
    __global const real *ym = masked ? y + y_off + n0 : g;
    realbv t[4];
    _Pragma("unroll")
    for (int u = 0; u < 4; ++u) t[u] = (realbv)ZERO;
    ulong m = begin;
#define MLP_BIAS_LOOP(MASKED, FULL)                                                        \
    for (; m + 4 <= end; m += 4) {                                                          \
        _Pragma("unroll") for (int u = 0; u < 4; ++u) t[u] +=                               \
            mlp_bias_row(g + (m + u) * lddy, ym + (m + u) * ldy, MASKED, FULL, cmax);       \
    }                                                                                       \
    for (; m < end; ++m) t[0] += mlp_bias_row(g + m * lddy, ym + m * ldy, MASKED, FULL, cmax);
    if (full) {
        if (masked) { MLP_BIAS_LOOP(1, 1) } else { MLP_BIAS_LOOP(0, 1) }
    } else {
        if (masked) { MLP_BIAS_LOOP(1, 0) } else { MLP_BIAS_LOOP(0, 0) }
    }
#undef MLP_BIAS_LOOP
    const realbv total = (t[0] + t[1]) + (t[2] + t[3]);
    __global real *o = partial + partial_off + s * N + n0;
    if (full) {
        BSTORE(total, o);
    } else {
        real e[BV];
        BSTORE(total, e);
        for (ulong k = 0; k <= cmax; ++k) o[k] = e[k];
    }
}

/* Bias gradients, pass 2, one work-item per column n:
 *   d_img_bias[b, n] (= or +=) Σ of image b's segments, in order;
 *   db[n]            (= or +=) Σ over images of those per-image sums.
 */
__kernel void linear_bias_grad_reduce(const ulong N, const ulong images,
                                      const ulong segs_per_image, const uint flags,
                                      __global const real *partial, const ulong partial_off,
                                      __global real *db, const ulong db_off,
                                      __global real *dib, const ulong dib_off, const ulong lddib)
{
    const ulong n = get_global_id(0);
    if (n >= N) return;
    const int accumulate = (flags & MLP_ACCUMULATE) != 0;
    real total = ZERO;
    for (ulong b = 0; b < images; ++b) {
        __global const real *p = partial + partial_off + b * segs_per_image * N + n;
        real s = p[0];
        for (ulong j = 1; j < segs_per_image; ++j) s += p[j * N];
        total += s;
        if (flags & MLP_IMG_BIAS) {
            __global real *o = dib + dib_off + b * lddib + n;
            *o = accumulate ? *o + s : s;
        }
    }
    if (flags & MLP_BIAS) {
        __global real *o = db + db_off + n;
        *o = accumulate ? *o + total : total;
    }
}

/* wt[k, n] = w[n, k]: the forward's weight layout. One work-item per
 * element, dim 0 = n so the writes are contiguous. */
__kernel void linear_transpose(const ulong N, const ulong K,
                               __global const real *w, const ulong w_off, const ulong ldw,
                               __global real *wt, const ulong wt_off, const ulong ldwt)
{
    const ulong n = get_global_id(0), k = get_global_id(1);
    if (n >= N || k >= K) return;
    wt[wt_off + k * ldwt + n] = w[w_off + n * ldw + k];
}
