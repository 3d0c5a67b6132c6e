"""Early ray termination (`graf-cl render --early-stop ε`, the generator's
early_stop_transmittance): ε = 0 is today's render bit for bit; ε > 0 moves
each pixel by at most the weight it neglects, < ε in rgb and acc and < ε·far in
depth — asserted against the full render of the same binary and against the
float64 torch render (tests/graf_torch.py), on random networks made partly
opaque and on hard scenes: an opaque wall (every ray stops after one block), ε
at the median transmittance of the rays after their first block (half the
rays stop right at the bound), and the hierarchical pass. Fresh weights,
latents and poses each run."""
import numpy as np
import pytest
import torch

import graf_torch as gt
from test_render import SMALL, _net, _poses, _render, _save, _torch_render

BLOCK = 16  # GRAF_EARLY_STOP_BLOCK (generator.h)
# 12×12 pixels, fov 30°, near 7.5, far 12.5, 40 samples: blocks of 16, 16 and 8.
ARGS = (12, 30.0, 7.5, 12.5, 40)
FAR = ARGS[3]


def _scene(tmp_path, oracle, density_shift):
    """A random SMALL network whose density head is shifted by density_shift
    (random weights alone make fog; a shift makes rays saturate)."""
    net = _net(SMALL, oracle.seed)
    with torch.no_grad():
        net.alpha_linear.bias += density_shift
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt)
    z = oracle.randn(2, SMALL["z_shape"] + SMALL["z_app"]).astype(np.float32)
    poses = _poses(oracle.rng, 2, 10.0)
    return net, ckpt, z, poses


def _outputs(tmp_path):
    return [np.load(str(tmp_path / f)) for f in ("out.npy", "depth.npy", "acc.npy")]


def _run(tmp_path, ckpt, z, poses, *extra, args=ARGS):
    r = _render(tmp_path, ckpt, z, poses, *args, "--chunk", "50", *extra)
    return r, _outputs(tmp_path)


def _fraction_evaluated(stdout):
    line = next(l for l in stdout.splitlines() if l.startswith("early stop at transmittance"))
    evaluated, total = (int(w) for w in line.split("evaluated ")[1].split(" points")[0].split(" of "))
    return evaluated / total


def _assert_bounded(name, got, full, eps, seed, extra_tol):
    """|got − full| ≤ ε (rgb, acc) or ε·far (depth) plus float32 rounding."""
    bound = (eps * (FAR if name == "depth" else 1.0)) + extra_tol * (FAR if name == "depth" else 1.0)
    err = np.abs(got - full)
    assert err.max() <= bound, (f"{name}: error {err.max():.3e} > bound {bound:.3e} (ε {eps:g}) at "
                                f"{np.unravel_index(err.argmax(), err.shape)} [seed {seed}]")
    return err.max()


def test_eps_zero_is_the_full_render_bit_for_bit(tmp_path, oracle):
    net, ckpt, z, poses = _scene(tmp_path, oracle, 2.0)
    _, full = _run(tmp_path, ckpt, z, poses)
    r, off = _run(tmp_path, ckpt, z, poses, "--early-stop", "0")
    assert "early stop" not in r.stdout
    for name, a, b in zip(("rgb", "depth", "acc"), full, off):
        assert np.array_equal(a, b), f"{name} differs with --early-stop 0 [seed {oracle.seed}]"


def test_tiny_eps_on_fog_evaluates_everything_and_matches(tmp_path, oracle):
    """Random weights make fog: no ray's transmittance reaches 1e-30, so the
    blocked march evaluates every point and must reproduce the full render (the
    packing, the blocks and the final composite are exercised, nothing is
    neglected); GEMMs of other row counts may round differently, by ~1e-7."""
    net, ckpt, z, poses = _scene(tmp_path, oracle, -2.0)
    _, full = _run(tmp_path, ckpt, z, poses)
    r, es = _run(tmp_path, ckpt, z, poses, "--early-stop", "1e-30")
    assert _fraction_evaluated(r.stdout) == 1.0, r.stdout
    for name, a, b in zip(("rgb", "depth", "acc"), es, full):
        _assert_bounded(name, a, b, 0.0, oracle.seed, 2e-6)


@pytest.mark.parametrize("eps", [1e-4, 1e-3, 1e-2, 1e-1])
def test_error_bounded_by_eps_on_random_scenes(tmp_path, oracle, eps):
    net, ckpt, z, poses = _scene(tmp_path, oracle, 3.0)
    _, full = _run(tmp_path, ckpt, z, poses)
    r, es = _run(tmp_path, ckpt, z, poses, "--early-stop", repr(eps))
    frac = _fraction_evaluated(r.stdout)
    for name, a, b in zip(("rgb", "depth", "acc"), es, full):
        _assert_bounded(name, a, b, eps, oracle.seed, 2e-6)
    # and against the float64 reference: ε plus the render bar (tests/test_render.py)
    want = _torch_render(net, z, poses, *ARGS, SMALL)
    unstable = gt.last_sample_unstable(torch.from_numpy(want[3])).numpy()
    for name, a, w in zip(("rgb", "depth", "acc"), es, want):
        err = np.abs(a - w)
        err = err.max(-1) if err.ndim == unstable.ndim + 1 else err
        err = np.where(unstable, 0.0, err)
        scale = FAR if name == "depth" else 1.0
        assert err.max() <= (eps + 1e-4) * scale, (f"{name} vs float64 torch: {err.max():.3e} > "
                                                   f"{(eps + 1e-4) * scale:.3e} [seed {oracle.seed}]")
    print(f"ε {eps:g}: evaluated {frac:.3f} of the points")


