"""The harness must reject broken kernels: tests/planted/activations.cl holds
one bug per kernel, built through the ordinary pygraf_cl wrappers; beyond the
elementwise family, tests/planted/ also holds a conv that skips one tap and a
reduction that drops its last partial (copies of the real kernels with one bug,
checked with the real tests' tolerances), and a __local-tiled GEMM with three
plants (gemm.cl: edge-tile bound, out-of-bounds read, missing barrier)."""
import difflib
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


# ------------------------------------------------- plants beyond one family
import math  # noqa: E402

import pyopencl as cl  # noqa: E402

import pygraf_cl.reduce as red  # noqa: E402
import test_conv  # noqa: E402
import test_reduce  # noqa: E402
from test_mlp import _tol as mlp_tol  # noqa: E402
from pygraf_cl.program import buffer_and_offset  # noqa: E402

KERNELS = os.path.join(os.path.dirname(PLANTED), "..", "kernels")


@pytest.mark.parametrize("folder,name", [("conv_skipped_tap", "conv.cl"),
                                         ("reduce_dropped_partial", "reduce.cl")])
def test_planted_copy_differs_from_the_real_kernel_only_at_its_bug(folder, name):
    """A planted copy must stay the real kernel plus one bug: when kernels/<name>
    changes, refresh the copy (every differing hunk of it is marked BUG or is its
    header)."""
    with open(os.path.join(KERNELS, name)) as f:
        real = f.read().splitlines()
    with open(os.path.join(PLANTED, folder, name)) as f:
        planted = f.read().splitlines()
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(None, real, planted, autojunk=False).get_opcodes():
        if op == "equal":
            continue
        hunk = "\n".join(planted[j1:j2])
        assert "BUG" in hunk or "planted/" in hunk, (
            f"tests/planted/{folder}/{name} differs from kernels/{name} beyond its bug at real lines "
            f"{i1 + 1}-{i2}: refresh the copy")


def test_harness_rejects_a_conv_that_skips_one_tap(queue):
    """One product of 8192 missing per element, on GRAF's 512 → 1 logits layer:
    the per-element bound (tests/test_conv.py) rejects it; the real kernel passes."""
    shape = (2, 512, 4, 4, 1, 4, 4, 1, 0)
    test_conv.check_all(Oracle(queue), *shape, dtype=np.float32, w_scale=0.05)  # the control
    oracle = Oracle(queue)
    with kernel_dir_override(os.path.join(PLANTED, "conv_skipped_tap")):
        with pytest.raises(HarnessFailure, match="'y': .* values off") as info:
            test_conv.check_all(oracle, *shape, dtype=np.float32, w_scale=0.05)
    assert f"GRAF_TEST_SEED={oracle.seed}" in str(info.value)


def _check_reduce(oracle, n, wg):
    x = oracle.randn(n)
    oracle.check(lambda x, y: red.reduce_sum(x, out=y, wg=wg), lambda x: {"y": x.sum().reshape(1)},
                 {"x": x}, {"y": (1,)}, tol=test_reduce._sum_tol(np.float32, x.astype(np.float32)))


@pytest.mark.parametrize("wg", (1, 48, 64))
def test_harness_rejects_a_reduction_that_drops_its_last_partial(queue, wg):
    """3 full chunks of 4096 and 37 elements more: the last chunk's partial is lost."""
    n = 3 * 4096 + 37
    _check_reduce(Oracle(queue), n, wg)  # the control
    with kernel_dir_override(os.path.join(PLANTED, "reduce_dropped_partial")):
        with pytest.raises(HarnessFailure, match="values off"):
            _check_reduce(Oracle(queue), n, wg)


def _check_gemm(oracle, plant, ts, M=37, N=29, K=45):
    """C = A·B through planted/gemm.cl, with the mlp tests' tolerance (√K·eps·Σ|terms|)."""
    ctx = oracle.queue.context
    with open(os.path.join(PLANTED, "gemm.cl")) as f:
        src = f.read()
    prog = cl.Program(ctx, src).build(
        options=f"-cl-std=CL1.2 -DGRAF_DTYPE=0 -DGRAF_WG_X={ts} -DPLANT={plant} -I {KERNELS}")
    kernel = prog.gemm_tiled
    grid = (math.ceil(N / ts) * ts, math.ceil(M / ts) * ts)

    def run(a, b, c):
        kernel(oracle.queue, grid, (ts, ts), np.uint32(M), np.uint32(N), np.uint32(K),
               *buffer_and_offset(a, "a"), *buffer_and_offset(b, "b"), *buffer_and_offset(c, "c"))

    a, b = oracle.randn(M, K), oracle.randn(K, N)
    terms = torch.from_numpy(np.abs(a.astype(np.float32)).astype(np.float64)) @ \
        torch.from_numpy(np.abs(b.astype(np.float32)).astype(np.float64))
    oracle.check(run, lambda a, b: {"c": a @ b}, {"a": a, "b": b}, {"c": (M, N)},
                 tol=mlp_tol(np.float32, "forward", K, terms))


GEMM_PLANTS = [  # (plant, what, the work-group edges it is tried at, expected message)
    (1, "the last, partial K tile is dropped", (8, 16), "values off"),
    (2, "the last row reads past the end of A", (8, 16), "NaN positions differ"),
    (3, "no barrier between loading a tile and using it", (8, 16), "values off|NaN positions"),
]


@pytest.mark.parametrize("ts", (1, 8, 16))
def test_tiled_gemm_control_passes(queue, ts):
    _check_gemm(Oracle(queue), 0, ts)


@pytest.mark.parametrize("plant,what,sizes,message", GEMM_PLANTS, ids=[p[1] for p in GEMM_PLANTS])
def test_harness_rejects_planted_gemm(queue, plant, what, sizes, message):
    for ts in sizes:
        oracle = Oracle(queue)
        with pytest.raises(HarnessFailure, match=message):
            _check_gemm(oracle, plant, ts)


def test_missing_barrier_is_invisible_at_one_work_item_per_group(queue):
    """Why the tests vary the work-group size: with a 1×1 group the barrier-less
    GEMM is correct, so a test at that size alone would pass it."""
    _check_gemm(Oracle(queue), 3, 1)
