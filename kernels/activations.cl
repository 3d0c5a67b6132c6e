/* activations.cl — element-wise activations, forward and backward.
 *
 * Conventions (shared by every kernel family):
 *   - one work-item per element, global size rounded up to the work-group
 *     size, so every kernel guards with `if (i >= n) return;`;
 *   - each tensor arrives as (buffer, element offset): the host passes the
 *     byte offset of its descriptor divided by the element size;
 *   - backward kernels take the forward *input* x and the upstream gradient dy
 *     and write dx, like torch's autograd formulas.
 */
#include "graf_common.clh"

__kernel void relu_forward(const ulong n,
                           __global const real *x, const ulong x_off,
                           __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    y[y_off + i] = v > REAL_C(0.0) ? v : REAL_C(0.0);
}

/* torch: grad is 0 where x <= 0 (threshold_backward with threshold 0). */
__kernel void relu_backward(const ulong n,
                            __global const real *x, const ulong x_off,
                            __global const real *dy, const ulong dy_off,
                            __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    dx[dx_off + i] = x[x_off + i] > REAL_C(0.0) ? dy[dy_off + i] : REAL_C(0.0);
}

__kernel void leaky_relu_forward(const ulong n, const real slope,
                                 __global const real *x, const ulong x_off,
                                 __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    y[y_off + i] = v > REAL_C(0.0) ? v : v * slope;
}

/* torch: the slope applies where x <= 0. */
__kernel void leaky_relu_backward(const ulong n, const real slope,
                                  __global const real *x, const ulong x_off,
                                  __global const real *dy, const ulong dy_off,
                                  __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real g = dy[dy_off + i];
    dx[dx_off + i] = x[x_off + i] > REAL_C(0.0) ? g : g * slope;
}

/* Stable for any x: exp is only ever taken of a non-positive number. */
inline real graf_sigmoid(const real v)
{
    const real e = GRAF_EXP(-fabs(v));
    const real r = REAL_C(1.0) / (REAL_C(1.0) + e);
    return v >= REAL_C(0.0) ? r : e * r;
}

__kernel void sigmoid_forward(const ulong n,
                              __global const real *x, const ulong x_off,
                              __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    y[y_off + i] = graf_sigmoid(x[x_off + i]);
}

__kernel void sigmoid_backward(const ulong n,
                               __global const real *x, const ulong x_off,
                               __global const real *dy, const ulong dy_off,
                               __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real s = graf_sigmoid(x[x_off + i]);
    dx[dx_off + i] = dy[dy_off + i] * s * (REAL_C(1.0) - s);
}

/* torch.nn.functional.softplus(x, beta, threshold): linear where
 * beta*x > threshold; otherwise log1p(exp(beta*x))/beta, written as
 * max(z,0) + log1p(exp(-|z|)) so that it never overflows. */
__kernel void softplus_forward(const ulong n, const real beta, const real threshold,
                               __global const real *x, const ulong x_off,
                               __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    const real z = beta * v;
    y[y_off + i] = z > threshold
        ? v
        : (fmax(z, REAL_C(0.0)) + log1p(GRAF_EXP(-fabs(z)))) / beta;
}

__kernel void softplus_backward(const ulong n, const real beta, const real threshold,
                                __global const real *x, const ulong x_off,
                                __global const real *dy, const ulong dy_off,
                                __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real z = beta * x[x_off + i];
    const real g = dy[dy_off + i];
    dx[dx_off + i] = z > threshold ? g : g * graf_sigmoid(z);
}

/* y = alpha·x + beta: scaling noise by its std, GRAF's rgb·2 − 1. */
__kernel void affine_forward(const ulong n, const real alpha, const real beta,
                             __global const real *x, const ulong x_off,
                             __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    y[y_off + i] = alpha * x[x_off + i] + beta;
}

/* dx = alpha·dy (x is unused but kept for the family's backward signature). */
__kernel void affine_backward(const ulong n, const real alpha, const real beta,
                              __global const real *x, const ulong x_off,
                              __global const real *dy, const ulong dy_off,
                              __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    (void)x;
    (void)beta;
    dx[dx_off + i] = alpha * dy[dy_off + i];
}
