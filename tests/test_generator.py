"""The C generator's patch forward and backward (what training calls) against
torch autograd through tests/graf_torch.py: multi-scale patches of GRAF's
FlexGridRaySampler, latents as biases, chunking across images, both
compositing modes. Driven through tests/c/generator_probe.c."""
import math
import os
import subprocess

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file
from safetensors.torch import save_file

import graf_torch as gt
from oracle import build_path

# Gradients are compared with 4 position frequencies instead of GRAF's 10:
# the encoding multiplies float32 points by up to 2^(L−1), so at L = 10 the
# points' own rounding moves PE entries by ~1e-4 and flips ReLUs whose
# pre-activation is that close to 0, each flip changing whole gradient terms
# (float64 torch and float32 torch disagree the same way). At L = 4 that
# amplification is 64× smaller. The forward at L = 10 is tested in
# test_render.py; the kernels do not depend on L.
MULTIRES = 4
PE_X = 3 + 6 * MULTIRES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _probe():
    return build_path("tests", "generator_probe")


def _case(oracle, depth=4, width=32, skip=1, z_shape=8, z_app=8, width_views=16, B=2):
    torch.manual_seed(oracle.seed)
    net = gt.NeRF(depth=depth, width=width, input_ch=PE_X + z_shape, input_ch_views=27 + z_app, skips=(skip,),
                  width_views=width_views).double()
    z = oracle.randn(B, z_shape + z_app).astype(np.float32)
    poses = np.stack([gt.pose_from_angles(oracle.rng.uniform(0, 360), oracle.rng.uniform(20, 85), 10.0).numpy()
                      for _ in range(B)]).astype(np.float32)
    s = oracle.uniform(0.25, 1.0, B)
    params = np.stack([s, (1 - s) * oracle.uniform(-1, 1, B), (1 - s) * oracle.uniform(-1, 1, B)], 1).astype(np.float32)
    return net, z, poses, params


def _run_probe(tmp, net, z, poses, params, K, size, samples, white, chunk, d_rgb=None):
    ckpt = str(tmp / "g.safetensors")
    save_file({f"generator.{k}": v.float().contiguous() for k, v in net.state_dict().items()}, ckpt)
    for name, a in (("z", z), ("c2w", poses), ("patch", params)):
        np.save(str(tmp / f"{name}.npy"), a)
    focal = size / 2 / math.tan(math.radians(15))
    args = [_probe(), ckpt, str(tmp / "z.npy"), str(tmp / "c2w.npy"), str(tmp / "patch.npy"), str(K), str(size),
            repr(focal), str(samples), "7.5", "12.5", str(int(white)), "0", str(chunk), str(tmp / "rgb.npy")]
    if d_rgb is not None:
        np.save(str(tmp / "d_rgb.npy"), d_rgb)
        args += [str(tmp / "d_rgb.npy"), str(tmp / "grads.safetensors")]
    r = subprocess.run(args, capture_output=True, text=True, env=dict(os.environ, GRAF_PROBE_MULTIRES=str(MULTIRES)))
    assert r.returncode == 0, r.stderr
    grads = load_file(str(tmp / "grads.safetensors")) if d_rgb is not None else None
    return np.load(str(tmp / "rgb.npy")), grads, focal


def _torch_patches(net, z, poses, params, K, size, focal, samples, white, z_app):
    outs, unstable = [], []
    for b in range(len(z)):
        ro, rd = gt.patch_rays(size, focal, torch.from_numpy(poses[b]).double(),
                               [float(v) for v in params[b]], K)
        rgb, _, _, sig = gt.render_rays(net, torch.from_numpy(z[b]).double(), ro, rd, 7.5, 12.5, samples, z_app,
                                        multires=MULTIRES, white_bkgd=white)
        outs.append(rgb)
        unstable.append(gt.last_sample_unstable(sig.detach()))
    return torch.stack(outs), torch.stack(unstable)


