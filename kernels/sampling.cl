/* sampling.cl — where along each ray the generator is evaluated (graf.md
 * §2.4, §3), NeRF semantics. One work-item per ray; no backward (samples are
 * detached in NeRF/GRAF). Random numbers arrive as tensors of uniforms.
 *
 * sample_stratified  rays_o, rays_d [R,3] → z [R,N], pts [R,N,3], viewdirs [R,3]
 * sample_points      rays_o, rays_d [R,3], z [R,N] → pts [R,N,3]
 * sample_midpoints   z [R,N] → mids [R,N-1]  (the bins of sample_pdf)
 * sample_pdf         bins [R,Nb+1], weights [R,Nb] (row-strided) → [R,Ni]
 * sample_merge       a [R,Na], b [R,Nb] → sorted [R,Na+Nb]
 */
#include "graf_common.clh"

/* torch.linspace(0, 1, n)[i] (n == 1 gives 0). */
inline real unit_linspace(const uint i, const uint n)
{
    return n > 1 ? (real)i / (real)(n - 1) : REAL_C(0.0);
}

/* The unperturbed depth of sample i: linear in depth or in disparity. */
inline real depth_at(const uint i, const uint n, const real near, const real far,
                     const int lindisp)
{
    const real t = unit_linspace(i, n);
    if (lindisp)
        return REAL_C(1.0) / (REAL_C(1.0) / near * (REAL_C(1.0) - t) + REAL_C(1.0) / far * t);
    return near * (REAL_C(1.0) - t) + far * t;
}

/* near/far: scalars; r_max > 0 shifts both by -(r_max - |o|) per ray (GRAF's
 * variable radius, graf.md §2.2). has_u: u [R,N] perturbs each sample within
 * its interval between midpoints (NeRF's perturb), else the grid is used. */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void sample_stratified(const ulong n_rays, const uint n, const real near_in, const real far_in,
                       const int lindisp, const real r_max, const int has_u,
                       __global const real *rays_o, const ulong o_off,
                       __global const real *rays_d, const ulong d_off,
                       __global const real *u, const ulong u_off,
                       __global real *z, const ulong z_off,
                       __global real *pts, const ulong pts_off,
                       __global real *viewdirs, const ulong vd_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *o = rays_o + o_off + 3 * (ulong)r;
    __global const real *d = rays_d + d_off + 3 * (ulong)r;
    const real o0 = o[0], o1 = o[1], o2 = o[2];
    const real d0 = d[0], d1 = d[1], d2 = d[2];
    real near = near_in, far = far_in;
    if (r_max > REAL_C(0.0)) {
        const real shift = r_max - sqrt(o0 * o0 + o1 * o1 + o2 * o2);
        near -= shift;
        far -= shift;
    }
    __global real *zr = z + z_off + (ulong)r * n;
    __global real *pr = pts + pts_off + (ulong)r * n * 3;
    __global const real *ur = u + u_off + (ulong)r * n;
    real prev = depth_at(0, n, near, far, lindisp), cur = prev;
    for (uint i = 0; i < n; ++i) {
        const real next = i + 1 < n ? depth_at(i + 1, n, near, far, lindisp) : cur;
        real zi = cur;
        if (has_u) {
            /* lower = [z0, mids], upper = [mids, z_last], z = lower + (upper-lower)·u */
            const real lower = i > 0 ? REAL_C(0.5) * (cur + prev) : cur;
            const real upper = i + 1 < n ? REAL_C(0.5) * (next + cur) : cur;
            zi = lower + (upper - lower) * ur[i];
        }
        zr[i] = zi;
        pr[3 * i + 0] = o0 + d0 * zi;
        pr[3 * i + 1] = o1 + d1 * zi;
        pr[3 * i + 2] = o2 + d2 * zi;
        prev = cur;
        cur = next;
    }
    const real norm = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
    __global real *v = viewdirs + vd_off + 3 * (ulong)r;
    v[0] = d0 / norm;
    v[1] = d1 / norm;
    v[2] = d2 / norm;
}

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void sample_points(const ulong n_rays, const uint n,
                   __global const real *rays_o, const ulong o_off,
                   __global const real *rays_d, const ulong d_off,
                   __global const real *z, const ulong z_off,
                   __global real *pts, const ulong pts_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *o = rays_o + o_off + 3 * (ulong)r;
    __global const real *d = rays_d + d_off + 3 * (ulong)r;
    __global const real *zr = z + z_off + (ulong)r * n;
    __global real *pr = pts + pts_off + (ulong)r * n * 3;
    for (uint i = 0; i < n; ++i) {
        const real zi = zr[i];
        pr[3 * i + 0] = o[0] + d[0] * zi;
        pr[3 * i + 1] = o[1] + d[1] * zi;
        pr[3 * i + 2] = o[2] + d[2] * zi;
    }
}

/* mids[i] = (z[i] + z[i+1]) / 2, i < N-1 (NeRF's z_vals_mid). */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void sample_midpoints(const ulong n_rays, const uint n,
                      __global const real *z, const ulong z_off,
                      __global real *mids, const ulong mids_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *zr = z + z_off + (ulong)r * n;
    __global real *mr = mids + mids_off + (ulong)r * (n - 1);
    for (uint i = 0; i + 1 < n; ++i) mr[i] = REAL_C(0.5) * (zr[i + 1] + zr[i]);
}