def test_opaque_wall_stops_after_one_block(tmp_path, oracle):
    """σ ≫ 1 everywhere: T ≈ 0 after the first sample, every ray stops after
    one block of 16 of its 40 samples, and the image is unchanged to rounding."""
    net, ckpt, z, poses = _scene(tmp_path, oracle, 200.0)
    _, full = _run(tmp_path, ckpt, z, poses)
    r, es = _run(tmp_path, ckpt, z, poses, "--early-stop", "1e-4")
    assert _fraction_evaluated(r.stdout) == pytest.approx(BLOCK / ARGS[4]), r.stdout
    for name, a, b in zip(("rgb", "depth", "acc"), es, full):
        _assert_bounded(name, a, b, 1e-4, oracle.seed, 2e-6)


def _first_block_transmittance(net, z, poses):
    """float64 T of every ray after its first BLOCK samples (GRAF's cumprod)."""
    import math
    size, fov, near, far, n = ARGS
    focal = size / 2 / math.tan(math.radians(fov) / 2)
    out = []
    for b in range(len(z)):
        c2w = torch.from_numpy(poses[b]).double()[:3]
        rays_o, rays_d = gt.get_rays(size, size, focal, c2w)
        rays_o, rays_d = rays_o.reshape(-1, 3), rays_d.reshape(-1, 3)
        t = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
        z_vals = (near * (1 - t) + far * t).expand(rays_o.shape[0], n)
        with torch.no_grad():
            raw = gt._query(net, torch.from_numpy(z[b]).double(), rays_o, rays_d, z_vals, SMALL["z_app"],
                            SMALL["multires"], SMALL["multires_views"], True)
        dists = (z_vals[:, 1:BLOCK + 1] - z_vals[:, :BLOCK]) * rays_d.norm(dim=-1, keepdim=True)
        alpha = 1 - torch.exp(-torch.relu(raw[:, :BLOCK, 3]) * dists)
        out.append(torch.prod(1 - alpha + 1e-10, -1))
    return torch.cat(out).numpy()


def test_eps_at_the_median_transmittance(tmp_path, oracle):
    """The hard case for the bound: ε is the median of the rays' transmittance
    after the first block, so half the rays stop with up to ε of weight left
    and the other half go on; the neglected weight is as large as allowed."""
    net, ckpt, z, poses = _scene(tmp_path, oracle, 0.0)
    trans = _first_block_transmittance(net, z, poses)
    eps = float(np.median(trans))
    if not 1e-6 < eps < 0.5:  # the random scene decides; shift the density until rays are half-opaque
        for shift in (1.0, 2.0, 4.0, 8.0, -1.0):
            with torch.no_grad():
                net.alpha_linear.bias += shift
            trans = _first_block_transmittance(net, z, poses)
            eps = float(np.median(trans))
            if 1e-6 < eps < 0.5:
                break
            with torch.no_grad():
                net.alpha_linear.bias -= shift
        _save(net, ckpt)
    assert 1e-6 < eps < 0.5, f"no half-opaque scene found (median T {eps:.3e}) [seed {oracle.seed}]"
    _, full = _run(tmp_path, ckpt, z, poses)
    r, es = _run(tmp_path, ckpt, z, poses, "--early-stop", repr(eps))
    frac = _fraction_evaluated(r.stdout)
    assert frac < 1.0, r.stdout
    worst = [_assert_bounded(name, a, b, eps, oracle.seed, 2e-6) for name, a, b in zip(("rgb", "depth", "acc"), es, full)]
    print(f"median T {eps:.3e}: evaluated {frac:.3f}; worst error / ε: rgb {worst[0] / eps:.3f}, "
          f"depth {worst[1] / (eps * FAR):.3f}, acc {worst[2] / eps:.3f}")


def test_hierarchical_fine_pass_stops_early(tmp_path, oracle):
    """With --importance the coarse pass runs in full (the fine depths come
    from its weights, unchanged) and the fine pass stops early: the bound holds
    against the full hierarchical render of the same binary."""
    net, ckpt, z, poses = _scene(tmp_path, oracle, 3.0)
    args = (8, 30.0, 7.5, 12.5, 24)
    _, full = _run(tmp_path, ckpt, z, poses, "--importance", "20", args=args)
    r, es = _run(tmp_path, ckpt, z, poses, "--importance", "20", "--early-stop", "1e-3", args=args)
    frac = _fraction_evaluated(r.stdout)
    assert frac < 1.0, r.stdout
    for name, a, b in zip(("rgb", "depth", "acc"), es, full):
        _assert_bounded(name, a, b, 1e-3, oracle.seed, 2e-6)


@pytest.mark.parametrize("value", ["1", "1.5", "-0.1", "nan", "x"])
def test_bad_eps_is_a_one_line_error(tmp_path, oracle, value):
    net, ckpt, z, poses = _scene(tmp_path, oracle, 0.0)
    r = _render(tmp_path, ckpt, z, poses, *ARGS, "--early-stop", value, check=False)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--early-stop" in lines[0], r.stderr
