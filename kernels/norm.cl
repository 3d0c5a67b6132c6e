/* norm.cl — instance normalisation (nn.InstanceNorm2d defaults: affine off,
 * biased variance, eps), forward, backward and the second-order term of a
 * forward-over-reverse pass (exact R1), on planes of HW contiguous
 * elements (NCHW: one plane per (n, c)).
 *
 * One work-item owns one plane and reads it with explicit vectors of NORM_VW
 * lanes: per-lane sequential sums, then a fixed tree across the lanes, so
 * results are deterministic and the error grows like HW/NORM_VW, not HW.
 *
 * Statistics are taken about a shift K = the plane's first element
 * ("shifted data"), in two passes: d = x - K, dmean = mean(d),
 * var = mean((d - dmean)^2). A constant plane then gives d = 0 exactly:
 * variance 0, rstd = 1/sqrt(eps), y = 0 exactly (no rounding residue that
 * eps would amplify). mean = K + dmean is saved with rstd for backward.
 *
 * Fast math: GRAF_FAST_MATH builds pass -cl-fast-relaxed-math, whose
 * reassociation rewrote the forward's (x - K) - dmean as x - (K + dmean):
 * K + dmean rounds to the ulp of the mean, which on planes with mean 1e3 and
 * spread 1e-2 cost y 1e-3 of its scale (against 1e-7) and rstd 71 ulps (PoCL
 * 3.1, LLVM 15; backward and second-order came out bit-identical to plain
 * math). Every function here starts with GRAF_KEEP_FP_ORDER (graf_common.clh,
 * as graf_kahan_add), so the written order holds in all three kernels. 1/sqrt stays as
 * written: it runs once per plane, so native_rsqrt would buy nothing
 * (fast math's 1/sqrt measured within 2 ulps).
 */
#include "graf_common.clh"

#if GRAF_DTYPE == 1
#define NORM_VW 8
typedef double8 normv;
#define NORM_VLOAD vload8
#define NORM_VSTORE vstore8
inline real norm_hsum(const normv v)
{
    GRAF_KEEP_FP_ORDER
    const double4 a = v.lo + v.hi;
    const double2 b = a.lo + a.hi;
    return b.s0 + b.s1;
}
#else
#define NORM_VW 16
typedef float16 normv;
#define NORM_VLOAD vload16
#define NORM_VSTORE vstore16
inline real norm_hsum(const normv v)
{
    GRAF_KEEP_FP_ORDER
    const float8 a = v.lo + v.hi;
    const float4 b = a.lo + a.hi;
    const float2 c = b.lo + b.hi;
    return c.s0 + c.s1;
}
#endif

/* mean(x − K) over a plane, in one fixed order: the forward's shifted mean,
 * which the backward recomputes bit for bit (x̂ is then exactly the forward's
 * y, not (x − mean)·rstd from the float32-rounded mean K + dmean, whose
 * rounding cost 2e−4 in dx on planes with mean 1e3 and spread 1e−2). */
inline real norm_shifted_mean(__global const real *xp, const uint hw, const real K, const real inv_n)
{
    GRAF_KEEP_FP_ORDER
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    normv acc = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) acc += NORM_VLOAD(i, xp) - (normv)(K);
    real s = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) s += xp[i] - K;
    return (norm_hsum(acc) + s) * inv_n;
}

/* x, y: [planes][hw]; mean, rstd: [planes]. */
__kernel void instance_norm_forward(const uint planes, const uint hw, const real eps,
                                    __global const real *x, const ulong x_off,
                                    __global real *y, const ulong y_off,
                                    __global real *mean, const ulong mean_off,
                                    __global real *rstd, const ulong rstd_off)
{
    GRAF_KEEP_FP_ORDER
    const uint p = get_global_id(0);
    if (p >= planes) return;
    __global const real *xp = x + x_off + (ulong)p * hw;
    __global real *yp = y + y_off + (ulong)p * hw;
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    const real K = xp[0];
    const real inv_n = REAL_C(1.0) / (real)hw;

    const real dmean = norm_shifted_mean(xp, hw, K, inv_n);

    normv acc = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) {
        const normv d = NORM_VLOAD(i, xp) - (normv)(K) - (normv)(dmean);
        acc = fma(d, d, acc);
    }
    real s = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) {
        const real d = xp[i] - K - dmean;
        s = fma(d, d, s);
    }
    const real var = (norm_hsum(acc) + s) * inv_n;
    const real r = REAL_C(1.0) / sqrt(var + eps);

    for (uint i = 0; i < nv; ++i)
        NORM_VSTORE((NORM_VLOAD(i, xp) - (normv)(K) - (normv)(dmean)) * (normv)(r), i, yp);
    for (uint i = tail; i < hw; ++i) yp[i] = (xp[i] - K - dmean) * r;
    mean[mean_off + p] = K + dmean;
    rstd[rstd_off + p] = r;
}

