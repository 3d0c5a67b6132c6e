/* norm.cl — instance normalisation (nn.InstanceNorm2d defaults: affine off,
 * biased variance, eps), forward and backward, on planes of HW contiguous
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
 */
#include "graf_common.clh"

#if GRAF_DTYPE == 1
#define NORM_VW 8
typedef double8 normv;
#define NORM_VLOAD vload8
#define NORM_VSTORE vstore8
inline real norm_hsum(const normv v)
{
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
    const float8 a = v.lo + v.hi;
    const float4 b = a.lo + a.hi;
    const float2 c = b.lo + b.hi;
    return c.s0 + c.s1;
}
#endif

/* x, y: [planes][hw]; mean, rstd: [planes]. */
__kernel void instance_norm_forward(const uint planes, const uint hw, const real eps,
                                    __global const real *x, const ulong x_off,
                                    __global real *y, const ulong y_off,
                                    __global real *mean, const ulong mean_off,
                                    __global real *rstd, const ulong rstd_off)
{
    const uint p = get_global_id(0);
    if (p >= planes) return;
    __global const real *xp = x + x_off + (ulong)p * hw;
    __global real *yp = y + y_off + (ulong)p * hw;
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    const real K = xp[0];
    const real inv_n = REAL_C(1.0) / (real)hw;

    normv acc = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) acc += NORM_VLOAD(i, xp) - (normv)(K);
    real s = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) s += xp[i] - K;
    const real dmean = (norm_hsum(acc) + s) * inv_n;

    acc = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) {
        const normv d = NORM_VLOAD(i, xp) - (normv)(K) - (normv)(dmean);
        acc = fma(d, d, acc);
    }
    s = REAL_C(0.0);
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
 * torch's gradient of instance_norm with the statistics as functions of x. */
__kernel void instance_norm_backward(const uint planes, const uint hw,
                                     __global const real *x, const ulong x_off,
                                     __global const real *mean, const ulong mean_off,
                                     __global const real *rstd, const ulong rstd_off,
                                     __global const real *dy, const ulong dy_off,
                                     __global real *dx, const ulong dx_off)
{
    const uint p = get_global_id(0);
    if (p >= planes) return;
    __global const real *xp = x + x_off + (ulong)p * hw;
    __global const real *gp = dy + dy_off + (ulong)p * hw;
    __global real *op = dx + dx_off + (ulong)p * hw;
    const uint nv = hw / NORM_VW, tail = nv * NORM_VW;
    const real m = mean[mean_off + p], r = rstd[rstd_off + p];
    const real inv_n = REAL_C(1.0) / (real)hw;

    normv sg = (normv)(REAL_C(0.0)), sgx = (normv)(REAL_C(0.0));
    for (uint i = 0; i < nv; ++i) {
        const normv g = NORM_VLOAD(i, gp);
        sg += g;
        sgx = fma(g, (NORM_VLOAD(i, xp) - (normv)(m)) * (normv)(r), sgx);
    }
    real tg = REAL_C(0.0), tgx = REAL_C(0.0);
    for (uint i = tail; i < hw; ++i) {
        tg += gp[i];
        tgx = fma(gp[i], (xp[i] - m) * r, tgx);
    }
    const real mg = (norm_hsum(sg) + tg) * inv_n;
    const real mgx = (norm_hsum(sgx) + tgx) * inv_n;

    for (uint i = 0; i < nv; ++i) {
        const normv xh = (NORM_VLOAD(i, xp) - (normv)(m)) * (normv)(r);
        NORM_VSTORE((normv)(r) * (NORM_VLOAD(i, gp) - (normv)(mg) - xh * (normv)(mgx)), i, op);
    }
    for (uint i = tail; i < hw; ++i) {
        const real xh = (xp[i] - m) * r;
        op[i] = r * (gp[i] - mg - xh * mgx);
    }
}
