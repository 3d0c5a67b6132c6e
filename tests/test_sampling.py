"""kernels/sampling.cl against float64 torch transcriptions of NeRF/GRAF
(graf.md §2.2, §2.4, §3): stratified samples, hierarchical (pdf) samples,
their merge, and the small helpers between them."""
import numpy as np
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.sampling as smp
from oracle import TOLERANCES
from pygraf_cl.options import BuildOptions

DTYPES = (np.float32, np.float64)
F64_EPS = float(np.finfo(np.float64).eps)


# ------------------------------------------------------------------ references
def stratified_ref(rays_o, rays_d, n, near, far, lindisp, r_max, u=None):
    """render_rays' z_vals and pts, with GRAF's variable-radius shift."""
    r = rays_o.shape[0]
    near_t = torch.full((r, 1), float(near), dtype=torch.float64)
    far_t = torch.full((r, 1), float(far), dtype=torch.float64)
    if r_max > 0:
        shift = (r_max - rays_o.norm(dim=-1)).view(-1, 1)
        near_t, far_t = near_t - shift, far_t - shift
    t = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
    if lindisp:
        z = 1.0 / (1.0 / near_t * (1.0 - t) + 1.0 / far_t * t)
    else:
        z = near_t * (1.0 - t) + far_t * t
    if u is not None:
        mids = 0.5 * (z[..., 1:] + z[..., :-1])
        upper = torch.cat([mids, z[..., -1:]], -1)
        lower = torch.cat([z[..., :1], mids], -1)
        z = lower + (upper - lower) * u
    pts = rays_o[..., None, :] + rays_d[..., None, :] * z[..., :, None]
    viewdirs = rays_d / torch.norm(rays_d, dim=-1, keepdim=True)
    return {"z_vals": z, "pts": pts, "viewdirs": viewdirs}


def sample_pdf_ref(bins, weights, u):
    """NeRF's sample_pdf with torch.searchsorted(right=True), in float64.

    One deliberate line: cdf[..., -1] = 1, as the kernel does (graf_cl/sampling.h).
    NeRF's cumsum may end at 1 ± 1 ulp, which decides only where u == 1 lands when
    the last bin's pdf is below 1e-5 (there the NeRF formula jumps by a bin width)."""
    weights = weights + 1e-5
    pdf = weights / torch.sum(weights, -1, keepdim=True)
    cdf = torch.cumsum(pdf, -1)
    cdf = torch.cat([torch.zeros_like(cdf[..., :1]), cdf], -1)
    cdf[..., -1] = 1.0
    u = u.contiguous()
    inds = torch.searchsorted(cdf, u, right=True)
    below = torch.max(torch.zeros_like(inds - 1), inds - 1)
    above = torch.min((cdf.shape[-1] - 1) * torch.ones_like(inds), inds)
    inds_g = torch.stack([below, above], -1)
    matched = [inds_g.shape[0], inds_g.shape[1], cdf.shape[-1]]
    cdf_g = torch.gather(cdf.unsqueeze(1).expand(matched), 2, inds_g)
    bins_g = torch.gather(bins.unsqueeze(1).expand(matched), 2, inds_g)
    denom = cdf_g[..., 1] - cdf_g[..., 0]
    denom = torch.where(denom < 1e-5, torch.ones_like(denom), denom)
    t = (u - cdf_g[..., 0]) / denom
    samples = bins_g[..., 0] + t * (bins_g[..., 1] - bins_g[..., 0])
    return samples, cdf, denom, bins_g[..., 1] - bins_g[..., 0]


def det_u(r, ni):
    return torch.linspace(0.0, 1.0, ni, dtype=torch.float64).expand(r, ni)


# ---------------------------------------------------------------- ray inputs
def graf_rays(oracle, r, radius=(9.5, 10.5)):
    """Rays like GRAF's: origins on a sphere of radius U(radius), unnormalised
    directions towards the origin with a lateral spread (|d| ≥ 1)."""
    v = oracle.randn(r, 3)
    o = v / np.linalg.norm(v, axis=1, keepdims=True) * oracle.uniform(*radius, r, 1)
    d = -o / np.linalg.norm(o, axis=1, keepdims=True) + oracle.uniform(-0.3, 0.3, r, 3)
    return o, d


