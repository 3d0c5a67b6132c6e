"""kernels/rays.cl against float64 torch re-implementations of GRAF's
get_rays (run_nerf_helpers_mod.py) and FlexGridRaySampler (graf/transforms.py).

Tolerances are the defaults. Why float32 fits in them: cameras are rotations
(|R_k0| + |R_k1| ≤ √2) and the tests keep fov ≤ 90° (|dx|, |dy| ≤ 1), so a
direction component carries at most ~5u from the camera-frame terms plus 2u
per unit of Σ|R_kl d_l| ≤ 3 from the rotation: < 8e-7 absolute (u = 2^-24),
inside atol 1e-6 even where the component cancels to ~0.
"""
import math

import numpy as np
import pyopencl.array as cla
import pytest
import scipy.stats
import torch
import torch.nn.functional as F

import pygraf_cl.rays as rays
import pygraf_cl.rng as rng

DTYPES = (np.float32, np.float64)
F64 = torch.float64


def focal_of(W, fov_deg):
    """GRAF's get_data: focal = (W/2) / tan(fov/2)."""
    return W / 2 / math.tan(math.radians(fov_deg) / 2)


def random_c2w(oracle, B, rows):
    """Proper rotations (QR of a Gaussian, det +1) and translations ~ 10."""
    q, r = np.linalg.qr(oracle.randn(B, 3, 3))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    c2w = np.concatenate([q, oracle.randn(B, 3, 1) * 10], 2)
    if rows == 4:
        c2w = np.concatenate([c2w, np.tile([[[0.0, 0.0, 0.0, 1.0]]], (B, 1, 1))], 1)
    return c2w


def get_rays(H, W, focal, c2w):
    """GRAF's get_rays in float64: [H, W, 3] origins and directions."""
    i, j = torch.meshgrid(torch.linspace(0, W - 1, W, dtype=F64), torch.linspace(0, H - 1, H, dtype=F64),
                          indexing="ij")
    i, j = i.t(), j.t()
    dirs = torch.stack([(i - W * 0.5) / focal, -(j - H * 0.5) / focal, -torch.ones_like(i)], -1)
    rays_d = torch.sum(dirs[..., None, :] * c2w[:3, :3], -1)
    return c2w[:3, -1].expand(rays_d.shape), rays_d


def flex_grid(K, s, dx, dy):
    """FlexGridRaySampler.sample_rays' grid for one patch: [K, K, 2] with
    grid[..., 0] = x (along columns) and grid[..., 1] = y (along rows)."""
    w, h = torch.meshgrid(torch.linspace(-1, 1, K, dtype=F64), torch.linspace(-1, 1, K, dtype=F64), indexing="ij")
    return torch.stack([h * s + dx, w * s + dy], -1)


def ref_rays_full(c2w, H, W, focal):
    o, d = zip(*(get_rays(H, W, focal, m) for m in c2w))
    return {"rays_o": torch.stack(o).reshape(len(c2w), H * W, 3), "rays_d": torch.stack(d).reshape(len(c2w), H * W, 3)}


def ref_rays_patch(c2w, params, H, W, focal, K):
    """RaySampler.__call__ with return_indices=False: grid_sample of the
    full-image rays as 3×H×W images, bilinear, align_corners=True."""
    outs = {"rays_o": [], "rays_d": []}
    for m, (s, dx, dy) in zip(c2w, params):
        grid = flex_grid(K, s, dx, dy)[None]
        for name, img in zip(("rays_o", "rays_d"), get_rays(H, W, focal, m)):
            sampled = F.grid_sample(img.permute(2, 0, 1)[None], grid, mode="bilinear", align_corners=True)[0]
            outs[name].append(sampled.permute(1, 2, 0).reshape(K * K, 3))
    return {k: torch.stack(v) for k, v in outs.items()}


def random_params(oracle, B, min_scale=0.25):
    """GRAF's draws: s ~ U(min_scale, 1), offsets U(0, 1 − s)·sign."""
    s = oracle.uniform(min_scale, 1, B)
    sign = lambda: np.where(oracle.rng.integers(0, 2, B) == 1, 1.0, -1.0)  # noqa: E731
    return np.stack([s, oracle.uniform(0, 1, B) * (1 - s) * sign(), oracle.uniform(0, 1, B) * (1 - s) * sign()], -1)


