"""kernels/loss.cl against torch (float64): BCE-with-logits and squared error,
per element and reduced, forward and gradient, scalar and tensor targets;
extreme logits against an exact (mpmath, enough digits) reference; GRAF's D and
G objectives; the C host wrappers (ctypes, see test_optim.CLib).

Tolerances:
* default (oracle.TOLERANCES) wherever torch's float64 answer is accurate to
  far better than the dtype's bound. Our float32 gradients (σ(x) − t)·g are
  accurate to about 2·eps32·(|σ| + |t|)·|g| ≤ 1e-6 for |g| ≤ 4 even where
  σ ≈ t cancels, so the default atol 1e-5 holds with room.
* float64 forward with large |x| and tensor targets: torch computes
  (1 − t)·x − logsigmoid(x), whose two terms of size |x| cancel, so torch
  itself is only accurate to about 2·eps64·(|x| + 1) absolute (e.g. it
  returns exactly 0 for x = −100, t = 0, where the loss is 3.7e−44). The
  comparison adds that to atol (2.2e−12 at |x| = 1e4).
* mean/sum: every term is ≥ 0 (targets in [0, 1]), so the pairwise sum's
  error stays relative, ≤ (log2 N + 3)·eps of the result (9e−7 in float32
  at N = 4097): the default rtol holds.
* against the exact reference at extreme logits: default rtol, and an atol of
  8 float subnormal spacings (8·2^−149 in float32, 8·2^−1074 in float64):
  below the normal range a result keeps only an absolute precision of a few
  spacings (exp's ≤ 3-ulp error there, then one rounding in ·g), which is
  the whole point of testing them — 3.7e−44 must come out as 3.7e−44, not 0.
"""
import mpmath
import numpy as np
import pytest
import pyopencl.array as cla
import torch
import torch.nn.functional as F

import pygraf_cl.loss as loss
from pygraf_cl.reduce import reduce_sum
from oracle import ODD_SIZES, TOLERANCES
from test_optim import GrafError, clib  # noqa: F401  (clib: the C-wrapper fixture)

DTYPES = (np.float32, np.float64)
EPS64 = float(np.finfo(np.float64).eps)
SUBNORMAL_ATOL = {np.dtype(np.float32): 8 * 2.0 ** -149, np.dtype(np.float64): 8 * 2.0 ** -1074}
TARGETS = ("zero", "one", "tensor")


