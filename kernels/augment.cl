/* augment.cl — the chairs generator's target augmentation (chairs.md §A.1):
 * one kernel resamples each target image and its mask with the same spatial
 * transform and recolours the image, driven by the transformation vector θ
 * that the network also receives. One work-item per output pixel.
 *
 * θ [B, 8] per image (the authors' 8 effective parameters, in the order of
 * their AugmentationCoeff fields; multiplicative ones as logs, so θ = 0 is
 * the identity, bit for bit):
 *   0 dx, 1 dy     translation, in output widths/heights (+x right, +y down)
 *   2 angle        rotation in radians (+ turns +x towards +y: clockwise on screen)
 *   3 log zoom_x, 4 log zoom_y   scale (> 0 enlarges the chair)
 *   5 log saturation             chroma scale about the grey axis
 *   6 log brightness             scales R, G and B (the authors' lmult_mult)
 *   7 hue          rotation of the chroma about the grey axis, radians
 *
 * images [N, H, H, 4]: NHWC, RGB in [0, 1] and the mask (coverage) as the
 *   fourth channel; `real` or uint8 (augment_target_u8: u/255).
 * indices: B image indices (uint) or none (use_indices 0: image b).
 *   An index ≥ N gives NaN outputs; nothing outside images is read.
 * rgb [B, 3, S, S], mask [B, CM, S, S] (CM 1 or 3, the authors' 3-channel
 *   mask target): NCHW, the network's output layout.
 *
 * Output pixel (oy, ox) has centred coordinates q = (ox + ½ − S/2, oy + ½ − S/2)
 * in output pixels; it reads the source point
 *   r = diag(1/zoom_x, 1/zoom_y) · R(−angle) · (q − (dx, dy)·S)
 * at input pixel (r·H/S + H/2 − ½) — grid_sample(bilinear,
 * align_corners=False, padding zeros) at affine_grid's normalised point r·2/S.
 * The chair premultiplied by its mask (colour·mask, "on black") and the mask
 * are what is resampled, so the zero padding outside the image is empty
 * background for both. Colour then acts on the premultiplied p (it is linear,
 * so it commutes with the mask):
 *   p' = α p + β (p_r + p_g + p_b) + γ (p_b − p_g, p_r − p_b, p_g − p_r)
 *   α = b s cos h,  β = b (1 − s cos h)/3,  γ = b s sin h / √3
 * (b brightness, s saturation, h hue: b · [grey part + s · chroma rotated by
 * h about (1,1,1)], Rodrigues' formula), clamped to [0, m'] (a valid colour
 * of coverage m'). rgb = p' (background 0: the authors' image × mask) or
 * p' + (1 − m') (background 1: composited on white); mask = m'.
 *
 * No backward: the targets are data, not trained.
 */
#include "graf_common.clh"

