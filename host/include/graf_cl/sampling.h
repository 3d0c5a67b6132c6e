/* graf_cl/sampling.h — sample depths and points along rays (NeRF semantics).
 * Include <graf_cl.h>. */
#ifndef GRAF_CL_SAMPLING_H
#define GRAF_CL_SAMPLING_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* --------------------------------------------------------- ops: sampling */
/* kernels/sampling.cl · pygraf_cl/sampling.py · tests/test_sampling.py
 *
 * All tensors are dense row-major of one dtype unless said otherwise; R rays.
 * Random numbers come in as tensors of U(0,1) values (e.g. from the RNG
 * family), so every op here is deterministic given its inputs. No backward:
 * NeRF/GRAF detach the samples.
 * options: NULL for the defaults; the tensors decide the dtype
 * (options->dtype is ignored), wg_x is the work-group size (one work-item per
 * ray); features are ignored.
 *
 * Hierarchical sampling (NeRF, unused by GRAF's configs, graf.md §3) chains:
 *   composite_forward(..., weights) → sample_midpoints(z) → sample_pdf(mids,
 *   weights[:, 1:-1] as a strided view) → sample_merge(z, samples) →
 *   sample_points(rays_o, rays_d, merged). */

/* Stratified depths (graf.md §2.4):
 *   t_i = linspace(0, 1, N)_i;  z_i = near·(1−t_i) + far·t_i, or with lindisp
 *   z_i = 1 / ((1/near)·(1−t_i) + (1/far)·t_i);
 *   r_max > 0: per ray, near and far are shifted by −(r_max − |rays_o|), GRAF's
 *   variable camera radius (graf.md §2.2); r_max ≤ 0: no shift;
 *   u [R,N] (NULL: no perturbation, NeRF's perturb = 0): mids_i = (z_i + z_{i+1})/2,
 *   lower = [z_0, mids], upper = [mids, z_{N−1}], z = lower + (upper − lower)·u.
 * Writes z_vals [R,N], pts [R,N,3] = rays_o + rays_d·z (rays_d is not
 * normalised: z is depth along the camera axis) and viewdirs [R,3] = d/|d|
 * (a zero direction gives NaN, as in torch). near, far, r_max: finite. */
GRAF_API graf_status graf_sample_stratified(graf_context *ctx, const graf_build_options *options,
                                            double near, double far, int lindisp, double r_max,
                                            const graf_tensor *rays_o, const graf_tensor *rays_d,
                                            const graf_tensor *u, const graf_tensor *z_vals,
                                            const graf_tensor *pts, const graf_tensor *viewdirs,
                                            cl_event *event);

/* pts [R,N,3] = rays_o [R,3] + rays_d [R,3]·z_vals [R,N] (e.g. after a merge). */
GRAF_API graf_status graf_sample_points(graf_context *ctx, const graf_build_options *options,
                                        const graf_tensor *rays_o, const graf_tensor *rays_d,
                                        const graf_tensor *z_vals, const graf_tensor *pts,
                                        cl_event *event);

/* mids [R,N−1] = (z_vals[:, 1:] + z_vals[:, :-1]) / 2, NeRF's z_vals_mid; N ≥ 2. */
GRAF_API graf_status graf_sample_midpoints(graf_context *ctx, const graf_build_options *options,
                                           const graf_tensor *z_vals, const graf_tensor *mids,
                                           cl_event *event);

/* NeRF's sample_pdf (graf.md §3): Ni samples [R,Ni] from the piecewise-constant
 * pdf of weights [R,Nb] over bins [R,Nb+1]:
 *   w' = weights + 1e−5; cdf = [0, cumsum(w'/Σw')]; idx = searchsorted(cdf, u, right=True);
 *   below = max(0, idx−1); above = min(Nb, idx); denom = cdf[above] − cdf[below],
 *   1 where < 1e−5; samples = bins[below] + (u − cdf[below])/denom·(bins[above] − bins[below]).
 * u [R,Ni] in [0,1], or NULL for det = linspace(0, 1, Ni). Finite for all-zero
 * weights (uniform pdf). weights ≥ 0. bins and weights may have strided rows
 * (strides {s, 1}): pass NeRF's weights[..., 1:-1] as a view, no copy.
 * The cdf ends at exactly 1 (torch's cumsum may end at 1 ± 1 ulp; that only
 * decides where u == 1 lands when the last bin's pdf is below 1e−5) and its
 * partial sums are compensated; otherwise the arithmetic is NeRF's. The
 * result is ill-conditioned where a sample lands in a bin of small pdf p:
 * d sample/d cdf = bin width / p (see tests/test_sampling.py). */
GRAF_API graf_status graf_sample_pdf(graf_context *ctx, const graf_build_options *options,
                                     const graf_tensor *bins, const graf_tensor *weights,
                                     const graf_tensor *u, const graf_tensor *samples,
                                     cl_event *event);

/* out [R,Na+Nb] = torch.sort(cat([a [R,Na], b [R,Nb]], -1), -1).values:
 * ascending, NaN last. Neither input needs to be sorted (a rank sort,
 * O((Na+Nb)²) per ray: meant for NeRF's few hundred samples per ray). */
GRAF_API graf_status graf_sample_merge(graf_context *ctx, const graf_build_options *options,
                                       const graf_tensor *a, const graf_tensor *b,
                                       const graf_tensor *out, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