def _logits(oracle, n):
    # N(0, 3²) with exact zeros and large magnitudes mixed in, as in test_activations.
    x = oracle.randn(n, scale=3.0)
    picks = oracle.rng.integers(0, n, size=max(1, n // 8))
    x[picks[: len(picks) // 2]] = 0.0
    x[picks[len(picks) // 2:]] *= 40.0
    return x


def _targets(oracle, n):
    t = oracle.uniform(0.0, 1.0, n)
    picks = oracle.rng.integers(0, n, size=max(1, n // 4))
    t[picks] = oracle.rng.choice([0.0, 0.5, 1.0], size=picks.size)
    return t


def _inputs(oracle, n, target):
    ins = {"x": _logits(oracle, n)}
    if target == "tensor":
        ins["t"] = _targets(oracle, n)
    return ins


def _tv(target, t):
    """The target as the wrappers take it: the array, or the GAN scalar."""
    return t if target == "tensor" else (0.0 if target == "zero" else 1.0)


def _tt(target, t, x):
    """The target as a torch tensor like x."""
    return t if target == "tensor" else torch.full_like(x, _tv(target, t))


def _fwd_tol(dtype, x):
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    return (rtol, atol + 2 * EPS64 * (float(np.abs(x).max()) + 1))


def _grad(fn, x, dy=None):
    x = x.clone().requires_grad_(True)
    y = fn(x)
    y.backward(dy) if dy is not None else y.backward()
    return x.grad


# ------------------------------------------------------- BCE with logits

@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", ODD_SIZES)
@pytest.mark.parametrize("target", TARGETS)
def test_bce_forward(oracle, target, n, dtype):
    ins = _inputs(oracle, n, target)

    def run(x, y, t=None):
        loss.bce_with_logits_forward(x, _tv(target, t), out=y)

    def ref(x, t=None):
        return {"y": F.binary_cross_entropy_with_logits(x, _tt(target, t, x), reduction="none")}

    oracle.check(run, ref, ins, {"y": (n,)}, dtype=dtype, tol=_fwd_tol(dtype, ins["x"]))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", ODD_SIZES)
@pytest.mark.parametrize("target", TARGETS)
def test_bce_backward(oracle, target, n, dtype):
    """reduction "none" with an upstream gradient tensor."""
    ins = _inputs(oracle, n, target)
    ins["dy"] = oracle.randn(n)

    def run(x, dy, dx, t=None):
        loss.bce_with_logits_backward(x, _tv(target, t), dy, out=dx)

    def ref(x, dy, t=None):
        tt = _tt(target, t, x)
        return {"dx": _grad(lambda v: F.binary_cross_entropy_with_logits(v, tt, reduction="none"), x, dy)}

    oracle.check(run, ref, ins, {"dx": (n,)}, dtype=dtype, kind="gradient")


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 33, 4097))
@pytest.mark.parametrize("reduction", ("mean", "sum"))
@pytest.mark.parametrize("target", TARGETS)
def test_bce_reduced(oracle, target, reduction, n, dtype):
    """Mean/sum forward through the reduce family, and its gradient (a scalar
    upstream 1/N or 1, times a random upstream value)."""
    ins = _inputs(oracle, n, target)
    up = float(oracle.randn(1)[0])

    def run(x, y, dx, t=None):
        tv = _tv(target, t)
        loss.bce_with_logits(x, tv, reduction=reduction, out=y)
        loss.bce_with_logits_backward(x, tv, up / n if reduction == "mean" else up, out=dx)

    def ref(x, t=None):
        tt = _tt(target, t, x)
        f = lambda v: F.binary_cross_entropy_with_logits(v, tt, reduction=reduction)  # noqa: E731
        return {"y": f(x).reshape(1), "dx": _grad(lambda v: f(v) * up, x)}

    tol = {"y": _fwd_tol(dtype, ins["x"]), "dx": TOLERANCES[(np.dtype(dtype).name, "gradient")]}
    oracle.check(run, ref, ins, {"y": (1,), "dx": (n,)}, dtype=dtype, tol=tol)


EXTREMES = np.array([1e4, -1e4, 100.0, -100.0, 20.0, -20.0, 0.0, 88.0, -88.0, 103.0, -103.0,
                     745.0, -745.0, 30.0, -30.0])


def _extreme_logits(oracle):
    return np.concatenate([EXTREMES, oracle.uniform(-1e4, 1e4, 20), oracle.uniform(-120, 120, 20)])


def _exact(x, t, dy):
    """Loss and gradient (σ(x) − t)·dy, rounded to float64 from a working
    precision of 40 + |x|/ln 10 digits: σ(x) − 1 at x = 1e4 is e^−1e4, which
    only survives the subtraction with that many digits."""
    y, dx = [], []
    for xi, ti, gi in zip(x.tolist(), t.tolist(), dy.tolist()):
        with mpmath.workdps(40 + int(abs(xi) / 2.302585) + 1):
            X, T = mpmath.mpf(xi), mpmath.mpf(ti)
            y.append(float(max(X, 0) - X * T + mpmath.log1p(mpmath.exp(-abs(X)))))
            dx.append(float((1 / (1 + mpmath.exp(-X)) - T) * mpmath.mpf(gi)))
    return torch.tensor(y, dtype=torch.float64), torch.tensor(dx, dtype=torch.float64)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("target", ("zero", "one", "binary_tensor"))
def test_bce_extremes_exact(oracle, target, dtype):
    """Logits at ±1e4, ±745, ±103, ±100, ±88, ±30, ±20, 0 and random: finite,
    and equal to the exact value, tiny ones included, for the GAN targets."""
    x = _extreme_logits(oracle)
    n = x.size
    ins = {"x": x, "dy": oracle.uniform(0.5, 2.0, n) * oracle.rng.choice([-1.0, 1.0], n)}
    if target == "binary_tensor":
        ins["t"] = oracle.rng.choice([0.0, 1.0], n)

    def tv(t):
        return t if target == "binary_tensor" else (0.0 if target == "zero" else 1.0)

    def run(x, dy, y, dx, t=None):
        loss.bce_with_logits_forward(x, tv(t), out=y)
        loss.bce_with_logits_backward(x, tv(t), dy, out=dx)

    def ref(x, dy, t=None):
        tt = t if t is not None else torch.full_like(x, tv(None))
        y, dx = _exact(x, tt, dy)
        return {"y": y, "dx": dx}

    atol = SUBNORMAL_ATOL[np.dtype(dtype)]
    tol = {"y": (TOLERANCES[(np.dtype(dtype).name, "forward")][0], atol),
           "dx": (TOLERANCES[(np.dtype(dtype).name, "gradient")][0], atol)}
    oracle.check(run, ref, ins, {"y": (n,), "dx": (n,)}, dtype=dtype, tol=tol)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_bce_near_binary_targets_exact(oracle, dtype):
    """Targets just inside [0, 1] (t = 1 − 2^−k for x > 0, 2^−k for x < 0) at
    |x| in [20, 1e4]: the loss |x|·2^−k is small against |x|, where the form
    max(x,0) − x·t would lose ~eps·|x| to cancellation; ours keeps the
    default relative tolerance against the exact value (1 − t is exact by
    Sterbenz, and no term cancels)."""
    n = 60
    x = oracle.uniform(20.0, 1e4, n) * oracle.rng.choice([-1.0, 1.0], n)
    k = oracle.rng.integers(1, 21, n).astype(np.float64)
    t = np.where(x > 0, 1.0 - 2.0 ** -k, 2.0 ** -k)
    ins = {"x": x, "t": t, "dy": oracle.uniform(0.5, 2.0, n)}

    def run(x, t, dy, y, dx):
        loss.bce_with_logits_forward(x, t, out=y)
        loss.bce_with_logits_backward(x, t, dy, out=dx)

    def ref(x, t, dy):
        y, dx = _exact(x, t, dy)
        return {"y": y, "dx": dx}

    atol = SUBNORMAL_ATOL[np.dtype(dtype)]
    tol = {"y": (TOLERANCES[(np.dtype(dtype).name, "forward")][0], atol),
           "dx": (TOLERANCES[(np.dtype(dtype).name, "gradient")][0], atol)}
    oracle.check(run, ref, ins, {"y": (n,), "dx": (n,)}, dtype=dtype, tol=tol)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("name", ("bce_with_logits", "mse"))
def test_backward_tensor_dy_times_scale(oracle, name, dtype):
    """g = scale·dy[i] with both given (a "none" loss weighted by a
    coefficient), through pygraf_cl."""
    n, scale = 65, 0.37
    ins = {"x": _logits(oracle, n), "t": _targets(oracle, n), "dy": oracle.randn(n)}
    bwd = getattr(loss, name + "_backward")
    fn = F.binary_cross_entropy_with_logits if name == "bce_with_logits" else F.mse_loss

    def run(x, t, dy, dx):
        bwd(x, t, dy, scale=scale, out=dx)

    def ref(x, t, dy):
        return {"dx": _grad(lambda v: scale * fn(v, t, reduction="none"), x, dy)}

    oracle.check(run, ref, ins, {"dx": (n,)}, dtype=dtype, kind="gradient")


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_bce_extremes_vs_torch(oracle, dtype):
    """The same logits with fractional targets, against torch (see the module
    docstring for the float64 forward atol: torch's own cancellation)."""
    x = _extreme_logits(oracle)
    n = x.size
    ins = {"x": x, "t": _targets(oracle, n), "dy": oracle.randn(n)}

    def run(x, t, dy, y, dx):
        loss.bce_with_logits_forward(x, t, out=y)
        loss.bce_with_logits_backward(x, t, dy, out=dx)

    def ref(x, t, dy):
        f = lambda v: F.binary_cross_entropy_with_logits(v, t, reduction="none")  # noqa: E731
        return {"y": f(x), "dx": _grad(f, x, dy)}

    tol = {"y": _fwd_tol(dtype, x), "dx": TOLERANCES[(np.dtype(dtype).name, "gradient")]}
    oracle.check(run, ref, ins, {"y": (n,), "dx": (n,)}, dtype=dtype, tol=tol)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 8, 33))
def test_graf_gan_objective(oracle, n, dtype):
    """GRAF (graf.md §5): D loss = BCE(D(real), 1) + BCE(D(fake), 0), G loss =
    BCE(D(G(z)), 1) (non-saturating), each a mean over the batch; and their
    gradients with respect to the logits."""
    ins = {"real": _logits(oracle, n), "fake": _logits(oracle, n)}

    def run(real, fake, d_loss, g_loss, d_real, d_fake, g_fake):
        q = real.queue
        lr = loss.bce_with_logits(real, 1.0)
        lf = loss.bce_with_logits(fake, 0.0)
        d_loss.set((lr + lf).get(), queue=q)  # two 1-element means added on the host side
        loss.bce_with_logits(fake, 1.0, out=g_loss)
        loss.bce_with_logits_backward(real, 1.0, 1.0 / n, out=d_real)
        loss.bce_with_logits_backward(fake, 0.0, 1.0 / n, out=d_fake)
        loss.bce_with_logits_backward(fake, 1.0, 1.0 / n, out=g_fake)

    def ref(real, fake):
        r, f = real.clone().requires_grad_(True), fake.clone().requires_grad_(True)
        d = F.binary_cross_entropy_with_logits(r, torch.ones_like(r)) + \
            F.binary_cross_entropy_with_logits(f, torch.zeros_like(f))
        d.backward()
        f2 = fake.clone().requires_grad_(True)
        g = F.binary_cross_entropy_with_logits(f2, torch.ones_like(f2))
        g.backward()
        return {"d_loss": d.reshape(1), "g_loss": g.reshape(1), "d_real": r.grad, "d_fake": f.grad,
                "g_fake": f2.grad}

    grad = TOLERANCES[(np.dtype(dtype).name, "gradient")]
    fwd = _fwd_tol(dtype, np.concatenate([ins["real"], ins["fake"]]))
    tol = {"d_loss": fwd, "g_loss": fwd, "d_real": grad, "d_fake": grad, "g_fake": grad}
    oracle.check(run, ref, ins, {"d_loss": (1,), "g_loss": (1,), "d_real": (n,), "d_fake": (n,),
                                 "g_fake": (n,)}, dtype=dtype, tol=tol)


# ------------------------------------------------------------ squared error

@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", ODD_SIZES)
@pytest.mark.parametrize("target", ("tensor", "scalar"))
def test_mse_forward_backward(oracle, target, n, dtype):
    ins = {"x": oracle.randn(n, scale=2.0), "dy": oracle.randn(n)}
    if target == "tensor":
        ins["t"] = oracle.uniform(0.0, 1.0, n)
    value = 0.25

    def tv(t):
        return t if t is not None else value

    def run(x, dy, y, dx, t=None):
        loss.mse_forward(x, tv(t), out=y)
        loss.mse_backward(x, tv(t), dy, out=dx)

    def ref(x, dy, t=None):
        tt = t if t is not None else torch.full_like(x, value)
        f = lambda v: F.mse_loss(v, tt, reduction="none")  # noqa: E731
        return {"y": f(x), "dx": _grad(f, x, dy)}

    oracle.check(run, ref, ins, {"y": (n,), "dx": (n,)}, dtype=dtype,
                 kinds={"y": "forward", "dx": "gradient"})


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 33, 4097))
@pytest.mark.parametrize("reduction", ("mean", "sum"))
def test_mse_reduced(oracle, reduction, n, dtype):
    ins = {"x": oracle.randn(n), "t": oracle.uniform(0.0, 1.0, n)}
    up = float(oracle.randn(1)[0])

    def run(x, t, y, dx):
        loss.mse(x, t, reduction=reduction, out=y)
        loss.mse_backward(x, t, up / n if reduction == "mean" else up, out=dx)

    def ref(x, t):
        f = lambda v: F.mse_loss(v, t, reduction=reduction)  # noqa: E731
        return {"y": f(x).reshape(1), "dx": _grad(lambda v: f(v) * up, x)}

    oracle.check(run, ref, ins, {"y": (1,), "dx": (n,)}, dtype=dtype,
                 kinds={"y": "forward", "dx": "gradient"})


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_chairs_euclidean_loss(oracle, dtype):
    """Chairs (chairs.md A.3): Caffe EuclideanLoss, coefficient c over a batch
    of B, is c/(2B)·Σ(x − t)² with gradient c/B·(x − t): scale c/(2B) summed,
    dy_scale c/(2B). RGB c = 10 against image×mask, mask c = 1."""
    B, shape = 2, (2, 3, 4, 4)
    n = int(np.prod(shape))
    ins = {"rgb": oracle.uniform(0, 1, n), "image": oracle.uniform(0, 1, n),
           "mask": (oracle.uniform(0, 1, n) > 0.5).astype(np.float64)}
    ins["mask_out"] = oracle.uniform(0, 1, n)

    def run(rgb, image, mask, mask_out, l_rgb, l_mask, d_rgb, d_mask):
        target = image * mask  # the authors' target: the segmented chair on black
        s_rgb, s_mask = 10 / (2 * B), 1 / (2 * B)
        reduce_sum(loss.mse_forward(rgb, target, scale=s_rgb), out=l_rgb)
        reduce_sum(loss.mse_forward(mask_out, mask, scale=s_mask), out=l_mask)
        loss.mse_backward(rgb, target, s_rgb, out=d_rgb)
        loss.mse_backward(mask_out, mask, s_mask, out=d_mask)

    def ref(rgb, image, mask, mask_out):
        target = image * mask
        return {"l_rgb": (10 / (2 * B) * ((rgb - target) ** 2).sum()).reshape(1),
                "l_mask": (1 / (2 * B) * ((mask_out - mask) ** 2).sum()).reshape(1),
                "d_rgb": 10 / B * (rgb - target), "d_mask": 1 / B * (mask_out - mask)}

    oracle.check(run, ref, ins, {"l_rgb": (1,), "l_mask": (1,), "d_rgb": (n,), "d_mask": (n,)},
                 dtype=dtype, kinds={"d_rgb": "gradient", "d_mask": "gradient"})


# -------------------------------------------------------------- C wrappers

KERNELS = {
    "bce_with_logits": (F.binary_cross_entropy_with_logits, "bce_with_logits"),
    "mse": (F.mse_loss, "mse"),
}


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("target", ("tensor", "one"))
@pytest.mark.parametrize("name", sorted(KERNELS))
def test_c_wrappers(oracle, clib, name, target, dtype):  # noqa: F811
    """graf_<name>_forward/backward on the same placed buffers: per element
    with a tensor upstream gradient times dy_scale 0.37, and the mean's
    scalar 1/N gradient."""
    fn, cname = KERNELS[name]
    n = 65
    ins = _inputs(oracle, n, target)
    ins["dy"] = oracle.randn(n)

    def run(x, dy, y, dx, dx_mean, t=None):
        tensor = t if t is not None else None
        value = 0.0 if t is not None else 1.0
        clib.call(cname + "_forward", x, tensor, value, 1.0, y)
        clib.call(cname + "_backward", x, tensor, value, dy, 0.37, dx)
        clib.call(cname + "_backward", x, tensor, value, None, 1.0 / n, dx_mean)

    def ref(x, dy, t=None):
        tt = t if t is not None else torch.ones_like(x)
        return {"y": fn(x, tt, reduction="none"),
                "dx": _grad(lambda v: 0.37 * fn(v, tt, reduction="none"), x, dy),
                "dx_mean": _grad(lambda v: fn(v, tt, reduction="mean"), x)}

    grad = TOLERANCES[(np.dtype(dtype).name, "gradient")]
    fwd = _fwd_tol(dtype, ins["x"]) if name == "bce_with_logits" else \
        TOLERANCES[(np.dtype(dtype).name, "forward")]
    oracle.check(run, ref, ins, {"y": (n,), "dx": (n,), "dx_mean": (n,)}, dtype=dtype,
                 tol={"y": fwd, "dx": grad, "dx_mean": grad})


def test_c_rejects_bad_arguments(queue, clib):  # noqa: F811
    z = lambda n, dt=np.float32: cla.zeros(queue, n, dt)  # noqa: E731
    x, y = z(5), z(5)
    cases = [
        (("bce_with_logits_forward", x, z(4), 0.0, 1.0, y), -2009, "target"),
        (("bce_with_logits_forward", x, None, 0.0, 1.0, z(5, np.float64)), -2010, "y"),
        (("bce_with_logits_forward", x, None, float("nan"), 1.0, y), -2001, "target_value"),
        (("mse_forward", x, None, 0.0, float("inf"), y), -2001, "scale"),
        (("mse_backward", x, None, 0.0, z(6), 1.0, y), -2009, "dy"),
        (("bce_with_logits_backward", x, None, 0.0, None, 1.0, None), -2002, "dx"),
    ]
    for args, status, word in cases:
        with pytest.raises(GrafError) as info:
            clib.call(*args)
        assert info.value.status == status, (args[0], info.value)
        assert word in info.value.message, (args[0], info.value.message)


# --------------------------------------------------------- Python wrappers

def test_python_rejects_bad_arguments(queue):
    z = lambda n, dt=np.float32: cla.zeros(queue, n, dt)  # noqa: E731
    with pytest.raises(ValueError, match="'target' has 4 elements"):
        loss.bce_with_logits_forward(z(5), z(4))
    with pytest.raises(TypeError, match="'dy' is float64"):
        loss.mse_backward(z(5), 0.0, z(5, np.float64))
    with pytest.raises(ValueError, match="'target' must be finite"):
        loss.bce_with_logits_forward(z(5), float("nan"))
    with pytest.raises(TypeError, match="'target' must be a pyopencl array or a number"):
        loss.mse_forward(z(5), "zero")
    with pytest.raises(ValueError, match="'reduction'"):
        loss.bce_with_logits(z(5), 1.0, reduction="avg")


def test_empty(queue):
    x = cla.zeros(queue, 0, np.float32)
    assert loss.bce_with_logits(x, 1.0, reduction="sum").get()[0] == 0.0
    assert np.isnan(loss.mse(x, 0.0, reduction="mean").get()[0])
    assert loss.bce_with_logits_forward(x, 1.0).size == 0
