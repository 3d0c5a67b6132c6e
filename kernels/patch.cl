/* patch.cl — bilinear patches of real images (GRAF's ImgToPatch), one
 * work-item per output value.
 *
 * images: [N, H, W, C] row-major (NHWC, as images are stored and loaded),
 *   `real` values in [−1, 1], or uint8 (patch_extract_u8) converted on the
 *   fly as (u/255)·2 − 1 (torchvision's ToTensor, then GRAF's x·2 − 1).
 * params: [B, 3] = (s, dx, dy) per patch, as rays_patch takes them;
 * indices: B image indices (uint), or none (use_indices = 0: patch b reads
 *   image b). An index ≥ N gives a patch of NaN; nothing outside images is read.
 * out: [B, C, K, K] (NCHW, what the discriminator's conv takes).
 *
 * Patch pixel (row j, column i) samples the image at x = s·lin_i + dx,
 * y = s·lin_j + dy (lin = linspace(−1, 1, K)), exactly as
 * grid_sample(mode='bilinear', align_corners=True, padding_mode='zeros'):
 * ix = (x + 1)/2·(W − 1), iy = (y + 1)/2·(H − 1), the four neighbours
 * weighted by the fractional parts, neighbours outside the image counting 0.
 *
 * No backward: real patches only need dR1/dpatch, which the discriminator
 * computes; the images themselves are never trained.
 */
#include "graf_common.clh"

inline real patch_lin(const ulong i, const ulong K)
{
    if (K == 1) return REAL_C(-1.0);
    return ((real)(2 * i) - (real)(K - 1)) / (real)(K - 1);
}

/* The body both kernels share; FETCH(e) reads element e of the images. */
#define PATCH_BODY(FETCH)                                                             \
    const size_t g = get_global_id(0);                                                \
    const ulong kk = K * K;                                                           \
    if (g >= B * C * kk) return;                                                      \
    const ulong b = g / (C * kk), c = (g / kk) % C, j = (g % kk) / K, i = g % K;      \
    const ulong n = use_indices ? (ulong)indices[indices_off + b] : b;                \
    if (n >= N) {                                                                     \
        out[out_off + g] = NAN;                                                       \
        return;                                                                       \
    }                                                                                 \
    __global const real *q = params + params_off + 3 * b;                             \
    const real x = q[0] * patch_lin(i, K) + q[1];                                     \
    const real y = q[0] * patch_lin(j, K) + q[2];                                     \
    const real ix = (x + REAL_C(1.0)) * REAL_C(0.5) * (real)(W - 1);                  \
    const real iy = (y + REAL_C(1.0)) * REAL_C(0.5) * (real)(H - 1);                  \
    const real fx0 = floor(ix), fy0 = floor(iy);                                      \
    const real wx1 = ix - fx0, wy1 = iy - fy0;                                        \
    const real wx0 = REAL_C(1.0) - wx1, wy0 = REAL_C(1.0) - wy1;                      \
    const ulong base = n * H * W * C + c;                                             \
    real acc = REAL_C(0.0);                                                           \
    for (int dy = 0; dy < 2; ++dy) {                                                  \
        const real yy = fy0 + (real)dy;                                               \
        if (!(yy >= REAL_C(0.0) && yy < (real)H)) continue;                           \
        real row = REAL_C(0.0);                                                       \
        for (int dx = 0; dx < 2; ++dx) {                                              \
            const real xx = fx0 + (real)dx;                                           \
            if (!(xx >= REAL_C(0.0) && xx < (real)W)) continue;                       \
            const ulong e = base + ((ulong)yy * W + (ulong)xx) * C;                   \
            row += (dx ? wx1 : wx0) * FETCH(e);                                       \
        }                                                                             \
        acc += (dy ? wy1 : wy0) * row;                                                \
    }                                                                                 \
    out[out_off + g] = acc

#define PATCH_FETCH_REAL(e) images[images_off + (e)]
/* ToTensor's u/255 in float, then ·2 − 1. */
#define PATCH_FETCH_U8(e) ((real)images[images_off + (e)] / REAL_C(255.0) * REAL_C(2.0) - REAL_C(1.0))

__kernel void patch_extract(const ulong B, const ulong N, const ulong H, const ulong W,
                            const ulong C, const ulong K,
                            __global const real *images, const ulong images_off,
                            __global const real *params, const ulong params_off,
                            __global const uint *indices, const ulong indices_off,
                            const uint use_indices,
                            __global real *out, const ulong out_off)
{
    PATCH_BODY(PATCH_FETCH_REAL);
}

__kernel void patch_extract_u8(const ulong B, const ulong N, const ulong H, const ulong W,
                               const ulong C, const ulong K,
                               __global const uchar *images, const ulong images_off,
                               __global const real *params, const ulong params_off,
                               __global const uint *indices, const ulong indices_off,
                               const uint use_indices,
                               __global real *out, const ulong out_off)
{
    PATCH_BODY(PATCH_FETCH_U8);
}