/* The cdf is summed with graf_kahan_add (graf_common.clh): with positive
 * terms the partial sums stay monotone and within ~2 eps of exact, which
 * matters here: the sample's error is the cdf's error divided by the bin's pdf. */
/* Inverse-transform sampling of the piecewise-constant pdf given by weights
 * over bins (NeRF's sample_pdf, graf.md §3):
 *   w' = w + 1e-5;  cdf = [0, cumsum(w' / Σw')];  idx = searchsorted(cdf, u, right)
 *   below = max(0, idx-1), above = min(Nb, idx), denom = cdf[above] - cdf[below]
 *   (denom < 1e-5 → 1), t = (u - cdf[below]) / denom,
 *   sample = bins[below] + t·(bins[above] - bins[below]).
 * Differences that do not change the mathematics: cdf[Nb] is exactly 1 (torch's
 * cumsum may end at 1 ± ulp, which only decides where u == 1 lands), and
 * denom of adjacent entries is computed as w'[below] / Σw' directly instead
 * of by subtracting two cdf values (no cancellation).
 * has_u == 0: u = linspace(0, 1, Ni) (NeRF's det). Weights are read with a
 * row stride (the caller passes NeRF's weights[..., 1:-1] as a view). */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void sample_pdf(const ulong n_rays, const uint nb, const uint ni, const int has_u,
                __global const real *bins, const ulong bins_off, const ulong bins_stride,
                __global const real *weights, const ulong w_off, const ulong w_stride,
                __global const real *u, const ulong u_off,
                __global real *samples, const ulong s_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *br = bins + bins_off + (ulong)r * bins_stride;
    __global const real *wr = weights + w_off + (ulong)r * w_stride;
    __global const real *ur = u + u_off + (ulong)r * ni;
    __global real *sr = samples + s_off + (ulong)r * ni;
    const real pad = REAL_C(1e-5);

    real total = REAL_C(0.0), comp = REAL_C(0.0);
    for (uint j = 0; j < nb; ++j) graf_kahan_add(&total, &comp, wr[j] + pad);

    for (uint s = 0; s < ni; ++s) {
        const real us = has_u ? ur[s] : unit_linspace(s, ni);
        /* idx = number of cdf entries <= us; cdf[0] = 0. */
        uint idx = us >= REAL_C(0.0) ? 1 : 0;
        real cdf_below = REAL_C(0.0);
        if (idx) {
            real run = REAL_C(0.0), c = REAL_C(0.0);
            for (uint k = 1; k <= nb; ++k) {
                graf_kahan_add(&run, &c, wr[k - 1] + pad);
                const real cdf_k = k == nb ? REAL_C(1.0) : run / total;
                if (!(cdf_k <= us)) break;
                cdf_below = cdf_k;
                idx = k + 1;
            }
        }
        const uint below = idx > 0 ? idx - 1 : 0;
        const uint above = min(idx, nb);
        real denom = above > below ? (wr[below] + pad) / total : REAL_C(0.0);
        if (denom < pad) denom = REAL_C(1.0);
        const real t = (us - cdf_below) / denom;
        const real lo = br[below];
        sr[s] = lo + t * (br[above] - lo);
    }
}

/* NaN sorts after everything, as in torch.sort. */
inline int sort_less(const real a, const real b)
{
    return a < b || (isnan(b) && !isnan(a));
}

/* Stable rank of element j among the row's concatenation [a, b]: the number
 * of elements before it in sorted order. */
inline uint merge_rank(const real v, const uint j, __global const real *ar, const uint na,
                       __global const real *br, const uint nb)
{
    uint rank = 0;
    for (uint k = 0; k < na; ++k)
        rank += k < j ? !sort_less(v, ar[k]) : sort_less(ar[k], v);
    for (uint k = 0; k < nb; ++k)
        rank += na + k < j ? !sort_less(v, br[k]) : sort_less(br[k], v);
    return rank;
}

/* out = sort(cat(a, b)) per row, ascending (torch.sort values). A counting
 * (rank) sort: O((Na+Nb)^2) comparisons per ray, no scratch, every output
 * element written exactly once, and neither input needs to be sorted. */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void sample_merge(const ulong n_rays, const uint na, const uint nb,
                  __global const real *a, const ulong a_off,
                  __global const real *b, const ulong b_off,
                  __global real *out, const ulong out_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *ar = a + a_off + (ulong)r * na;
    __global const real *brow = b + b_off + (ulong)r * nb;
    __global real *orow = out + out_off + (ulong)r * (na + nb);
    for (uint j = 0; j < na; ++j) {
        const real v = ar[j];
        orow[merge_rank(v, j, ar, na, brow, nb)] = v;
    }
    for (uint j = 0; j < nb; ++j) {
        const real v = brow[j];
        orow[merge_rank(v, na + j, ar, na, brow, nb)] = v;
    }
}
