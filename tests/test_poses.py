"""kernels/poses.cl against a float64 torch re-implementation of GRAF's
sample_on_sphere / to_sphere / look_at / polar_to_cartesian (graf/utils.py)."""
import math

import numpy as np
import pyopencl.array as cla
import pytest
import scipy.stats
import torch

import pygraf_cl.poses as poses
import pygraf_cl.rng as rng

DTYPES = (np.float32, np.float64)
EPS = 1e-5  # GRAF's look_at eps
UP = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)

# (range_u, range_v, radius) of GRAF's configs (graf.md §6), plus a wide one.
CONFIGS = {
    "carla": ((0.0, 1.0), (0.0, 0.45642), 10.0),
    "celebA": ((0.0, 0.25), (0.32899, 0.45642), (9.5, 10.5)),
    "cats": ((0.0, 0.19444), (0.32899, 0.45642), 10.0),
    "cub": ((0.0, 1.0), (0.25, 0.54358), (9.0, 11.0)),
    "wide": ((-1.3, 2.7), (0.0, 1.0), (0.5, 3.0)),
}


# ------------------------------------------------------------- reference
def graf_to_sphere(u, v):
    """GRAF's to_sphere, literally (arccos)."""
    theta, phi = 2 * math.pi * u, torch.arccos(1 - 2 * v)
    return torch.stack([torch.sin(phi) * torch.cos(theta), torch.sin(phi) * torch.sin(theta), torch.cos(phi)], -1)


def to_sphere(u, v):
    """The same numbers with sin(arccos(1 − 2v)) written as 2·sqrt(v(1 − v)):
    float64 arccos near 1 loses the low bits of a tiny v (relative error
    ~1e-16/(4v)), which would make the *reference* the inaccurate side.
    test_reference_equals_graf_literal checks the two agree."""
    theta = 2 * math.pi * u
    sp, cp = 2 * torch.sqrt(v * (1 - v)), 1 - 2 * v
    return torch.stack([sp * torch.cos(theta), sp * torch.sin(theta), cp], -1)


def sincos_deg(a):
    """sin, cos of degrees with exact reduction to ±45° (a − 90q is exact),
    so that 90°, 180°, … give exact zeros as the true values do: GRAF's
    sin(π·180/180) = 1.2e-16 would otherwise be amplified 1e5× by look_at's
    eps branch at the poles."""
    a = torch.fmod(a, 360.0)
    q = torch.round(a / 90.0)
    r = (a - 90.0 * q) * (math.pi / 180.0)
    s0, c0 = torch.sin(r), torch.cos(r)
    k = torch.remainder(q, 4).long()
    s = torch.stack([s0, c0, -s0, -c0], -1).gather(-1, k[..., None])[..., 0]
    c = torch.stack([c0, -s0, -c0, s0], -1).gather(-1, k[..., None])[..., 0]
    return s, c


def _normalize(a):
    # GRAF: a / np.max(np.stack([norm, eps])). GRAF calls look_at on one pose at a time, so that
    # max over the whole stack is this per-pose max (batched, it would take the batch's max).
    return a / torch.clamp(torch.linalg.norm(a, dim=-1, keepdim=True), min=EPS)


def look_at(eye):
    z = _normalize(eye)
    x = _normalize(torch.linalg.cross(UP.expand_as(z), z))
    y = _normalize(torch.linalg.cross(z, x))
    return torch.stack([x, y, z], -1)  # columns


def c2w_of(eye, rows):
    c2w = torch.cat([look_at(eye), eye[..., None]], -1)
    if rows == 4:
        last = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64).expand(eye.shape[0], 1, 4)
        c2w = torch.cat([c2w, last], 1)
    return c2w


def ref_from_uniforms(uniforms, range_u, range_v, radius, rows):
    # numpy.random.uniform(low, high) = low + (high − low)·U, per GRAF's sample_pose.
    (umin, umax), (vmin, vmax) = range_u, range_v
    rmin, rmax = (radius, radius) if np.isscalar(radius) else radius
    u = umin + (umax - umin) * uniforms[:, 0]
    v = vmin + (vmax - vmin) * uniforms[:, 1]
    r = rmin + (rmax - rmin) * uniforms[:, 2]
    return c2w_of(to_sphere(u, v) * r[:, None], rows)


def ref_from_angles(azimuth, polar, radius, rows):
    st, ct = sincos_deg(azimuth)
    sp, cp = sincos_deg(polar)
    return c2w_of(torch.stack([sp * ct, sp * st, cp], -1) * radius[:, None], rows)


