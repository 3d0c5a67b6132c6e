"""`graf-cl render` against a torch GRAF generator (tests/graf_torch.py) with
fresh random weights, latent codes and poses each run; and every kind of bad
input gives a one-line error naming the problem and a non-zero exit."""
import math
import os
import subprocess

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

import graf_torch as gt
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A small generator: every structural feature of GRAF's (skip, latent split,
# view branch), at a size PoCL renders in seconds.
SMALL = dict(depth=4, width=32, skip=1, multires=10, multires_views=4, z_shape=8, z_app=8, width_views=16)


def _graf_cl():
    return build_path("graf-cl")


def _net(spec, seed, use_viewdirs=True):
    torch.manual_seed(seed)
    pe_x, pe_d = 3 + 6 * spec["multires"], (3 + 6 * spec["multires_views"]) if use_viewdirs else 0
    net = gt.NeRF(depth=spec["depth"], width=spec["width"], input_ch=pe_x + spec["z_shape"],
                  input_ch_views=pe_d + spec["z_app"], skips=(spec["skip"],), width_views=spec["width_views"])
    return net.double()


def _save(net, path, prefix="generator", extra=None):
    tensors = {f"{prefix}.{k}": v.float().contiguous() for k, v in net.state_dict().items()}
    tensors.update(extra or {})
    save_file(tensors, path)


def _poses(rng, n, radius):
    return np.stack([gt.pose_from_angles(rng.uniform(0, 360), rng.uniform(20, 85), radius).numpy()
                     for _ in range(n)]).astype(np.float32)


def _render(tmp, ckpt, z, poses, size, fov, near, far, samples, *extra, check=True, env_extra=None):
    zp, pp, out = str(tmp / "z.npy"), str(tmp / "poses.npy"), str(tmp / "out.npy")
    np.save(zp, z)
    np.save(pp, poses)
    args = [_graf_cl(), "render", "--checkpoint", ckpt, "--z", zp, "--poses", pp, "--size", str(size),
            "--fov", str(fov), "--near", str(near), "--far", str(far), "--samples", str(samples),
            "--out", out, "--depth", str(tmp / "depth.npy"), "--acc", str(tmp / "acc.npy"), *extra]
    # meson test sets MALLOC_PERTURB_, which makes every malloc'd byte resident
    # (PoCL's compiler allocates a lot): peak memory is measured without it.
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_PERTURB_"}
    env.update(env_extra or {})
    r = subprocess.run(args, capture_output=True, text=True, env=env)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def _torch_render(net, z, poses, size, fov, near, far, samples, spec, white=True, use_viewdirs=True, importance=0,
                  fine_net=None):
    focal = size / 2 / math.tan(math.radians(fov) / 2)
    outs = [gt.render(net, torch.from_numpy(z[b]).double(), torch.from_numpy(poses[b]).double()[:3], size, focal,
                      near, far, samples, spec["z_app"], spec["multires"], spec["multires_views"], white, use_viewdirs,
                      importance, fine_net=fine_net)
            for b in range(len(z))]
    return [torch.stack([o[i] for o in outs]).numpy() for i in range(4)]


def _assert_close(name, got, want, sigma_last, tol, seed):
    """|got − want| ≤ tol except on rays where GRAF's compositing is
    discontinuous at float32 precision (graf_torch.last_sample_unstable);
    those must be rare, and are counted in the message."""
    unstable = gt.last_sample_unstable(torch.from_numpy(sigma_last)).numpy()
    assert unstable.mean() < 1e-2, f"{unstable.sum()} unstable rays [seed {seed}]"
    err = np.abs(got - want)
    if err.ndim == unstable.ndim + 1:
        err = err.max(-1)
    err = np.where(unstable, 0.0, err)
    assert err.max() <= tol, (f"{name}: max error {err.max():.3e} > {tol:.1e} at {np.unravel_index(err.argmax(), err.shape)} "
                              f"({int(unstable.sum())} unstable rays excluded) [seed {seed}]")