@pytest.mark.parametrize("white", [True, False])
def test_patch_forward_and_backward_equal_torch(tmp_path, oracle, white):
    net, z, poses, params = _case(oracle)
    K, size, samples = 5, 16, 12
    d_rgb = oracle.randn(len(z), K * K, 3).astype(np.float32)
    focal = size / 2 / math.tan(math.radians(15))  # as _run_probe passes it

    with gt.GradientMass(net) as mass:
        want, unstable = _torch_patches(net, z, poses, params, K, size, focal, samples, white, 8)
        unstable = unstable.numpy()
        # Rays on GRAF's σ_last = 0 discontinuity are masked, not the whole test: no
        # upstream gradient through them (here and in the probe), no rgb comparison.
        d_rgb[unstable] = 0.0
        net.zero_grad()
        want.backward(torch.from_numpy(d_rgb).double(), retain_graph=True)
    assert unstable.mean() <= 0.25, f"{int(unstable.sum())} of {unstable.size} rays unstable [seed {oracle.seed}]"
    # chunk 7: chunks that do not divide an image's 25 rays, several per image
    rgb, grads, _ = _run_probe(tmp_path, net, z, poses, params, K, size, samples, white, 7, d_rgb)
    err = np.where(unstable[..., None], 0.0, np.abs(rgb - want.detach().numpy())).max()
    assert err <= 1e-4, (f"rgb: {err:.3e} ({int(unstable.sum())} rays on the σ_last = 0 discontinuity "
                         f"masked) [seed {oracle.seed}]")

    for name, p in net.named_parameters():
        _check_grad(name, grads[f"grad.{name}"], p.grad.numpy(), mass[name].numpy(), oracle.seed)


def _check_grad(name, got, want, mass, seed):
    """The issue's 1e-4 bar relative to the tensor's largest entry, widened
    where the sum Gᵀ·X cancels: + 256·eps32·mass (graf_torch.GradientMass).
    256·eps32 ≈ 3e-5 bounds G's relative error: ≤ 8 float32 layers (√width·eps
    each) after the compositing backward, whose dσ_k is itself a difference
    (the sample's colour minus what lies behind it, summed over N samples),
    so |G| can be far below the terms it is made of."""
    bound = 1e-4 * max(np.abs(want).max(), 1e-30) + 256 * np.finfo(np.float32).eps * mass
    err = np.abs(got - want)
    worst = np.unravel_index(np.argmax(err / bound), err.shape)
    assert np.all(err <= bound), (f"{name}: error {err[worst]:.3e} > bound {bound[worst]:.3e} at {worst} "
                                  f"(max |grad| {np.abs(want).max():.3e}) [seed {seed}]")


def test_full_image_forward_equals_render(tmp_path, oracle):
    """Without patches the forward is the render (same rays, same samples)."""
    net, z, poses, _ = _case(oracle, B=1)
    ckpt_dir = tmp_path
    rgb, _, focal = _run_probe(ckpt_dir, net, z, poses, np.zeros((1, 3), np.float32), 6, 6, 10, True, 1000)
    # generator_probe was given a patch file; run again with "-" for full images
    args = [_probe(), str(tmp_path / "g.safetensors"), str(tmp_path / "z.npy"), str(tmp_path / "c2w.npy"), "-", "6", "6",
            repr(focal), "10", "7.5", "12.5", "1", "0", "1000", str(tmp_path / "full.npy")]
    r = subprocess.run(args, capture_output=True, text=True, env=dict(os.environ, GRAF_PROBE_MULTIRES=str(MULTIRES)))
    assert r.returncode == 0, r.stderr
    full = np.load(str(tmp_path / "full.npy"))
    want = gt.render(net, torch.from_numpy(z[0]).double(), torch.from_numpy(poses[0]).double(), 6, focal, 7.5, 12.5,
                     10, 8, multires=MULTIRES)
    unstable = gt.last_sample_unstable(want[3]).detach().numpy()  # rays on the σ_last = 0 discontinuity: masked
    assert unstable.mean() <= 0.25, f"{int(unstable.sum())} of 36 rays unstable [seed {oracle.seed}]"
    err = np.where(unstable[..., None], 0.0, np.abs(full[0].reshape(6, 6, 3) - want[0].numpy())).max()
    assert err <= 1e-4, f"rgb: {err:.3e} ({int(unstable.sum())} unstable rays masked) [seed {oracle.seed}]"