def _rounded(dtype, value):
    """A scalar as the kernel sees it (float32 kernels take float32 ranges)."""
    if np.isscalar(value):
        return float(np.dtype(dtype).type(value))
    return tuple(float(np.dtype(dtype).type(x)) for x in value)


# ----------------------------------------------------------------- tests
def test_reference_equals_graf_literal(oracle):
    u = torch.from_numpy(oracle.uniform(-2, 2, 200))
    v = torch.from_numpy(np.concatenate([oracle.uniform(1e-3, 1, 197), [1e-3, 0.5, 1.0]]))
    # Away from v → 0 the literal form's conditioning error is ≤ 1.1e-16/(4v) ≤ 3e-14.
    assert torch.allclose(to_sphere(u, v), graf_to_sphere(u, v), rtol=1e-12, atol=1e-13)
    zero = torch.zeros(1, dtype=torch.float64)
    assert torch.equal(to_sphere(zero, zero), graf_to_sphere(zero, zero))  # the pole, exactly
    a = torch.from_numpy(oracle.uniform(-720, 720, 200))
    s, c = sincos_deg(a)
    assert torch.allclose(s, torch.sin(a * math.pi / 180), rtol=0, atol=1e-13)
    assert torch.allclose(c, torch.cos(a * math.pi / 180), rtol=0, atol=1e-13)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("rows", (3, 4))
@pytest.mark.parametrize("B", (1, 7, 33, 65))
@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_poses_from_uniforms(oracle, config, B, rows, dtype):
    range_u, range_v, radius = (_rounded(dtype, x) for x in CONFIGS[config])
    oracle.check(lambda uniforms, c2w: poses.poses_from_uniforms(uniforms, range_u, range_v, radius, out=c2w),
                 lambda uniforms: {"c2w": ref_from_uniforms(uniforms, range_u, range_v, radius, rows)},
                 {"uniforms": oracle.uniform(0, 1, B, 3)}, {"c2w": (B, rows, 4)}, dtype=dtype)


def _pole_uniforms(dtype):
    """U_v values at and near the poles for range_v = (0, 1): v = U_v exactly.
    sinφ = 2√(v(1−v)): 0 at v = 0 and 1; 2^-19, 2^-9 (unit x); 5e-6, 2e-6 (inside
    the eps branch: |x| = sinφ/1e-5 < 1); 2e-5 (just outside)."""
    tiny = [(s / 2) ** 2 for s in (5e-6, 2e-6, 2e-5)]
    v = [0.0, 1.0, 2.0**-40, 2.0**-20, 1 - 2.0**-20] + tiny + [1 - t for t in tiny] + [0.5]
    v = np.array(v, dtype=dtype).astype(np.float64)
    u = np.linspace(0, 1, v.size, endpoint=False)
    return np.stack([u, v, np.full_like(v, 0.5)], -1)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_poles_match_graf_eps_and_stay_finite(oracle, queue, dtype):
    uniforms = _pole_uniforms(dtype)
    B = uniforms.shape[0]
    args = ((0.0, 1.0), (0.0, 1.0), (9.0, 11.0))
    oracle.check(lambda uniforms, c2w: poses.poses_from_uniforms(uniforms, *args, out=c2w),
                 lambda uniforms: {"c2w": ref_from_uniforms(uniforms, *args, 3)},
                 {"uniforms": uniforms}, {"c2w": (B, 3, 4)}, dtype=dtype)
    got = poses.poses_from_uniforms(cla.to_device(queue, uniforms.astype(dtype)), *args).get()
    assert np.all(np.isfinite(got))
    # At the poles up × z = 0: GRAF's eps turns x and y into exact zeros, z = ±e_z.
    for b, sign in ((0, 1.0), (1, -1.0)):
        assert np.all(got[b, :, :2] == 0.0) and np.array_equal(got[b, :, 2], [0.0, 0.0, sign])


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("rows", (3, 4))
@pytest.mark.parametrize("B", (1, 7, 65))
def test_poses_from_angles(oracle, B, rows, dtype):
    special_az = [0.0, 90.0, 180.0, 270.0, 360.0, -90.0, 45.0, 1e-3, 719.5]
    special_po = [0.0, 180.0, 90.0, 1e-4, 179.9999, 5.0, 85.0, 60.0, 95.0]  # 1e-4°: inside the eps branch
    az = oracle.uniform(-720, 720, B)
    po = oracle.uniform(0, 180, B)
    k = min(B, len(special_az))
    az[:k], po[:k] = special_az[:k], special_po[:k]
    oracle.check(lambda az, po, r, c2w: poses.poses_from_angles(az, po, r, out=c2w),
                 lambda az, po, r: {"c2w": ref_from_angles(az, po, r, rows)},
                 {"az": az, "po": po, "r": oracle.uniform(0.5, 12, B)}, {"c2w": (B, rows, 4)}, dtype=dtype)