@pytest.mark.parametrize("white", [True, False])
def test_render_equals_torch(tmp_path, oracle, white):
    spec = SMALL
    net = _net(spec, oracle.seed)
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt)
    z = oracle.randn(2, spec["z_shape"] + spec["z_app"]).astype(np.float32)
    poses = _poses(oracle.rng, 2, 10.0)
    args = (12, 30.0, 7.5, 12.5, 24)
    r = _render(tmp_path, ckpt, z, poses, *args, "--white-bkgd" if white else "--no-white-bkgd", "--chunk", "50")
    assert "peak memory" in r.stdout
    rgb, depth, acc = (np.load(str(tmp_path / f)) for f in ("out.npy", "depth.npy", "acc.npy"))
    assert rgb.shape == (2, 12, 12, 3) and rgb.dtype == np.float32 and depth.shape == acc.shape == (2, 12, 12)
    want = _torch_render(net, z, poses, *args, spec, white=white)
    for name, got, w in zip(("rgb", "depth", "acc"), (rgb, depth, acc), want):
        # The bar: 1e-4 (float32 through an MLP, against float64 torch).
        # Depth is Σ w·z with z up to 12.5, so its bound scales with far.
        _assert_close(name, got, w, want[3], 1e-4 * (12.5 if name == "depth" else 1.0), oracle.seed)


def test_render_fast_math_equals_torch(tmp_path, oracle):
    """--fast-math (graf_context_set_fast_math: every kernel built with native
    exp/log and -cl-fast-relaxed-math) still meets the render bar: in GRAF's
    range the fast positional encoding and exp are within ~1e-7
    (docs/accuracy-vs-time.md), far below 1e-4. The build log (level 3)
    shows that every program was built with the fast-math flags."""
    spec = SMALL
    net = _net(spec, oracle.seed)
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt)
    z = oracle.randn(2, spec["z_shape"] + spec["z_app"]).astype(np.float32)
    poses = _poses(oracle.rng, 2, 10.0)
    args = (12, 30.0, 7.5, 12.5, 24)
    r = _render(tmp_path, ckpt, z, poses, *args, "--white-bkgd", "--fast-math",
                env_extra={"GRAF_CL_LOG_LEVEL": "3"})
    builds = [line for line in r.stderr.splitlines() if "-cl-std=" in line]
    assert builds and all("-DGRAF_FAST_MATH=1 -cl-fast-relaxed-math" in line for line in builds), r.stderr
    rgb, depth, acc = (np.load(str(tmp_path / f)) for f in ("out.npy", "depth.npy", "acc.npy"))
    want = _torch_render(net, z, poses, *args, spec, white=True)
    for name, got, w in zip(("rgb", "depth", "acc"), (rgb, depth, acc), want):
        _assert_close(name, got, w, want[3], 1e-4 * (12.5 if name == "depth" else 1.0), oracle.seed)


def test_render_hierarchical_equals_torch(tmp_path, oracle):
    """--importance M: NeRF's fine pass (det sampling, sorted merge); without a
    generator_fine in the checkpoint the coarse network serves both passes, and
    the summary says so."""
    r = _check_hierarchical(tmp_path, oracle, with_fine=False)
    assert "fine pass: the coarse network generator (the checkpoint has no generator_fine)" in r.stdout, r.stdout


def test_render_hierarchical_uses_the_fine_network(tmp_path, oracle):
    """A checkpoint trained with N_importance > 0 holds generator_fine and its
    EMA copy generator_fine_test: the fine pass runs generator_fine_test (a
    network of another width here), as GRAF renders."""
    r = _check_hierarchical(tmp_path, oracle, with_fine=True)
    assert "fine pass: generator_fine_test" in r.stdout, r.stdout


