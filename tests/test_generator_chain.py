"""The kernels chained in Python exactly as the generator chains them: patch
rays → stratified points → positional encoding → the conditional radiance
field (GRAF state dict loaded from torch) → compositing, forward and
backward, equal to torch (tests/graf_torch.py) on a few rays."""
import math

import numpy as np
import pyopencl.array as cla
import pytest
import torch

import graf_torch as gt

from test_generator import MULTIRES, PE_X, _check_grad  # fewer frequencies for gradients: see there
import pygraf_cl.compositing as comp
import pygraf_cl.encoding as enc
import pygraf_cl.mlp as mlp
import pygraf_cl.rays as rays
import pygraf_cl.sampling as smp
from pygraf_cl.options import BuildOptions

Z_SHAPE, Z_APP = 8, 8


def _dev(queue, a):
    return cla.to_device(queue, np.ascontiguousarray(a, dtype=np.float32))


@pytest.mark.parametrize("white", [True, False])
def test_chain_equals_torch_forward_and_backward(queue, oracle, white):
    torch.manual_seed(oracle.seed)
    net = gt.NeRF(depth=4, width=32, input_ch=PE_X + Z_SHAPE, input_ch_views=27 + Z_APP, skips=(1,), width_views=16)
    net = net.double()
    size, K, N, near, far = 16, 4, 12, 7.5, 12.5
    focal = size / 2 / math.tan(math.radians(15))
    z = oracle.randn(Z_SHAPE + Z_APP)
    c2w = gt.pose_from_angles(oracle.rng.uniform(0, 360), oracle.rng.uniform(20, 85), 10.0)
    s = oracle.uniform(0.3, 1.0)
    params = np.array([[s, (1 - s) * oracle.uniform(-1, 1), (1 - s) * oracle.uniform(-1, 1)]])
    z32, c2w32, params32 = (np.float32(a) for a in (z, c2w.numpy(), params))

    # --- libgraf_cl kernels, chained ---
    ro, rd = rays.rays_patch(_dev(queue, c2w32[None]), _dev(queue, params32), size, size, focal, K)
    ro, rd = ro.reshape(K * K, 3), rd.reshape(K * K, 3)
    z_vals, pts, viewdirs = smp.sample_stratified(ro, rd, N, near, far)
    M = K * K * N
    pe_x = enc.posenc_forward(pts.reshape(M, 3), MULTIRES)
    dirs_per_point = _dev(queue, np.repeat(viewdirs.get(), N, axis=0))
    pe_d = enc.posenc_forward(dirs_per_point, 4)
    field = mlp.ConditionalRadianceField.from_state_dict(
        queue, {k: v.float() for k, v in net.state_dict().items()}, depth=4, width=32, skips=(1,), input_ch=PE_X,
        z_shape_dim=Z_SHAPE, input_ch_views=27, z_app_dim=Z_APP)
    raw = field.forward(pe_x, z_shape=_dev(queue, z32[None, :Z_SHAPE]), pe_d=pe_d, z_app=_dev(queue, z32[None, Z_SHAPE:]))
    feats = frozenset({"white_background"} if white else ())
    opts = BuildOptions(features=feats)
    rgb = comp.composite_forward(raw.reshape(K * K, N, 4), z_vals, rd, options=opts)[0]

    # --- torch, GRAF's way (grid_sample of full-image rays), float64 ---
    t_ro, t_rd = gt.patch_rays(size, focal, torch.from_numpy(c2w32).double(), [float(v) for v in params32[0]], K)
    want, _, _, sigma_last = gt.render_rays(net, torch.from_numpy(z32).double(), t_ro, t_rd, near, far, N, Z_APP,
                                            multires=MULTIRES, white_bkgd=white)
    # Rays on GRAF's σ_last = 0 discontinuity are masked (no rgb comparison, no
    # upstream gradient), not the whole test.
    unstable = gt.last_sample_unstable(sigma_last.detach()).numpy()
    assert unstable.mean() <= 0.25, f"{int(unstable.sum())} of {unstable.size} rays unstable [seed {oracle.seed}]"
    err = np.where(unstable[:, None], 0.0, np.abs(rgb.get() - want.detach().numpy())).max()
    # the bar for a float32 chain through an MLP
    assert err <= 1e-4, f"rgb {err:.3e} ({int(unstable.sum())} unstable rays masked) [seed {oracle.seed}]"

    # --- backward through the chain ---
    d_rgb = oracle.randn(K * K, 3)
    d_rgb[unstable] = 0.0
    d_raw = comp.composite_backward(raw.reshape(K * K, N, 4), z_vals, rd, d_rgb=_dev(queue, d_rgb), options=opts)
    grads = field.backward(d_raw.reshape(M, 4))
    net.zero_grad()
    with gt.GradientMass(net) as mass:
        want2 = gt.render_rays(net, torch.from_numpy(z32).double(), t_ro, t_rd, near, far, N, Z_APP,
                               multires=MULTIRES, white_bkgd=white)[0]
        want2.backward(torch.from_numpy(d_rgb))
    for name, p in net.named_parameters():
        g = grads[name].get() if hasattr(grads[name], "get") else grads[name]
        _check_grad(name, g, p.grad.numpy(), mass[name].numpy(), oracle.seed)
