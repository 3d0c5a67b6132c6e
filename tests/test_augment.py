"""kernels/augment.cl against torch (float64): the chairs target augmentation
(affine_grid + grid_sample(bilinear, align_corners=False, zeros) on the
premultiplied image and its mask, then the colour matrix and the clamp),
θ drawn from uniforms, the C wrappers (ctypes) against pygraf_cl.

Tolerance of the augmented targets (float32; derived, not fitted).
Each output is a bilinear blend of premultiplied values in [0, 1] at a
source position, then a 3×3 colour matrix C. float32 gets the position
wrong by δ per axis: q − dx·S (2 roundings of |q| ≤ R), the rotation (cos,
sin ≤ 4 ulp each, 2 products, 1 sum), exp(−z) (≤ 4 ulp) and its product,
·H/S and + (H/2 − ½) — together ≤ 16u·(R·H/S + H) with R the largest |r|
in output pixels and u = 2^-24. A bilinear function of values in [0, 1]
(the zero padding included) moves by at most 1 per pixel of position per
axis, so the blend is off by ≤ 2δ plus its own ≤ 8u; the colour matrix
multiplies that by its largest row sum ‖C‖∞ and adds ≤ 8u·‖C‖∞ of its own
rounding (its entries from exp, cos, sin: ≤ 4 ulp each). The clamp is
1-Lipschitz; the white composite adds u. Hence
    atol = ‖C‖∞·(2δ + 16u) + u,   rtol = default,
computed from the θ drawn in each test (≈ 1e-4…1e-3 for 17-33 px images and
the authors' full spreads). float64: the same formula with u = 2^-53 is
below float64's default atol, which then applies. Masks use ‖C‖∞ = 1.
θ = 0 with S = H is the identity and must be bit-exact; θ = 0 with H = 2S is
a 2×2 box filter (one blend of 4 values: default tolerance).
"""
import ctypes
import math

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.augment as aug
from oracle import TOLERANCES
from test_optim import GrafError, GrafTensor, clib  # noqa: F401  (clib: the C-wrapper fixture)

DTYPES = (np.float32, np.float64)
F64 = torch.float64
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731


# ------------------------------------------------------------- reference
def colour_matrix(theta):
    """C [B, 3, 3] = b·(grey + s·rotate_h(chroma)), Rodrigues about (1,1,1)/√3."""
    b, s, h = torch.exp(theta[:, 6]), torch.exp(theta[:, 5]), theta[:, 7]
    eye = torch.eye(3, dtype=F64)
    J = torch.ones(3, 3, dtype=F64) / 3
    K = torch.tensor([[0, -1, 1], [1, 0, -1], [-1, 1, 0]], dtype=F64) / math.sqrt(3)
    sc, ss = (s * torch.cos(h))[:, None, None], (s * torch.sin(h))[:, None, None]
    return b[:, None, None] * (J + sc * (eye - J) + ss * K)


def sampling_matrix(theta):
    """affine_grid's [B, 2, 3]: normalised output point → normalised source."""
    dx, dy, a = theta[:, 0], theta[:, 1], theta[:, 2]
    izx, izy = torch.exp(-theta[:, 3]), torch.exp(-theta[:, 4])
    c, s = torch.cos(a), torch.sin(a)
    A = torch.stack([torch.stack([c * izx, s * izx], -1), torch.stack([-s * izy, c * izy], -1)], -2)
    t = torch.stack([2 * dx, 2 * dy], -1)[..., None]
    return torch.cat([A, -A @ t], -1)


def ref_target(images, theta, size, indices=None, mask_channels=3, background=0):
    """images [N, H, H, 4] (float64 in [0, 1]) → (rgb, mask) as the kernel."""
    imgs = images if indices is None else images[torch.as_tensor(indices, dtype=torch.long)]
    imgs = imgs[: theta.shape[0]]
    a = imgs[..., 3:4]
    x = torch.cat([imgs[..., :3] * a, a], -1).permute(0, 3, 1, 2)
    B = theta.shape[0]
    grid = F.affine_grid(sampling_matrix(theta), (B, 4, size, size), align_corners=False)
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    p, m = out[:, :3], out[:, 3:4]
    v = torch.einsum("bij,bjyx->biyx", colour_matrix(theta), p)
    rgb = torch.minimum(torch.maximum(v, torch.zeros_like(v)), m)
    if background:
        rgb = rgb + (1 - m)
    return rgb, m.expand(B, mask_channels, size, size).contiguous()