def _check_hierarchical(tmp_path, oracle, with_fine):
    spec = SMALL
    net = _net(spec, oracle.seed)
    fine_spec = dict(SMALL, width=24, width_views=12)
    fine = _net(fine_spec, oracle.seed + 1) if with_fine else None
    ckpt = str(tmp_path / "g.safetensors")
    extra = {}
    if with_fine:  # the EMA copy is the one to use; generator_fine is a decoy
        decoy = _net(fine_spec, oracle.seed + 2)
        extra = {f"generator_fine.{k}": v.float().contiguous() for k, v in decoy.state_dict().items()}
        extra.update({f"generator_fine_test.{k}": v.float().contiguous() for k, v in fine.state_dict().items()})
    _save(net, ckpt, extra=extra)
    z = oracle.randn(1, 16).astype(np.float32)
    poses = _poses(oracle.rng, 1, 10.0)
    args = (8, 30.0, 7.5, 12.5, 16)
    r = _render(tmp_path, ckpt, z, poses, *args, "--importance", "12", "--chunk", "20")
    assert "16+12 samples" in r.stdout
    want = _torch_render(net, z, poses, *args, spec, importance=12, fine_net=fine)
    got = np.load(str(tmp_path / "out.npy"))
    # The fine depths invert a cdf of the coarse weights: d depth / d cdf = bin
    # width / pdf (tests/test_sampling.py), so the output inherits the float32
    # error of the coarse pass amplified by that conditioning. It is worst on
    # nearly empty rays: a float32 MLP's error in σ_raw is absolute (~1e-5), the
    # weights there are ~1e-4..1e-2, and the pdf's normaliser Σ(w + 1e-5) is only
    # a few times its padding, so fine depths move by up to ~1e-2 and pixels
    # by up to ~1e-3 — torch's own float32 coarse pass does the same (the
    # reference's fine pass on libgraf_cl's coarse weights reproduces
    # libgraf_cl's pixels to ~2e-6: the error is not in the fine pass). The
    # amplification is measured in the reference itself: every coarse σ_raw is
    # perturbed by N(0, s²), s the largest float32 σ error on these points
    # (graf_torch.float32_sigma_error), weights by 4e-6 relative; the bar is
    # 1e-4 plus 4× the spread of 8 such renders, per pixel. 8 draws and the
    # largest error (not the rms): moving a sample by ~1e-3 turns the phase
    # of the 2^9 frequency by ~0.5 rad, so the response is not monotone in
    # the perturbation and a few small draws can miss a pixel's range (the
    # kernels chained from Python, 100 seeds: worst error / bar 0.24 this way,
    # 3.4 with 4 draws at the rms error).
    focal = 8 / 2 / math.tan(math.radians(15))
    z0, c2w = torch.from_numpy(z[0]).double(), torch.from_numpy(poses[0]).double()
    sigma_err = gt.float32_sigma_error(net, z0, c2w, 8, focal, 7.5, 12.5, 16, spec["z_app"])
    # a float32 MLP of this size errs by ~1e-5 in σ_raw; much more would make the bar meaningless
    assert sigma_err < 1e-4, f"float32 σ error {sigma_err:.2e} [seed {oracle.seed}]"
    spread = np.zeros_like(want[0])
    for k in range(8):
        jit = (torch.Generator().manual_seed(oracle.seed + k), sigma_err)
        alt = gt.render(net, z0, c2w, 8, focal, 7.5, 12.5, 16, spec["z_app"], n_importance=12, jitter=jit,
                        fine_net=fine)[0].numpy()
        spread = np.maximum(spread, np.abs(alt - want[0][0]))
    unstable = gt.last_sample_unstable(torch.from_numpy(want[3])).numpy()
    err = np.where(unstable[..., None], 0, np.abs(got - want[0]))
    bound = 1e-4 + 4 * spread
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    loose = int((bound.max(-1) > 2e-4).sum())
    assert np.all(err <= bound), (f"rgb error {err[worst]:.3e} > bound {bound[worst]:.3e} at {worst} "
                                  f"(spread {spread[worst]:.3e}; float32 σ error {sigma_err:.2e}; {loose} of 64 "
                                  f"pixels ill-conditioned, bound > 2e-4; {int(unstable.sum())} unstable rays "
                                  f"excluded) [seed {oracle.seed}]")
    print(f"hierarchical: max error {err.max():.2e}, max spread {spread.max():.2e}, worst error/bound "
          f"{(err / bound).max():.2f}, {loose} of 64 pixels with bound > 2e-4")
    return r


def test_render_graf_default_network(tmp_path, oracle):
    """GRAF's real shape (8×256, skip 4, 128+128 latents) on a few pixels,
    from generator_test.* when both are present."""
    spec = dict(depth=8, width=256, skip=4, multires=10, multires_views=4, z_shape=128, z_app=128, width_views=128)
    net = _net(spec, oracle.seed)
    decoy = {f"generator.{k}": torch.zeros_like(v).float() for k, v in net.state_dict().items()}
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt, prefix="generator_test", extra=decoy)
    z = oracle.randn(1, 256).astype(np.float32)
    poses = _poses(oracle.rng, 1, 10.0)
    args = (4, 30.0, 7.5, 12.5, 16)
    r = _render(tmp_path, ckpt, z, poses, *args)
    assert "generator_test" in r.stdout
    rgb = np.load(str(tmp_path / "out.npy"))
    want = _torch_render(net, z, poses, *args, spec)
    _assert_close("rgb", rgb, want[0], want[3], 1e-4, oracle.seed)


