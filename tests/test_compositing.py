"""kernels/compositing.cl against float64 torch transcriptions of both modes
(graf.md §3; numerics-and-performance.md §6), forward and backward
(torch.autograd), including the hard cases that must stay finite."""
import numpy as np
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.compositing as comp
from pygraf_cl.options import BuildOptions

DTYPES = (np.float32, np.float64)
OUTPUTS = ("rgb", "depth", "acc", "disp", "weights")
GRADS = ("d_rgb", "d_depth", "d_acc", "d_disp")
FEATURE_SETS = {  # id → features besides the mode
    "plain": frozenset(), "white": frozenset({"white_background"}),
    "noise": frozenset({"density_noise"}), "white_noise": frozenset({"white_background", "density_noise"}),
}


# ------------------------------------------------------------------ reference
def composite_ref(raw, z_vals, rays_d, noise=None, stable=False, white=False):
    """raw2outputs in float64. GRAF mode is GRAF's code path; stable mode is the
    log-space transmittance with an infinite last interval (graf_cl/compositing.h)."""
    dists = z_vals[..., 1:] - z_vals[..., :-1]
    dists = torch.cat([dists, torch.full_like(z_vals[..., :1], 1e10)], -1)
    dists = dists * torch.norm(rays_d[..., None, :], dim=-1)
    rgb = torch.sigmoid(raw[..., :3])
    a = raw[..., 3] + noise if noise is not None else raw[..., 3]
    sigma = F.relu(a)
    if stable:
        x = sigma * dists
        alpha = torch.cat([-torch.expm1(-x[..., :-1]), (sigma[..., -1:] > 0).to(x.dtype)], -1)
        s = torch.cat([torch.zeros_like(x[..., :1]), torch.cumsum(x[..., :-1], -1)], -1)
        trans = torch.exp(-s)
    else:
        # GRAF writes 1 − exp(−σδ); −expm1 is the same function without the
        # cancellation that makes even float64 return α = 0 for σδ < 1e−16.
        alpha = -torch.expm1(-sigma * dists)
        ones = torch.ones_like(alpha[..., :1])
        trans = torch.cumprod(torch.cat([ones, 1.0 - alpha + 1e-10], -1), -1)[..., :-1]
    weights = alpha * trans
    rgb_map = torch.sum(weights[..., None] * rgb, -2)
    depth = torch.sum(weights * z_vals, -1)
    acc = torch.sum(weights, -1)
    disp = 1.0 / torch.max(1e-10 * torch.ones_like(depth), depth / (acc + 1e-10))
    if white:
        rgb_map = rgb_map + (1.0 - acc[..., None])
    return {"rgb": rgb_map, "depth": depth, "acc": acc, "disp": disp, "weights": weights}


def grad_ref(raw, z_vals, rays_d, noise, stable, white, grads):
    raw = raw.clone().requires_grad_(True)
    out = composite_ref(raw, z_vals, rays_d, noise, stable, white)
    loss = sum((out[name[2:]] * g).sum() for name, g in grads.items())
    loss.backward()
    return raw.grad


# --------------------------------------------------------------------- inputs
def ray_inputs(oracle, r, n, noise):
    """GRAF-like: z sorted in [7.5, 12.5], |d| in ~[1, 1.4], logits N(0, 2²),
    σ_raw N(0.5, 2²) with exact zeros (ReLU's kink), noise N(0, 1)."""
    raw = oracle.randn(r, n, 4) * 2.0
    raw[..., 3] += 0.5
    raw[..., 3][oracle.rng.random((r, n)) < 0.1] = 0.0
    z = np.sort(oracle.uniform(7.5, 12.5, r, n), axis=1)
    d = np.concatenate([oracle.uniform(-0.4, 0.4, r, 2), -np.ones((r, 1))], axis=1)
    inputs = {"raw": raw, "z_vals": z, "rays_d": d}
    if noise:
        inputs["noise"] = oracle.randn(r, n)
    return inputs


def options(stable, features, wg_x=64, fast_math=False):
    f = set(features) | ({"stable_compositing"} if stable else set())
    return BuildOptions(features=frozenset(f), wg_x=wg_x, fast_math=fast_math)


