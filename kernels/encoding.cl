/* encoding.cl — NeRF/GRAF positional encoding (graf.md §1.2), forward only.
 *
 * posenc_forward: x [M,3] → out [M, 3 + 6L], per row
 *   out = [x0 x1 x2, sin(2^0 x) (3), cos(2^0 x) (3), …, sin(2^(L-1) x), cos(2^(L-1) x)]
 *   with no π factor (the nerf-pytorch convention). One work-item per row.
 *   Rows of x and out may be strided (x_stride, out_stride in elements), so
 *   the encoding can land in a column range of a wider MLP input.
 *
 * Accuracy: 2^k·x is exact in floating point (a power of two), so the only
 * error is sin/cos itself. Arguments reach thousands (|x|·512), where
 * native_sin/native_cos have no accuracy guarantee; they are used only under
 * GRAF_FAST_MATH (tests/test_encoding.py measures what that costs).
 * No backward: GRAF's inputs (points, directions) need no gradient.
 */
#include "graf_common.clh"

/* sin and cos of one argument: sincos shares the range reduction (2.3x faster
 * than sin + cos on PoCL 3.1, bit-identical there). */
inline real posenc_sincos(const real a, real *c)
{
#if GRAF_FAST_MATH
    *c = native_cos(a);
    return native_sin(a);
#else
    return sincos(a, c);
#endif
}

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void posenc_forward(const ulong m, const uint n_freqs,
                    __global const real *x, const ulong x_off, const ulong x_stride,
                    __global real *out, const ulong out_off, const ulong out_stride)
{
    const size_t r = get_global_id(0);
    if (r >= m) return;
    __global const real *xr = x + x_off + (ulong)r * x_stride;
    __global real *o = out + out_off + (ulong)r * out_stride;
    const real x0 = xr[0], x1 = xr[1], x2 = xr[2];
    o[0] = x0;
    o[1] = x1;
    o[2] = x2;
    real f = REAL_C(1.0);
    for (uint k = 0; k < n_freqs; ++k) {
        real c0, c1, c2;
        const real s0 = posenc_sincos(f * x0, &c0);
        const real s1 = posenc_sincos(f * x1, &c1);
        const real s2 = posenc_sincos(f * x2, &c2);
        __global real *ok = o + 3 + 6 * (ulong)k;
        ok[0] = s0;
        ok[1] = s1;
        ok[2] = s2;
        ok[3] = c0;
        ok[4] = c1;
        ok[5] = c2;
        f += f; /* exact doubling */
    }
}