# ----------------------------------------------------------------- tests
@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("rows", (3, 4))
@pytest.mark.parametrize("B,H,W,fov", [(1, 1, 1, 30.0), (3, 7, 5, 90.0), (2, 17, 33, 10.0), (1, 64, 64, 30.0)])
def test_rays_full(oracle, B, H, W, fov, rows, dtype):
    focal = float(np.dtype(dtype).type(focal_of(W, fov)))
    oracle.check(lambda c2w, rays_o, rays_d: rays.rays_full(c2w, H, W, focal, rays_o=rays_o, rays_d=rays_d),
                 lambda c2w: ref_rays_full(c2w, H, W, focal),
                 {"c2w": random_c2w(oracle, B, rows)}, {"rays_o": (B, H * W, 3), "rays_d": (B, H * W, 3)},
                 dtype=dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("B,K,H,W,fov", [(1, 1, 64, 64, 30.0), (3, 7, 33, 17, 90.0), (2, 32, 64, 64, 30.0),
                                         (5, 5, 1, 9, 10.0), (2, 2, 128, 128, 30.0)])
def test_rays_patch_equals_grid_sample(oracle, B, K, H, W, fov, dtype):
    focal = float(np.dtype(dtype).type(focal_of(W, fov)))
    params = random_params(oracle, B)
    # Border patches: the whole image (s = 1), and half-size patches in two corners.
    border = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, -0.5], [0.5, -0.5, 0.5]])
    params[:min(B, 3)] = border[:min(B, 3)]
    oracle.check(lambda c2w, params, rays_o, rays_d: rays.rays_patch(c2w, params, H, W, focal, K,
                                                                     rays_o=rays_o, rays_d=rays_d),
                 lambda c2w, params: ref_rays_patch(c2w, params, H, W, focal, K),
                 {"c2w": random_c2w(oracle, B, 3), "params": params},
                 {"rays_o": (B, K * K, 3), "rays_d": (B, K * K, 3)}, dtype=dtype)


def test_full_image_patch_on_the_pixel_grid_is_the_full_image(queue, oracle):
    """s = 1, no offset and K = W = H: the patch rays are the image's rays."""
    c2w = cla.to_device(queue, random_c2w(oracle, 2, 3))
    params = cla.to_device(queue, np.tile([[1.0, 0.0, 0.0]], (2, 1)))
    fo, fd = rays.rays_full(c2w, 16, 16, 20.0)
    po, pd = rays.rays_patch(c2w, params, 16, 16, 20.0, 16)
    assert np.allclose(po.get(), fo.get(), rtol=0, atol=1e-13)
    assert np.allclose(pd.get(), fd.get(), rtol=0, atol=1e-13)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("B", (1, 7, 65))
@pytest.mark.parametrize("scales", [(0.25, 1.0), (0.9, 1.0), (0.125, 1.0), (1.0, 1.0), (0.5, 0.5)])
def test_patch_params(oracle, B, scales, dtype):
    lo, hi = (float(np.dtype(dtype).type(x)) for x in scales)
    u = oracle.uniform(0, 1, B, 3)
    u[0] = [0.0, 0.0, 1 - 2.0**-24]  # extremes: smallest scale, offsets at ∓(1 − s)

    def ref(uniforms):
        s = lo + (hi - lo) * uniforms[:, 0]
        return {"params": torch.stack([s, (1 - s) * (2 * uniforms[:, 1] - 1), (1 - s) * (2 * uniforms[:, 2] - 1)], -1)}

    oracle.check(lambda uniforms, params: rays.patch_params(uniforms, lo, hi, out=params), ref,
                 {"uniforms": u}, {"params": (B, 3)}, dtype=dtype)


def test_patches_stay_inside_the_image(queue, oracle):
    seed = int(oracle.rng.integers(0, 2**63))
    u = rng.rng_uniform(seed, 0, 0, queue=queue, shape=(4096, 3))
    p = rays.patch_params(u, 0.25, 1.0).get().astype(np.float64)
    s, d = p[:, 0], p[:, 1:]
    assert np.all((s >= 0.25) & (s <= 1.0))
    assert np.all(np.abs(d) <= (1 - s)[:, None])
    assert np.all(np.abs(d) + s[:, None] <= 1.0 + 1e-7)  # the grid's extremes s·(±1) + d stay in [−1, 1]


