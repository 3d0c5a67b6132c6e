/* optim.cl — optimiser steps and the parameter EMA, one work-item per element
 * of a flat parameter buffer (a whole model's parameters can share one), one
 * launch per step.
 *
 * The updates follow torch.optim's single-tensor code (torch 2.x) operation
 * by operation, so that float64 results agree to rounding. Parameters and
 * state are updated in place; the gradient is read only (weight decay, as in
 * torch, changes a local copy). Constants such as 1 − β are computed by the
 * host in double and passed in: rounding β to float first and subtracting in
 * float would put a 1e−5 relative error into 1 − 0.999.
 */
#include "graf_common.clh"

/* torch.optim.RMSprop(centered=False):
 *   g ← g + wd·p;  v ← α·v + (1−α)·g²;  a ← √v + ε
 *   momentum = 0: p ← p − lr·g/a
 *   momentum > 0: b ← μ·b + g/a;  p ← p − lr·b   (b starts at 0)
 * buf is read only when use_momentum is 1. */
__kernel void rmsprop_step(const ulong n, const uint use_momentum, const real lr, const real alpha,
                           const real one_minus_alpha, const real eps, const real weight_decay,
                           const real momentum,
                           __global real *p, const ulong p_off,
                           __global const real *grad, const ulong grad_off,
                           __global real *square_avg, const ulong sa_off,
                           __global real *buf, const ulong buf_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real param = p[p_off + i];
    real g = grad[grad_off + i];
    if (weight_decay != REAL_C(0.0)) g = g + weight_decay * param;
    const real v = alpha * square_avg[sa_off + i] + one_minus_alpha * g * g;
    square_avg[sa_off + i] = v;
    const real avg = sqrt(v) + eps;
    if (use_momentum) {
        const real b = momentum * buf[buf_off + i] + g / avg;
        buf[buf_off + i] = b;
        p[p_off + i] = param - lr * b;
    } else {
        p[p_off + i] = param - lr * (g / avg);
    }
}

/* torch.optim.Adam (L2 weight decay added to the gradient, not AdamW;
 * amsgrad=False). The host passes, for step count t ≥ 1 (this step included):
 *   step_size = lr / (1 − β1^t),  bc2_sqrt = (1 − β2^t)^½
 *   g ← g + wd·p;  m ← lerp(m, g, 1−β1);  v ← β2·v + (1−β2)·g²
 *   p ← p − step_size · m / (√v / bc2_sqrt + ε)
 * lerp is torch's: a + w·(b−a) for w < ½, else b − (b−a)·(1−w). */
__kernel void adam_step(const ulong n, const real one_minus_beta1, const real beta2,
                        const real one_minus_beta2, const real step_size, const real bc2_sqrt,
                        const real eps, const real weight_decay,
                        __global real *p, const ulong p_off,
                        __global const real *grad, const ulong grad_off,
                        __global real *exp_avg, const ulong m_off,
                        __global real *exp_avg_sq, const ulong v_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real param = p[p_off + i];
    real g = grad[grad_off + i];
    if (weight_decay != REAL_C(0.0)) g = g + weight_decay * param;
    const real m0 = exp_avg[m_off + i];
    const real w = one_minus_beta1;
    const real m = w < REAL_C(0.5) ? m0 + w * (g - m0) : g - (g - m0) * (REAL_C(1.0) - w);
    const real v = beta2 * exp_avg_sq[v_off + i] + one_minus_beta2 * g * g;
    exp_avg[m_off + i] = m;
    exp_avg_sq[v_off + i] = v;
    const real denom = sqrt(v) / bc2_sqrt + eps;
    p[p_off + i] = param - step_size * (m / denom);
}

/* torch.optim.SGD:
 *   g ← g + wd·p
 *   momentum ≠ 0: b ← g on the first step (torch's buffer is None then),
 *                 else b ← μ·b + (1−dampening)·g;
 *                 g ← g + μ·b (nesterov) or g ← b
 *   p ← p − lr·g
 * buf is touched only when use_momentum is 1. */
__kernel void sgd_step(const ulong n, const uint use_momentum, const uint first_step,
                       const uint nesterov, const real lr, const real momentum,
                       const real one_minus_dampening, const real weight_decay,
                       __global real *p, const ulong p_off,
                       __global const real *grad, const ulong grad_off,
                       __global real *buf, const ulong buf_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real param = p[p_off + i];
    real g = grad[grad_off + i];
    if (weight_decay != REAL_C(0.0)) g = g + weight_decay * param;
    if (use_momentum) {
        const real b = first_step ? g : momentum * buf[buf_off + i] + one_minus_dampening * g;
        buf[buf_off + i] = b;
        g = nesterov ? g + momentum * b : b;
    }
    p[p_off + i] = param - lr * g;
}

/* GAN_stability's update_average: p_ema ← β·p_ema + (1−β)·p. */
__kernel void ema_update(const ulong n, const real beta, const real one_minus_beta,
                         __global real *p_ema, const ulong ema_off,
                         __global const real *p, const ulong p_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    p_ema[ema_off + i] = beta * p_ema[ema_off + i] + one_minus_beta * p[p_off + i];
}