def pts_tolerance(dtype, o, d, far):
    """pts = o + d·z cancels (|o| ≈ 10, the result ≈ 0 near the origin), so its
    error scales with |o| + |d|·|z|, not with |pts|: z carries ≤ ~4 eps·|z|, the
    product and sum 2 eps more; 8 eps·max(|o| + |d|·|z|) bounds it."""
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    eps = float(np.finfo(dtype).eps)
    scale = float(np.abs(o).max() + np.abs(d).max() * abs(far) * 1.1)
    return (rtol, atol + 8 * eps * scale)


# -------------------------------------------------------------- stratified
CASES = [  # (R, N, lindisp, perturb, r_max)
    (1, 1, False, False, 0.0), (1, 1, False, True, 0.0), (7, 2, False, True, 0.0),
    (33, 64, False, True, 10.5), (33, 64, False, False, 10.5), (65, 7, True, True, 0.0),
    (65, 24, True, False, 10.5), (130, 33, False, True, 0.0),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("r,n,lindisp,perturb,r_max", CASES)
def test_sample_stratified(oracle, r, n, lindisp, perturb, r_max, dtype):
    near, far = 7.5, 12.5
    o, d = graf_rays(oracle, r)
    inputs = {"rays_o": o, "rays_d": d}
    if perturb:
        u = oracle.uniform(0.0, 1.0, r, n)
        u[0, 0] = 0.0  # the interval ends are hit exactly
        u[-1, -1] = 1.0
        inputs["u"] = u

    def run(rays_o, rays_d, z_vals, pts, viewdirs, u=None):
        smp.sample_stratified(rays_o, rays_d, n, near, far, lindisp, r_max, u=u,
                              z_vals=z_vals, pts=pts, viewdirs=viewdirs)

    oracle.check(run, lambda rays_o, rays_d, u=None: stratified_ref(rays_o, rays_d, n, near, far,
                                                                    lindisp, r_max, u),
                 inputs, {"z_vals": (r, n), "pts": (r, n, 3), "viewdirs": (r, 3)}, dtype=dtype,
                 tol={"pts": pts_tolerance(dtype, o, d, far + 1.0)})


def test_sample_stratified_radius_shift_keeps_the_slab_fixed(queue):
    """GRAF §2.2: with radius U(9.5, 10.5) and near/far 7.5/12.5 shifted by
    −(r_max − |o|), every ray's samples span the same world-space slab: from
    3.0 units in front of the origin (along the ray) to 2.0 behind it."""
    o = np.array([[0, 0, 9.5], [0, 10.5, 0], [10.0, 0, 0]], np.float32)
    d = -o / np.linalg.norm(o, axis=1, keepdims=True)  # unit directions through the origin
    z, pts, _ = smp.sample_stratified(cla.to_device(queue, o), cla.to_device(queue, d.astype(np.float32)),
                                      5, 7.5, 12.5, r_max=10.5)
    in_front = -(pts.get() * d[:, None, :]).sum(-1)  # distance in front of the origin, camera side > 0
    np.testing.assert_allclose(in_front[:, 0], 3.0, atol=2e-6)
    np.testing.assert_allclose(in_front[:, -1], -2.0, atol=2e-6)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("r,n", [(1, 1), (7, 2), (65, 33)])
def test_sample_points_and_midpoints(oracle, r, n, dtype):
    o, d = graf_rays(oracle, r)
    z = np.sort(oracle.uniform(7.5, 12.5, r, n), axis=1)
    oracle.check(lambda rays_o, rays_d, z_vals, pts: smp.sample_points(rays_o, rays_d, z_vals, out=pts),
                 lambda rays_o, rays_d, z_vals: {
                     "pts": rays_o[..., None, :] + rays_d[..., None, :] * z_vals[..., :, None]},
                 {"rays_o": o, "rays_d": d, "z_vals": z}, {"pts": (r, n, 3)}, dtype=dtype,
                 tol=pts_tolerance(dtype, o, d, 12.5))
    if n >= 2:
        oracle.check(lambda z_vals, mids: smp.sample_midpoints(z_vals, out=mids),
                     lambda z_vals: {"mids": 0.5 * (z_vals[..., 1:] + z_vals[..., :-1])},
                     {"z_vals": z}, {"mids": (r, n - 1)}, dtype=dtype)


# --------------------------------------------------------------------- pdf
def unambiguous_u(u, bins, weights, dtype):
    """Moves uniforms off the knots where NeRF's inverse cdf jumps.

    At the right end c_k of a bin whose denominator is replaced by 1 (pdf < 1e-5)
    the formula is discontinuous by a whole bin width: just left of c_k it gives
    ≈ bins[k−1], just right ≈ bins[k]. A u within the cdf's rounding (≤ ~8 eps)
    of such a knot lands on either side in float32 and in float64 alike; those u
    (rare: one in ~10^5 draws per tiny bin) are moved 4e-6 to the left."""
    w = weights.astype(dtype).astype(np.float64) + 1e-5
    pdf = w / w.sum(-1, keepdims=True)
    cdf = np.concatenate([np.zeros_like(pdf[:, :1]), np.cumsum(pdf, -1)], -1)
    moved = u.copy()
    for r in range(u.shape[0]):
        knots = cdf[r, 1:-1][pdf[r, :-1] < 1e-5]  # right ends of tiny bins, except the last
        if knots.size:
            near = np.abs(moved[r][:, None] - knots[None, :]).min(1) < 2e-6
            moved[r, near] -= 4e-6
    return moved


def pdf_tolerance(dtype, bins, weights, u):
    """Per sample: its error is ill-conditioned where it lands in a bin of small
    pdf p: d sample / d cdf = Δ/p (Δ the bin width). The kernel's cdf carries ≤ ~6 eps
    (compensated partial sums, one division), the float64 reference's cumsum up to
    (Nb + 2)·eps64 plus a cancelling subtraction; so |error| ≤ (8 eps + (2 Nb + 4) eps64)·
    Δ/p of that sample, on top of the usual rtol for the rest of the arithmetic
    (atol: an array of the samples' shape, not one number from the worst sample)."""
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    b = torch.from_numpy(bins.astype(dtype).astype(np.float64))
    w = torch.from_numpy(weights.astype(dtype).astype(np.float64))
    _, _, denom, width = sample_pdf_ref(b, w, u)
    slope = (width.abs() / denom).numpy()
    nb = weights.shape[1]
    eps = float(np.finfo(dtype).eps)
    return (rtol, atol + (8 * eps + (2 * nb + 4) * F64_EPS) * slope)


def _bins(oracle, r, nb):
    z = np.sort(oracle.uniform(2.0, 6.0, r, nb + 2), axis=1)
    return 0.5 * (z[:, 1:] + z[:, :-1])  # NeRF's mids: [R, Nb + 1]


def _weights(oracle, kind, r, nb):
    if kind == "random":
        w = oracle.uniform(0.0, 1.0, r, nb) ** 2
        w[oracle.rng.random((r, nb)) < 0.2] = 0.0  # empty stretches along the ray
        return w
    if kind == "zero":
        return np.zeros((r, nb))
    w = np.zeros((r, nb))  # one-hot: a hard surface in one bin
    w[np.arange(r), oracle.rng.integers(0, nb, r)] = oracle.uniform(0.1, 1.0, r)
    return w


def _check_pdf(oracle, r, nb, ni, kind, det, dtype, options=None):
    bins, weights = _bins(oracle, r, nb), _weights(oracle, kind, r, nb)
    inputs = {"bins": bins, "weights": weights}
    if det:
        u_used = det_u(r, ni)

        def run(bins, weights, samples):
            smp.sample_pdf(bins, weights, n_importance=ni, out=samples, options=options)

        def ref(bins, weights):
            return {"samples": sample_pdf_ref(bins, weights, det_u(r, ni))[0]}
    else:
        u = oracle.uniform(0.0, 1.0, r, ni)
        u[0, 0], u[-1, -1] = 0.0, 1.0
        u = unambiguous_u(u, bins, weights, dtype)
        inputs["u"] = u
        u_used = torch.from_numpy(u.astype(dtype).astype(np.float64))

        def run(bins, weights, u, samples):
            smp.sample_pdf(bins, weights, u=u, out=samples, options=options)

        def ref(bins, weights, u):
            return {"samples": sample_pdf_ref(bins, weights, u)[0]}
    oracle.check(run, ref, inputs, {"samples": (r, ni)}, dtype=dtype,
                 tol=pdf_tolerance(dtype, bins, weights, u_used))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("det", (True, False), ids=("det", "random_u"))
@pytest.mark.parametrize("kind", ("random", "zero", "one_hot"))
@pytest.mark.parametrize("r,nb,ni", [(1, 1, 1), (7, 2, 5), (33, 62, 128), (65, 7, 33)])
def test_sample_pdf(oracle, r, nb, ni, kind, det, dtype):
    _check_pdf(oracle, r, nb, ni, kind, det, dtype)


def test_sample_pdf_work_group_size_is_a_build_option(oracle):
    _check_pdf(oracle, 37, 9, 17, "random", False, np.float32, BuildOptions(wg_x=16))


def test_sample_pdf_fast_math_keeps_the_compensated_cdf(oracle, queue):
    """GRAF_FAST_MATH builds pass -cl-fast-relaxed-math, which lets the
    compiler reassociate the Kahan step into a plain sum; graf_kahan_add's
    pragma keeps it compensated. Checked per sample against its own
    conditioning, eps·(|z| + Δ/p) (Δ the bin's width, p its pdf: a cdf error
    δ moves the sample by δ·Δ/p): the compensated cdf is within ~2 eps and the
    interpolation adds a few roundings of z, so 4 units bound it (measured
    ~1.0 with fast math, 0.9 without). Weights log-normal over ~6 decades make
    small-pdf bins common; with a plain sum (pragma removed) the error was 7 to 95
    units over the seeds tried (8 with
    the uniform² weights of the other tests)."""
    r, nb, ni = 1024, 62, 128
    bins = _bins(oracle, r, nb).astype(np.float32)
    w = np.exp(3.0 * oracle.randn(r, nb)).astype(np.float32)
    u = oracle.uniform(0.0, 1.0, r, ni).astype(np.float32)
    out = cla.empty(queue, (r, ni), np.float32)
    smp.sample_pdf(*(cla.to_device(queue, a) for a in (bins, w)), u=cla.to_device(queue, u), out=out,
                   options=BuildOptions(fast_math=True))
    want, _, denom, width = sample_pdf_ref(*(torch.from_numpy(a.astype(np.float64)) for a in (bins, w, u)))
    want = want.numpy()
    unit = np.finfo(np.float32).eps * (np.abs(want) + (width.abs() / denom).numpy())
    worst = float(np.max(np.abs(out.get() - want) / unit))
    assert worst <= 4.0, f"fast-math sample_pdf error {worst:.3g} eps·(|z|+Δ/p) > 4 [seed {oracle.seed}]"


def _hard_rows():
    """Constructed rows (Nb = 6 bins) for the cases where NeRF's sample_pdf is
    delicate; with det u = linspace(0, 1, 13), u = j/12 lands on every cdf knot
    k/6 of a uniform pdf."""
    bins = np.tile(np.linspace(2.0, 8.0, 7), (7, 1))
    bins[5] = [2.0, 3.0, 3.0, 4.0, 4.0, 4.0, 5.0]  # ties: zero-width bins
    w = np.zeros((7, 6))
    w[1] = 0.3  # equal weights: uniform pdf, u on every knot (either side gives bins[k])
    w[2] = [0.50003, 0, 0, 0.5, 0, 0]  # Σw' > 1: the empty bins' pdf < 1e-5, denominator → 1;
    #                                    u = 1/2 falls mid-way inside empty bin 1 (cdf 0.499995 … 0.500005)
    w[3] = [0, 0, 6e-4, 0, 0, 0]  # nearly empty ray: Σw' ≈ 7e-4, only ~10× its 6e-5 padding
    w[4] = [1.0, 0, 0, 0, 0, 0]  # one-hot first bin, replaced denominators after it
    w[5] = [0.2, 0.0, 0.4, 0.1, 0.0, 0.3]  # with the tied bins
    w[6] = [1e-7, 0, 2e-7, 0, 0, 1e-7]  # weights far below the pad: ≈ uniform
    return bins, w  # row 0: all zero (uniform)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("det", (True, False), ids=("det", "u_on_knots"))
def test_sample_pdf_hard_cases(oracle, det, dtype):
    """Zero-weight bins (with and without replaced denominators), u exactly on
    cdf knots, tied bins and a nearly empty ray (the shape of the rays on which
    the hierarchical render is ill-conditioned, tests/test_render.py) follow
    NeRF's formula to the conditioning bound; in float64 that bound is ~1e-12:
    the compensated cdf, the right-side search, the det grid and the 1e-5
    denominators agree with torch's cumsum/searchsorted at the knots."""
    bins, weights = _hard_rows()
    r, ni = bins.shape[0], 13
    if det:
        u_used = det_u(r, ni)

        def run(bins, weights, samples):
            smp.sample_pdf(bins, weights, n_importance=ni, out=samples)

        def ref(bins, weights):
            return {"samples": sample_pdf_ref(bins, weights, det_u(r, ni))[0]}
        inputs = {"bins": bins, "weights": weights}
    else:
        # u exactly on every interior knot of the (dtype-rounded) weights' cdf,
        # except where the bin left of it has a replaced denominator: there the
        # formula jumps by a bin width (see unambiguous_u), a discontinuity of
        # NeRF's, not a rounding question; plus 0, 1 and each bin's middle.
        w = weights.astype(dtype).astype(np.float64) + 1e-5
        pdf = w / w.sum(-1, keepdims=True)
        cdf = np.concatenate([np.zeros((r, 1)), np.cumsum(pdf, -1)], -1)
        mid = 0.5 * (cdf[:, 1:] + cdf[:, :-1])
        knots = np.where(pdf[:, :-1] < 1e-5, mid[:, :-1], cdf[:, 1:-1])
        u = np.concatenate([np.zeros((r, 1)), knots, mid, np.ones((r, 1))], -1)
        ni = u.shape[1]
        u_used = torch.from_numpy(u.astype(dtype).astype(np.float64))

        def run(bins, weights, u, samples):
            smp.sample_pdf(bins, weights, u=u, out=samples)

        def ref(bins, weights, u):
            return {"samples": sample_pdf_ref(bins, weights, u)[0]}
        inputs = {"bins": bins, "weights": weights, "u": u}
    oracle.check(run, ref, inputs, {"samples": (r, ni)}, dtype=dtype,
                 tol=pdf_tolerance(dtype, bins, weights, u_used))


def test_sample_pdf_zero_weights_is_uniform_and_finite(queue):
    """All-zero weights: the pdf is uniform (w + 1e-5 everywhere), so det samples
    are linspace over [bins[0], bins[-1]] — finite, no 0/0."""
    bins = np.linspace(2.0, 6.0, 9, dtype=np.float32)[None].repeat(3, 0)
    got = smp.sample_pdf(cla.to_device(queue, bins), cla.zeros(queue, (3, 8), np.float32),
                         n_importance=5).get()
    np.testing.assert_allclose(got, np.linspace(2.0, 6.0, 5)[None].repeat(3, 0), rtol=1e-6)


# ------------------------------------------------------------------- merge
@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("r,n,ni", [(1, 1, 1), (7, 2, 5), (33, 64, 128), (65, 7, 0), (3, 0, 4)])
def test_sample_merge(oracle, r, n, ni, dtype):
    z = np.sort(oracle.uniform(2.0, 6.0, r, n), axis=1)
    s = oracle.uniform(1.5, 6.5, r, ni)  # unsorted, some outside z's range
    if n and ni > 1:
        s[:, 0] = z[:, -1]  # ties between the two inputs
        s[:, 1] = z[:, 0]
    oracle.check(lambda a, b, out: smp.sample_merge(a, b, out=out),
                 lambda a, b: {"out": torch.sort(torch.cat([a, b], -1), -1).values},
                 {"a": z, "b": s}, {"out": (r, n + ni)}, dtype=dtype)


def test_sample_merge_ties_unsorted_and_nan(oracle):
    """Neither input sorted, repeated values within and across inputs, ±0, and NaN
    (torch.sort puts NaN last)."""
    a = np.array([[3.0, 1.0, 2.0, 1.0], [0.0, -0.0, np.nan, 5.0]])
    b = np.array([[1.0, np.nan, 3.0], [-1.0, 0.0, 5.0]])
    oracle.check(lambda a, b, out: smp.sample_merge(a, b, out=out),
                 lambda a, b: {"out": torch.sort(torch.cat([a, b], -1), -1).values},
                 {"a": a, "b": b}, {"out": (2, 7)})


# -------------------------------------------------------- the whole chain
def test_hierarchical_chain(oracle):
    """NeRF's fine-sampling path with the weights passed as the strided view
    weights[:, 1:-1] (no copy): midpoints → sample_pdf → merge → points."""
    r, n, ni = 33, 16, 24
    o, d = graf_rays(oracle, r)
    z = np.sort(oracle.uniform(7.5, 12.5, r, n), axis=1)
    w = _weights(oracle, "random", r, n)
    u = oracle.uniform(0.0, 1.0, r, ni)
    mids_np = 0.5 * (z.astype(np.float32)[:, 1:] + z.astype(np.float32)[:, :-1])
    u = unambiguous_u(u, mids_np, w[:, 1:-1], np.float32)

    def run(rays_o, rays_d, z_vals, weights, u, pts):
        mids = smp.sample_midpoints(z_vals)
        fine = smp.sample_pdf(mids, weights[:, 1:-1], u=u)
        merged = smp.sample_merge(z_vals, fine)
        smp.sample_points(rays_o, rays_d, merged, out=pts)

    def ref(rays_o, rays_d, z_vals, weights, u):
        mids = 0.5 * (z_vals[..., 1:] + z_vals[..., :-1])
        fine = sample_pdf_ref(mids, weights[..., 1:-1], u)[0]
        merged = torch.sort(torch.cat([z_vals, fine], -1), -1).values
        return {"pts": rays_o[..., None, :] + rays_d[..., None, :] * merged[..., :, None]}

    rtol, atol_pdf = pdf_tolerance(np.float32, mids_np, w[:, 1:-1],
                                   torch.from_numpy(u.astype(np.float32).astype(np.float64)))
    # pts inherit the samples' error times |d| plus the cancellation of o + d·z; the merge
    # sorts the samples among z_vals, so here the worst sample's bound serves them all.
    _, atol_pts = pts_tolerance(np.float32, o, d, 12.5)
    oracle.check(run, ref, {"rays_o": o, "rays_d": d, "z_vals": z, "weights": w, "u": u},
                 {"pts": (r, n + ni, 3)},
                 tol=(rtol, atol_pts + float(np.max(atol_pdf)) * float(np.abs(d).max())))


def test_sampling_wrappers_reject_bad_arguments(queue):
    f32 = np.float32
    o = cla.zeros(queue, (4, 3), f32)
    with pytest.raises(ValueError, match="'u' must have shape"):
        smp.sample_stratified(o, o, 8, 1.0, 2.0, u=cla.zeros(queue, (4, 7), f32))
    with pytest.raises(ValueError, match="finite"):
        smp.sample_stratified(o, o, 8, 1.0, float("inf"))
    with pytest.raises(TypeError, match="'rays_d' is float64"):
        smp.sample_stratified(o, cla.zeros(queue, (4, 3), np.float64), 8, 1.0, 2.0)
    w = cla.zeros(queue, (4, 6), f32)
    with pytest.raises(ValueError, match="'bins' must have shape"):
        smp.sample_pdf(cla.zeros(queue, (4, 6), f32), w, n_importance=3)
    with pytest.raises(ValueError, match="give u or n_importance"):
        smp.sample_pdf(cla.zeros(queue, (4, 7), f32), w)
    with pytest.raises(ValueError, match="'out' must have shape"):
        smp.sample_merge(w, w, out=cla.zeros(queue, (4, 11), f32))
