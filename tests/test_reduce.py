"""kernels/reduce.cl against torch (float64)."""
import numpy as np
import pytest
import torch

import pygraf_cl.reduce as red

DTYPES = (np.float32, np.float64)


def _sum_tol(dtype, x):
    # A sum's error scales with Σ|x|, not with the (possibly cancelling) result:
    # pairwise summation bounds it by about log2(n)·eps·Σ|x|.
    eps = np.finfo(dtype).eps
    n = max(x.size, 2)
    return (0.0, float(2 * np.log2(n) * eps * np.abs(x).sum()) + float(np.finfo(dtype).tiny))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 7, 63, 4095, 4096, 4097, 100_003))
def test_reduce_sum(oracle, n, dtype):
    x = oracle.randn(n)
    x32 = x.astype(dtype)

    def run(x, y):
        red.reduce_sum(x, out=y)

    oracle.check(run, lambda x: {"y": x.sum().reshape(1)}, {"x": x}, {"y": (1,)}, dtype=dtype,
                 tol=_sum_tol(dtype, x32))


@pytest.mark.parametrize("wg", (1, 2, 7, 16, 48, 256))
@pytest.mark.parametrize("n", (1, 5, 4095, 4097, 3 * 4096 + 37))
def test_reduce_sum_work_group_sizes(oracle, n, wg):
    """The in-group tree at powers of two and at odd sizes (1, 7, 48: the halving
    carries the odd partial), and chunks that do not fill the group."""
    x = oracle.randn(n)
    oracle.check(lambda x, y: red.reduce_sum(x, out=y, wg=wg), lambda x: {"y": x.sum().reshape(1)},
                 {"x": x}, {"y": (1,)}, tol=_sum_tol(np.float32, x.astype(np.float32)))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("rows,cols", [(1, 1), (7, 3), (65, 9), (33, 256), (130, 1)])
def test_reduce_sum_rows(oracle, rows, cols, dtype):
    x = oracle.randn(rows, cols)
    rtol = float(2 * np.log2(max(cols, 2)) * np.finfo(dtype).eps)
    # Same bound per row: atol from the largest row's Σ|x|.
    atol = rtol * float(np.abs(x).sum(axis=1).max())
    oracle.check(lambda x, y: red.reduce_sum_rows(x, out=y), lambda x: {"y": x.sum(dim=1)},
                 {"x": x}, {"y": (rows,)}, dtype=dtype, tol=(0.0, atol))


def test_reduce_sum_cancellation(oracle):
    """Hard case: a sum that cancels to ~0 across many groups stays within
    the Σ|x| bound (pairwise, not naive left-to-right)."""
    half = oracle.randn(50_000) * 1e3
    x = np.concatenate([half, -half[::-1]]) + oracle.randn(100_000) * 1e-3
    oracle.check(lambda x, y: red.reduce_sum(x, out=y), lambda x: {"y": x.sum().reshape(1)},
                 {"x": x}, {"y": (1,)}, tol=_sum_tol(np.float32, x.astype(np.float32)))


def test_reduce_sum_empty(queue):
    import pyopencl.array as cla
    x = cla.zeros(queue, 0, np.float32)
    assert red.reduce_sum(x).get()[0] == 0.0
    with pytest.raises(ValueError, match="must be 2-D"):
        red.reduce_sum_rows(x)
