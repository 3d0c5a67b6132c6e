"""Equivalence with GRAF: a traced `graf-cl train` run replayed in float64
torch written from GRAF's equations (tests/graf_train_torch.py).

`graf-cl train … --trace DIR` (docs/trace.md) writes state_{i} and draws_{i}
for every iteration. For i = 1, 2 the replay starts from the trace's
state_{i−1} (the C library's own state, so errors never compound across
iterations), takes draws_{i}, and predicts state_{i} and the losses; every
float tensor of state_{i} (G, EMA, D's weight_orig, u and v, both optimisers'
square_avg and step) and every loss must lie within float32 tolerance of
the prediction. The G step is replayed on the D the run used (state_{i}'s
weight_orig, graf_train_torch's d_for_g), and that D is itself checked
against the replay's D step.

The bound, per tensor (derived, then stated in each failure):
* Gradients are not in the trace; what a float32 implementation may deviate
  by is bounded by e = 1e-4·max|g64| (the project's float32 gradient bar,
  norm-wise) + 4·max|g32 − g64|, where g32 is the same replay run in float32
  torch on the same inputs (0 where both replays give exactly 0: a unit dead
  at every point has no term to round). The second term is the measured conditioning of
  that gradient on these inputs (PE frequencies up to 2^(L−1) amplifying the
  points' rounding, sums Gᵀ·X that cancel, R1's double backward): any float32
  implementation deviates by about as much (libgraf_cl measured 0.8–1.0×
  torch float32 on the render, graf_torch.float32_sigma_error), 4× is the
  margin.
* RMSprop's update u(g) = g/(√(α·sq + (1−α)g²) + ε) is increasing in g
  (u' = (α·sq/s + ε)/(s + ε)² > 0), so for g ∈ [g64 − e, g64 + e] the new
  parameter lies in [p − lr·u(g64 + e), p − lr·u(g64 − e)] and square_avg
  between the extremes of g² on the interval: an element whose gradient is
  within e of 0 has an undetermined update sign (at the first step, with
  sq = 0, u ≈ ±10) and so a wide interval — honest, and counted. Float32
  storage adds 2·eps32·|p| + 8·eps32·lr·|u| (the subtraction and the
  update's own rounding); square_avg 4·eps32·sq; EMA β·ema + (1−β)·p takes
  p's interval, + 2·eps32·|ema|.
* u, v (three power iterations): 3e-5·(|u64| + max|u64|) + 4·max|u32 − u64|.
* Losses: 4e-5·(|l64| + 1) (discriminator_torch's "model" kind) + 4·|l32 − l64|.
* The optimiser steps are integers: exact.

Also checked, from the draws: real.pixels equals grid_sample(dataset image,
real.grid, bilinear, align_corners=True) of the image real.indices names
(flipped where real.flip), read from the dataset folder; every draw
regenerated with pygraf_cl.rng at docs/trace.md's streams and counters
(z, jitter, noise, flips bit-exact; poses GRAF's sample_pose of the
regenerated u, v, r and valid look-at poses within the config's ranges;
patches GRAF's FlexGridRaySampler within the annealed scale range), the
learning rates MultiStepLR's and the noise std GRAF's decay.

Sizes: configs/chairs_tiny.yaml (2×32 net, B 2, 16² patches) for three iterations, and one iteration at GRAF's
real shapes (8×256, B 8, 32², 64 samples; marked slow, run by CI: minutes on
2 cores, mostly the float64 replay).
"""
import json
import math
import os
import subprocess

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import graf_train_torch as gtt
import pygraf_cl.rng as rng
from oracle import build_path, skip_unless_ci

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EPS32 = float(np.finfo(np.float32).eps)
ALPHA, EPS = gtt.RMSPROP_ALPHA, gtt.RMSPROP_EPS


# ------------------------------------------------------------------ running
def _graf_cl():
    exe = build_path("graf-cl")
    r = subprocess.run([exe, "train", "--help"], capture_output=True, text=True)
    if "unknown command" in (r.stdout + r.stderr).lower():
        skip_unless_ci("graf-cl train not built")
    return exe


