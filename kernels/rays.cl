/* rays.cl — GRAF's pinhole rays (run_nerf_helpers_mod.get_rays) and its
 * FlexGridRaySampler patches (graf/transforms.py), one work-item per ray.
 *
 * Camera frame (NeRF/OpenGL): pixel (column i, row j) has the direction
 * ((i − W/2)/f, −(j − H/2)/f, −1) — no half-pixel offset — rotated by
 * R = c2w[:3, :3] and not normalised; every ray starts at the camera centre
 * c2w[:3, 3]. c2w is [B, rows, 4] row-major with rows = 3 or 4 (only the
 * first three rows are read). Outputs are [B, rays, 3] row-major.
 *
 * Patches: per batch element params (s, dx, dy); grid point (row j, column
 * i) of a K×K patch is x = s·lin_i + dx, y = s·lin_j + dy with
 * lin = linspace(−1, 1, K) (K = 1: lin = {−1}, as torch.linspace), in
 * grid_sample coordinates. The ray is computed directly at the fractional
 * pixel ((x + 1)/2·(W − 1), (y + 1)/2·(H − 1)): since directions are affine
 * in the pixel position this equals grid_sample(full-image rays, grid,
 * bilinear, align_corners=True) wherever the grid lies inside [−1, 1]² (GRAF's
 * sampler guarantees it; outside, this extends the pinhole model instead of
 * grid_sample's zero padding).
 *
 * No gradients: rays depend on sampled poses and patches only.
 */
#include "graf_common.clh"

/* R·(dx, dy, −1), summed in get_rays' order. */
inline void ray_store(__global const real *m, const real dx, const real dy,
                      __global real *o, __global real *d)
{
    for (int k = 0; k < 3; ++k) {
        d[k] = (m[4 * k] * dx + m[4 * k + 1] * dy) - m[4 * k + 2];
        o[k] = m[4 * k + 3];
    }
}

__kernel void rays_full(const ulong B, const ulong H, const ulong W, const uint c2w_rows,
                        const real focal,
                        __global const real *c2w, const ulong c2w_off,
                        __global real *rays_o, const ulong rays_o_off,
                        __global real *rays_d, const ulong rays_d_off)
{
    const size_t g = get_global_id(0);
    const ulong per = H * W;
    if (g >= B * per) return;
    const ulong b = g / per, p = g % per, j = p / W, i = p % W;
    const real dx = ((real)i - REAL_C(0.5) * (real)W) / focal;
    const real dy = -((real)j - REAL_C(0.5) * (real)H) / focal;
    ray_store(c2w + c2w_off + b * c2w_rows * 4, dx, dy, rays_o + rays_o_off + 3 * (ulong)g,
              rays_d + rays_d_off + 3 * (ulong)g);
}

/* linspace(−1, 1, K)[i] with one rounding: (2i − (K − 1)) / (K − 1). */
inline real ray_lin(const ulong i, const ulong K)
{
    if (K == 1) return REAL_C(-1.0);
    return ((real)(2 * i) - (real)(K - 1)) / (real)(K - 1);
}

__kernel void rays_patch(const ulong B, const ulong K, const ulong H, const ulong W,
                         const uint c2w_rows, const real focal,
                         __global const real *c2w, const ulong c2w_off,
                         __global const real *params, const ulong params_off,
                         __global real *rays_o, const ulong rays_o_off,
                         __global real *rays_d, const ulong rays_d_off)
{
    const size_t g = get_global_id(0);
    const ulong per = K * K;
    if (g >= B * per) return;
    const ulong b = g / per, p = g % per, j = p / K, i = p % K;
    __global const real *q = params + params_off + 3 * b;
    const real s = q[0];
    const real x = s * ray_lin(i, K) + q[1];
    const real y = s * ray_lin(j, K) + q[2];
    /* (px − W/2)/f with px = (x + 1)/2·(W − 1), rearranged to (x(W − 1) − 1)/(2f)
     * so that no rounded pixel position is subtracted from W/2. */
    const real dx = (x * (real)(W - 1) - REAL_C(1.0)) / (REAL_C(2.0) * focal);
    const real dy = -(y * (real)(H - 1) - REAL_C(1.0)) / (REAL_C(2.0) * focal);
    ray_store(c2w + c2w_off + b * c2w_rows * 4, dx, dy, rays_o + rays_o_off + 3 * (ulong)g,
              rays_d + rays_d_off + 3 * (ulong)g);
}

/* uniforms [B, 3] → params [B, 3] = (s, dx, dy):
 *   s  = min_scale + (max_scale − min_scale)·U0   (torch's uniform_(a, b) form)
 *   dx = (1 − s)·(2·U1 − 1),  dy = (1 − s)·(2·U2 − 1).
 * GRAF draws each offset as U(0, 1 − s) times a random sign; one uniform per
 * axis mapped onto [−(1 − s), 1 − s) has that same distribution. */
__kernel void patch_params(const ulong B, const real min_scale, const real max_scale,
                           __global const real *uniforms, const ulong uniforms_off,
                           __global real *params, const ulong params_off)
{
    const size_t b = get_global_id(0);
    if (b >= B) return;
    __global const real *u = uniforms + uniforms_off + 3 * (ulong)b;
    __global real *o = params + params_off + 3 * (ulong)b;
    const real s = min_scale + (max_scale - min_scale) * u[0];
    const real m = REAL_C(1.0) - s;
    o[0] = s;
    o[1] = m * (REAL_C(2.0) * u[1] - REAL_C(1.0));
    o[2] = m * (REAL_C(2.0) * u[2] - REAL_C(1.0));
}
