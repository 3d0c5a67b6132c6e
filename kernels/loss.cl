/* loss.cl — per-element losses and their gradients with respect to the
 * prediction.
 *
 * Every kernel writes one value per element; a mean or sum is the reduce
 * family's graf_reduce_sum over that output (the forward `scale` folds in
 * 1/N or a loss coefficient, so no separate scaling pass is needed).
 *
 * Targets and upstream gradients are either a tensor [N] (`*_is_tensor` = 1)
 * or one scalar for every element (`*_is_tensor` = 0; the buffer argument is
 * then never read and the host passes any valid buffer). Backward kernels
 * multiply by g = g_scale · (g_is_tensor ? dy[i] : 1).
 */
#include "graf_common.clh"

/* BCE with logits, ℓ = max(x,0) − x·t + log1p(exp(−|x|)), written per sign
 * of x as x·(1−t) or −x·t: for t ∈ [0, 1] both terms are ≥ 0, so nothing
 * cancels and the result keeps full relative precision (the max − x·t form
 * loses it when t ≈ 1 and x is large). exp only sees −|x|: no overflow. */
__kernel void bce_with_logits_forward(const ulong n, const uint t_is_tensor, const real t_value,
                                      const real scale,
                                      __global const real *x, const ulong x_off,
                                      __global const real *t, const ulong t_off,
                                      __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    const real tt = t_is_tensor ? t[t_off + i] : t_value;
    const real lin = v >= REAL_C(0.0) ? v * (REAL_C(1.0) - tt) : -v * tt;
    y[y_off + i] = scale * (lin + log1p(GRAF_EXP(-fabs(v))));
}

/* dℓ/dx = sigmoid(x) − t. With e = exp(−|x|) and r = 1/(1+e):
 *   x ≥ 0: sigmoid(x) − t = (1 − t) − e·r     (sigmoid(−x) = e·r)
 *   x < 0: sigmoid(x) − t = e·r − t
 * For the GAN targets t ∈ {0, 1} one side is exactly 0, so tiny gradients
 * (x = 100, t = 1 → −3.7e−44) come out with full relative precision instead
 * of as 1 − 1 = 0. */
__kernel void bce_with_logits_backward(const ulong n, const uint t_is_tensor, const real t_value,
                                       const uint g_is_tensor, const real g_scale,
                                       __global const real *x, const ulong x_off,
                                       __global const real *t, const ulong t_off,
                                       __global const real *dy, const ulong dy_off,
                                       __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    const real tt = t_is_tensor ? t[t_off + i] : t_value;
    const real g = g_is_tensor ? g_scale * dy[dy_off + i] : g_scale;
    const real e = GRAF_EXP(-fabs(v));
    const real s_neg = e / (REAL_C(1.0) + e); /* sigmoid(−|x|) */
    const real d = v >= REAL_C(0.0) ? (REAL_C(1.0) - tt) - s_neg : s_neg - tt;
    dx[dx_off + i] = d * g;
}

/* Squared error ℓ = scale·(x − t)². torch's mse_loss is scale = 1/N (mean)
 * or 1 (sum); Caffe's EuclideanLoss with coefficient c over a batch B is
 * scale = c/(2B) summed. */
__kernel void mse_forward(const ulong n, const uint t_is_tensor, const real t_value,
                          const real scale,
                          __global const real *x, const ulong x_off,
                          __global const real *t, const ulong t_off,
                          __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real d = x[x_off + i] - (t_is_tensor ? t[t_off + i] : t_value);
    y[y_off + i] = scale * (d * d);
}

/* dℓ/dx = 2·(x − t)·g. */
__kernel void mse_backward(const ulong n, const uint t_is_tensor, const real t_value,
                           const uint g_is_tensor, const real g_scale,
                           __global const real *x, const ulong x_off,
                           __global const real *t, const ulong t_off,
                           __global const real *dy, const ulong dy_off,
                           __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real d = x[x_off + i] - (t_is_tensor ? t[t_off + i] : t_value);
    const real g = g_is_tensor ? g_scale * dy[dy_off + i] : g_scale;
    dx[dx_off + i] = REAL_C(2.0) * d * g;
}