def _run(args, **kw):
    r = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, **kw)
    assert r.returncode == 0, f"{' '.join(args)}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r


def traced_run(tmp, size, models, iterations, overrides):
    """A chairs dataset (GRAF layout) and a traced run of `iterations`."""
    exe = _graf_cl()
    data, out, trace = tmp / "chairs", tmp / "out", tmp / "trace"
    _run([exe, "dataset", "chairs", "--out", str(data), "--models", str(models), "--size", str(size),
          "--layout", "graf"])
    sets = [f"data.datadir={data / 'images'}", f"data.imsize={size}"] + overrides
    args = [exe, "train", os.path.join(ROOT, "configs", "chairs_tiny.yaml"), "--iterations", str(iterations),
            "--trace", str(trace), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    _run(args)
    return trace, data / "images"


def load_iteration(trace, i):
    prev, meta = gtt.load_checkpoint(str(trace / f"state_{i - 1:06d}.safetensors"))
    cur, meta_i = gtt.load_checkpoint(str(trace / f"state_{i:06d}.safetensors"))
    draws = gtt.load_draws(str(trace / f"draws_{i:06d}.safetensors"))
    return prev, cur, draws, meta_i


# ------------------------------------------------------------------ bounds
def _max(a):
    return float(a.abs().max()) if a.numel() else 0.0


def grad_slack(g64, g32):
    """e: what a float32 gradient may deviate by (the module docstring),
    element-wise; 0 where both replays give exactly 0 (a unit whose ReLU is
    off at every point: no term to round, in any precision)."""
    e = torch.full_like(g64, 1e-4 * _max(g64) + 4 * _max(g32 - g64))
    return torch.where((g64 == 0) & (g32 == 0), torch.zeros_like(e), e)


def _update(g, sq_prev):
    return g / (torch.sqrt(ALPHA * sq_prev + (1 - ALPHA) * g * g) + EPS)


def rmsprop_bounds(p_prev, sq_prev, g64, e, lr):
    """(p_lo, p_hi, sq_lo, sq_hi, undetermined) for g ∈ [g64 − e, g64 + e]."""
    lo, hi = g64 - e, g64 + e
    u_lo, u_hi = _update(lo, sq_prev), _update(hi, sq_prev)
    p_lo, p_hi = p_prev - lr * u_hi, p_prev - lr * u_lo
    g2_max = torch.maximum(lo * lo, hi * hi)
    g2_min = torch.where((lo <= 0) & (hi >= 0), torch.zeros_like(lo), torch.minimum(lo * lo, hi * hi))
    sq_lo, sq_hi = ALPHA * sq_prev + (1 - ALPHA) * g2_min, ALPHA * sq_prev + (1 - ALPHA) * g2_max
    slack = 2 * EPS32 * torch.maximum(p_lo.abs(), p_hi.abs()) + 8 * EPS32 * lr * torch.maximum(u_lo.abs(), u_hi.abs())
    return (p_lo - slack, p_hi + slack, sq_lo * (1 - 4 * EPS32), sq_hi * (1 + 4 * EPS32),
            (lo <= 0) & (hi >= 0) & (e > 0))


def _outside(got, lo, hi):
    """How far got lies outside [lo, hi], relative to the interval's half-width."""
    got = got.double()
    width = torch.clamp((hi - lo) / 2, min=1e-30)
    over = torch.clamp(got - hi, min=0) + torch.clamp(lo - got, min=0)
    return float((over / width).max()) if got.numel() else 0.0, over


class Report:
    def __init__(self, tag):
        self.tag, self.failures, self.lines = tag, [], []

    def interval(self, name, got, lo, hi):
        ratio, over = _outside(got, lo, hi)
        if float(over.max()) > 0:
            k = int(torch.argmax(over.reshape(-1)))
            self.failures.append(f"{name}: {int((over > 0).sum())} of {got.numel()} elements outside the bound, "
                                 f"worst at flat {k}: got {float(got.reshape(-1)[k]):.9g}, bound "
                                 f"[{float(lo.reshape(-1)[k]):.9g}, {float(hi.reshape(-1)[k]):.9g}]")

    def close(self, name, got, want, bound):
        err = (got.double() - want).abs()
        if not bool(torch.all(err <= bound)):
            k = int(torch.argmax((err - bound).reshape(-1)))
            self.failures.append(f"{name}: error {float(err.reshape(-1)[k]):.3e} > bound "
                                 f"{float(bound.reshape(-1)[k]):.3e} at flat {k}")

    def check(self):
        print(f"\n{self.tag}:\n  " + "\n  ".join(self.lines))
        assert not self.failures, f"{self.tag}:\n" + "\n".join(self.failures)


def compare_iteration(prev, cur, draws, setup, tag):
    """Replays one traced iteration and checks every float tensor of state_i
    and the losses (the module docstring's bounds). Returns the Report."""
    d_for_g = {k: v for k, v in cur.items() if k.startswith("discriminator.") and k.endswith("weight_orig")}
    r64 = gtt.replay_iteration(prev, draws, setup, torch.float64, d_for_g)
    r32 = gtt.replay_iteration(prev, draws, setup, torch.float32, d_for_g)
    unstable = {ph: int(torch.sum(s.abs() < 2e-5)) for ph, s in r64.last_sigma.items()}
    if any(unstable.values()):
        pytest.skip(f"{tag}: rays on GRAF's σ_last = 0 discontinuity {unstable} (float32 may composite "
                    "them either way)")
    rep = Report(tag)
    lr = {"generator.": float(draws["lr.g"]), "discriminator.": float(draws["lr.d"])}
    undetermined = total = zeros = 0
    worst_und = (0.0, "")
    for prefix, opt in (("generator.", "g_optimizer"), ("discriminator.", "d_optimizer")):
        names = [k for k in r64.grads if k.startswith(prefix)]
        for idx, key in enumerate(names):
            g64, g32 = r64.grads[key], r32.grads[key].double()
            e = grad_slack(g64, g32)
            sq_key, step_key = gtt.optimiser_keys(opt, idx)
            p_lo, p_hi, sq_lo, sq_hi, und = rmsprop_bounds(prev[key], prev[sq_key], g64, e, lr[prefix])
            rep.interval(key, cur[key], p_lo, p_hi)
            rep.interval(sq_key, cur[sq_key], sq_lo, sq_hi)
            assert float(cur[step_key]) == float(prev[step_key]) + 1, f"{tag}: {step_key}"
            undetermined += int(und.sum())
            total += und.numel()
            worst_und = max(worst_und, (float(und.double().mean()), key))
            zeros += int((e == 0).sum())
            if prefix == "generator." and setup.ema:
                ema = "generator_test." + key[len(prefix):]
                lo = setup.beta * prev[ema] + (1 - setup.beta) * p_lo
                hi = setup.beta * prev[ema] + (1 - setup.beta) * p_hi
                s = 2 * EPS32 * torch.maximum(lo.abs(), hi.abs())
                rep.interval(ema, cur[ema], lo - s, hi + s)
    for key, want in r64.state.items():
        if key.endswith(("weight_u", "weight_v")):
            bound = 3e-5 * (want.abs() + _max(want)) + 4 * _max(r32.state[key].double() - want)
            rep.close(key, cur[key], want, bound)
    losses = {k: float(draws[k]) for k in ("loss.d_real", "loss.d_fake", "loss.r1", "loss.g")}
    for k, got in losses.items():
        want, w32 = float(r64.losses[k]), float(r32.losses[k])
        bound = 4e-5 * (abs(want) + 1) + 4 * abs(w32 - want)
        rep.close(k, torch.tensor(got), torch.tensor(want), torch.tensor(bound))
    rep.lines.append("losses C / torch64: " + ", ".join(f"{k[5:]} {losses[k]:.6g} / {float(r64.losses[k]):.6g}"
                                                      for k in losses))
    rep.lines.append(f"{undetermined} of {total} parameters have a gradient within its float32 bound of 0 "
                     f"(update sign undetermined; most in {worst_und[1]}: {100 * worst_und[0]:.1f} %); "
                     f"{zeros} with an exactly-zero gradient held exactly")
    assert set(cur) >= set(r64.state), f"{tag}: state lacks {sorted(set(r64.state) - set(cur))[:5]}"
    return rep


# ------------------------------------------------------------------ draws
def _regen(queue, kind, seed, stream, counter, n):
    f = rng.rng_uniform if kind == "u" else rng.rng_normal
    return torch.from_numpy(f(seed, stream, counter, queue=queue, shape=(n,)).get())


def check_draws(queue, draws, cfg, meta, it, data_dir):
    """The draws of GRAF iteration it (0-based) against their definitions."""
    seed = int(meta["seed"])
    B, P = draws["real.pixels"].shape[0], draws["real.pixels"].shape[-1]
    num = lambda k: float(cfg[k])
    flag = lambda k: str(cfg[k]).lower() in ("1", "true")
    base = it << 32
    # learning rates and the density-noise schedule
    miles = [int(m) for m in str(cfg["training.lr_anneal_every"]).split(",") if m.strip()]
    for ph, key in (("g", "training.lr_g"), ("d", "training.lr_d")):
        want = gtt.multistep_lr(num(key), it, miles, num("training.lr_anneal"))
        assert abs(float(draws[f"lr.{ph}"]) - want) <= 1e-6 * want, (f"lr.{ph}", float(draws[f"lr.{ph}"]), want)
    for ph, at in (("d", it - 1), ("g", it)):
        want = gtt.noise_std_at(at, num("nerf.raw_noise_std"), flag("nerf.decrease_noise"))
        assert abs(float(draws[f"{ph}.noise_std"]) - want) <= 1e-6, (ph, float(draws[f"{ph}.noise_std"]), want)
    # patches: scale within the annealed range, offsets inside, the grid from them, regenerated
    smin = gtt.min_scale_at(it, num("ray_sampler.min_scale"), num("ray_sampler.max_scale"),
                            num("ray_sampler.scale_anneal"))
    smax = num("ray_sampler.max_scale")
    for ph, stream in (("real", 18), ("d", 22), ("g", 32)):
        p = draws[f"{ph}.patch"].double()
        u = _regen(queue, "u", seed, stream, base, 3 * B).double().reshape(B, 3)
        s = smin + (smax - smin) * u[:, 0]
        want = torch.stack([s, (1 - s) * (2 * u[:, 1] - 1), (1 - s) * (2 * u[:, 2] - 1)], 1)
        assert torch.allclose(p, want, atol=1e-6), (ph, p, want)
        assert bool(torch.all((p[:, 0] >= smin * (1 - 1e-6)) & (p[:, 0] <= smax)))
        assert bool(torch.all(p[:, 1:].abs() <= 1 - p[:, :1] + 1e-6))
        grid = gtt.patch_grid(p, P)
        assert torch.allclose(draws[f"{ph}.grid"].double(), grid, atol=4 * EPS32), ph
    # flips: U < 0.5 where the option is on, zeros where off
    for name, stream, on in (("real.flip", 17, flag("data.flip") if "data.flip" in cfg else False),
                             ("real.d_flip", 19, flag("discriminator.hflip")),
                             ("d.flip", 23, flag("discriminator.hflip")), ("g.flip", 33, flag("discriminator.hflip"))):
        want = (_regen(queue, "u", seed, stream, base, B) < 0.5).int() if on else torch.zeros(B, dtype=torch.int32)
        assert torch.equal(draws[name].int(), want), (name, draws[name], want)
    # latents, poses, jitter and noise
    Z = draws["d.z"].shape[1]
    umin, umax, vmin, vmax = (num(f"data.{k}") for k in ("umin", "umax", "vmin", "vmax"))
    radius = [float(r) for r in str(cfg["data.radius"]).split(",")]
    rmin, rmax = radius[0], radius[-1]
    N = draws["d.t_rand"].shape[-1]
    for phase, (ph, zs, ps) in enumerate((("d", 20, 21), ("g", 30, 31))):
        assert torch.equal(draws[f"{ph}.z"], _regen(queue, "n", seed, zs, base, B * Z).reshape(B, Z)), f"{ph}.z"
        uvr = _regen(queue, "u", seed, ps, base, 3 * B).double().reshape(B, 3)
        for b in range(B):
            u = umin + (umax - umin) * float(uvr[b, 0])
            v = vmin + (vmax - vmin) * float(uvr[b, 1])
            r = rmin + (rmax - rmin) * float(uvr[b, 2])
            want = gtt.sample_pose(u, v, r)
            got = draws[f"{ph}.poses"][b].double()
            assert torch.allclose(got, want, atol=1e-5 * max(r, 1)), (f"{ph}.poses[{b}]", got, want)
            _check_look_at(got, umin, umax, vmin, vmax, rmin, rmax)
        counter = (2 * it + phase) << 40
        n = B * P * P * N
        assert torch.equal(draws[f"{ph}.t_rand"].reshape(-1), _regen(queue, "u", seed, 1, counter, n)), f"{ph}.t_rand"
        assert torch.equal(draws[f"{ph}.noise"].reshape(-1), _regen(queue, "n", seed, 2, counter, n)), f"{ph}.noise"
    # real patches: grid_sample of the dataset images the indices name
    files = json.loads(meta["dataset.files"])
    idx = draws["real.indices"].long()
    assert len(set(idx.tolist())) == B and int(idx.min()) >= 0 and int(idx.max()) < len(files), idx
    for b in range(B):
        img = _read_image(files[int(idx[b])], data_dir)
        if int(draws["real.flip"][b]):
            img = img.flip(-1)
        want = F.grid_sample(img[None], draws["real.grid"][b:b + 1].double(), mode="bilinear", align_corners=True)[0]
        # float32 sampling position error ≤ eps32·size pixels, times a slope ≤ 2 per pixel, + the arithmetic
        bound = 4 * EPS32 * img.shape[-1] + 1e-6
        err = float((draws["real.pixels"][b].double() - want).abs().max())
        mirrored = float((draws["real.pixels"][b].double() - want.flip(-1)).abs().max())
        assert err <= bound, (f"real.pixels[{b}] ({files[int(idx[b])]}, real.flip {int(draws['real.flip'][b])}): "
                              f"error {err:.3e} > {bound:.3e}" +
                              (" — it is the mirror of the expected patch" if mirrored <= bound else ""))


def _check_look_at(c2w, umin, umax, vmin, vmax, rmin, rmax):
    R, eye = c2w[:, :3], c2w[:, 3]
    r = float(eye.norm())
    assert rmin * (1 - 1e-6) <= r <= rmax * (1 + 1e-6), r
    assert torch.allclose(R.T @ R, torch.eye(3, dtype=R.dtype), atol=1e-5), R
    assert torch.allclose(R[:, 2], eye / r, atol=1e-5), "z axis must point from the origin to the camera"
    assert abs(float(R[2, 0])) <= 1e-5, "x axis must be horizontal (up = +z, no roll)"
    v = (1 - float(eye[2]) / r) / 2  # v = (1 − cos φ)/2
    assert vmin - 1e-5 <= v <= vmax + 1e-5, v
    u = (math.atan2(float(eye[1]), float(eye[0])) / (2 * math.pi)) % 1.0
    if umax - umin < 1:  # a partial azimuth range: u within it (mod 1)
        assert any(umin - 1e-5 <= u + k <= umax + 1e-5 for k in (-1, 0, 1)), u


def _read_image(name, data_dir):
    from PIL import Image
    path = name if os.path.isabs(name) else None
    for base in (data_dir, data_dir / "images"):
        if path is None and (base / name).exists():
            path = str(base / name)
    assert path is not None, f"dataset file {name} not found under {data_dir}"
    a = np.asarray(Image.open(path).convert("RGB"), np.float64) / 255 * 2 - 1
    return torch.from_numpy(a).permute(2, 0, 1).contiguous()


# ------------------------------------------------------------------ tests
# configs/chairs_tiny.yaml (2×32 net, B 2, 16² patches, 8 samples, a radius
# range, milestones at 2 and 4) with both flips on: three iterations, so the
# third uses the first learning-rate milestone. A fresh training seed each run.
ITERATIONS = 3


@pytest.fixture(scope="module")
def tiny_trace(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiny")
    seed = int.from_bytes(os.urandom(4), "little")
    # both flips on (GRAF's celebA/cats data.flip, cub's discriminator.hflip), so their paths run too
    trace, data = traced_run(tmp, 32, 2, ITERATIONS, [f"training.seed={seed}", "data.flip=true",
                                                      "discriminator.hflip=true"])
    return trace, data, seed


def test_replay_of_traced_iterations(tiny_trace):
    trace, _, seed = tiny_trace
    for i in range(1, ITERATIONS + 1):
        prev, cur, draws, meta = load_iteration(trace, i)
        setup = gtt.Setup.from_config(gtt.config_from(meta))
        compare_iteration(prev, cur, draws, setup, f"iteration {i} [training.seed {seed}]").check()


def test_draws_are_grafs(tiny_trace, queue):
    trace, data, _ = tiny_trace
    for i in range(1, ITERATIONS + 1):
        _, _, draws, meta = load_iteration(trace, i)
        check_draws(queue, draws, gtt.config_from(meta), meta, i - 1, data)


@pytest.mark.slow
def test_replay_at_grafs_shapes(tmp_path, queue):
    """One iteration at GRAF's real shapes: 8×256 net, B 8, 32² patches, 64 samples (multires 10)."""
    seed = int.from_bytes(os.urandom(4), "little")
    sets = ["training.batch_size=8", "ray_sampler.N_samples=1024", "nerf.N_samples=64", "nerf.netdepth=8",
            "nerf.netwidth=256", "discriminator.ndf=64", "nerf.multires=10", "nerf.multires_views=4",
            "z_dist.dim=256", "z_dist.dim_appearance=128", f"training.seed={seed}"]
    # images 32² (GRAF: 64² and up; the iteration does not depend on it): the end-of-run test grid
    # (8 × 4 full images at 8×256, 64 samples) then costs about one iteration, not four
    trace, data = traced_run(tmp_path, 32, 1, 1, sets)
    prev, cur, draws, meta = load_iteration(trace, 1)
    cfg = gtt.config_from(meta)
    check_draws(queue, draws, cfg, meta, 0, data)
    compare_iteration(prev, cur, draws, gtt.Setup.from_config(cfg), f"GRAF's shapes [training.seed {seed}]").check()


# ------------------------------------------------- the replay's own bookkeeping
def test_rmsprop_is_torchs():
    """graf_train_torch.rmsprop equals torch.optim.RMSprop (α 0.99, ε 1e-8) over three steps."""
    g = torch.Generator().manual_seed(1)
    p = torch.randn(50, dtype=torch.float64, generator=g)
    ref = p.clone().requires_grad_()
    opt = torch.optim.RMSprop([ref], lr=1e-3, alpha=0.99, eps=1e-8)
    sq = torch.zeros_like(p)
    for _ in range(3):
        grad = torch.randn(50, dtype=torch.float64, generator=g) * torch.logspace(-9, 1, 50, dtype=torch.float64)
        ref.grad = grad.clone()
        opt.step()
        p, sq = gtt.rmsprop(p, grad, sq, 1e-3)
        assert torch.allclose(p, ref.detach(), rtol=1e-15, atol=0)
        assert torch.allclose(sq, opt.state[ref]["square_avg"], rtol=1e-15, atol=0)


def test_rmsprop_bounds_contain_every_gradient_in_the_interval():
    """rmsprop_bounds is the exact image of the gradient interval (monotone
    update), checked by sampling gradients inside it."""
    g = torch.Generator().manual_seed(2)
    n = 400
    p, sq = torch.randn(n, dtype=torch.float64, generator=g), torch.rand(n, dtype=torch.float64, generator=g) ** 4
    sq[: n // 2] = 0  # the first step
    g64 = torch.randn(n, dtype=torch.float64, generator=g) * torch.logspace(-10, 0, n, dtype=torch.float64)
    e = torch.full_like(g64, 1e-6)
    p_lo, p_hi, sq_lo, sq_hi, und = rmsprop_bounds(p, sq, g64, e, 1e-3)
    for t in torch.linspace(-1, 1, 21, dtype=torch.float64):
        pn, sqn = gtt.rmsprop(p, g64 + t * e, sq, 1e-3)
        assert bool(torch.all((pn >= p_lo) & (pn <= p_hi) & (sqn >= sq_lo) & (sqn <= sq_hi)))
    assert 0 < int(und.sum()) < n  # tiny gradients straddle 0, large ones do not


def synthetic_state(setup, depth, width, z_dim, seed):
    """A fresh GRAF state (torch's default inits, zero optimiser states) for
    the replay's self-checks."""
    import graf_torch as gt
    from discriminator_torch import torch_discriminator
    torch.manual_seed(seed)
    pe_x, pe_d = 3 + 6 * setup.multires, 3 + 6 * setup.multires_views
    z_s = z_dim - setup.dim_appearance
    net = gt.NeRF(depth, width, pe_x + z_s, pe_d + setup.dim_appearance, (1,), width // 2).double()
    dsc = torch_discriminator(setup.patch, setup.ndf)
    dsc.train()
    with torch.no_grad():  # one power iteration, as a first training forward would, so σ is not ~0
        dsc.main(torch.zeros(1, 3, setup.patch, setup.patch, dtype=torch.float64))
    state = {}
    for k, v in net.state_dict().items():
        state["generator." + k], state["generator_test." + k] = v.clone(), v.clone()
    for k, v in dsc.state_dict().items():
        state["discriminator." + k] = v.clone()
    for opt, mod in (("g_optimizer", net), ("d_optimizer", dsc)):
        for i, (_, p) in enumerate(mod.named_parameters()):
            state[f"{opt}.state.{i}.square_avg"] = torch.zeros_like(p.detach())
            state[f"{opt}.state.{i}.step"] = torch.tensor(0.0)
    return state


def synthetic_draws(setup, B, z_dim, seed):
    g = torch.Generator().manual_seed(seed)
    P, N = setup.patch, setup.n_samples
    rand = lambda *s: torch.rand(*s, generator=g, dtype=torch.float64)
    d = {"real.pixels": (rand(B, 3, P, P) * 2 - 1).float(), "real.d_flip": (rand(B) < 0.5).int(),
         "lr.g": torch.tensor(5e-4), "lr.d": torch.tensor(1e-4)}
    for ph in "dg":
        d[ph + ".z"] = torch.randn(B, z_dim, generator=g).float()
        d[ph + ".poses"] = torch.stack([gtt.sample_pose(float(rand(1)), 0.45 * float(rand(1)), 10.0)
                                        for _ in range(B)]).float()
        s = 0.5 + 0.5 * rand(B)
        d[ph + ".grid"] = gtt.patch_grid(torch.stack([s, (1 - s) * (2 * rand(B) - 1), (1 - s) * (2 * rand(B) - 1)], 1),
                                         P).float()
        d[ph + ".t_rand"] = rand(B, P * P, N).float()
        d[ph + ".noise"] = torch.randn(B, P * P, N, generator=g).float()
        d[ph + ".noise_std"] = torch.tensor(0.8)
        d[ph + ".flip"] = (rand(B) < 0.5).int()
    return d


def test_replay_is_gan_stabilitys_train_steps():
    """The replay's bookkeeping against GRAF's loop as GAN_stability writes it
    (graf.md §5): persistent models, torch.optim.RMSprop, GRAF's flat
    [B·P², 3] pixel tensors (R1 by compute_grad2 on them), D.train() in both
    steps, EMA by update_average. Two chained iterations, float64, equal to
    rounding. The renderer is shared (test_generator_training.py checks it)."""
    import copy
    setup = gtt.Setup(imsize=32, focal=60.0, near=7.5, far=12.5, radius_max=0.0, n_samples=4, white_bkgd=True,
                      multires=2, multires_views=2, use_viewdirs=True, dim_appearance=4, patch=32, ndf=2,
                      reg_param=10.0, r1_per_image=False, ema=True, beta=0.9)
    B, z_dim = 2, 8
    state = synthetic_state(setup, 3, 16, z_dim, 3)
    G, D = gtt.generator_from(state, setup), gtt.discriminator_from(state, setup)
    G_test = copy.deepcopy(G)
    d_opt = torch.optim.RMSprop(D.parameters(), lr=1e-4, alpha=0.99, eps=1e-8)
    g_opt = torch.optim.RMSprop(G.parameters(), lr=5e-4, alpha=0.99, eps=1e-8)
    P = setup.patch

    def d_forward(flat, flip):  # GRAF's DCDiscriminator.forward on the flat pixels
        img = flat.view(B, P, P, 3).permute(0, 3, 1, 2)
        return D.main(torch.where(flip.bool().view(-1, 1, 1, 1), img.flip(3), img)).view(-1)

    def generate(draws, ph):  # GRAF's Generator.__call__ in training mode: flat rgb·2 − 1
        rgb, _ = gtt.render_patches(G, setup, draws[ph + ".z"].double(), draws[ph + ".poses"].double(),
                                    draws[ph + ".grid"].double(), draws[ph + ".t_rand"].double(),
                                    draws[ph + ".noise"].double(), float(draws[ph + ".noise_std"]))
        return (rgb * 2 - 1).reshape(B * P * P, 3)

    for it in range(2):
        draws = synthetic_draws(setup, B, z_dim, 10 + it)
        want = gtt.replay_iteration(state, draws, setup)
        for opt, lr in ((d_opt, float(draws["lr.d"])), (g_opt, float(draws["lr.g"]))):
            opt.param_groups[0]["lr"] = lr
        # discriminator_trainstep
        d_opt.zero_grad()
        x_real = draws["real.pixels"].double().permute(0, 2, 3, 1).reshape(B * P * P, 3).requires_grad_()
        d_real = d_forward(x_real, draws["real.d_flip"])
        gtt.bce(d_real, 1.0).backward(retain_graph=True)
        grad = torch.autograd.grad(d_real.sum(), x_real, create_graph=True)[0]
        reg = setup.reg_param * grad.pow(2).view(grad.size(0), -1).sum(1).mean()
        reg.backward()
        with torch.no_grad():
            x_fake = generate(draws, "d")
        x_fake.requires_grad_()
        gtt.bce(d_forward(x_fake, draws["d.flip"]), 0.0).backward()
        d_opt.step()
        # generator_trainstep
        for p in D.parameters():
            p.requires_grad_(False)
        g_opt.zero_grad()
        gloss = gtt.bce(d_forward(generate(draws, "g"), draws["g.flip"]), 1.0)
        gloss.backward()
        g_opt.step()
        for p in D.parameters():
            p.requires_grad_(True)
        with torch.no_grad():  # update_average
            for pt, p in zip(G_test.parameters(), G.parameters()):
                pt.copy_(setup.beta * pt + (1 - setup.beta) * p)
        gloss, reg = float(gloss.detach()), float(reg.detach())
        assert abs(gloss - float(want.losses["loss.g"])) <= 1e-12 * abs(gloss)
        assert abs(reg - float(want.losses["loss.r1"])) <= 1e-12 * abs(reg)
        got = {}
        for prefix, mod in (("generator.", G), ("generator_test.", G_test), ("discriminator.", D)):
            got.update({prefix + k: v for k, v in mod.state_dict().items()})
        for opt, name, mod in ((g_opt, "g_optimizer", G), (d_opt, "d_optimizer", D)):
            for i, p in enumerate(mod.parameters()):
                got[f"{name}.state.{i}.square_avg"] = opt.state[p]["square_avg"]
                got[f"{name}.state.{i}.step"] = torch.as_tensor(opt.state[p]["step"], dtype=torch.float64)
        assert set(got) == set(want.state), set(got) ^ set(want.state)
        for k, v in want.state.items():
            ref = got[k].double()
            tol = 1e-12 * float(ref.abs().max()) + 1e-300
            assert float((v.double() - ref).abs().max()) <= tol, f"iteration {it + 1}: {k}"
        state = want.state
