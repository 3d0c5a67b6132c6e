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

/* Per-image transposes between the generator's ray layout and the
 * discriminator's NCHW images (GRAF's rgb.view(B, K, K, 3).permute(0, 3, 1, 2)
 * after its ×2 − 1):
 *   rays_to_nchw:  y[b][c][p] = alpha · x[b][p][c] + beta
 *   nchw_to_rays:  x[b][p][c] = alpha · y[b][c][p]      (the backward: beta drops out)
 * n = B·P·C output elements; one work-item per output element (a gather). */
__kernel void rays_to_nchw(const ulong n, const ulong P, const ulong C, const real alpha,
                           const real beta, __global const real *x, const ulong x_off,
                           __global real *y, const ulong y_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const ulong per_image = P * C, b = i / per_image, r = i % per_image;
    const ulong c = r / P, p = r % P;
    y[y_off + i] = fma(alpha, x[x_off + b * per_image + p * C + c], beta);
}

__kernel void nchw_to_rays(const ulong n, const ulong P, const ulong C, const real alpha,
                           __global const real *y, const ulong y_off,
                           __global real *x, const ulong x_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    const ulong per_image = P * C, b = i / per_image, r = i % per_image;
    const ulong p = r / C, c = r % C;
    x[x_off + i] = alpha * y[y_off + b * per_image + c * P + p];
}
