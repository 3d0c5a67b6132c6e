"""kernels/norm.cl against torch (float64): instance normalisation forward
(y, and the saved mean and rstd) and backward.

Tolerances: the default rtol (oracle.TOLERANCES) with an atol raised, where
needed, to a first-order rounding-error bound derived from the data (see
bounds()): the plane sums cancel (mean near 0 against the spread, xhat near 0,
dy - mean(dy) near 0), so their error scales with the sums of |terms|, not
with the result. Each sum of n terms has error <= gamma_n * sum|terms|
(gamma_n = n*u/(1 - n*u), u the unit roundoff); a factor 2 covers the
second-order terms.

F.instance_norm refuses a 1x1 plane in training mode ("Expected more than 1
spatial element"); there the reference is the same formula written out in
torch (var = 0, y = 0, dx = 0), which test_reference_formula_matches_torch
proves equal to F.instance_norm wherever torch accepts the input.
"""
import numpy as np
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.norm as nm
from oracle import TOLERANCES

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731
EPS = 1e-5


def formula(x, eps=EPS):
    """nn.InstanceNorm2d(affine=False) in training mode, written out (differentiable)."""
    dims = tuple(range(2, x.dim()))
    mean = x.mean(dim=dims, keepdim=True)
    var = ((x - mean) ** 2).mean(dim=dims, keepdim=True)
    return (x - mean) / torch.sqrt(var + eps)


def reference(x, eps=EPS):
    plane = int(np.prod(x.shape[2:]))
    y = F.instance_norm(x, eps=eps) if plane > 1 else formula(x, eps)
    dims = tuple(range(2, x.dim()))
    mean = x.mean(dim=dims)
    var = x.var(dim=dims, unbiased=False)
    return y, mean, 1 / torch.sqrt(var + eps)


def grad(x, dy, eps=EPS):
    x = x.clone().requires_grad_(True)
    y = F.instance_norm(x, eps=eps) if int(np.prod(x.shape[2:])) > 1 else formula(x, eps)
    y.backward(dy)
    return x.grad


def bounds(x, dy, dtype):
    """First-order error bounds (atol) for y, mean, rstd and dx of the kernel's
    algorithm on float64 copies of the dtype-rounded x [N, C, ...], dy."""
    x = torch.from_numpy(np.asarray(x, dtype).astype(np.float64))
    dy = torch.from_numpy(np.asarray(dy, dtype).astype(np.float64))
    x = x.reshape(x.shape[0], x.shape[1], -1)
    dy = dy.reshape(x.shape)
    n = x.shape[2]
    u = float(np.finfo(dtype).eps) / 2
    g = (n + 8) * u / (1 - (n + 8) * u)  # the plane sums plus the few roundings around them
    mean = x.mean(dim=2, keepdim=True)
    r = 1 / torch.sqrt(((x - mean) ** 2).mean(dim=2, keepdim=True) + EPS)
    d = (x - x[:, :, :1]).abs()  # |x - K|, the shifted values the kernel sums
    ad = (x - mean).abs()
    e_mean = g * (d.mean(dim=2, keepdim=True) + mean.abs())
    e_r = g * r  # var = mean of squares of shifted values: relative error ~g, halved by sqrt
    xh = (x - mean) * r
    e_xh = (g * (d + d.mean(dim=2, keepdim=True)) + e_mean) * r + ad * e_r
    mg, mgx = dy.mean(dim=2, keepdim=True), (dy * xh).mean(dim=2, keepdim=True)
    e_mg = g * dy.abs().mean(dim=2, keepdim=True)
    e_mgx = g * (dy.abs() * xh.abs()).mean(dim=2, keepdim=True) + (dy.abs() * e_xh).mean(dim=2, keepdim=True)
    dx = r * (dy - mg - xh * mgx)
    e_dx = (r * (g * (dy.abs() + mg.abs() + xh.abs() * mgx.abs()) + e_mg + e_xh * mgx.abs()
                 + xh.abs() * e_mgx) + dx.abs() * e_r / r)
    return {k: 2 * float(v.max()) for k, v in
            (("y", e_xh), ("mean", e_mean), ("rstd", e_r), ("dx", e_dx))}


def _tol(dtype, kind, atol):
    rtol, default = TOLERANCES[(np.dtype(dtype).name, kind)]
    return rtol, max(default, atol)


def check(oracle, x, dtype, dy=None):
    shape = x.shape
    stats = shape[:2]
    dy = oracle.randn(*shape) if dy is None else dy
    b = bounds(x, dy, dtype)
    oracle.check(lambda x, y, mean, rstd: nm.instance_norm_forward(x, out=y, mean=mean, rstd=rstd),
                 lambda x: dict(zip(("y", "mean", "rstd"), reference(x))),
                 {"x": x}, {"y": shape, "mean": stats, "rstd": stats}, dtype=dtype,
                 tol={k: _tol(dtype, "forward", b[k]) for k in ("y", "mean", "rstd")})
    # Backward from the kernel's own saved statistics, as training uses it.

    def run(x, dy, dx):
        _, mean, rstd = nm.instance_norm_forward(x)
        nm.instance_norm_backward(x, mean, rstd, dy, out=dx)

    oracle.check(run, lambda x, dy: {"dx": grad(x, dy)}, {"x": x, "dy": dy}, {"dx": shape},
                 dtype=dtype, kind="gradient", tol=_tol(dtype, "gradient", b["dx"]))