/* dx = rstd * (dy - mean(dy) - xhat * mean(dy * xhat)), xhat = (x - mean) * rstd:
 * torch's gradient of instance_norm with the statistics as functions of x.
 * xhat is the forward's ((x − K) − dmean)·rstd, recomputed with the forward's
 * shift K = x[0] and norm_shifted_mean (one more read of x); `mean` is not
 * read (it stays in the signature: callers and the second-order pass keep it). */
__kernel void instance_norm_backward(const uint planes, const uint hw,
                                     __global const real *x, const ulong x_off,
                                     __global const real *mean, const ulong mean_off,
                                     __global const real *rstd, const ulong rstd_off,
                                     __global const real *dy, const ulong dy_off,
                                     __global real *dx, const ulong dx_off)
{
    GRAF_KEEP_FP_ORDER
    const uint p = get_global_id(0);
    if (p >= planes) return;
    __global const real *xp = x + x_off + (ulong)p * hw;
    __global const real *gp = dy + dy_off + (ulong)p * hw;
    __global real *op = dx + dx_off + (ulong)p * hw;
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    const real r = rstd[rstd_off + p];
    const real inv_n = REAL_C(1.0) / (real)hw;
    const real K = xp[0], dmean = norm_shifted_mean(xp, hw, K, inv_n);

    normv sg = (normv)(REAL_C(0.0)), sgx = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) {
        const normv g = NORM_VLOAD(i, gp);
        sg += g;
        sgx = fma(g, (NORM_VLOAD(i, xp) - (normv)(K) - (normv)(dmean)) * (normv)(r), sgx);
    }
    real tg = REAL_C(0.0), tgx = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) {
        tg += gp[i];
        tgx = fma(gp[i], (xp[i] - K - dmean) * r, tgx);
    }
    const real mg = (norm_hsum(sg) + tg) * inv_n;
    const real mgx = (norm_hsum(sgx) + tgx) * inv_n;

    for (uint i = 0; i < nv; ++i) {
        const normv xh = (NORM_VLOAD(i, xp) - (normv)(K) - (normv)(dmean)) * (normv)(r);
        NORM_VSTORE((normv)(r) * (NORM_VLOAD(i, gp) - (normv)(mg) - xh * (normv)(mgx)), i, op);
    }
    for (uint i = tail; i < hw; ++i) {
        const real xh = (xp[i] - K - dmean) * r;
        op[i] = r * (gp[i] - mg - xh * mgx);
    }
}

/* The instance norm's term of a second-order (forward-over-reverse) pass,
 * term = d/dh <a, J(h) hdot> per plane of n pixels (J = IN's Jacobian):
 *   p = mean(xhat hdot), q = mean(a xhat), M = mean(a hdot) - mean(a) mean(hdot),
 *   term = -r (q ydot + p abar) - r^2 xhat (M - p q),
 * r = rstd, xhat = y (the forward's output), ydot = J hdot, abar = J a.
 * out = term (accumulate 0) or out + term (accumulate 1).
 * Derivation: <a, J hdot> = n r (mean(a t) - p q) with t = hdot - mean(hdot);
 * d r/d h_i = -r^2 xhat_i / n and d mean(z xhat)/d h_i = (r/n)(z_i - mean(z) - xhat_i mean(z xhat)).
 *
 * One work-item per plane, like the kernels above: the five sums are taken
 * in one pass over y, hdot and a (lane sums, then the fixed tree), then one
 * pass writes out. Every sum is taken about shifts, the plane's first a and
 * hdot (as the forward's K): M is a covariance, and p, q cancel too
 * (mean(xhat) = 0), so with means large against the spread unshifted sums
 * would lose u * mean / spread relative. Since mean(xhat) = 0 exactly,
 * mean(xhat (hdot - h0)) = p; with the forward's rounded xhat the shifted
 * form also drops that rounding's common part times the mean of hdot.
 * A constant plane (xhat = 0 exactly from the forward) gives p = q = 0 and
 * term = 0 exactly. */