def test_offsets_have_grafs_distribution(queue, oracle):
    """One uniform per axis mapped to (1 − s)(2U − 1) vs GRAF's U(0, 1 − s)
    times a random sign: same distribution of d / (1 − s), by two-sample KS
    (p < 1e-8 would be a false alarm rarer than 1e-6; see tests/test_rng.py)."""
    seed = int(oracle.rng.integers(0, 2**63))
    n = 1 << 15
    p = rays.patch_params(rng.rng_uniform(seed, 1, 0, queue=queue, shape=(n, 3), dtype=np.float64), 0.25).get()
    ours = p[:, 1:] / (1 - p[:, :1])
    g = torch.Generator().manual_seed(int(oracle.rng.integers(0, 2**62)))
    graf = torch.empty(n).uniform_(0, 1, generator=g) * (torch.randint(2, (n,), generator=g).float() - 0.5) * 2
    for axis in (0, 1):
        assert scipy.stats.ks_2samp(ours[:, axis], graf.numpy()).pvalue > 1e-8
    assert np.all(np.abs(ours) <= 1.0)


def graf_min_scale(it, min_scale, max_scale, scale_anneal):
    """FlexGridRaySampler.sample_rays' schedule, restated."""
    if scale_anneal > 0:
        k_iter = it // 1000 * 3
        return min(0.9, max(min_scale, max_scale * math.exp(-k_iter * scale_anneal)))
    return min_scale


def test_patch_min_scale_staircase():
    # graf.md §2.3: 0.9 cap early, ≈ 0.69 at 50k, ≈ 0.47 at 100k, 0.25 from ~185k (defaults);
    # CelebA-HQ (0.125, 0.0019): ≈ 0.57 at 100k.
    assert rays.patch_min_scale(0, 0.25, 1.0, 0.0025) == 0.9
    assert rays.patch_min_scale(14_999, 0.25, 1.0, 0.0025) == 0.9
    assert rays.patch_min_scale(50_000, 0.25, 1.0, 0.0025) == pytest.approx(math.exp(-0.375))
    assert round(rays.patch_min_scale(50_000, 0.25, 1.0, 0.0025), 2) == 0.69
    assert round(rays.patch_min_scale(100_000, 0.25, 1.0, 0.0025), 2) == 0.47
    assert rays.patch_min_scale(184_999, 0.25, 1.0, 0.0025) > 0.25
    assert rays.patch_min_scale(185_000, 0.25, 1.0, 0.0025) == 0.25
    assert round(rays.patch_min_scale(100_000, 0.125, 1.0, 0.0019), 2) == 0.57
    assert rays.patch_min_scale(10**6, 0.25, 1.0, -1) == 0.25  # annealing off: min_scale, no cap
    assert rays.patch_min_scale(0, 0.95, 1.0, -1) == 0.95
    for it in list(range(0, 400_000, 997)) + [999, 1000, 1999, 2000]:
        for cfg in ((0.25, 1.0, 0.0025), (0.125, 1.0, 0.0019), (0.3, 0.8, 0.01)):
            assert rays.patch_min_scale(it, *cfg) == graf_min_scale(it, *cfg)
    # A staircase: constant within each block of 1000 iterations.
    assert len({rays.patch_min_scale(it, 0.25, 1.0, 0.0025) for it in range(53_000, 54_000)}) == 1


def test_wrappers_reject_bad_arguments(queue):
    c2w = cla.zeros(queue, (2, 3, 4), np.float32)
    params = cla.zeros(queue, (2, 3), np.float32)
    for kwargs, match in [(dict(H=0), "'H'"), (dict(W=-1), "'W'"), (dict(focal=0.0), "'focal'"),
                          (dict(focal=float("nan")), "'focal'")]:
        args = dict(H=4, W=4, focal=2.0)
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            rays.rays_full(c2w, **args)
    with pytest.raises(ValueError, match="'K'"):
        rays.rays_patch(c2w, params, 4, 4, 2.0, 0)
    with pytest.raises(ValueError, match="'c2w'"):
        rays.rays_full(cla.zeros(queue, (2, 3, 3), np.float32), 4, 4, 2.0)
    with pytest.raises(ValueError, match="'params'"):
        rays.rays_patch(c2w, cla.zeros(queue, (3, 3), np.float32), 4, 4, 2.0, 2)
    with pytest.raises(TypeError, match="'params'"):
        rays.rays_patch(c2w, cla.zeros(queue, (2, 3), np.float64), 4, 4, 2.0, 2)
    with pytest.raises(ValueError, match="'rays_d'"):
        rays.rays_full(c2w, 4, 4, 2.0, rays_d=cla.zeros(queue, (2, 15, 3), np.float32))
    with pytest.raises(ValueError, match="min_scale <= max_scale"):
        rays.patch_params(params, 0.8, 0.5)
    with pytest.raises(ValueError, match="min_scale <= max_scale"):
        rays.patch_params(params, 0.0, 1.0)
    with pytest.raises(ValueError, match="'iteration'"):
        rays.patch_min_scale(-1, 0.25)
