/* graf_cl/rays.h — GRAF's pinhole rays and FlexGridRaySampler patches. Include <graf_cl.h>. */
#ifndef GRAF_CL_RAYS_H
#define GRAF_CL_RAYS_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* -------------------------------------------------------------- ops: rays */
/* kernels/rays.cl · pygraf_cl/rays.py · tests/test_rays.py
 *
 * Pinhole rays as GRAF's get_rays: pixel (column i, row j) has the camera-
 * frame direction ((i − W/2)/f, −(j − H/2)/f, −1) — no half-pixel offset,
 * the camera looks down −z with y up — rotated by R = c2w[:3, :3], not
 * normalised; the origin is the camera centre c2w[:3, 3]. So the depth
 * along a ray is depth along the optical axis (near/far are planes).
 * c2w: [B, 3, 4] or [B, 4, 4] (only the first three rows are read).
 * f: focal length in pixels, (W/2)/tan(fov/2).
 * Patches as GRAF's FlexGridRaySampler: params [B, 3] = (s, dx, dy) per
 * batch element; K×K grid points x = s·lin_i + dx, y = s·lin_j + dy with
 * lin = linspace(−1, 1, K), in grid_sample coordinates (±1: the centres of
 * the first and last pixels, align_corners=True).
 * All tensors dense, one dtype. No gradients: rays depend only on sampled
 * poses and patches. */

/* rays_o, rays_d: [B, H·W, 3], pixel p = j·W + i. H, W ≥ 1; focal > 0. */
GRAF_API graf_status graf_rays_full(graf_context *ctx, const graf_tensor *c2w, size_t H, size_t W,
                                    double focal, const graf_tensor *rays_o,
                                    const graf_tensor *rays_d, cl_event *event);

/* rays_o, rays_d: [B, K·K, 3], ray p = j·K + i (patch row j, column i), the
 * ray through the fractional pixel ((x + 1)/2·(W − 1), (y + 1)/2·(H − 1)).
 * Equals grid_sample(full-image rays as 3×H×W, grid, 'bilinear',
 * align_corners=True) while the grid lies in [−1, 1]² (|d| ≤ 1 − s, which
 * graf_patch_params guarantees); outside it extends the pinhole model
 * rather than zero-padding. K, H, W ≥ 1; focal > 0. */
GRAF_API graf_status graf_rays_patch(graf_context *ctx, const graf_tensor *c2w,
                                     const graf_tensor *params, size_t H, size_t W, double focal,
                                     size_t K, const graf_tensor *rays_o,
                                     const graf_tensor *rays_d, cl_event *event);

/* uniforms [B, 3] in [0, 1) → params [B, 3] = (s, dx, dy):
 *   s = min_scale + (max_scale − min_scale)·U0,
 *   dx = (1 − s)·(2·U1 − 1), dy = (1 − s)·(2·U2 − 1).
 * GRAF draws |d| ~ U(0, 1 − s) and a random sign; one uniform per axis
 * mapped onto [−(1 − s), 1 − s) has the same distribution, so the patch
 * stays inside the image. 0 < min_scale ≤ max_scale ≤ 1. */
GRAF_API graf_status graf_patch_params(graf_context *ctx, double min_scale, double max_scale,
                                       const graf_tensor *uniforms, const graf_tensor *params,
                                       cl_event *event);

/* GRAF's annealed lower patch scale at `iteration` (host only, no context):
 * scale_anneal > 0: min(0.9, max(min_scale, max_scale·exp(−k·scale_anneal)))
 * with k = 3·floor(iteration/1000) — a staircase, 0.9 until ~15k, ≈ 0.69 at
 * 50k, ≈ 0.47 at 100k, min_scale 0.25 from 185k for GRAF's defaults
 * (0.25, 1, 0.0025); scale_anneal ≤ 0: min_scale (no 0.9 cap, as GRAF).
 * 0 < min_scale ≤ max_scale ≤ 1 and a finite scale_anneal, else
 * GRAF_ERROR_INVALID_ARGUMENT. The result is ≤ max_scale, and ≥ min_scale
 * unless min_scale > 0.9 with annealing on (GRAF's cap wins then). */
GRAF_API graf_status graf_patch_min_scale(uint64_t iteration, double min_scale, double max_scale,
                                          double scale_anneal, double *out);

#ifdef __cplusplus
}
#endif
#endif