def test_render_with_config(tmp_path, oracle):
    spec = SMALL
    net = _net(spec, oracle.seed)
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("data:\n  imsize: 6\n  fov: 20\n  near: 8\n  far: 12\n  white_bkgd: false\n"
                   "nerf:\n  N_samples: 12\n  netdepth: 4\n  netwidth: 32\n"
                   "z_dist:\n  dim: 16\n  dim_appearance: 8\n")
    z = oracle.randn(1, 16).astype(np.float32)
    poses = _poses(oracle.rng, 1, 10.0)
    zp, pp, out = str(tmp_path / "z.npy"), str(tmp_path / "p.npy"), str(tmp_path / "o.npy")
    np.save(zp, z)
    np.save(pp, poses)
    r = subprocess.run([_graf_cl(), "render", "--checkpoint", ckpt, "--z", zp, "--poses", pp, "--config", str(cfg),
                        "--samples", "10", "--out", out], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    want = _torch_render(net, z, poses, 6, 20.0, 8.0, 12.0, 10, spec, white=False)  # --samples overrides
    _assert_close("rgb", np.load(out), want[0], want[3], 1e-4, oracle.seed)
    cfg.write_text("nerf:\n  netdepth: 8\n")
    r = subprocess.run([_graf_cl(), "render", "--checkpoint", ckpt, "--z", zp, "--poses", pp, "--config", str(cfg),
                        "--size", "4", "--fov", "30", "--near", "7", "--far", "12", "--samples", "4", "--out", out],
                       capture_output=True, text=True)
    assert r.returncode != 0 and "netdepth 8" in r.stderr


def test_render_512_bounded_memory(tmp_path, oracle):
    """A 512×512 render with chunking: memory stays bounded (printed and checked
    against what unchunked activations alone would need)."""
    spec = dict(SMALL, width=64)
    net = _net(spec, oracle.seed)
    ckpt = str(tmp_path / "g.safetensors")
    _save(net, ckpt)
    z = oracle.randn(1, 16).astype(np.float32)
    poses = _poses(oracle.rng, 1, 10.0)
    # A small render first, so that every kernel is in PoCL's cache: the peak
    # then measures rendering, not the LLVM compiler building the kernels.
    _render(tmp_path, ckpt, z, poses, 32, 30.0, 7.5, 12.5, 16, "--chunk", "2048")
    r = _render(tmp_path, ckpt, z, poses, 512, 30.0, 7.5, 12.5, 16, "--chunk", "2048")
    peak_mib = float(r.stdout.rsplit("peak memory ", 1)[1].split(" MiB")[0])
    unchunked_mib = 512 * 512 * 16 * 64 * 4 * 3 / 2 ** 20  # three activation buffers for all points
    print(r.stdout.strip(), f"(unchunked activations alone: {unchunked_mib:.0f} MiB)")
    assert peak_mib < unchunked_mib / 2
    rgb = np.load(str(tmp_path / "out.npy"))
    assert rgb.shape == (1, 512, 512, 3) and np.isfinite(rgb).all()
    # The whole image against torch (float64 torch takes a few seconds here).
    focal = 512 / 2 / math.tan(math.radians(15))
    want = gt.render(net, torch.from_numpy(z[0]).double(), torch.from_numpy(poses[0]).double(), 512, focal,
                     7.5, 12.5, 16, spec["z_app"])
    _assert_close("rgb", rgb[0], want[0].numpy(), want[3].numpy(), 1e-4, oracle.seed)


def _bad_render(tmp_path, *, ckpt_bytes=None, ckpt_tensors=None, z=None, poses=None, extra=(), drop=()):
    ckpt = str(tmp_path / "g.safetensors")
    if ckpt_bytes is not None:
        open(ckpt, "wb").write(ckpt_bytes)
    else:
        save_file(ckpt_tensors, ckpt)
    zp, pp = str(tmp_path / "z.npy"), str(tmp_path / "p.npy")
    np.save(zp, np.zeros((1, 16), np.float32) if z is None else z)
    np.save(pp, np.tile(np.eye(4, dtype=np.float32)[:3][None], (1, 1, 1)) if poses is None else poses)
    args = {"--checkpoint": ckpt, "--z": zp, "--poses": pp, "--size": "4", "--fov": "30", "--near": "7.5",
            "--far": "12.5", "--samples": "4", "--out": str(tmp_path / "o.npy")}
    for k in drop:
        args.pop(k)
    argv = [_graf_cl(), "render"] + [x for kv in args.items() for x in kv] + list(extra)
    r = subprocess.run(argv, capture_output=True, text=True)
    assert r.returncode != 0
    assert len(r.stderr.strip().splitlines()) >= 1 and "graf-cl render" in r.stderr
    assert not os.path.exists(str(tmp_path / "o.npy"))
    return r.stderr


def _small_tensors(oracle):
    return {f"generator.{k}": v.float() for k, v in _net(SMALL, oracle.seed).state_dict().items()}


def test_render_bad_checkpoints(tmp_path, oracle):
    good = _small_tensors(oracle)
    assert "too short" in _bad_render(tmp_path, ckpt_bytes=b"abc")
    assert "header length" in _bad_render(tmp_path, ckpt_bytes=b"\xff" * 8 + b"{}")
    missing = dict(good)
    missing.pop("generator.rgb_linear.weight")
    assert "rgb_linear" in _bad_render(tmp_path, ckpt_tensors=missing)
    no_gen = {"discriminator.main.0.weight_orig": torch.zeros(2, 2)}
    assert "pts_linears.0.weight" in _bad_render(tmp_path, ckpt_tensors=no_gen)
    bad_shape = dict(good)
    bad_shape["generator.pts_linears.2.weight"] = torch.zeros(32, 31)
    assert "pts_linears.2.weight" in _bad_render(tmp_path, ckpt_tensors=bad_shape)
    bad_bias = dict(good)
    bad_bias["generator.pts_linears.1.bias"] = torch.zeros(31)
    assert "pts_linears.1.bias" in _bad_render(tmp_path, ckpt_tensors=bad_bias)
    nan = dict(good)
    nan["generator.alpha_linear.weight"] = torch.full((1, 32), float("nan"))
    assert "non-finite" in _bad_render(tmp_path, ckpt_tensors=nan)
    ints = dict(good)
    ints["generator.alpha_linear.bias"] = torch.zeros(1, dtype=torch.int64)
    assert "alpha_linear.bias" in _bad_render(tmp_path, ckpt_tensors=ints)
    narrow = dict(good)  # inputs narrower than PE(x) itself: not a GRAF generator
    narrow["generator.pts_linears.0.weight"] = torch.zeros(32, 40)
    narrow["generator.pts_linears.2.weight"] = torch.zeros(32, 72)
    assert "narrower than the encodings" in _bad_render(tmp_path, ckpt_tensors=narrow)


def test_render_bad_arrays_and_flags(tmp_path, oracle):
    good = _small_tensors(oracle)
    ok = ()
    assert "must be [B, 16]" in _bad_render(tmp_path, ckpt_tensors=good, z=np.zeros((1, 15), np.float32), extra=ok)
    assert "expected float32" in _bad_render(tmp_path, ckpt_tensors=good, z=np.zeros((1, 16)), extra=ok)
    assert "[2, 3, 4]" in _bad_render(tmp_path, ckpt_tensors=good, z=np.zeros((2, 16), np.float32), extra=ok)
    bad_pose = np.full((1, 3, 4), np.nan, np.float32)
    assert "non-finite" in _bad_render(tmp_path, ckpt_tensors=good, poses=bad_pose, extra=ok)
    assert "--fov" in _bad_render(tmp_path, ckpt_tensors=good, extra=ok + ("--fov", "0"))
    assert "--near" in _bad_render(tmp_path, ckpt_tensors=good, extra=ok + ("--far", "1"))
    assert "--size" in _bad_render(tmp_path, ckpt_tensors=good, extra=ok + ("--size", "-3"))
    assert "unknown option" in _bad_render(tmp_path, ckpt_tensors=good, extra=ok + ("--bogus", "1"))
    assert "required" in _bad_render(tmp_path, ckpt_tensors=good, extra=ok, drop=("--z",))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("z_dist:\n  dim: 256\n  dim_appearance: 128\n")
    assert "trained with 16 and 8" in _bad_render(tmp_path, ckpt_tensors=good, extra=("--config", str(cfg)))
    (tmp_path / "z_missing.npy").unlink(missing_ok=True)
    assert "cannot open" in _bad_render(tmp_path, ckpt_tensors=good,
                                        extra=ok + ("--z", str(tmp_path / "z_missing.npy")))
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("data:\n  fov: [1, 2\n")
    assert "bad.yaml" in _bad_render(tmp_path, ckpt_tensors=good, extra=("--config", str(bad_yaml)))