def target_tol(dtype, theta, H, S):
    """The bound of the module docstring for these θ (numpy float64 [B, 8])."""
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    u = float(np.finfo(dtype).eps) / 2
    C = colour_matrix(torch.from_numpy(theta)).numpy()
    c_inf = float(np.abs(C).sum(-1).max()) if len(theta) else 1.0
    q = S * (math.sqrt(2) / 2 + float(np.abs(theta[:, :2]).max(initial=0)))
    R = q * float(np.exp(-theta[:, 3:5]).max(initial=1))
    delta = 16 * u * (R * H / S + H)
    return {"rgb": (rtol, max(atol, c_inf * (2 * delta + 16 * u) + u)),
            "mask": (rtol, max(atol, 2 * delta + 8 * u))}


# ---------------------------------------------------------------- inputs
def random_images(oracle, N, H):
    """Noise colours; masks soft, with exact 0 and 1 regions (a chair's edge)."""
    rgb = oracle.uniform(0, 1, N, H, H, 3)
    m = np.clip(oracle.uniform(-0.5, 1.5, N, H, H, 1), 0, 1)
    return np.concatenate([rgb, m], -1)


def random_theta(oracle, B, scale=1.0):
    """The authors' draws (full spreads × scale), built like augment_theta."""
    u = oracle.uniform(0, 1, B, 8)
    x = (2 * u - 1) * np.array(aug.DEFAULT_SPREADS) * scale
    th = x.copy()
    th[:, 3], th[:, 4] = x[:, 3] + x[:, 4], x[:, 3] - x[:, 4]
    return th


def _dev(queue, a, dtype=None):
    return cla.to_device(queue, np.ascontiguousarray(a if dtype is None else a.astype(dtype)))


# ----------------------------------------------------------------- tests
@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("N,H,B,S,CM,bg", [(3, 17, 3, 17, 3, 0), (5, 33, 7, 16, 1, 1),
                                          (2, 8, 4, 19, 3, 1), (1, 1, 2, 5, 1, 0)])
def test_augment_target_matches_grid_sample(oracle, queue, dtype, N, H, B, S, CM, bg):
    images = random_images(oracle, N, H)
    theta = random_theta(oracle, B)
    idx = oracle.rng.integers(0, N, B).astype(np.uint32)
    th_r = theta.astype(dtype).astype(np.float64)  # what the kernel sees

    def run(images, theta, rgb, mask):
        aug.augment_target(images, theta, S, indices=_dev(queue, idx), mask_channels=CM,
                           background=bg, rgb=rgb, mask=mask)

    def reference(images, theta):
        rgb, mask = ref_target(images, theta, S, idx, CM, bg)
        return {"rgb": rgb, "mask": mask}

    oracle.check(run, reference, {"images": images, "theta": theta},
                 {"rgb": (B, 3, S, S), "mask": (B, CM, S, S)}, dtype=dtype,
                 tol=target_tol(dtype, th_r, H, S))


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_augment_target_u8(oracle, queue, dtype):
    N, H, B, S = 4, 21, 5, 13
    img8 = oracle.rng.integers(0, 256, (N, H, H, 4)).astype(np.uint8)
    img8[0, :, :, 3] = 255  # fully covered and empty regions too
    img8[1, :5, :, 3] = 0
    theta = random_theta(oracle, B)
    idx = oracle.rng.integers(0, N, B).astype(np.uint32)
    images_dev = _dev(queue, img8)
    th_r = theta.astype(dtype).astype(np.float64)

    def run(theta, rgb, mask):
        aug.augment_target(images_dev, theta, S, indices=_dev(queue, idx), rgb=rgb, mask=mask)

    def reference(theta):
        rgb, mask = ref_target(torch.from_numpy(img8.astype(np.float64) / 255), theta, S, idx)
        return {"rgb": rgb, "mask": mask}

    oracle.check(run, reference, {"theta": theta}, {"rgb": (B, 3, S, S), "mask": (B, 3, S, S)},
                 dtype=dtype, tol=target_tol(dtype, th_r, H, S))


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("bg", [0, 1])
def test_zero_theta_is_identity_bit_exact(oracle, queue, dtype, bg):
    N, H = 3, 23
    images = random_images(oracle, N, H).astype(dtype)
    rgb, mask = aug.augment_target(_dev(queue, images), cla.zeros(queue, (N, 8), dtype), H, background=bg)
    a = images[..., 3:4]
    want = (images[..., :3] * a + ((1 - a) if bg else 0)).transpose(0, 3, 1, 2)  # dtype arithmetic
    np.testing.assert_array_equal(rgb.get(), want.astype(dtype))
    np.testing.assert_array_equal(mask.get(), np.repeat(a.transpose(0, 3, 1, 2), 3, 1))


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_zero_theta_halving_is_box_filter(oracle, queue, dtype):
    N, S = 2, 9
    images = random_images(oracle, N, 2 * S)
    rgb, mask = aug.augment_target(_dev(queue, images, dtype), cla.zeros(queue, (N, 8), dtype), S)
    x = torch.from_numpy(images.astype(dtype).astype(np.float64)).permute(0, 3, 1, 2)
    pre = torch.cat([x[:, :3] * x[:, 3:], x[:, 3:]], 1)
    want = F.avg_pool2d(pre, 2)
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    np.testing.assert_allclose(rgb.get(), want[:, :3].numpy(), rtol=rtol, atol=atol)
    np.testing.assert_allclose(mask.get()[:, :1], want[:, 3:].numpy(), rtol=rtol, atol=atol)


