/* elementwise.cl — small whole-tensor utilities: a scaled add (gradient
 * accumulation) and the per-image horizontal flip of GRAF's augmentation.
 * One work-item per element of the output (activations.cl's conventions).
 */
#include "graf_common.clh"

/* y = alpha * x + beta * y. beta == 0 writes alpha * x without reading y, so
 * an uninitialised (NaN, poisoned) y is overwritten, as BLAS. The branch is
 * uniform across the launch. */
__kernel void axpby(const ulong n, const real alpha, const real beta,
                    __global const real *x, const ulong x_off,
                    __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const real ax = alpha * x[x_off + i];
    y[y_off + i] = beta == REAL_C(0.0) ? ax : fma(beta, y[y_off + i], ax);
}

/* x, y: [images][per_image] with rows of w along the last axis; u: [images].
 * Image b is mirrored along the rows where u[b] < p (NaN u: copied). A gather:
 * each output element reads its mirrored source, so y must not alias x. */
__kernel void image_hflip(const ulong n, const ulong per_image, const ulong w, const real p,
                          __global const real *x, const ulong x_off,
                          __global const real *u, const ulong u_off,
                          __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const ulong b = i / per_image, col = i % w;
    const ulong src = u[u_off + b] < p ? i - col + (w - 1 - col) : i;
    y[y_off + i] = x[x_off + src];
}
