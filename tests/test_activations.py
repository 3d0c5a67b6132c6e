"""kernels/activations.cl against torch (float64), forward and backward."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.activations as act
from oracle import ODD_SIZES

DTYPES = (np.float32, np.float64)


def _grad(fn, x, dy):
    x = x.clone().requires_grad_(True)
    fn(x).backward(dy)
    return x.grad


# name → (wrapper forward, wrapper backward, torch function, scalars)
CASES = {
    "relu": (act.relu_forward, act.relu_backward, F.relu, {}),
    "leaky_relu": (act.leaky_relu_forward, act.leaky_relu_backward,
                   lambda x, slope: F.leaky_relu(x, slope), {"slope": 0.2}),
    "sigmoid": (act.sigmoid_forward, act.sigmoid_backward, torch.sigmoid, {}),
    "affine": (act.affine_forward, act.affine_backward,
               lambda x, alpha, beta: alpha * x + beta, {"alpha": -2.5, "beta": 0.75}),
    "softplus": (act.softplus_forward, act.softplus_backward,
                 lambda x, beta, threshold: F.softplus(x, beta, threshold),
                 {"beta": 1.0, "threshold": 20.0}),
}


def _inputs(oracle, n):
    # Mostly N(0, 3²), with exact zeros (the kinks) and large magnitudes mixed in.
    x = oracle.randn(n, scale=3.0)
    picks = oracle.rng.integers(0, n, size=max(1, n // 8))
    x[picks[: len(picks) // 2]] = 0.0
    x[picks[len(picks) // 2:]] *= 40.0
    return x


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", ODD_SIZES)
@pytest.mark.parametrize("name", sorted(CASES))
def test_forward(oracle, name, n, dtype):
    fwd, _, ref, scalars = CASES[name]
    oracle.check(lambda x, y, **s: fwd(x, out=y, **s),
                 lambda x, **s: {"y": ref(x, **s)},
                 {"x": _inputs(oracle, n)}, {"y": (n,)}, dtype=dtype, scalars=scalars)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", ODD_SIZES)
@pytest.mark.parametrize("name", sorted(CASES))
def test_backward(oracle, name, n, dtype):
    _, bwd, ref, scalars = CASES[name]
    oracle.check(lambda x, dy, dx, **s: bwd(x, dy, out=dx, **s),
                 lambda x, dy, **s: {"dx": _grad(lambda t: ref(t, **s), x, dy)},
                 {"x": _inputs(oracle, n), "dy": oracle.randn(n)}, {"dx": (n,)},
                 dtype=dtype, kind="gradient", scalars=scalars)


@pytest.mark.parametrize("beta,threshold", [(1.0, 20.0), (2.5, 20.0), (0.5, 5.0)])
def test_softplus_extremes_stay_finite(oracle, beta, threshold):
    """Hard cases: |x| up to 1e4, where log(1+exp(x)) overflows when written naively."""
    x = np.concatenate([oracle.uniform(-1e4, 1e4, 50), [-1e4, -200.0, -88.0, 0.0, 88.0, 200.0, 1e4],
                        threshold / beta + oracle.uniform(-1e-3, 1e-3, 4)])
    n = x.size
    oracle.check(lambda x, y: act.softplus_forward(x, beta, threshold, out=y),
                 lambda x: {"y": F.softplus(x, beta, threshold)}, {"x": x}, {"y": (n,)})
    oracle.check(lambda x, dy, dx: act.softplus_backward(x, dy, beta, threshold, out=dx),
                 lambda x, dy: {"dx": _grad(lambda t: F.softplus(t, beta, threshold), x, dy)},
                 {"x": x, "dy": oracle.randn(n)}, {"dx": (n,)}, kind="gradient")


def test_sigmoid_extremes_stay_finite(oracle):
    x = np.array([-1e4, -150.0, -89.0, -30.0, 0.0, 30.0, 89.0, 150.0, 1e4])
    # Tiny results (sigmoid(-89) ≈ 2e-39, subnormal in float32): compare relatively with no
    # absolute slack, since the whole point is that they are not flushed to garbage.
    oracle.check(lambda x, y: act.sigmoid_forward(x, out=y), lambda x: {"y": torch.sigmoid(x)},
                 {"x": x}, {"y": (x.size,)}, tol=(1e-5, 1e-44))


def test_in_place_and_views(queue):
    """Wrappers honour array offsets (views) and may write in place."""
    import pyopencl.array as cla
    host = np.linspace(-3, 3, 37).astype(np.float32)
    whole = cla.to_device(queue, host)
    view = whole[5:30]
    act.relu_forward(view, out=view)
    got = whole.get()
    want = host.copy()
    want[5:30] = np.maximum(want[5:30], 0)
    assert np.array_equal(got, want)


def test_wrapper_rejects_mismatches(queue):
    import pyopencl.array as cla
    x = cla.zeros(queue, 10, np.float32)
    with pytest.raises(ValueError, match="'y' has 9 elements"):
        act.relu_forward(x, out=cla.zeros(queue, 9, np.float32))
    with pytest.raises(TypeError, match="'y' is float64"):
        act.relu_forward(x, out=cla.zeros(queue, 10, np.float64))
    with pytest.raises(ValueError, match="beta must be > 0"):
        act.softplus_forward(x, beta=0.0)