def test_parameter_directions(queue):
    """The header's words: +dx moves right, +dy down, log zoom > 0 enlarges,
    +angle turns +x towards +y, brightness scales, saturation 0 is grey."""
    S = 16
    img = np.zeros((1, S, S, 4), np.float32)
    img[0, 8, 12] = [1.0, 0.5, 0.25, 1.0]  # one pixel right of centre (centre 7.5/8)

    def run(**kw):
        th = np.zeros((1, 8), np.float32)
        for k, v in kw.items():
            th[0, ["dx", "dy", "angle", "zx", "zy", "sat", "bright", "hue"].index(k)] = v
        rgb, mask = aug.augment_target(_dev(queue, img), _dev(queue, th), S, mask_channels=1)
        return rgb.get()[0], mask.get()[0, 0]

    _, m = run(dx=3 / S)
    assert m[8, 15] == pytest.approx(1.0, abs=1e-5) and m[8, 12] == 0
    _, m = run(dy=-2 / S)
    assert m[6, 12] == pytest.approx(1.0, abs=1e-5)
    img[0, 8, 12] = 0
    img[0, 8, 9] = [1.0, 0.5, 0.25, 1.0]  # centred x 1.5 → 3 at zoom 2, two pixels wide
    _, m = run(zx=math.log(2.0))
    np.testing.assert_allclose(m[8, 9:13], [0.25, 0.75, 0.75, 0.25], atol=1e-5)
    assert m[8].sum() == pytest.approx(2.0, abs=1e-4) and m[7].sum() == 0
    img[0, 8, 9] = 0
    img[0, 8, 12] = [1.0, 0.5, 0.25, 1.0]
    _, m = run(angle=math.pi / 2)  # (+4.5, +0.5) from the centre → (−0.5, +4.5)
    assert m[12, 7] == pytest.approx(1.0, abs=1e-4)
    rgb, _ = run(bright=math.log(0.5))
    np.testing.assert_allclose(rgb[:, 8, 12], [0.5, 0.25, 0.125], rtol=1e-6)
    rgb, _ = run(sat=-60.0)
    np.testing.assert_allclose(rgb[:, 8, 12], [1.75 / 3] * 3, rtol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("B", [1, 7, 65])
def test_augment_theta(oracle, queue, dtype, B):
    spread = oracle.uniform(0, 2, 8)
    coeff = float(oracle.uniform(0, 1.5, 1)[0])

    def run(u, theta):
        aug.augment_theta(u, spread, coeff, out=theta)

    def reference(u):
        sp, c = torch.tensor(spread.astype(dtype).astype(np.float64)), float(np.dtype(dtype).type(coeff))
        x = (2 * u - 1) * (sp * c)
        th = x.clone()
        th[:, 3], th[:, 4] = x[:, 3] + x[:, 4], x[:, 3] - x[:, 4]
        return {"theta": th}

    # x_k has 3 roundings (2u − 1 exact for u on 2^-24, the products ≤ 2u|x|), θ3/θ4 one more
    # (≤ u·(|x3| + |x4|)): 4u·max|x| absolute.
    u = float(np.finfo(dtype).eps) / 2
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    tol = (rtol, max(atol, 4 * u * float(spread.max()) * 1.5))
    oracle.check(run, reference, {"u": oracle.uniform(0, 1, B, 8)}, {"theta": (B, 8)}, dtype=dtype, tol=tol)


def test_augment_theta_in_place(queue):
    u = cla.to_device(queue, np.random.default_rng(0).uniform(0, 1, (9, 8)).astype(np.float32))
    want = aug.augment_theta(u, coeff=0.7).get()
    aug.augment_theta(u, coeff=0.7, out=u)
    np.testing.assert_array_equal(u.get(), want)


def test_schedule():
    assert aug.schedule(0, 1, 1e-5, 0) == 0
    assert aug.schedule(0.2, 1, 1e-5, 10 ** 9) == pytest.approx(1.0)
    assert aug.schedule(0, 1, 1e-5, 10 ** 5) == pytest.approx(2 / (1 + math.exp(-1)) - 1)


def test_index_out_of_range_gives_nan(queue):
    images = _dev(queue, np.ones((2, 4, 4, 4), np.float32))
    rgb, mask = aug.augment_target(images, cla.zeros(queue, (2, 8), np.float32), 4,
                                   indices=_dev(queue, np.array([1, 2], np.uint32)))
    assert np.all(np.isfinite(rgb.get()[0])) and np.all(np.isnan(rgb.get()[1]))
    assert np.all(np.isnan(mask.get()[1]))


# ------------------------------------------------------------ C wrappers
def _c_tensor(a):
    t = GrafTensor(a.base_data.int_ptr, a.offset, 1 if a.dtype == np.float64 else 0, a.ndim)
    for d, s in enumerate(a.shape):
        t.shape[d] = s
    return ctypes.pointer(t)


def _c_fn(clib, name, argtypes):
    fn = getattr(clib.lib, name)
    fn.argtypes, fn.restype = argtypes, ctypes.c_int
    return fn


def _raise(clib, st):
    if st != 0:
        raise GrafError(st, clib.lib.graf_status_string(st).decode(),
                        clib.lib.graf_context_last_error(clib.ctx).decode())


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_c_wrappers_equal_pygraf_cl(oracle, clib, queue, dtype):  # noqa: F811
    P, T, S_, D = ctypes.c_void_p, ctypes.POINTER(GrafTensor), ctypes.c_size_t, ctypes.c_double
    clib.lib.graf_status_string.restype = ctypes.c_char_p
    N, H, B, S = 3, 12, 4, 10
    img8 = oracle.rng.integers(0, 256, (N, H, H, 4)).astype(np.uint8)
    images_f = _dev(queue, img8.astype(dtype) / 255)
    images_u8 = _dev(queue, img8)
    idx = _dev(queue, np.array([2, 0, 1, 2], np.uint32))
    u = _dev(queue, oracle.uniform(0, 1, B, 8), dtype)
    spread = (ctypes.c_double * 8)(*aug.DEFAULT_SPREADS)
    theta_c = cla.empty_like(u)
    _raise(clib, _c_fn(clib, "graf_augment_theta", [P, T, ctypes.c_double * 8, D, T, P])(
        clib.ctx, _c_tensor(u), spread, 0.8, _c_tensor(theta_c), None))
    theta_py = aug.augment_theta(u, coeff=0.8)
    np.testing.assert_array_equal(theta_c.get(), theta_py.get())

    want_rgb, want_mask = aug.augment_target(images_f, theta_py, S, indices=idx, background=1)
    rgb, mask = cla.empty_like(want_rgb), cla.empty_like(want_mask)
    target = _c_fn(clib, "graf_augment_target", [P, T, P, S_, T, ctypes.c_int, T, T, P])
    _raise(clib, target(clib.ctx, _c_tensor(images_f), idx.base_data.int_ptr, idx.offset,
                        _c_tensor(theta_c), 1, _c_tensor(rgb), _c_tensor(mask), None))
    np.testing.assert_array_equal(rgb.get(), want_rgb.get())
    np.testing.assert_array_equal(mask.get(), want_mask.get())

    want_rgb, want_mask = aug.augment_target(images_u8, theta_py, S, indices=idx)
    target8 = _c_fn(clib, "graf_augment_target_u8", [P, P, S_, S_ * 4, P, S_, T, ctypes.c_int, T, T, P])
    _raise(clib, target8(clib.ctx, images_u8.base_data.int_ptr, 0, (S_ * 4)(N, H, H, 4),
                         idx.base_data.int_ptr, idx.offset, _c_tensor(theta_c), 0, _c_tensor(rgb),
                         _c_tensor(mask), None))
    np.testing.assert_array_equal(rgb.get(), want_rgb.get())
    np.testing.assert_array_equal(mask.get(), want_mask.get())

    # Errors name the argument.
    bad = cla.empty(queue, (B, 3, S, S + 1), dtype)
    with pytest.raises(GrafError, match="'rgb' must be"):
        _raise(clib, target(clib.ctx, _c_tensor(images_f), None, 0, _c_tensor(theta_c), 0,
                            _c_tensor(bad), _c_tensor(mask), None))
    with pytest.raises(GrafError, match="background 5"):
        _raise(clib, target(clib.ctx, _c_tensor(images_f), None, 0, _c_tensor(theta_c), 5,
                            _c_tensor(rgb), _c_tensor(mask), None))
    spread[2] = -1.0
    with pytest.raises(GrafError, match=r"spread\[2\]"):
        _raise(clib, _c_fn(clib, "graf_augment_theta", [P, T, ctypes.c_double * 8, D, T, P])(
            clib.ctx, _c_tensor(u), spread, 0.8, _c_tensor(theta_c), None))
