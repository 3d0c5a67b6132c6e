"""kernels/encoding.cl against torch (float64): GRAF's positional encoding.

The harness rounds x to the kernel's dtype and gives torch the rounded values
in float64; 2^k·x is exact in both, so what is compared is the kernel's own
sin/cos against float64 sin/cos of the same argument — at arguments up to
|x|·2^(L−1) (thousands for GRAF's positions, L = 10).
"""
import numpy as np
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.encoding as enc
from pygraf_cl.options import BuildOptions

DTYPES = (np.float32, np.float64)


def posenc_ref(x, n_freqs):
    """nerf-pytorch's Embedder (include_input, log sampling, no π)."""
    parts = [x]
    for k in range(n_freqs):
        parts += [torch.sin(x * 2.0 ** k), torch.cos(x * 2.0 ** k)]
    return torch.cat(parts, -1)


def _points(oracle, m):
    # GRAF's points lie within a few units of the origin; some reach 12 (|arg| ≈ 6000 at L = 10),
    # plus exact zeros and tiny values.
    x = oracle.uniform(-3.0, 3.0, m, 3)
    picks = oracle.rng.integers(0, m, size=max(1, m // 6))
    x[picks[: len(picks) // 2]] *= 4.0
    x[picks[len(picks) // 2:], 0] = 0.0
    return x


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n_freqs", (0, 1, 4, 10))
@pytest.mark.parametrize("m", (1, 7, 33, 65, 1000))
def test_posenc_forward(oracle, m, n_freqs, dtype):
    width = 3 + 6 * n_freqs
    oracle.check(lambda x, out: enc.posenc_forward(x, n_freqs, out=out),
                 lambda x: {"out": posenc_ref(x, n_freqs)},
                 {"x": _points(oracle, m)}, {"out": (m, width)}, dtype=dtype)


@pytest.mark.parametrize("wg_x", (1, 16))
def test_posenc_work_group_size_is_a_build_option(oracle, wg_x):
    m = 37  # not a multiple of 16
    oracle.check(lambda x, out: enc.posenc_forward(x, 10, out=out, options=BuildOptions(wg_x=wg_x)),
                 lambda x: {"out": posenc_ref(x, 10)}, {"x": _points(oracle, m)}, {"out": (m, 63)})


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_posenc_strided_rows_into_a_column_range(oracle, dtype):
    """x read from columns 1..3 of a [M,5] array, written into columns
    [c, c+27) of a wider [M,W] row-major buffer (the concatenated MLP input);
    every other column of that buffer must keep its value."""
    m, n_freqs, col, wide = 33, 4, 128, 346
    fill = 7.25

    def run(xw, out):
        out.fill(fill)
        enc.posenc_forward(xw[:, 1:4], n_freqs, out=out[:, col:col + 27])

    def ref(xw):
        want = torch.full((m, wide), fill, dtype=torch.float64)
        want[:, col:col + 27] = posenc_ref(xw[:, 1:4], n_freqs)
        return {"out": want}

    xw = np.concatenate([oracle.randn(m, 1), _points(oracle, m), oracle.randn(m, 1)], axis=1)
    oracle.check(run, ref, {"xw": xw}, {"out": (m, wide)}, dtype=dtype)


def test_posenc_extremes(oracle):
    """Hard cases: huge finite arguments (full range reduction), ±0, tiny, ±Inf and NaN
    (sin/cos of Inf/NaN are NaN, exactly where torch has them). Values stay below
    float32_max / 2^9 so that 2^k·x does not overflow in float32 alone."""
    rows = np.array([[1e30, -3e35, 6.0e5], [0.0, -0.0, 1e-30], [np.inf, -np.inf, np.nan],
                     [12.0, -12.0, 2.5], [5e6, 1e4, -8191.5]])
    oracle.check(lambda x, out: enc.posenc_forward(x, 10, out=out),
                 lambda x: {"out": posenc_ref(x, 10)}, {"x": rows}, {"out": (rows.shape[0], 63)})


def _max_error(queue, x32, n_freqs, fast):
    got = enc.posenc_forward(cla.to_device(queue, x32), n_freqs,
                             options=BuildOptions(fast_math=fast)).get()
    want = posenc_ref(torch.from_numpy(x32.astype(np.float64)), n_freqs).numpy()
    return float(np.abs(got - want).max())


# What GRAF_FAST_MATH (native_sin/native_cos) costs, measured on PoCL 3.1 (LLVM 15, SLEEF):
# for GRAF's range (|x| ≤ 12, L = 10: |arg| ≤ 6144) max |error| 1.1e-7 against 9.5e-8 for
# sin/cos; from |arg| ≈ 1e5 on, native_sin's range reduction fails (7.8e-3 at 1.6e5,
# 0.25 at 5e6, 2.0 — no information at all — by 8e6). native_* accuracy is the device's choice, so
# this bound is a property of the device the test runs on: where it fails, fast_math is not fit
# for GRAF's positional encoding there.
FAST_MATH_BOUND_GRAF_RANGE = 1e-6


def test_posenc_fast_math_error_is_stated(oracle, queue, record_property):
    x = oracle.uniform(-12.0, 12.0, 20000, 3).astype(np.float32)
    accurate = _max_error(queue, x, 10, fast=False)
    fast = _max_error(queue, x, 10, fast=True)
    record_property("posenc_fast_math_max_abs_error_graf_range", fast)
    assert accurate <= 1e-6, f"accurate path: {accurate:.3e} [seed {oracle.seed}]"
    assert fast <= FAST_MATH_BOUND_GRAF_RANGE, (
        f"GRAF_FAST_MATH posenc error {fast:.3e} on |arg| <= 6144 exceeds "
        f"{FAST_MATH_BOUND_GRAF_RANGE:g} on this device [seed {oracle.seed}]")
    # Far beyond GRAF's range only the default path keeps its accuracy.
    big = oracle.uniform(-1e4, 1e4, 2000, 3).astype(np.float32)
    record_property("posenc_fast_math_max_abs_error_args_to_5e6", _max_error(queue, big, 10, True))
    assert _max_error(queue, big, 10, fast=False) <= 1e-6


def test_posenc_wrapper_rejects_bad_arguments(queue):
    x = cla.zeros(queue, (5, 3), np.float32)
    with pytest.raises(ValueError, match="n_freqs"):
        enc.posenc_forward(x, 65)
    with pytest.raises(ValueError, match="'x' must have shape"):
        enc.posenc_forward(cla.zeros(queue, (5, 4), np.float32), 4)
    with pytest.raises(ValueError, match="'out' must have shape"):
        enc.posenc_forward(x, 4, out=cla.zeros(queue, (5, 26), np.float32))
    with pytest.raises(TypeError, match="'out' is float64"):
        enc.posenc_forward(x, 4, out=cla.zeros(queue, (5, 27), np.float64))
    with pytest.raises(ValueError, match="contiguous, non-overlapping rows"):
        enc.posenc_forward(x, 4, out=cla.zeros(queue, (5, 60), np.float32)[:, 0:54:2])
