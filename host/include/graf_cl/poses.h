/* graf_cl/poses.h — GRAF's camera poses. Include <graf_cl.h>. */
#ifndef GRAF_CL_POSES_H
#define GRAF_CL_POSES_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------- ops: poses */
/* kernels/poses.cl · pygraf_cl/poses.py · tests/test_poses.py
 *
 * c2w: [B, 3, 4] or [B, 4, 4] (then the last row is 0 0 0 1), dense,
 * row-major: c2w[b] = [R | eye], R's columns the camera axes x, y, z.
 * GRAF's sample_pose / to_sphere / look_at (graf/utils.py):
 *   θ = 2πu (azimuth), φ = arccos(1 − 2v) (polar angle from +z),
 *   eye = r·(sinφ cosθ, sinφ sinθ, cosφ), looking at the origin, up = +z,
 *   z = eye/max(|eye|, ε), x = (up × z)/max(|up × z|, ε),
 *   y = (z × x)/max(|z × x|, ε), ε = 1e-5.
 * At a pole (v = 0 or 1) x = y = 0 and R = [0 0 z], finite, as GRAF gives.
 * Uniform u, v on [0, 1) put cameras uniformly on the sphere; GRAF's
 * polar-angle limits in degrees map to v = (1 − cos φ)/2 (85° ↔ 0.45642).
 * No gradients: poses are sampled inputs of the generator. */

/* Ranges of u, v and the radius r. Valid: all finite, umin ≤ umax,
 * 0 ≤ vmin ≤ vmax ≤ 1, 0 < rmin ≤ rmax (rmin == rmax: a fixed radius). */
typedef struct graf_pose_ranges {
    double umin, umax, vmin, vmax, rmin, rmax;
} graf_pose_ranges;

/* uniforms [B, 3] (the u, v, r draws, in [0, 1)) → c2w, with
 * u = umin + (umax − umin)·U_u and v, r alike (numpy.random.uniform's form).
 * The ranges are passed to the kernel in the tensors' dtype. */
GRAF_API graf_status graf_poses_from_uniforms(graf_context *ctx, const graf_pose_ranges *ranges,
                                              const graf_tensor *uniforms, const graf_tensor *c2w,
                                              cl_event *event);

/* azimuth_deg, polar_deg, radius: [B] each (degrees; polar from +z) → c2w,
 * eye = radius·(sinφ cosθ, sinφ sinθ, cosφ), θ = azimuth, φ = polar
 * (GRAF's polar_to_cartesian, then look_at). */
GRAF_API graf_status graf_poses_from_angles(graf_context *ctx, const graf_tensor *azimuth_deg,
                                            const graf_tensor *polar_deg, const graf_tensor *radius,
                                            const graf_tensor *c2w, cl_event *event);

/* B random poses: graf_rng_uniform(seed, stream, counter) into scratch
 * [B, 3] (pose b uses elements counter + 3b, +1, +2 for u, v, r; the next
 * draw of this stream may start at counter + 3B), then
 * graf_poses_from_uniforms. scratch: dense, c2w's dtype, caller-owned; it
 * holds the uniforms afterwards. Everything is validated before anything
 * is enqueued; event receives the pose kernel's event. */
GRAF_API graf_status graf_poses_sample(graf_context *ctx, uint64_t seed, uint32_t stream,
                                       uint64_t counter, const graf_pose_ranges *ranges,
                                       const graf_tensor *scratch, const graf_tensor *c2w,
                                       cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
