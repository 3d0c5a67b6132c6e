"""The harness must reject broken kernels: tests/planted/activations.cl holds
one bug per kernel, built through the ordinary pygraf_cl wrappers."""
import os

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.activations as act
from oracle import HarnessFailure, Oracle
from pygraf_cl.program import kernel_dir_override

PLANTED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "planted")


def _grad(fn, x, dy):
    x = x.clone().requires_grad_(True)
    fn(x).backward(dy)
    return x.grad


def _check_relu_forward(o, n):
    o.check(lambda x, y: act.relu_forward(x, out=y), lambda x: {"y": F.relu(x)},
            {"x": o.randn(n)}, {"y": (n,)})


def _check_relu_backward(o, n):
    o.check(lambda x, dy, dx: act.relu_backward(x, dy, out=dx),
            lambda x, dy: {"dx": _grad(F.relu, x, dy)},
            {"x": o.randn(n), "dy": o.randn(n)}, {"dx": (n,)}, kind="gradient")


def _check_leaky(o, n):
    o.check(lambda x, y: act.leaky_relu_forward(x, 0.2, out=y), lambda x: {"y": F.leaky_relu(x, 0.2)},
            {"x": o.randn(n)}, {"y": (n,)})


def _check_sigmoid(o, n):
    o.check(lambda x, y: act.sigmoid_forward(x, out=y), lambda x: {"y": torch.sigmoid(x)},
            {"x": o.randn(n)}, {"y": (n,)})


def _check_sigmoid_backward(o, n):
    o.check(lambda x, dy, dx: act.sigmoid_backward(x, dy, out=dx),
            lambda x, dy: {"dx": _grad(torch.sigmoid, x, dy)},
            {"x": o.randn(n), "dy": o.randn(n)}, {"dx": (n,)}, kind="gradient")


def _check_softplus(o, n):
    o.check(lambda x, y: act.softplus_forward(x, out=y), lambda x: {"y": F.softplus(x)},
            {"x": o.randn(n, scale=60.0)}, {"y": (n,)})


PLANTED_BUGS = [
    ("relu_forward skips the last element", _check_relu_forward, "never written"),
    ("relu_backward writes its input", _check_relu_backward, "input 'x' was modified"),
    ("leaky_relu_forward is 1e-4 off", _check_leaky, "values off"),
    ("sigmoid_forward writes past the end", _check_sigmoid, "write outside"),
    ("sigmoid_backward has the wrong formula", _check_sigmoid_backward, "values off"),
    ("softplus_forward overflows", _check_softplus, "Inf positions differ"),
]


@pytest.mark.parametrize("what,check,message", PLANTED_BUGS, ids=[b[0] for b in PLANTED_BUGS])
def test_harness_rejects_planted_bug(queue, what, check, message):
    oracle = Oracle(queue)
    with kernel_dir_override(PLANTED):
        with pytest.raises(HarnessFailure, match=message) as info:
            check(oracle, 1000)
    assert f"GRAF_TEST_SEED={oracle.seed}" in str(info.value)


@pytest.mark.parametrize("what,check,message", PLANTED_BUGS, ids=[b[0] for b in PLANTED_BUGS])
def test_same_checks_pass_on_the_real_kernels(queue, what, check, message):
    """The control: the very checks above accept the real kernels."""
    check(Oracle(queue), 1000)


def test_harness_compares_nan_positions(queue):
    """A run that writes NaN where torch has a number is rejected."""
    import pyopencl.array as cla

    def run(x, y):
        host = np.maximum(x.get(), 0)
        host[3] = np.nan
        y.set(host.astype(y.dtype)) if False else cla.Array.set(y, host.astype(y.dtype))

    with pytest.raises(HarnessFailure, match="NaN positions differ"):
        Oracle(queue).check(run, lambda x: {"y": F.relu(x)}, {"x": np.ones(8)}, {"y": (8,)})


def test_harness_compares_shapes(queue):
    def run(x, y):
        act.relu_forward(x, out=y)

    with pytest.raises(HarnessFailure, match="shape"):
        Oracle(queue).check(run, lambda x: {"y": F.relu(x).reshape(2, 4)}, {"x": np.ones(8)}, {"y": (8,)})
