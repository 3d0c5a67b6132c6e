/* spectral_norm.cl — torch.nn.utils.spectral_norm for a weight W viewed as
 * a matrix [rows = Cout][cols = Cin*KH*KW], with persistent u [rows] and
 * v [cols].
 *
 * Training forward (one power iteration; u and v are updated in place):
 *   v = normalize(W^T u), u = normalize(W v), sigma = u . (W v), W_sn = W / sigma
 * with normalize(t) = t / max(||t||, eps) as torch.nn.functional.normalize.
 * Evaluation forward: sigma = u . (W v) from the stored u, v; no update.
 * Backward (u, v held constant, as autograd treats them):
 *   dW = G / sigma - (<G, W> / sigma^2) u v^T.
 *
 * Every dot product, norm and matrix-vector product is a pairwise sum
 * (binary-counter stack over vector leaves, then a fixed tree across the
 * lanes): deterministic, error growing like log2(n). Reductions over a whole
 * vector run in one work-item (n is at most a few thousand here).
 */
#include "graf_common.clh"

#if GRAF_DTYPE == 1
#define SN_VW 8
typedef double8 snv;
#define SN_VLOAD vload8
#define SN_VSTORE vstore8
inline real sn_hsum(const snv v)
{
    const double4 a = v.lo + v.hi;
    const double2 b = a.lo + a.hi;
    return b.s0 + b.s1;
}
#else
#define SN_VW 16
typedef float16 snv;
#define SN_VLOAD vload16
#define SN_VSTORE vstore16
inline real sn_hsum(const snv v)
{
    const float8 a = v.lo + v.hi;
    const float4 b = a.lo + a.hi;
    const float2 c = b.lo + b.hi;
    return c.s0 + c.s1;
}
#endif

/* Pairwise summation with a binary counter: after the k-th push, partial sums
 * of equal size are merged, so the stack holds at most log2(k)+1 entries. */
#define PW_DECL(T, a) T a##_s[33]; uint a##_d = 0, a##_c = 0
#define PW_PUSH(a, v)                                                        \
    do {                                                                     \
        a##_s[a##_d++] = (v);                                                \
        for (uint m_ = ++a##_c; !(m_ & 1u); m_ >>= 1) {                      \
            a##_s[a##_d - 2] += a##_s[a##_d - 1];                            \
            --a##_d;                                                         \
        }                                                                    \
    } while (0)