SHAPES = [(1, 1, 1, 1), (3, 5, 1, 1), (2, 3, 7, 5), (1, 7, 33, 33), (3, 2, 1, 33), (2, 3, 4, 4),
          (1, 1, 2, 2), (2, 128, 16, 16), (2, 512, 4, 4), (1, 3, 17, 16)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_instance_norm(oracle, shape, dtype):
    x = oracle.randn(*shape, scale=2.0) + oracle.uniform(-2, 2, shape[0], shape[1], 1, 1)
    check(oracle, x, dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_constant_planes_stay_finite(oracle, dtype):
    """Hard case: planes of one repeated value (any value, not only exactly
    representable sums) have variance 0: rstd = 1/sqrt(eps), y = 0, finite dx.
    The kernel gets them exactly; torch's float64 mean carries a rounding
    residue that rstd amplifies to ~1e-12 in y, so on those planes the
    reference is the exact answer: y = 0, mean = the value, rstd = eps^-1/2,
    dx = rstd * (dy - mean(dy))."""
    shape = (3, 6, 5, 7)
    x = oracle.randn(*shape)
    x[:, ::2] = oracle.uniform(-3, 3, 3, 3, 1, 1)  # every other plane constant
    const = torch.zeros(shape[:2], dtype=torch.bool)
    const[:, ::2] = True

    def ref(x):
        y, mean, rstd = reference(x)
        y[const] = 0.0
        mean[const] = x[:, :, 0, 0][const]
        rstd[const] = 1 / np.sqrt(EPS)
        return {"y": y, "mean": mean, "rstd": rstd}

    dy = oracle.randn(*shape)
    b = bounds(x, dy, dtype)
    oracle.check(lambda x, y, mean, rstd: nm.instance_norm_forward(x, out=y, mean=mean, rstd=rstd),
                 ref, {"x": x}, {"y": shape, "mean": shape[:2], "rstd": shape[:2]}, dtype=dtype,
                 tol={k: _tol(dtype, "forward", b[k]) for k in ("y", "mean", "rstd")})

    def run(x, dy, dx):
        _, mean, rstd = nm.instance_norm_forward(x)
        nm.instance_norm_backward(x, mean, rstd, dy, out=dx)

    def ref_dx(x, dy):
        dx = grad(x, dy)
        exact = (dy - dy.mean(dim=(2, 3), keepdim=True)) / np.sqrt(EPS)
        dx[const] = exact[const]
        return {"dx": dx}

    oracle.check(run, ref_dx, {"x": x, "dy": dy}, {"dx": shape}, dtype=dtype, kind="gradient",
                 tol=_tol(dtype, "gradient", b["dx"]))


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_extreme_scales(oracle, dtype):
    """Hard cases: a spread far below sqrt(eps) (eps dominates the variance)
    and one near 1e15 (squares ~1e30, still finite in float32). dy is scaled
    so that dx is O(1) and the default gradient tolerance is meaningful."""
    tiny = oracle.randn(2, 3, 6, 6, scale=1e-20)
    check(oracle, tiny, dtype)
    huge = oracle.randn(2, 3, 6, 6, scale=1e15)
    check(oracle, huge, dtype, dy=oracle.randn(2, 3, 6, 6, scale=1e15))


def test_reference_formula_matches_torch(oracle):
    x = torch.from_numpy(oracle.randn(2, 3, 5, 4))
    assert torch.allclose(formula(x), F.instance_norm(x, eps=EPS), rtol=1e-12, atol=1e-12)
    dy = torch.from_numpy(oracle.randn(2, 3, 5, 4))
    a = x.clone().requires_grad_(True)
    formula(a).backward(dy)
    assert torch.allclose(a.grad, grad(x, dy), rtol=1e-10, atol=1e-12)


def test_wrapper_rejects_bad_arguments(queue):
    x = cla.zeros(queue, (2, 3, 4, 4), np.float32)
    with pytest.raises(ValueError, match="must be \\[N, C, ...\\]"):
        nm.instance_norm_forward(cla.zeros(queue, (6, 16), np.float32))
    with pytest.raises(ValueError, match="eps must be > 0"):
        nm.instance_norm_forward(x, eps=0.0)
    with pytest.raises(ValueError, match="'mean' has 5 elements"):
        nm.instance_norm_forward(x, mean=cla.zeros(queue, (5,), np.float32))
    with pytest.raises(TypeError, match="'dy' is float64"):
        nm.instance_norm_backward(x, cla.zeros(queue, (2, 3), np.float32),
                                  cla.zeros(queue, (2, 3), np.float32),
                                  cla.zeros(queue, (2, 3, 4, 4), np.float64))
