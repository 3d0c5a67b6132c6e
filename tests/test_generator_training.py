"""The C generator's training path (graf_generator_forward/backward with
batch.perturb = 1 and noise_std > 0: what graf_trainer_step renders) against
float64 torch given the same draws, in GRAF's compositing mode and in
stable_compositing mode. The draws are regenerated here with pygraf_cl.rng at
the generator's streams and counters (host/src/models/generator_forward.c,
docs/trace.md): jitter t_rand = uniform(seed, stream 1, counter + ray·N + k),
density noise = normal(seed, stream 2, same counter), ray = b·K² + p over the
whole batch. The torch side is tests/graf_train_torch.render_patches (the
replay's renderer: GRAF's stratified jitter between midpoints, σ_raw +
std·noise before the ReLU), so this test also checks the renderer the trace
replay trusts. Driven through tests/c/generator_probe.c.

Tolerances are test_generator.py's: rgb 1e-4 absolute; parameter gradients
1e-4 of the tensor's largest entry + 256·eps32·mass (graf_torch.GradientMass:
the absolute mass Σ|G|ᵀ|X| a weight gradient sums, where it cancels), with 4
position frequencies instead of GRAF's 10 (test_generator.py says why).
Rays whose last sample sits within float32 rounding of GRAF's σ_last = 0
discontinuity (σ_raw + noise there, graf_torch.last_sample_unstable) get a
zero upstream gradient on both sides and are left out of the rgb comparison,
so no seed is skipped.
"""
import math
import os
import subprocess

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file
from safetensors.torch import save_file

import graf_torch as gt
import graf_train_torch as gtt
import pygraf_cl.rng as rng
from oracle import build_path

MULTIRES = 4
PE_X = 3 + 6 * MULTIRES
STREAM_JITTER, STREAM_NOISE = 1, 2  # generator_internal.h's GEN_STREAM_JITTER / GEN_STREAM_NOISE


def _probe():
    return build_path("tests", "generator_probe")


# (mode, white background, radius range): GRAF's mode with a fixed radius; the
# stable mode with a radius range, so GRAF's per-ray near/far shift is in the jitter too.
CASES = [("graf", True, (10.0, 10.0)), ("stable", False, (9.5, 10.5))]