/* The body both kernels share; FETCH(e) reads element e of the images. */
#define AUGMENT_BODY(FETCH)                                                           \
    const size_t g = get_global_id(0);                                                \
    const ulong ss = S * S;                                                           \
    if (g >= B * ss) return;                                                          \
    const ulong b = g / ss, oy = (g % ss) / S, ox = g % S;                            \
    const ulong n = use_indices ? (ulong)indices[indices_off + b] : b;                \
    __global real *rgb_p = rgb + rgb_off + b * 3 * ss + oy * S + ox;                  \
    __global real *mask_p = mask + mask_off + b * CM * ss + oy * S + ox;              \
    if (n >= N) {                                                                     \
        for (int c = 0; c < 3; ++c) rgb_p[c * ss] = NAN;                              \
        for (ulong c = 0; c < CM; ++c) mask_p[c * ss] = NAN;                          \
        return;                                                                       \
    }                                                                                 \
    __global const real *th = theta + theta_off + 8 * b;                              \
    const real half_s = (real)S * REAL_C(0.5);                                        \
    const real qx = ((real)ox + REAL_C(0.5) - half_s) - th[0] * (real)S;              \
    const real qy = ((real)oy + REAL_C(0.5) - half_s) - th[1] * (real)S;              \
    const real ca = cos(th[2]), sa = sin(th[2]);                                      \
    const real rx = (ca * qx + sa * qy) * exp(-th[3]);                                \
    const real ry = (ca * qy - sa * qx) * exp(-th[4]);                                \
    const real scale = (real)H / (real)S, half_h = (real)H * REAL_C(0.5);             \
    const real ix = rx * scale + (half_h - REAL_C(0.5));                              \
    const real iy = ry * scale + (half_h - REAL_C(0.5));                              \
    const real fx0 = floor(ix), fy0 = floor(iy);                                      \
    const real wx1 = ix - fx0, wy1 = iy - fy0;                                        \
    const real wx0 = REAL_C(1.0) - wx1, wy0 = REAL_C(1.0) - wy1;                      \
    const ulong base = n * H * H * 4;                                                 \
    real p[3] = {REAL_C(0.0), REAL_C(0.0), REAL_C(0.0)};                              \
    real m = REAL_C(0.0);                                                             \
    for (int dy = 0; dy < 2; ++dy) {                                                  \
        const real yy = fy0 + (real)dy;                                               \
        if (!(yy >= REAL_C(0.0) && yy < (real)H)) continue;                           \
        real row[3] = {REAL_C(0.0), REAL_C(0.0), REAL_C(0.0)}, row_m = REAL_C(0.0);   \
        for (int dx = 0; dx < 2; ++dx) {                                              \
            const real xx = fx0 + (real)dx;                                           \
            if (!(xx >= REAL_C(0.0) && xx < (real)H)) continue;                       \
            const ulong e = base + ((ulong)yy * H + (ulong)xx) * 4;                   \
            const real w = dx ? wx1 : wx0, a = FETCH(e + 3);                          \
            for (int c = 0; c < 3; ++c) row[c] += w * (FETCH(e + c) * a);             \
            row_m += w * a;                                                           \
        }                                                                             \
        const real w = dy ? wy1 : wy0;                                                \
        for (int c = 0; c < 3; ++c) p[c] += w * row[c];                               \
        m += w * row_m;                                                               \
    }                                                                                 \
    const real bright = exp(th[6]), sat = exp(th[5]);                                 \
    const real sc = sat * cos(th[7]);                                                 \
    const real alpha = bright * sc;                                                   \
    const real beta = bright * (REAL_C(1.0) - sc) / REAL_C(3.0);                      \
    const real gamma = bright * sat * sin(th[7]) / sqrt(REAL_C(3.0));                 \
    const real grey = p[0] + p[1] + p[2];                                             \
    const real turn[3] = {p[2] - p[1], p[0] - p[2], p[1] - p[0]};                    \
    const real white = background ? REAL_C(1.0) - m : REAL_C(0.0);                    \
    for (int c = 0; c < 3; ++c) {                                                     \
        const real v = alpha * p[c] + beta * grey + gamma * turn[c];                 \
        rgb_p[c * ss] = fmin(fmax(v, REAL_C(0.0)), m) + white;                        \
    }                                                                                 \
    for (ulong c = 0; c < CM; ++c) mask_p[c * ss] = m

#define AUGMENT_FETCH_REAL(e) images[images_off + (e)]
#define AUGMENT_FETCH_U8(e) ((real)images[images_off + (e)] / REAL_C(255.0))

__kernel void augment_target(const ulong B, const ulong N, const ulong H, const ulong S,
                             const ulong CM, const uint background,
                             __global const real *images, const ulong images_off,
                             __global const uint *indices, const ulong indices_off,
                             const uint use_indices,
                             __global const real *theta, const ulong theta_off,
                             __global real *rgb, const ulong rgb_off,
                             __global real *mask, const ulong mask_off)
{
    AUGMENT_BODY(AUGMENT_FETCH_REAL);
}

__kernel void augment_target_u8(const ulong B, const ulong N, const ulong H, const ulong S,
                                const ulong CM, const uint background,
                                __global const uchar *images, const ulong images_off,
                                __global const uint *indices, const ulong indices_off,
                                const uint use_indices,
                                __global const real *theta, const ulong theta_off,
                                __global real *rgb, const ulong rgb_off,
                                __global real *mask, const ulong mask_off)
{
    AUGMENT_BODY(AUGMENT_FETCH_U8);
}

/* θ from uniforms (graf_rng_uniform): u [B, 8] in [0, 1) → theta [B, 8].
 * Each parameter is x_k = (2u_k − 1)·spread_k·coeff, the authors'
 * uniform_bernoulli draws (prob 1, mean 0) with the spread scaled by the
 * schedule coefficient; u_k are, in order, dx, dy, angle, log zoom,
 * log squeeze, log saturation, log brightness, hue, and the squeeze
 * multiplies zoom_x and divides zoom_y: θ3 = x3 + x4, θ4 = x3 − x4.
 * In place (u == theta) is allowed: each work-item reads its row first. */
__kernel void augment_theta(const ulong B, const real coeff,
                            const real s0, const real s1, const real s2, const real s3,
                            const real s4, const real s5, const real s6, const real s7,
                            __global const real *u, const ulong u_off,
                            __global real *theta, const ulong theta_off)
{
    const size_t b = get_global_id(0);
    if (b >= B) return;
    const real spread[8] = {s0, s1, s2, s3, s4, s5, s6, s7};
    real x[8];
    for (int k = 0; k < 8; ++k)
        x[k] = (REAL_C(2.0) * u[u_off + 8 * b + k] - REAL_C(1.0)) * (spread[k] * coeff);
    __global real *t = theta + theta_off + 8 * b;
    t[0] = x[0];
    t[1] = x[1];
    t[2] = x[2];
    t[3] = x[3] + x[4];
    t[4] = x[3] - x[4];
    t[5] = x[5];
    t[6] = x[6];
    t[7] = x[7];
}