def test_poses_are_look_at_cameras(queue, oracle):
    """Beyond the reference: away from the poles R is a rotation (det +1),
    x is horizontal, and the camera's −z axis points at the origin."""
    u = oracle.uniform(0, 1, 200, 3)
    u[:, 1] = oracle.uniform(0.01, 0.99, 200)
    c2w = poses.poses_from_uniforms(cla.to_device(queue, u), (0, 1), (0, 1), (2.0, 4.0)).get()
    R, eye = c2w[:, :, :3].astype(np.float64), c2w[:, :, 3].astype(np.float64)
    assert np.allclose(R.transpose(0, 2, 1) @ R, np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-6)
    assert np.all(R[:, 2, 0] == 0.0)
    assert np.allclose(R[:, :, 2] * np.linalg.norm(eye, axis=1, keepdims=True), eye, atol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_poses_sample_is_rng_then_poses(queue, oracle, dtype):
    seed, stream, counter = int(oracle.rng.integers(0, 2**63)), 3, int(oracle.rng.integers(0, 2**40))
    range_u, range_v, radius = (_rounded(dtype, x) for x in CONFIGS["celebA"])
    B = 37
    scratch = cla.empty(queue, (B, 3), dtype)
    got = poses.poses_sample(queue, B, seed, stream, counter, range_u, range_v, radius, dtype=dtype,
                             scratch=scratch, rows=4).get()
    uniforms = rng.rng_uniform(seed, stream, counter, queue=queue, shape=(B, 3), dtype=dtype)
    assert np.array_equal(scratch.get(), uniforms.get())
    want = poses.poses_from_uniforms(uniforms, range_u, range_v, radius, rows=4).get()
    assert np.array_equal(got, want)


def test_sampled_cameras_are_uniform_on_the_sphere(queue, oracle):
    """GRAF's claim (issue #9): u, v ~ U(0,1) puts cameras uniformly on the
    sphere, so the height z/r is U(−1, 1) (Archimedes) and the azimuth U(0, 2π).
    Threshold p < 1e-8: a false alarm rarer than 1e-6 even summed over all
    statistical checks of the suite (see tests/test_rng.py)."""
    seed = int(oracle.rng.integers(0, 2**63))
    c2w = poses.poses_sample(queue, 1 << 16, seed, 0, 0, radius=3.0, dtype=np.float64).get()
    eye = c2w[:, :, 3] / 3.0
    assert scipy.stats.kstest(eye[:, 2], "uniform", args=(-1, 2)).pvalue > 1e-8
    azimuth = np.mod(np.arctan2(eye[:, 1], eye[:, 0]), 2 * np.pi)
    assert scipy.stats.kstest(azimuth, "uniform", args=(0, 2 * np.pi)).pvalue > 1e-8


def test_wrapper_rejects_bad_arguments(queue):
    u = cla.zeros(queue, (4, 3), np.float32)
    with pytest.raises(ValueError, match="range_v"):
        poses.poses_from_uniforms(u, range_v=(0.0, 1.5))
    with pytest.raises(ValueError, match="range_u"):
        poses.poses_from_uniforms(u, range_u=(1.0, 0.0))
    with pytest.raises(ValueError, match="radius"):
        poses.poses_from_uniforms(u, radius=0.0)
    with pytest.raises(ValueError, match="radius"):
        poses.poses_from_uniforms(u, radius=(2.0, 1.0))
    with pytest.raises(ValueError, match="'uniforms'"):
        poses.poses_from_uniforms(cla.zeros(queue, (4, 2), np.float32))
    with pytest.raises(ValueError, match="'c2w'"):
        poses.poses_from_uniforms(u, out=cla.zeros(queue, (4, 3, 3), np.float32))
    with pytest.raises(TypeError, match="'c2w'"):
        poses.poses_from_uniforms(u, out=cla.zeros(queue, (4, 3, 4), np.float64))
    a = cla.zeros(queue, 4, np.float32)
    with pytest.raises(ValueError, match="'radius'"):
        poses.poses_from_angles(a, a, cla.zeros(queue, 5, np.float32))
    with pytest.raises(ValueError, match="rows"):
        poses.poses_from_angles(a, a, a, rows=5)