def _forward_check(oracle, inputs, stable, features, dtype, wg_x=64, tol=None):
    r, n = inputs["z_vals"].shape
    white = "white_background" in features

    def run(raw, z_vals, rays_d, rgb, depth, acc, disp, weights, noise=None):
        comp.composite_forward(raw, z_vals, rays_d, noise, options(stable, features, wg_x),
                               rgb=rgb, depth=depth, acc=acc, disp=disp, weights=weights)

    oracle.check(run, lambda raw, z_vals, rays_d, noise=None: composite_ref(raw, z_vals, rays_d, noise,
                                                                            stable, white),
                 inputs, {"rgb": (r, 3), "depth": (r,), "acc": (r,), "disp": (r,), "weights": (r, n)},
                 dtype=dtype, tol=tol)


def _backward_check(oracle, inputs, stable, features, dtype, given=GRADS, tol=None):
    r, n = inputs["z_vals"].shape
    white = "white_background" in features
    shapes = {"d_rgb": (r, 3), "d_depth": (r,), "d_acc": (r,), "d_disp": (r,)}
    grads = {g: oracle.randn(*shapes[g]) for g in given}

    def run(raw, z_vals, rays_d, d_raw, noise=None, **g):
        comp.composite_backward(raw, z_vals, rays_d, noise=noise, options=options(stable, features),
                                out=d_raw, **g)

    def ref(raw, z_vals, rays_d, noise=None, **g):
        return {"d_raw": grad_ref(raw, z_vals, rays_d, noise, stable, white, g)}

    oracle.check(run, ref, {**inputs, **grads}, {"d_raw": (r, n, 4)}, dtype=dtype, kind="gradient",
                 tol=tol)


SIZES = [(1, 1), (7, 2), (33, 64), (65, 7)]