#define PW_TOTAL(T, a, out)                                                  \
    do {                                                                     \
        T t_ = a##_d ? a##_s[a##_d - 1] : (T)(REAL_C(0.0));                  \
        for (int k_ = (int)a##_d - 2; k_ >= 0; --k_) t_ = a##_s[k_] + t_;    \
        out = t_;                                                            \
    } while (0)

/* sum_i a[i] * b[i], pairwise: leaves are trees of 4 vector products (the
 * last < 4 vectors are leaves of their own), the < SN_VW tail is added last. */
inline real sn_dot(__global const real *a, __global const real *b, const uint n)
{
    PW_DECL(snv, acc);
    const uint nv = n / SN_VW;
    uint i = 0;
    for (; i + 4 <= nv; i += 4)
        PW_PUSH(acc, (SN_VLOAD(i, a) * SN_VLOAD(i, b) + SN_VLOAD(i + 1, a) * SN_VLOAD(i + 1, b)) +
                         (SN_VLOAD(i + 2, a) * SN_VLOAD(i + 2, b) +
                          SN_VLOAD(i + 3, a) * SN_VLOAD(i + 3, b)));
    for (; i < nv; ++i) PW_PUSH(acc, SN_VLOAD(i, a) * SN_VLOAD(i, b));
    snv tot;
    PW_TOTAL(snv, acc, tot);
    real tail = REAL_C(0.0);
    for (uint i = nv * SN_VW; i < n; ++i) tail = fma(a[i], b[i], tail);
    return sn_hsum(tot) + tail;
}

/* t = W^T u, written over v (its old value is not needed). One work-item per
 * SN_VW consecutive columns, pairwise over the rows. */
__kernel void spectral_norm_wt_u(const uint rows, const uint cols,
                                 __global const real *w, const ulong w_off,
                                 __global const real *u, const ulong u_off,
                                 __global real *t, const ulong t_off)
{
    const uint j0 = get_global_id(0) * SN_VW;
    if (j0 >= cols) return;
    __global const real *W = w + w_off;
    __global const real *U = u + u_off;
    if (j0 + SN_VW <= cols) {
        /* leaves: trees of 4 rows' products, then single rows */
        PW_DECL(snv, acc);
        __global const real *col = W + j0;
        uint i = 0;
        for (; i + 4 <= rows; i += 4, col += 4 * (ulong)cols)
            PW_PUSH(acc, (SN_VLOAD(0, col) * (snv)(U[i]) + SN_VLOAD(0, col + cols) * (snv)(U[i + 1])) +
                             (SN_VLOAD(0, col + 2 * (ulong)cols) * (snv)(U[i + 2]) +
                              SN_VLOAD(0, col + 3 * (ulong)cols) * (snv)(U[i + 3])));
        for (; i < rows; ++i, col += cols) PW_PUSH(acc, SN_VLOAD(0, col) * (snv)(U[i]));
        snv tot;
        PW_TOTAL(snv, acc, tot);
        real out[SN_VW];
#if GRAF_DTYPE == 1
        vstore8(tot, 0, out);
#else
        vstore16(tot, 0, out);
#endif
        for (int l = 0; l < SN_VW; ++l) t[t_off + j0 + l] = out[l];
    } else {
        for (uint j = j0; j < cols; ++j) {
            PW_DECL(real, acc);
            for (uint i = 0; i < rows; ++i) PW_PUSH(acc, W[(ulong)i * cols + j] * U[i]);
            real tot;
            PW_TOTAL(real, acc, tot);
            t[t_off + j] = tot;
        }
    }
}

/* s = W v: one work-item per row. */
__kernel void spectral_norm_w_v(const uint rows, const uint cols,
                                __global const real *w, const ulong w_off,
                                __global const real *v, const ulong v_off,
                                __global real *s, const ulong s_off)
{
    const uint i = get_global_id(0);
    if (i >= rows) return;
    s[s_off + i] = sn_dot(w + w_off + (ulong)i * cols, v + v_off, cols);
}

/* x = x / max(||x||, eps) in place; a single work-item. */
__kernel void spectral_norm_normalize(const uint n, const real eps,
                                      __global real *x, const ulong x_off)
{
    if (get_global_id(0) != 0) return;
    __global real *X = x + x_off;
    const real d = fmax(sqrt(sn_dot(X, X, n)), eps);
    for (uint i = 0; i < n; ++i) X[i] = X[i] / d;
}

/* Training: u = s / max(||s||, eps), then sigma = u . s. Evaluation
 * (update == 0): sigma = u . s with u as stored. A single work-item. */
__kernel void spectral_norm_sigma(const uint rows, const real eps, const uint update,
                                  __global const real *s, const ulong s_off,
                                  __global real *u, const ulong u_off,
                                  __global real *sigma, const ulong sigma_off)
{
    if (get_global_id(0) != 0) return;
    __global const real *S = s + s_off;
    __global real *U = u + u_off;
    if (update) {
        const real d = fmax(sqrt(sn_dot(S, S, rows)), eps);
        for (uint i = 0; i < rows; ++i) U[i] = S[i] / d;
    }
    sigma[sigma_off] = sn_dot(U, S, rows);
}

/* w_sn = w / sigma, SN_VW elements per work-item (the last one fewer). */
__kernel void spectral_norm_scale(const uint n, __global const real *w, const ulong w_off,
                                  __global const real *sigma, const ulong sigma_off,
                                  __global real *w_sn, const ulong w_sn_off)
{
    const uint i0 = get_global_id(0) * SN_VW;
    if (i0 >= n) return;
    const real sg = sigma[sigma_off];
    if (i0 + SN_VW <= n) {
        SN_VSTORE(SN_VLOAD(0, w + w_off + i0) / (snv)(sg), 0, w_sn + w_sn_off + i0);
    } else {
        for (uint i = i0; i < n; ++i) w_sn[w_sn_off + i] = w[w_off + i] / sg;
    }
}

/* r[i] = <G_i, W_i> per row: the first stage of <G, W>. */
__kernel void spectral_norm_row_dot(const uint rows, const uint cols,
                                    __global const real *g, const ulong g_off,
                                    __global const real *w, const ulong w_off,
                                    __global real *r, const ulong r_off)
{
    const uint i = get_global_id(0);
    if (i >= rows) return;
    r[r_off + i] = sn_dot(g + g_off + (ulong)i * cols, w + w_off + (ulong)i * cols, cols);
}

/* c = (sum_i r[i]) / sigma^2 into r[rows]; a single work-item. Divided by
 * sigma twice: sigma^2 would underflow (float32, sigma < 1e-19) or overflow. */
__kernel void spectral_norm_coefficient(const uint rows, __global real *r, const ulong r_off,
                                        __global const real *sigma, const ulong sigma_off)
{
    if (get_global_id(0) != 0) return;
    __global real *R = r + r_off;
    PW_DECL(real, acc);
    for (uint i = 0; i < rows; ++i) PW_PUSH(acc, R[i]);
    real tot;
    PW_TOTAL(real, acc, tot);
    const real sg = sigma[sigma_off];
    R[rows] = tot / sg / sg;
}

/* dw[i][j] = g[i][j] / sigma - c * u[i] * v[j], c = r[rows]. Global:
 * (ceil(cols / SN_VW), rows): SN_VW columns of one row per work-item. */
__kernel void spectral_norm_backward_apply(const uint rows, const uint cols,
                                           __global const real *g, const ulong g_off,
                                           __global const real *u, const ulong u_off,
                                           __global const real *v, const ulong v_off,
                                           __global const real *sigma, const ulong sigma_off,
                                           __global const real *r, const ulong r_off,
                                           __global real *dw, const ulong dw_off)
{
    const uint j0 = get_global_id(0) * SN_VW, i = get_global_id(1);
    if (j0 >= cols || i >= rows) return;
    const real sg = sigma[sigma_off], cu = r[r_off + rows] * u[u_off + i];
    const ulong k = (ulong)i * cols + j0;
    if (j0 + SN_VW <= cols) {
        SN_VSTORE(SN_VLOAD(0, g + g_off + k) / (snv)(sg) - (snv)(cu) * SN_VLOAD(0, v + v_off + j0), 0,
                  dw + dw_off + k);
    } else {
        for (uint j = j0; j < cols; ++j)
            dw[dw_off + k + (j - j0)] = g[g_off + k + (j - j0)] / sg - cu * v[v_off + j];
    }
}
