"""kernels/patch.cl against torch.nn.functional.grid_sample (float64,
bilinear, align_corners=True, padding_mode='zeros'), as GRAF's ImgToPatch.

Tolerance (float32). The output is a bilinear function of the sample
position, so a position error δ moves it by up to D·δ, where D is the
largest difference between neighbouring pixels (or a pixel and the zero
padding, i.e. max|I|) — up to 2 for images in [−1, 1]. float32 cannot do
better than its own rounding of the position: x = s·lin + dx carries ≤ 3u
(lin, product, sum; |x| ≤ 1), x + 1 another 2u, and ix = (x + 1)/2·(W − 1)
a last u·(W − 1), so |δix| ≤ 3.5u·(W − 1) and |δiy| ≤ 3.5u·(H − 1), with
u = 2^-24. The blend itself (weights 1 − f, 4 products, 3 sums, uint8
conversion) adds ≤ 8u·max|I|. Hence atol = D·3.5u·(W + H − 2) + 8u·max|I|
(about 2.7e-5 for 33×33 images of noise in [−1, 1]); rtol stays 1e-5. The
same bound with u = 2^-53 is below float64's default atol, which then applies.
"""
import numpy as np
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.patch as patch
from oracle import TOLERANCES

DTYPES = (np.float32, np.float64)
F64 = torch.float64


def flex_grid(K, s, dx, dy):
    """FlexGridRaySampler's grid for one patch: [K, K, 2], [..., 0] = x."""
    w, h = torch.meshgrid(torch.linspace(-1, 1, K, dtype=F64), torch.linspace(-1, 1, K, dtype=F64), indexing="ij")
    return torch.stack([h * s + dx, w * s + dy], -1)


def ref_patches(images, params, K, indices):
    """ImgToPatch: grid_sample of each image (as C×H×W) at its patch grid."""
    out = []
    for b, (s, dx, dy) in enumerate(params):
        img = images[int(indices[b]) if indices is not None else b].permute(2, 0, 1)[None]
        grid = flex_grid(K, s, dx, dy)[None]
        out.append(F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=True)[0])
    return torch.stack(out)


def tolerance(dtype, images):
    """The bound derived in the module docstring, for these images."""
    _, H, W, _ = images.shape
    u = np.finfo(dtype).eps / 2
    a = float(np.abs(images).max())
    d = max([a] + [float(np.abs(np.diff(images, axis=ax)).max()) for ax in (1, 2) if images.shape[ax] > 1])
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    return rtol, max(atol, d * 3.5 * u * (W + H - 2) + 8 * u * a)


def random_params(oracle, B, min_scale=0.25):
    """GRAF's draws plus border patches: the whole image (s = 1), half-size
    patches in opposite corners, a quarter-size one in a corner."""
    s = oracle.uniform(min_scale, 1, B)
    sign = lambda: np.where(oracle.rng.integers(0, 2, B) == 1, 1.0, -1.0)  # noqa: E731
    p = np.stack([s, oracle.uniform(0, 1, B) * (1 - s) * sign(), oracle.uniform(0, 1, B) * (1 - s) * sign()], -1)
    border = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, -0.5], [0.5, -0.5, 0.5], [0.25, 0.75, 0.75]])
    k = min(B, len(border))
    p[:k] = border[:k]
    return p


def place_ints(queue, oracle, host):
    """An integer array at a random offset inside a buffer of random guard
    bytes; returns the device view and a check that nothing changed."""
    g1, g2 = oracle._guards()
    n = host.size
    whole = oracle.rng.integers(0, 256, (g1 + n + g2) * host.itemsize, dtype=np.uint8).view(host.dtype)
    whole[g1:g1 + n] = host.ravel()
    initial = whole.copy()
    dev = cla.to_device(queue, whole)
    return dev[g1:g1 + n].reshape(host.shape), lambda: np.array_equal(dev.get(), initial)