# ------------------------------------------------------------ forward/backward
@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("feat", sorted(FEATURE_SETS))
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
@pytest.mark.parametrize("r,n", SIZES)
def test_composite_forward(oracle, r, n, stable, feat, dtype):
    features = FEATURE_SETS[feat]
    _forward_check(oracle, ray_inputs(oracle, r, n, "density_noise" in features), stable, features, dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("feat", sorted(FEATURE_SETS))
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
@pytest.mark.parametrize("r,n", SIZES)
def test_composite_backward(oracle, r, n, stable, feat, dtype):
    features = FEATURE_SETS[feat]
    _backward_check(oracle, ray_inputs(oracle, r, n, "density_noise" in features), stable, features, dtype)


@pytest.mark.parametrize("given", [("d_rgb",), ("d_disp",), ("d_depth", "d_acc")], ids="+".join)
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_composite_backward_absent_gradients_are_zero(oracle, stable, given):
    _backward_check(oracle, ray_inputs(oracle, 33, 16, False), stable, frozenset({"white_background"}),
                    np.float32, given=given)


@pytest.mark.parametrize("wg_x", (1, 16))
def test_composite_work_group_size_is_a_build_option(oracle, wg_x):
    _forward_check(oracle, ray_inputs(oracle, 37, 9, False), True, frozenset(), np.float32, wg_x=wg_x)


# ----------------------------------------------------------------- hard cases
@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("white", (False, True), ids=("black", "white"))
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_empty_rays_stay_finite(oracle, stable, white, dtype):
    """σ = 0 everywhere (σ_raw ≤ 0, exact zeros included): acc = depth = 0,
    disp = 1/1e-10 (GRAF's guarded form), gradients finite."""
    r, n = 7, 12
    inputs = ray_inputs(oracle, r, n, False)
    inputs["raw"][..., 3] = -np.abs(inputs["raw"][..., 3])
    inputs["raw"][::2, :, 3] = 0.0
    features = frozenset({"white_background"} if white else ())
    _forward_check(oracle, inputs, stable, features, dtype)
    _backward_check(oracle, inputs, stable, features, dtype)
    out = comp.composite_forward(*(cla.to_device(oracle.queue, inputs[k].astype(dtype))
                                   for k in ("raw", "z_vals", "rays_d")), options=options(stable, features))
    assert np.all(out.acc.get() == 0) and np.all(out.depth.get() == 0)
    np.testing.assert_allclose(out.disp.get(), 1e10, rtol=1e-7)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_huge_density_stays_finite(oracle, stable, dtype):
    """σ = 1e4 (α = 1 at once; GRAF's T collapses to 1e−10 per sample and
    underflows, stable's to exp(−huge) = 0), alone and mixed with empty samples."""
    r, n = 9, 33
    inputs = ray_inputs(oracle, r, n, True)
    inputs["raw"][..., 3] = 1e4
    inputs["raw"][1::2, ::3, 3] = -1.0
    features = frozenset({"density_noise"})
    _forward_check(oracle, inputs, stable, features, dtype)
    _backward_check(oracle, inputs, stable, features, dtype)


def _overflow_inputs(oracle, dtype):
    """One ray per hard case, then ordinary rays:
    0 σ = +Inf mid-ray;  1 σ·δ overflows (σ finite, δ = 2);  2 σ = 1e−30 before an opaque last sample;
    3 a first sample whose optical depth leaves a denormal T (x = 100 in float32,
    720 in float64);  4 rgb logits ±Inf;  5 σ = +Inf at the first and the last
    sample with ±Inf logits after it;  6 σ_last finite but σ_last·1e10·|d| overflows."""
    r, n = 9, 7
    inputs = ray_inputs(oracle, r, n, False)
    raw, z, d = inputs["raw"], inputs["z_vals"], inputs["rays_d"]
    big = 2e38 if dtype == np.float32 else 1e308
    raw[0, 3, 3] = np.inf
    z[1] = 7.5 + 2.0 * np.arange(n)
    d[1] = (0.0, 0.0, -1.0)
    raw[1, 2, 3] = big
    raw[2, :-1, 3] = 1e-30  # (the last sample stays opaque: with σ_last = 1e−30, disp's
    raw[2, -1, 3] = 1.0     # true gradient at GRAF's 1e10 interval exceeds float32's range)
    d[3] = (0.0, 0.0, -1.0)
    raw[3, 0, 3] = (100.0 if dtype == np.float32 else 720.0) / (z[3, 1] - z[3, 0])
    raw[3, 1:, 3] = np.abs(raw[3, 1:, 3])
    raw[4, 1, :3] = (np.inf, -np.inf, np.inf)
    raw[4, 4, :3] = (-np.inf, np.inf, -np.inf)
    raw[5, 0, 3] = raw[5, -1, 3] = np.inf
    raw[5, 2, :3] = (np.inf, -np.inf, 0.0)
    raw[6, -1, 3] = 1e30 if dtype == np.float32 else 1e300
    return inputs


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("white", (False, True), ids=("black", "white"))
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_infinite_and_overflowing_density_stays_finite(oracle, stable, white, dtype):
    """Once a ray's optical depth is infinite (σ = +Inf, or σ·δ overflowing) its
    transmittance is 0 (stable mode) or 1e−10 per sample (GRAF mode): the later
    samples contribute nothing, and every output and gradient is finite and
    equals torch's. Also tiny σ (1e−30), denormal T and ±Inf rgb logits."""
    inputs = _overflow_inputs(oracle, dtype)
    features = frozenset({"white_background"} if white else ())
    _forward_check(oracle, inputs, stable, features, dtype)
    _backward_check(oracle, inputs, stable, features, dtype)


@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_infinite_density_stays_finite_under_fast_math(oracle, stable):
    """-cl-fast-relaxed-math assumes finite values (isfinite may fold to 1): the
    compensated sums test the bits, so the overflowing rays stay finite there too.
    Fast math's native exp is not float32-accurate, hence the looser bound."""
    inputs = _overflow_inputs(oracle, np.float32)
    q = oracle.queue
    dev = {k: cla.to_device(q, v.astype(np.float32)) for k, v in inputs.items()}
    opts = options(stable, (), fast_math=True)
    out = comp.composite_forward(dev["raw"], dev["z_vals"], dev["rays_d"], None, opts, weights=True)
    g = {"d_rgb": cla.to_device(q, np.ones((9, 3), np.float32)),
         "d_acc": cla.to_device(q, np.ones(9, np.float32))}
    d_raw = comp.composite_backward(dev["raw"], dev["z_vals"], dev["rays_d"], options=opts, **g).get()
    t = {k: torch.from_numpy(v.astype(np.float32).astype(np.float64)) for k, v in inputs.items()}
    want = composite_ref(t["raw"], t["z_vals"], t["rays_d"], stable=stable)
    for name in ("rgb", "weights"):
        got = getattr(out, name).get()
        assert np.all(np.isfinite(got)), f"{name} not finite under fast math [seed {oracle.seed}]"
        np.testing.assert_allclose(got, want[name].numpy(), rtol=1e-3, atol=1e-4,
                                   err_msg=f"{name} [seed {oracle.seed}]")
    assert np.all(np.isfinite(d_raw)), f"d_raw not finite under fast math [seed {oracle.seed}]"


def _spike_inputs(oracle, r=6, n=8):
    """Thin density (σ_raw U(0, 0.2)) and, at the last sample, σ with σ·1e10·|d| = O(1):
    GRAF's 1e10 interval makes ∂α/∂σ = 1e10·|d|·exp(−σ·1e10·|d|) there."""
    inputs = ray_inputs(oracle, r, n, False)
    inputs["raw"][..., 3] = oracle.uniform(0.0, 0.2, r, n)
    inputs["raw"][:, -1, 3] = np.array([1e-11, 3e-11, 1e-10, 2e-10, 5e-10, 0.0])[:r]
    return inputs


def test_last_interval_gradient_spike_graf_matches_torch(oracle):
    """GRAF mode reproduces torch's ~1e10 gradient (it is torch's behaviour too)."""
    inputs = _spike_inputs(oracle)
    _backward_check(oracle, inputs, False, frozenset(), np.float32)
    _backward_check(oracle, inputs, False, frozenset(), np.float64)


def test_stable_mode_gradient_stays_bounded_where_graf_spikes(oracle):
    """Stable mode's gradient on the same inputs equals its torch transcription
    and is bounded by 2·max finite δ·max|∂L/∂w| (|T·∂α/∂x| ≤ 1, |R_k| ≤ max|∂L/∂w|),
    while GRAF's exceeds 1e9 at the last sample."""
    r = 6
    inputs = _spike_inputs(oracle, r)
    _backward_check(oracle, inputs, True, frozenset(), np.float32)
    q = oracle.queue
    dev = {k: cla.to_device(q, v.astype(np.float32)) for k, v in inputs.items()}
    # Fixed upstream gradients: ∂L/∂w_last = Σ_c rgb_c + 1 ≥ 1, so GRAF's spike is certain.
    g = {"d_rgb": np.ones((r, 3), np.float32), "d_acc": np.ones(r, np.float32)}
    gd = {k: cla.to_device(q, v) for k, v in g.items()}
    graf = comp.composite_backward(dev["raw"], dev["z_vals"], dev["rays_d"],
                                   options=options(False, ()), **gd).get()
    stable = comp.composite_backward(dev["raw"], dev["z_vals"], dev["rays_d"],
                                     options=options(True, ()), **gd).get()
    z, d = inputs["z_vals"], inputs["rays_d"]
    delta_max = float((np.diff(z, axis=1) * np.linalg.norm(d, axis=1, keepdims=True)).max())
    bound = 2 * delta_max * 4.0  # max |∂L/∂w| ≤ Σ_c |d_rgb_c| + |d_acc| = 4
    assert np.all(np.isfinite(graf)) and np.all(np.isfinite(stable))
    assert np.abs(graf[:, -1, 3]).max() > 1e9, f"GRAF spike missing [seed {oracle.seed}]"
    assert np.abs(stable).max() <= bound, f"{np.abs(stable).max()} > {bound} [seed {oracle.seed}]"
    # (The earlier samples' gradients differ between the modes on these rays: this is the one
    # regime, 0 < σ_last·1e10·|d| < ~17, where their forward differs too — α_last is
    # 1 − exp(−σ·1e10·|d|) in GRAF mode and 1 in stable mode.)


# -------------------------------------------------- features compiled in/out
@pytest.mark.parametrize("stable", (False, True), ids=("graf", "stable"))
def test_features_compiled_out_equal_the_neutralised_general_kernel(oracle, stable):
    """density_noise with noise = 0 and white_background minus its (1 − acc)
    give, bit for bit, the kernel built without those flags; backward too, with
    white's −Σ d_rgb folded into d_acc (the same float32 operations)."""
    r, n = 33, 16
    inputs = ray_inputs(oracle, r, n, False)
    q = oracle.queue
    raw, z, d = (cla.to_device(q, inputs[k].astype(np.float32)) for k in ("raw", "z_vals", "rays_d"))
    zero = cla.zeros(q, (r, n), np.float32)
    general = options(stable, {"white_background", "density_noise"})
    plain = options(stable, ())
    a = comp.composite_forward(raw, z, d, zero, general, weights=True)
    b = comp.composite_forward(raw, z, d, None, plain, weights=True)
    for name in ("depth", "acc", "disp", "weights"):
        assert np.array_equal(getattr(a, name).get(), getattr(b, name).get()), name
    acc_b = b.acc.get()
    assert np.array_equal(a.rgb.get(), b.rgb.get() + (np.float32(1) - acc_b)[:, None])

    g = {k: oracle.randn(*s).astype(np.float32) for k, s in
         (("d_rgb", (r, 3)), ("d_depth", (r,)), ("d_acc", (r,)), ("d_disp", (r,)))}
    g_plain = dict(g, d_acc=g["d_acc"] - ((g["d_rgb"][:, 0] + g["d_rgb"][:, 1]) + g["d_rgb"][:, 2]))
    dev = {k: cla.to_device(q, v) for k, v in g.items()}
    dev_plain = {k: cla.to_device(q, v) for k, v in g_plain.items()}
    ga = comp.composite_backward(raw, z, d, noise=zero, options=general, **dev).get()
    gb = comp.composite_backward(raw, z, d, options=plain, **dev_plain).get()
    assert np.array_equal(ga, gb)


# ------------------------------------------------ how far apart the modes are
def test_modes_agree_on_random_inputs(oracle, record_property):
    """On GRAF-like random inputs the two modes differ only by the 1e−10 terms
    (|Δw_i| ≤ i·1e−10) and, at the last sample, where 0 < σ·1e10·|d| < ~17 (not
    drawn here): their float32 outputs are within float32 rounding of each other."""
    r, n = 65, 64
    inputs = ray_inputs(oracle, r, n, True)
    q = oracle.queue
    dev = {k: cla.to_device(q, v.astype(np.float32)) for k, v in inputs.items()}
    feats = {"density_noise", "white_background"}
    out = {}
    for stable in (False, True):
        o = comp.composite_forward(dev["raw"], dev["z_vals"], dev["rays_d"], dev["noise"],
                                   options(stable, feats), weights=True)
        out[stable] = {k: getattr(o, k).get().astype(np.float64) for k in OUTPUTS}
    worst = 0.0
    for k in OUTPUTS:
        a, b = out[False][k], out[True][k]
        rel = float((np.abs(a - b) / (np.abs(a) + 1e-6)).max())
        record_property(f"modes_max_rel_diff_{k}", rel)
        worst = max(worst, rel)
    # Each is within 1e-5 relative (+1e-6) of its float64 reference and the references are
    # within n²·1e-10 of each other, so 2e-5 bounds the float32 gap.
    assert worst <= 2e-5, f"modes differ by {worst:.3e} [seed {oracle.seed}]"
    g = {k: cla.to_device(q, oracle.randn(*s).astype(np.float32)) for k, s in
         (("d_rgb", (r, 3)), ("d_depth", (r,)), ("d_acc", (r,)), ("d_disp", (r,)))}
    grads = [comp.composite_backward(dev["raw"], dev["z_vals"], dev["rays_d"], noise=dev["noise"],
                                     options=options(stable, feats), **g).get().astype(np.float64)
             for stable in (False, True)]
    scale = np.abs(grads[0]).max()
    gap = float(np.abs(grads[0] - grads[1]).max() / scale)
    record_property("modes_max_diff_d_raw_relative_to_max", gap)
    # Gradients: float32 tolerance 1e-4 relative each, 2e-4 for the gap.
    assert gap <= 2e-4, f"mode gradients differ by {gap:.3e} of the largest [seed {oracle.seed}]"


def test_compositing_wrappers_reject_bad_arguments(queue):
    f32 = np.float32
    raw = cla.zeros(queue, (4, 5, 4), f32)
    z, d = cla.zeros(queue, (4, 5), f32), cla.zeros(queue, (4, 3), f32)
    with pytest.raises(ValueError, match="'noise' given"):
        comp.composite_forward(raw, z, d, z)
    with pytest.raises(ValueError, match="'noise' is required"):
        comp.composite_forward(raw, z, d, options=BuildOptions(features=frozenset({"density_noise"})))
    with pytest.raises(ValueError, match="'z_vals' must have shape"):
        comp.composite_forward(raw, cla.zeros(queue, (4, 6), f32), d)
    with pytest.raises(ValueError, match="'raw' must be"):
        comp.composite_forward(cla.zeros(queue, (4, 5, 3), f32), z, d)
    with pytest.raises(TypeError, match="'rays_d' is float64"):
        comp.composite_backward(raw, z, cla.zeros(queue, (4, 3), np.float64))
    big = cla.zeros(queue, (2, 4, 5, 4), f32)
    with pytest.raises(ValueError, match="overlaps 'raw'"):
        comp.composite_backward(big[0], z, d, out=big[0])