__kernel void instance_norm_second_order(const uint planes, const uint hw, const int accumulate,
                                         __global const real *y, const ulong y_off,
                                         __global const real *rstd, const ulong rstd_off,
                                         __global const real *hdot, const ulong hdot_off,
                                         __global const real *ydot, const ulong ydot_off,
                                         __global const real *a, const ulong a_off,
                                         __global const real *abar, const ulong abar_off,
                                         __global real *out, const ulong out_off)
{
    GRAF_KEEP_FP_ORDER
    const uint pl = get_global_id(0);
    if (pl >= planes) return;
    const ulong base = (ulong)pl * hw;
    __global const real *yp = y + y_off + base;
    __global const real *hp = hdot + hdot_off + base;
    __global const real *ap = a + a_off + base;
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    const real inv_n = REAL_C(1.0) / (real)hw;
    const real a0 = ap[0], h0 = hp[0];

    normv s_yh = (normv)(REAL_C(0.0)), s_ay = s_yh, s_a = s_yh, s_h = s_yh, s_ah = s_yh;
    for (uint i = 0; i < nv; ++i) {
        const normv yv = NORM_VLOAD(i, yp), hv = NORM_VLOAD(i, hp), av = NORM_VLOAD(i, ap);
        const normv da = av - (normv)(a0), dh = hv - (normv)(h0);
        s_yh = fma(yv, dh, s_yh);
        s_ay = fma(da, yv, s_ay);
        s_a += da;
        s_h += dh;
        s_ah = fma(da, dh, s_ah);
    }
    real t_yh = REAL_C(0.0), t_ay = REAL_C(0.0), t_a = REAL_C(0.0), t_h = REAL_C(0.0),
         t_ah = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) {
        const real da = ap[i] - a0, dh = hp[i] - h0;
        t_yh = fma(yp[i], dh, t_yh);
        t_ay = fma(da, yp[i], t_ay);
        t_a += da;
        t_h += dh;
        t_ah = fma(da, dh, t_ah);
    }
    const real P = (norm_hsum(s_yh) + t_yh) * inv_n, Q = (norm_hsum(s_ay) + t_ay) * inv_n;
    const real ma = (norm_hsum(s_a) + t_a) * inv_n, mh = (norm_hsum(s_h) + t_h) * inv_n;
    const real M = (norm_hsum(s_ah) + t_ah) * inv_n - ma * mh;
    const real r = rstd[rstd_off + pl];
    const real c1 = -r * Q, c2 = -r * P, c3 = -r * r * (M - P * Q);

    __global const real *dp = ydot + ydot_off + base;
    __global const real *bp = abar + abar_off + base;
    __global real *op = out + out_off + base;
    if (accumulate) {
        for (uint i = 0; i < nv; ++i) {
            const normv t = fma((normv)(c1), NORM_VLOAD(i, dp),
                                fma((normv)(c2), NORM_VLOAD(i, bp), (normv)(c3) * NORM_VLOAD(i, yp)));
            NORM_VSTORE(NORM_VLOAD(i, op) + t, i, op);
        }
        for (uint i = tail; i < hw; ++i) op[i] += fma(c1, dp[i], fma(c2, bp[i], c3 * yp[i]));
    } else {
        for (uint i = 0; i < nv; ++i)
            NORM_VSTORE(fma((normv)(c1), NORM_VLOAD(i, dp),
                            fma((normv)(c2), NORM_VLOAD(i, bp), (normv)(c3) * NORM_VLOAD(i, yp))),
                        i, op);
        for (uint i = tail; i < hw; ++i) op[i] = fma(c1, dp[i], fma(c2, bp[i], c3 * yp[i]));
    }
}