CASES = [  # (B, N, H, W, C, K)
    (1, 1, 1, 1, 1, 1),
    (3, 2, 9, 5, 1, 7),
    (5, 3, 17, 23, 3, 7),
    (2, 2, 64, 64, 3, 32),
    (4, 4, 1, 7, 3, 5),
    (7, 2, 33, 33, 3, 4),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("with_indices", (False, True))
@pytest.mark.parametrize("B,N,H,W,C,K", CASES)
def test_patch_extract_equals_grid_sample(queue, oracle, B, N, H, W, C, K, with_indices, dtype):
    if not with_indices and B > N:
        N = B
    images = oracle.uniform(-1, 1, N, H, W, C)
    images[0, 0, 0, 0], images[-1, -1, -1, -1] = -1.0, 1.0  # extremes at the corners the border patches touch
    idx_host = oracle.rng.integers(0, N, B).astype(np.uint32) if with_indices else None
    idx, unchanged = place_ints(queue, oracle, idx_host) if with_indices else (None, lambda: True)
    oracle.check(lambda images, params, out: patch.patch_extract(images, params, K, indices=idx, out=out),
                 lambda images, params: {"out": ref_patches(images, params, K, idx_host)},
                 {"images": images, "params": random_params(oracle, B)}, {"out": (B, C, K, K)}, dtype=dtype,
                 tol=tolerance(dtype, images.astype(dtype)))
    assert unchanged(), "indices or their guard bytes were modified"


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("B,N,H,W,C,K", [CASES[1], CASES[2], CASES[4], CASES[5]])
def test_patch_extract_u8_equals_to_tensor_then_grid_sample(queue, oracle, B, N, H, W, C, K, dtype):
    raw = oracle.rng.integers(0, 256, (N, H, W, C)).astype(np.uint8)
    raw[0, 0, 0, 0], raw[-1, -1, -1, -1] = 0, 255
    images, unchanged_images = place_ints(queue, oracle, raw)
    idx_host = oracle.rng.integers(0, N, B).astype(np.uint32)
    idx, unchanged_idx = place_ints(queue, oracle, idx_host)
    as_float = torch.from_numpy(raw.astype(np.float64)) / 255 * 2 - 1  # ToTensor, then x·2 − 1
    oracle.check(lambda params, out: patch.patch_extract(images, params, K, indices=idx, out=out),
                 lambda params: {"out": ref_patches(as_float, params, K, idx_host)},
                 {"params": random_params(oracle, B)}, {"out": (B, C, K, K)}, dtype=dtype,
                 tol=tolerance(dtype, as_float.numpy()))
    assert unchanged_images() and unchanged_idx(), "inputs or their guard bytes were modified"


def test_whole_image_on_the_pixel_grid_is_the_image(queue, oracle):
    """s = 1, no offset, K = H = W: every sample lands on a pixel centre."""
    images = oracle.uniform(-1, 1, 2, 16, 16, 3)
    params = cla.to_device(queue, np.tile([[1.0, 0.0, 0.0]], (2, 1)).astype(np.float32))
    got = patch.patch_extract(cla.to_device(queue, images.astype(np.float32)), params, 16).get()
    _, atol = tolerance(np.float32, images)
    assert np.allclose(got, images.transpose(0, 3, 1, 2), rtol=0, atol=atol)


def test_index_out_of_range_gives_nan_and_reads_nothing_outside(queue, oracle):
    images = cla.to_device(queue, oracle.uniform(-1, 1, 2, 5, 5, 3).astype(np.float32))
    params = cla.to_device(queue, np.array([[0.5, 0.1, -0.2]] * 3, np.float32))
    idx = cla.to_device(queue, np.array([1, 2, 0xFFFFFFFF], np.uint32))
    got = patch.patch_extract(images, params, 4, indices=idx).get()
    assert np.all(np.isfinite(got[0])) and np.all(np.isnan(got[1])) and np.all(np.isnan(got[2]))


def test_wrapper_rejects_bad_arguments(queue):
    img = cla.zeros(queue, (2, 8, 8, 3), np.float32)
    params = cla.zeros(queue, (2, 3), np.float32)
    with pytest.raises(ValueError, match="'images'"):
        patch.patch_extract(cla.zeros(queue, (8, 8, 3), np.float32), params, 4)
    with pytest.raises(TypeError, match="'images'"):
        patch.patch_extract(cla.zeros(queue, (2, 8, 8, 3), np.int32), params, 4)
    with pytest.raises(ValueError, match="'K'"):
        patch.patch_extract(img, params, 0)
    with pytest.raises(ValueError, match="'params'"):
        patch.patch_extract(img, cla.zeros(queue, (2, 2), np.float32), 4)
    with pytest.raises(TypeError, match="'params'"):
        patch.patch_extract(img, cla.zeros(queue, (2, 3), np.float64), 4)
    with pytest.raises(ValueError, match="B=3 > N=2"):
        patch.patch_extract(img, cla.zeros(queue, (3, 3), np.float32), 4)
    with pytest.raises(TypeError, match="'indices'"):
        patch.patch_extract(img, params, 4, indices=cla.zeros(queue, 2, np.int64))
    with pytest.raises(ValueError, match="'indices'"):
        patch.patch_extract(img, params, 4, indices=cla.zeros(queue, 3, np.uint32))
    with pytest.raises(ValueError, match="'out'"):
        patch.patch_extract(img, params, 4, out=cla.zeros(queue, (2, 3, 4, 5), np.float32))
