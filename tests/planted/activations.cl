/* planted/activations.cl — deliberately broken copies of kernels/activations.cl.
 * tests/test_harness.py builds these through the ordinary wrappers and
 * asserts that the oracle rejects each one. Every kernel has one bug: */
#include "graf_common.clh"

/* BUG: the last element is never written. */
__kernel void relu_forward(const ulong n, __global const real *x, const ulong x_off,
                           __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i + 1 >= n && n > 1) return;
    if (i >= n) return;
    const real v = x[x_off + i];
    y[y_off + i] = v > 0 ? v : 0;
}

/* BUG: modifies its input x. */
__kernel void relu_backward(const ulong n, __global real *x, const ulong x_off,
                            __global const real *dy, const ulong dy_off,
                            __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    dx[dx_off + i] = x[x_off + i] > 0 ? dy[dy_off + i] : 0;
    x[x_off + i] = 0;
}

/* BUG: off by 1e-4 relative — a plausible rounding slip. */
__kernel void leaky_relu_forward(const ulong n, const real slope, __global const real *x,
                                 const ulong x_off, __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real v = x[x_off + i];
    y[y_off + i] = (v > 0 ? v : v * slope) * (real)1.0001;
}

/* BUG: the bounds check lets work-item n write one element past the end. */
__kernel void sigmoid_forward(const ulong n, __global const real *x, const ulong x_off,
                              __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i > n) return;
    const real v = i < n ? x[x_off + i] : 0;
    y[y_off + i] = 1 / (1 + exp(-v));
}

/* BUG: forgets the (1 - s) factor. */
__kernel void sigmoid_backward(const ulong n, __global const real *x, const ulong x_off,
                               __global const real *dy, const ulong dy_off,
                               __global real *dx, const ulong dx_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real s = 1 / (1 + exp(-x[x_off + i]));
    dx[dx_off + i] = dy[dy_off + i] * s;
}

/* BUG: the naive form overflows to Inf for large x. */
__kernel void softplus_forward(const ulong n, const real beta, const real threshold,
                               __global const real *x, const ulong x_off,
                               __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real z = beta * x[x_off + i];
    y[y_off + i] = log(1 + exp(z)) / beta;
}