@pytest.mark.parametrize("mode,white,radius", CASES, ids=[c[0] for c in CASES])
def test_training_forward_and_backward_equal_torch(tmp_path, oracle, mode, white, radius):
    torch.manual_seed(oracle.seed)
    B, K, size, N, chunk, z_shape, z_app = 2, 5, 16, 12, 7, 8, 8
    net = gt.NeRF(depth=4, width=32, input_ch=PE_X + z_shape, input_ch_views=27 + z_app, skips=(1,),
                  width_views=16).double()
    with torch.no_grad():  # torch sees the float32 values the probe loads
        for p in net.parameters():
            p.copy_(p.float().double())
    o = oracle
    z = o.randn(B, z_shape + z_app).astype(np.float32)
    radii = o.uniform(*radius, B)
    poses = np.stack([gt.pose_from_angles(o.rng.uniform(0, 360), o.rng.uniform(20, 85), r).numpy()
                      for r in radii]).astype(np.float32)
    s = o.uniform(0.25, 1.0, B)
    params = np.stack([s, (1 - s) * o.uniform(-1, 1, B), (1 - s) * o.uniform(-1, 1, B)], 1).astype(np.float32)
    seed = int(o.rng.integers(0, 2 ** 63))
    it, phase = int(o.rng.integers(0, 10 ** 6)), int(o.rng.integers(0, 2))
    counter = (2 * it + phase) << 40  # the trainer's position of a phase's draws (docs/trace.md)
    noise_std = float(o.uniform(0.3, 1.0))

    n = B * K * K * N
    t_rand = rng.rng_uniform(seed, STREAM_JITTER, counter, queue=o.queue, shape=(n,)).get().reshape(B, K * K, N)
    noise = rng.rng_normal(seed, STREAM_NOISE, counter, queue=o.queue, shape=(n,)).get().reshape(B, K * K, N)
    assert 0 <= t_rand.min() and t_rand.max() < 1 and abs(noise.std() - 1) < 0.2

    focal = size / 2 / math.tan(math.radians(15))
    setup = gtt.Setup(imsize=size, focal=focal, near=7.5, far=12.5, radius_max=radius[1] if radius[0] < radius[1] else 0.0,
                      n_samples=N, white_bkgd=white, multires=MULTIRES, multires_views=4, use_viewdirs=True,
                      dim_appearance=z_app, patch=K, ndf=0, reg_param=0, r1_per_image=False, ema=False, beta=0,
                      stable=mode == "stable")
    tz, tc = torch.from_numpy(z).double(), torch.from_numpy(poses).double()
    grid = gtt.patch_grid(torch.from_numpy(params), K)
    with gt.GradientMass(net) as mass:
        want, last = gtt.render_patches(net, setup, tz, tc, grid, torch.from_numpy(t_rand).double(),
                                        torch.from_numpy(noise).double(), noise_std)
        unstable = gt.last_sample_unstable(last.detach()).numpy()
        d_rgb = o.randn(B, K * K, 3).astype(np.float32)
        d_rgb[unstable] = 0.0
        net.zero_grad()
        want.backward(torch.from_numpy(d_rgb).double())

    ckpt = str(tmp_path / "g.safetensors")
    save_file({f"generator.{k}": v.float().contiguous() for k, v in net.state_dict().items()}, ckpt)
    for name, a in (("z", z), ("c2w", poses), ("patch", params), ("d_rgb", d_rgb)):
        np.save(str(tmp_path / f"{name}.npy"), a)
    env = dict(os.environ, GRAF_PROBE_MULTIRES=str(MULTIRES), GRAF_PROBE_PERTURB="1",
               GRAF_PROBE_NOISE_STD=repr(noise_std), GRAF_PROBE_SEED=str(seed), GRAF_PROBE_COUNTER=str(counter),
               GRAF_PROBE_RADIUS_MAX=repr(setup.radius_max))
    args = [_probe(), ckpt] + [str(tmp_path / f"{n}.npy") for n in ("z", "c2w", "patch")] + [
        str(K), str(size), repr(focal), str(N), "7.5", "12.5", str(int(white)), str(int(mode == "stable")),
        str(chunk), str(tmp_path / "rgb.npy"), str(tmp_path / "d_rgb.npy"), str(tmp_path / "grads.safetensors")]
    r = subprocess.run(args, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    rgb, grads = np.load(str(tmp_path / "rgb.npy")), load_file(str(tmp_path / "grads.safetensors"))

    want_rgb = want.detach().numpy()
    err = np.abs(rgb - want_rgb)[~unstable].max()
    assert err <= 1e-4, f"rgb: {err:.3e} [seed {o.seed}]"
    # The draws matter: without them torch's render differs from the C's by far more than the bound.
    with torch.no_grad():
        plain, _ = gtt.render_patches(net, setup, tz, tc, grid, None, None, 0.0)
    assert np.abs(rgb - plain.numpy())[~unstable].max() > 100 * 1e-4, f"jitter and noise changed nothing [seed {o.seed}]"
    print(f"\n{mode}: rgb max error {err:.2e}; {int(unstable.sum())} rays on the σ_last = 0 discontinuity left out")

    for name, p in net.named_parameters():
        _check_grad(name, grads[f"grad.{name}"], p.grad.numpy(), mass[name].numpy(), o.seed)


def _check_grad(name, got, want, mass, seed):
    """test_generator.py's bound: 1e-4 of the tensor's scale + 256·eps32·mass."""
    bound = 1e-4 * max(np.abs(want).max(), 1e-30) + 256 * np.finfo(np.float32).eps * mass
    err = np.abs(got - want)
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), (f"{name}: error {err[worst]:.3e} > bound {bound[worst]:.3e} at {worst} "
                                  f"(max |grad| {np.abs(want).max():.3e}) [seed {seed}]")
