"""kernels/mlp.cl against torch (float64): linear layers forward and backward,
and GRAF's whole conditional radiance field (pygraf_cl.mlp.ConditionalRadianceField)
against a torch transcription of GRAF's NeRF module.

Tolerances. Every kernel output is a sum: a chain of n roundings per element
(n fused multiply-adds over the reduction index, plus the bias/accumulate
adds). Its error is about sqrt(n)·eps·Σ|terms| (random-walk model of the
rounding errors), which can exceed rtol·|result| where the terms cancel; so
each check keeps the default rtol (oracle.TOLERANCES) and adds an atol of
sqrt(n)·eps·max_elements(Σ|terms|), the Σ|terms| computed in the test from the
actual (dtype-rounded) inputs, e.g. |X|·|W|ᵀ for the forward.
"""
import itertools
import math

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.mlp as mlp
import pygraf_cl.tuning as tuning
from oracle import TOLERANCES

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731


def _t(a, dtype):
    """A float64 torch tensor of the dtype-rounded values (what the kernel sees)."""
    return torch.from_numpy(np.asarray(a, dtype=dtype).astype(np.float64))


def _tol(dtype, kind, n_chain, abs_terms):
    """(rtol, atol) for sums of n_chain roundings whose |terms| sum to abs_terms
    (a tensor over the output's elements): see the module docstring."""
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, kind)]
    info = np.finfo(dtype)
    terms = torch.nan_to_num(torch.as_tensor(abs_terms), nan=0.0, posinf=0.0)
    bound = math.sqrt(max(n_chain, 1)) * float(info.eps) * float(terms.max())
    # In the subnormal range each rounding errs by up to half the smallest
    # subnormal, absolutely: n roundings, n·smallest/2.
    bound += n_chain * float(info.smallest_subnormal) / 2
    return rtol, max(atol, bound)


def _copy(queue, dst, src):
    """Device copy of a placed input into a placed output (same size)."""
    cl.enqueue_copy(queue, dst.base_data, src.base_data, byte_count=src.nbytes,
                    src_offset=src.offset, dst_offset=dst.offset)


def _layout(strided, cols, pad):
    """(first column, leading dimension) of an operand: a column slice of a wider
    buffer when strided."""
    return (pad, cols + pad + 2) if strided else (0, cols)


# ---------------------------------------------------------------- forward

# (M, K, N, relu, bias, img_bias, accumulate, strided, rows_per_image): a
# covering set of the sizes GRAF uses and odd ones (1, 7, 33, 65, 1000 rows).
FORWARD_CASES = [
    (1, 1, 1, False, False, False, False, False, 1),
    (7, 3, 3, True, True, True, False, True, 2),
    (33, 63, 128, True, True, False, True, False, 33),
    (65, 191, 256, True, True, True, True, True, 7),
    (1000, 447, 256, True, False, True, False, False, 100),
    (1000, 27, 128, False, True, True, True, True, 1000),
    (65, 447, 1, True, True, True, True, True, 13),
    (33, 191, 3, False, True, False, True, False, 33),
    (1, 256, 256, True, True, True, True, True, 1),
]


def _forward_check(oracle, dtype, M, K, N, relu, bias, img, accumulate, strided, rpi,
                   tuning=None, sink=None, inputs=None):
    cx, ldx = _layout(strided, K, 2)
    cw, ldw = _layout(strided, K, 1)
    cy, ldy = _layout(strided, N, 3)
    B = -(-M // rpi)
    if inputs is None:
        inputs = {"x": oracle.randn(M, ldx), "w": oracle.randn(N, ldw) / math.sqrt(K),
                  "y0": oracle.randn(M, ldy)}
        if bias:
            inputs["b"] = oracle.randn(N)
        if img:
            inputs["ib"] = oracle.randn(B, N + (2 if strided else 0))
    q = oracle.queue

    def run(x, w, y0, y, b=None, ib=None):
        _copy(q, y, y0)  # the columns outside the view must survive
        wt = mlp.linear_transpose(w[:, cw:cw + K])
        mlp.linear_forward(x[:, cx:cx + K], wt, b=b, img_bias=None if ib is None else ib[:, :N],
                           rows_per_image=rpi, relu=relu, accumulate=accumulate,
                           out=y[:, cy:cy + N], tuning=tuning)
        if sink is not None:
            q.finish()
            sink.append(y.get())

    rows = torch.arange(M) // rpi

    def reference(x, w, y0, b=None, ib=None):
        v = F.linear(x[:, cx:cx + K], w[:, cw:cw + K], b)
        if ib is not None:
            v = v + ib[rows, :N]
        if accumulate:
            v = v + y0[:, cy:cy + N]
        if relu:
            v = F.relu(v)
        out = y0.clone()
        out[:, cy:cy + N] = v
        return {"y": out}

    # |terms| of the finite inputs: outputs of rows with ±Inf/NaN are not finite
    # (or an exact 0 after ReLU), so only finite terms bound finite outputs.
    r = {n: torch.nan_to_num(_t(v, dtype), nan=0.0, posinf=0.0, neginf=0.0)
         for n, v in inputs.items()}
    terms = r["x"][:, cx:cx + K].abs() @ r["w"][:, cw:cw + K].abs().T
    if bias:
        terms = terms + r["b"].abs()
    if img:
        terms = terms + r["ib"][rows, :N].abs()
    if accumulate:
        terms = terms + r["y0"][:, cy:cy + N].abs()
    tol = _tol(dtype, "forward", K + 3, terms)
    oracle.check(run, reference, inputs, {"y": (M, ldy)}, dtype=dtype, kind="forward", tol=tol)
    return inputs


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("case", FORWARD_CASES, ids=lambda c: "M{}K{}N{}".format(*c[:3]))
def test_linear_forward(oracle, case, dtype):
    _forward_check(oracle, dtype, *case)


@pytest.mark.parametrize("flags", list(itertools.product((False, True), repeat=5)),
                         ids=lambda f: "".join("RBIAS"[i] if v else "-" for i, v in enumerate(f)))
def test_linear_forward_every_flag_combination(oracle, flags):
    """relu, bias, img_bias, accumulate, strided: all 32 combinations."""
    relu, bias, img, acc, strided = flags
    _forward_check(oracle, np.float32, 33, 63, 128, relu, bias, img, acc, strided, 5)


# Tile/work-group settings: the AVX-512 row, small, wide, odd, the 1×1 scalar
# path, and the AVX2 row's forward and backward-weight tilings. float64 runs
# the first two, the scalar path and the AVX2 ones (TUNINGS_F64).
TUNINGS = [mlp.LinearTuning(8, 32, 8, 4), mlp.LinearTuning(4, 16, 4, 2),
           mlp.LinearTuning(6, 64, 4, 4), mlp.LinearTuning(3, 8, 16, 1),
           mlp.LinearTuning(1, 1, 1, 1), mlp.LinearTuning(6, 16, 8, 4),
           mlp.LinearTuning(6, 16, 16, 43)]
TUNINGS_F64 = TUNINGS[:2] + TUNINGS[4:5] + [mlp.LinearTuning(6, 8, 8, 4),
                                            mlp.LinearTuning(6, 8, 32, 43)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_linear_forward_tunings_agree_bitwise(oracle, dtype):
    """Each output is one fma chain in k order whatever the tiling, so every
    tuning gives the same bits (and each one equals torch)."""
    tunings = TUNINGS if dtype == np.float32 else TUNINGS_F64
    for shape in ((65, 191, 200), (33, 63, 3)):
        got, inputs = [], None
        for t in tunings:
            inputs = _forward_check(oracle, dtype, *shape, True, True, True, True, True, 4,
                                    tuning=t, sink=got, inputs=inputs)
        for t, g in zip(tunings[1:], got[1:]):
            assert np.array_equal(g, got[0]), f"{t} differs from {tunings[0]} at shape {shape}"


# ---------------------------------------------------------- backward input

# (M, N, K, relu mask, x_mask, accumulate, strided)
BACKWARD_INPUT_CASES = [
    (1, 1, 1, False, False, False, False),
    (7, 3, 3, True, True, True, True),
    (33, 128, 63, True, False, False, False),
    (65, 256, 191, True, True, True, True),
    (1000, 256, 447, False, True, False, False),
    (65, 1, 256, False, True, True, True),
    (33, 3, 128, False, True, False, False),
    (1000, 256, 256, True, True, True, False),
]


def _backward_input_check(oracle, dtype, M, N, K, relu, use_mask, accumulate, strided,
                          tuning=None, sink=None, inputs=None):
    """The layer: x = relu(u) (when use_mask: its input is a ReLU output, which is
    x_mask), y = [relu](x·Wᵀ + b); dx from autograd through all of it."""
    cd, lddy = _layout(strided, N, 1)
    cw, ldw = _layout(strided, K, 2)
    cx, ldx = _layout(strided, K, 3)
    if inputs is None:
        u = _t(oracle.randn(M, K), dtype)
        w = _t(oracle.randn(N, ldw) / math.sqrt(K), dtype)
        b = _t(oracle.randn(N), dtype)
        x = F.relu(u) if use_mask else u
        y = F.linear(x, w[:, cw:cw + K], b)
        y = F.relu(y) if relu else y  # exact zeros: where G is masked
        # y and x_mask are computed here from the rounded u, w, b, exactly as the
        # reference recomputes them, so both see the same masks.
        inputs = {"dy": oracle.randn(M, lddy), "w": w.numpy(), "u": u.numpy(), "b": b.numpy(),
                  "y": y.numpy(), "xm": x.numpy(), "dx0": oracle.randn(M, ldx)}
    q = oracle.queue

    def run(dy, w, u, b, y, xm, dx0, dx):
        _copy(q, dx, dx0)
        mlp.linear_backward_input(dy[:, cd:cd + N], w[:, cw:cw + K], y=y if relu else None,
                                  x_mask=xm if use_mask else None, relu=relu,
                                  accumulate=accumulate, out=dx[:, cx:cx + K], tuning=tuning)
        if sink is not None:
            q.finish()
            sink.append(dx.get())

    def reference(dy, w, u, b, y, xm, dx0):
        u = u.clone().requires_grad_(True)
        x = F.relu(u) if use_mask else u
        out = F.linear(x, w[:, cw:cw + K], b)
        if relu:
            out = F.relu(out)
        out.backward(dy[:, cd:cd + N])
        g = u.grad  # = mask ⊙ (G·W)
        if accumulate:  # the kernel: mask ⊙ (prev + G·W)
            prev = dx0[:, cx:cx + K]
            g = g + (prev * (u > 0) if use_mask else prev)
        res = dx0.clone()
        res[:, cx:cx + K] = g
        return {"dx": res}

    r = {n: _t(v, dtype) for n, v in inputs.items()}
    G = r["dy"][:, cd:cd + N] * ((r["y"] > 0) if relu else 1)
    terms = G.abs() @ r["w"][:, cw:cw + K].abs()
    if accumulate:
        terms = terms + r["dx0"][:, cx:cx + K].abs()
    tol = _tol(dtype, "gradient", N + 1, terms)
    oracle.check(run, reference, inputs, {"dx": (M, ldx)}, dtype=dtype, kind="gradient", tol=tol)
    return inputs


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("case", BACKWARD_INPUT_CASES, ids=lambda c: "M{}N{}K{}".format(*c[:3]))
def test_linear_backward_input(oracle, case, dtype):
    _backward_input_check(oracle, dtype, *case)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_linear_backward_input_tunings_agree_bitwise(oracle, dtype):
    tunings = TUNINGS if dtype == np.float32 else TUNINGS_F64
    for shape in ((65, 256, 191), (33, 3, 63)):
        got, inputs = [], None
        for t in tunings:
            inputs = _backward_input_check(oracle, dtype, *shape, True, True, True, True,
                                           tuning=t, sink=got, inputs=inputs)
        for t, g in zip(tunings[1:], got[1:]):
            assert np.array_equal(g, got[0]), f"{t} differs from {tunings[0]} at shape {shape}"


# --------------------------------------------------------- backward weight

# (M, K, N, relu, rows_per_image, accumulate, strided, outputs). M > 4096
# spans several chunks of the deterministic reduction; rows_per_image > 1024
# splits an image into several bias segments; rows_per_image 1 makes every
# row its own image.
BACKWARD_WEIGHT_CASES = [
    (1, 1, 1, False, 1, False, False, ("dw", "db", "d_img_bias")),
    (7, 3, 3, True, 2, True, True, ("dw", "db", "d_img_bias")),
    (33, 63, 128, True, 33, False, False, ("dw", "db")),
    (65, 191, 256, True, 7, True, True, ("dw", "db", "d_img_bias")),
    (1000, 447, 256, False, 1000, False, False, ("dw",)),
    (1000, 27, 128, True, 1, False, True, ("dw", "db", "d_img_bias")),
    (9000, 63, 3, True, 4500, True, False, ("dw", "db", "d_img_bias")),
    (9000, 3, 128, False, 3000, False, True, ("db", "d_img_bias")),
    (4097, 191, 1, True, 4097, False, False, ("dw", "db")),
]


def _backward_weight_check(oracle, dtype, M, K, N, relu, rpi, accumulate, strided, outputs,
                           tuning=None, sink=None, inputs=None):
    """The layer y = [relu](x·Wᵀ + b + img_bias[m // rpi]); dW, db, d_img_bias
    from autograd."""
    cx, ldx = _layout(strided, K, 1)
    cd, lddy = _layout(strided, N, 2)
    cw, ldw = _layout(strided, K, 3)
    B = -(-M // rpi)
    rows = torch.arange(M) // rpi
    if inputs is None:
        x = _t(oracle.randn(M, ldx), dtype)
        w = _t(oracle.randn(N, K) / math.sqrt(K), dtype)
        b, ib = _t(oracle.randn(N), dtype), _t(oracle.randn(B, N), dtype)
        y = F.linear(x[:, cx:cx + K], w, b) + ib[rows]
        y = F.relu(y) if relu else y
        inputs = {"x": x.numpy(), "w": w.numpy(), "b": b.numpy(), "ib": ib.numpy(),
                  "y": y.numpy(), "dy": oracle.randn(M, lddy), "dw0": oracle.randn(N, ldw),
                  "db0": oracle.randn(N), "dib0": oracle.randn(B, N)}
    q = oracle.queue
    shapes = {"dw": (N, ldw), "db": (N,), "d_img_bias": (B, N)}
    out_shapes = {n: shapes[n] for n in outputs}

    def run(x, w, b, ib, y, dy, dw0, db0, dib0, dw=None, db=None, d_img_bias=None):
        for dst, src in ((dw, dw0), (db, db0), (d_img_bias, dib0)):
            if dst is not None:
                _copy(q, dst, src)
        mlp.linear_backward_weight(dy[:, cd:cd + N], x=x[:, cx:cx + K], y=y if relu else None,
                                   relu=relu, dw=None if dw is None else dw[:, cw:cw + K],
                                   db=db, d_img_bias=d_img_bias, rows_per_image=rpi,
                                   accumulate=accumulate, tuning=tuning, outputs=outputs)
        if sink is not None:
            q.finish()
            sink.append([a.get() for a in (dw, db, d_img_bias) if a is not None])

    def reference(x, w, b, ib, y, dy, dw0, db0, dib0):
        w, b, ib = (t.clone().requires_grad_(True) for t in (w, b, ib))
        out = F.linear(x[:, cx:cx + K], w, b) + ib[rows]
        if relu:
            out = F.relu(out)
        out.backward(dy[:, cd:cd + N])
        dw = dw0.clone()
        dw[:, cw:cw + K] = w.grad + (dw0[:, cw:cw + K] if accumulate else 0)
        res = {"dw": dw, "db": b.grad + (db0 if accumulate else 0),
               "d_img_bias": ib.grad + (dib0 if accumulate else 0)}
        return {n: res[n] for n in outputs}

    r = {n: _t(v, dtype) for n, v in inputs.items()}
    G = (r["dy"][:, cd:cd + N] * ((r["y"] > 0) if relu else 1)).abs()
    chunks = -(-M // mlp.CHUNK_ROWS)
    # dW: an fma chain over ≤ CHUNK_ROWS rows, then the chunk partials in order.
    dw_terms = G.T @ r["x"][:, cx:cx + K].abs() + (r["dw0"][:, cw:cw + K].abs() if accumulate else 0)
    # db, d_img_bias: no chain is longer than the M rows plus the accumulate add.
    db_terms = G.sum(0) + (r["db0"].abs() if accumulate else 0)
    tol = {"dw": _tol(dtype, "gradient", min(M, mlp.CHUNK_ROWS) + chunks + 1, dw_terms),
           "db": _tol(dtype, "gradient", M + 1, db_terms),
           "d_img_bias": _tol(dtype, "gradient", M + 1, db_terms)}
    oracle.check(run, reference, inputs, out_shapes, dtype=dtype, kind="gradient", tol=tol)
    return inputs


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("case", BACKWARD_WEIGHT_CASES, ids=lambda c: "M{}K{}N{}".format(*c[:3]))
def test_linear_backward_weight(oracle, case, dtype):
    _backward_weight_check(oracle, dtype, *case)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_linear_backward_weight_tunings_agree_bitwise(oracle, dtype):
    """Chunks are fixed (CHUNK_ROWS), not set by the tiling: same bits for every tuning."""
    tunings = TUNINGS if dtype == np.float32 else TUNINGS_F64
    for shape in ((4200, 63, 200), (65, 191, 3)):
        got, inputs = [], None
        for t in tunings:
            inputs = _backward_weight_check(oracle, dtype, *shape, True, 1000, True, True,
                                            ("dw", "db", "d_img_bias"), tuning=t, sink=got,
                                            inputs=inputs)
        for t, g in zip(tunings[1:], got[1:]):
            assert all(np.array_equal(a, b) for a, b in zip(g, got[0])), f"{t} differs at {shape}"


# ------------------------------------------------------------ tuning table

def _c_table():
    """The rows of host/src/ops/linear_tuning.c, parsed from its source."""
    import os
    import re
    src = open(os.path.join(os.path.dirname(__file__), "..", "host", "src", "ops",
                            "linear_tuning.c")).read()
    body = src[src.index("table[] = {"):src.index("};", src.index("table[] = {"))]
    rows = []
    for m in re.finditer(r'\{"([\w-]+)", (\w+), (NULL|"[^"]*"), (\d+),(.*?)\}\}\}', body, re.S):
        name, dtype_, vendor, width, rest = m.groups()
        tiles = [tuple(map(int, t)) for t in re.findall(r"T\((\d+), (\d+), (\d+), (\d+)\)", rest)]
        rows.append((name, dtype_, None if vendor == "NULL" else vendor.strip('"'), int(width),
                     tiles))
    return rows


def test_tuning_table_mirrors_the_c_table():
    c_rows = _c_table()
    assert [r[0] for r in c_rows] == list(tuning.ROW_NAMES)
    types = {"0": 0, "CL_DEVICE_TYPE_CPU": cl.device_type.CPU, "CL_DEVICE_TYPE_GPU": cl.device_type.GPU}
    for (name, dev_type, vendor, width, tiles), row in zip(c_rows, tuning.TABLE):
        assert (types[dev_type], vendor, width) == (row.device_type, row.vendor, row.vector_width), name
        py = [tuple(vars(t).values()) for per_op in row.ops for t in per_op]
        assert py == tiles, f"row {name}: C {tiles} vs Python {py}"


def test_tuning_rows_by_device(queue, monkeypatch):
    match = tuning.match
    CPU, GPU = cl.device_type.CPU, cl.device_type.GPU
    assert match(CPU, "AuthenticAMD", 8).name == "cpu-avx2"
    assert match(CPU, "GenuineIntel", 16).name == "cpu-avx512"
    assert match(GPU, "NVIDIA Corporation", 1).name == "gpu"
    assert match(CPU, "x", 4).name == "default"
    assert match(cl.device_type.ACCELERATOR, "x", 8).name == "default"
    monkeypatch.delenv("GRAF_CL_LINEAR_TUNING", raising=False)
    dev = queue.device
    row = mlp.row_for(dev)
    assert row is match(dev.type, dev.vendor, dev.native_vector_width_float)
    assert mlp.device_tuning(dev, "forward", np.float32, 256) == row.ops[0][0]
    assert mlp.device_tuning(dev, "backward_weight", np.float64, 256) == row.ops[2][1]
    assert mlp.device_tuning(dev, "forward", np.float32, 3).tile_n == 4  # narrow heads
    monkeypatch.setenv("GRAF_CL_LINEAR_TUNING", "gpu")
    assert mlp.row_for(dev).name == "gpu"
    monkeypatch.setenv("GRAF_CL_LINEAR_TUNING", "5x8,4x2")
    assert mlp.device_tuning(dev, "backward_input", np.float32, 256) == mlp.LinearTuning(5, 8, 4, 2)
    for bad in ("avx9", "5x8", "0x8,4x2", "5x65,1x1"):
        monkeypatch.setenv("GRAF_CL_LINEAR_TUNING", bad)
        with pytest.raises(ValueError, match=f"GRAF_CL_LINEAR_TUNING='{bad}'"):
            mlp.device_tuning(dev, "forward", np.float32, 256)


def test_linear_results_repeat_bitwise(oracle):
    """Same inputs, same bits, run after run (the trainer's determinism rests on
    it): each op three times with the device's default tiling."""
    rng = np.random.default_rng(oracle.seed)
    q = oracle.queue
    M, K, N = 4500, 191, 256
    x = cla.to_device(q, np.maximum(rng.standard_normal((M, K)), 0).astype(np.float32))
    w = cla.to_device(q, rng.standard_normal((N, K)).astype(np.float32))
    g = cla.to_device(q, rng.standard_normal((M, N)).astype(np.float32))
    wt = mlp.linear_transpose(w)
    runs = []
    for _ in range(3):
        y = mlp.linear_forward(x, wt, relu=True).get()
        dx = mlp.linear_backward_input(g, w, x_mask=x).get()
        dw, db, _ = mlp.linear_backward_weight(g, x=x, dw=cla.empty(q, (N, K), np.float32),
                                               db=cla.empty(q, (N,), np.float32))
        runs.append((y, dx, dw.get(), db.get()))
    for r in runs[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(r, runs[0]))


# -------------------------------------------------------------- hard cases

@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_linear_hard_cases(oracle, dtype):
    """Zero weights give exactly the biases; ±Inf and NaN inputs land where
    torch puts them (Inf·0 = NaN, Inf − Inf = NaN, ReLU(−Inf) = 0); huge and
    subnormal magnitudes stay finite and accurate."""
    M, K, N = 9, 63, 128
    zero = {"x": oracle.randn(M, K), "w": np.zeros((N, K)), "y0": oracle.randn(M, N),
            "b": oracle.randn(N), "ib": oracle.randn(3, N)}
    _forward_check(oracle, dtype, M, K, N, True, True, True, False, False, 3, inputs=zero)
    bad = {"x": oracle.randn(M, K), "w": oracle.randn(N, K), "y0": oracle.randn(M, N)}
    bad["x"][2, 5], bad["x"][3, 0], bad["x"][4, 1] = np.inf, -np.inf, np.nan
    bad["x"][5, 7] = bad["x"][5, 8] = np.inf  # +Inf·w + Inf·w': ±Inf or NaN by sign
    bad["w"][0, 5] = 0.0                      # Inf·0
    for relu in (False, True):
        _forward_check(oracle, dtype, M, K, N, relu, False, False, False, False, 1, inputs=bad)
    big = 1e15 if dtype == np.float32 else 1e150   # products near 1e30 / 1e300, sums finite
    small = 1e-20 if dtype == np.float32 else 1e-160  # products subnormal
    for scale in (big, small):
        ext = {"x": oracle.randn(M, K) * scale, "w": oracle.randn(N, K) * scale,
               "y0": oracle.randn(M, N)}
        _forward_check(oracle, dtype, M, K, N, False, False, False, False, False, 1, inputs=ext)
    # Zero weights backward: dx is exactly the masked previous value.
    u, b = _t(oracle.randn(7, 63), dtype), _t(oracle.randn(128), dtype)
    zero_bwd = {"dy": oracle.randn(7, 128), "w": np.zeros((128, 63)), "u": u.numpy(),
                "b": b.numpy(), "y": F.relu(b).expand(7, 128).numpy(),  # y = relu(0·x + b)
                "xm": F.relu(u).numpy(), "dx0": oracle.randn(7, 63)}
    _backward_input_check(oracle, dtype, 7, 128, 63, True, True, True, False, inputs=zero_bwd)


def test_wrappers_reject_bad_arguments(queue):
    z = lambda *s, dt=np.float32: cla.zeros(queue, s, dt)  # noqa: E731
    wt = z(5, 4)
    with pytest.raises(ValueError, match="'wt' is \\[5, 4\\], needs \\[3, N\\]"):
        mlp.linear_forward(z(2, 3), wt)
    with pytest.raises(TypeError, match="'wt' is float64"):
        mlp.linear_forward(z(2, 5), z(5, 4, dt=np.float64))
    with pytest.raises(ValueError, match="'y' is \\[2, 3\\], needs \\[2, 4\\]"):
        mlp.linear_forward(z(2, 5), wt, out=z(2, 3))
    with pytest.raises(ValueError, match="'b' has 3 elements, needs 4"):
        mlp.linear_forward(z(2, 5), wt, b=z(3))
    with pytest.raises(ValueError, match="rows_per_image must be >= 1"):
        mlp.linear_forward(z(2, 5), wt, img_bias=z(1, 4))
    with pytest.raises(ValueError, match="'img_bias' is \\[1, 4\\], needs \\[>= 2, 4\\]"):
        mlp.linear_forward(z(2, 5), wt, img_bias=z(1, 4), rows_per_image=1)
    with pytest.raises(ValueError, match="accumulate=True needs out="):
        mlp.linear_forward(z(2, 5), wt, accumulate=True)
    with pytest.raises(ValueError, match="rows must be contiguous"):
        mlp.linear_forward(z(4, 10)[:, ::2], wt)
    with pytest.raises(ValueError, match="'x' must be 2-D"):
        mlp.linear_forward(z(10), wt)
    with pytest.raises(ValueError, match="relu=True needs y"):
        mlp.linear_backward_input(z(2, 5), wt, relu=True)
    with pytest.raises(ValueError, match="'x_mask' is \\[2, 5\\], needs \\[2, 4\\]"):
        mlp.linear_backward_input(z(2, 5), wt, x_mask=z(2, 5))
    with pytest.raises(ValueError, match="dw needs x"):
        mlp.linear_backward_weight(z(2, 4))
    with pytest.raises(ValueError, match="unknown outputs"):
        mlp.linear_backward_weight(z(2, 4), outputs=("dW",))
    with pytest.raises(ValueError, match="'scratch' needs"):
        mlp.linear_backward_weight(z(2, 4), x=z(2, 5), scratch=z(3))
    with pytest.raises(ValueError, match=r"tile \d+x65"):
        mlp.linear_forward(z(2, 5), wt, tuning=mlp.LinearTuning(tile_n=65))


# ------------------------------------------------ the conditional radiance field

# GRAF's NeRF module, transcribed once for all tests (tests/graf_torch.py).
from graf_torch import NeRF as GrafNeRF  # noqa: E402


NET_SMALL = dict(depth=4, width=32, skips=(1,), input_ch=9, z_shape_dim=5, input_ch_views=7,
                 z_app_dim=6)
NET_CUB = dict(NET_SMALL, input_ch_views=0)  # GRAF without view directions
NET_GRAF = dict(depth=8, width=256, skips=(4,), input_ch=63, z_shape_dim=128, input_ch_views=27,
                z_app_dim=128)  # GRAF's default (configs/default.yaml)


def _torch_net(cfg, seed, dtype):
    torch.manual_seed(seed)  # torch's default nn.Linear init, as GRAF uses
    net = GrafNeRF(cfg["depth"], cfg["width"], cfg["input_ch"] + cfg["z_shape_dim"],
                   cfg["input_ch_views"] + cfg["z_app_dim"], list(cfg["skips"])).double()
    with torch.no_grad():  # the kernels see dtype-rounded weights; so does torch
        for p in net.parameters():
            p.copy_(p.to(torch.float32).double() if dtype == np.float32 else p)
    return net


def _net_inputs(oracle, cfg, M, B):
    inputs = {"pe_x": oracle.randn(M, cfg["input_ch"]), "z_s": oracle.randn(B, cfg["z_shape_dim"]),
              "z_a": oracle.randn(B, cfg["z_app_dim"])}
    if cfg["input_ch_views"]:
        inputs["pe_d"] = oracle.randn(M, cfg["input_ch_views"])
    return inputs


def _concat_input(pe_x, z_s, z_a, pe_d, R):
    rows = torch.arange(pe_x.shape[0]) // R
    parts = [pe_x, z_s[rows]] + ([pe_d] if pe_d is not None else []) + [z_a[rows]]
    return torch.cat(parts, -1)


def _forward_error_bound(net, x, dtype):
    """Largest forward error of raw under the random-walk model, propagated:
    each layer adds sqrt(n)·eps·(|x|·|W|ᵀ + |b|) (n = its fan-in plus the adds of
    the split sum, the img_bias and the bias), and passes its input error on
    in quadrature through W (e_out² = (W∘W)·e_in²); ReLU is 1-Lipschitz."""
    eps = float(np.finfo(dtype).eps)

    def layer(lin, v, e):
        k = lin.weight.shape[1]
        fresh = math.sqrt(k + 4) * eps * (v.abs() @ lin.weight.abs().T + lin.bias.abs())
        return lin(v), fresh + torch.sqrt(e.square() @ lin.weight.square().T)

    with torch.no_grad():
        pts, views = torch.split(x, [net.input_ch, net.input_ch_views], dim=-1)
        h, e = pts, torch.zeros_like(pts)
        for i, lin in enumerate(net.pts_linears):
            h, e = layer(lin, h, e)
            h = F.relu(h)
            if i in net.skips:
                h, e = torch.cat([pts, h], -1), torch.cat([torch.zeros_like(pts), e], -1)
        alpha, e_alpha = layer(net.alpha_linear, h, e)
        feat, e_feat = layer(net.feature_linear, h, e)
        hv, ev = layer(net.views_linears[0], torch.cat([feat, views], -1),
                       torch.cat([e_feat, torch.zeros_like(views)], -1))
        _, e_rgb = layer(net.rgb_linear, F.relu(hv), ev)
        return float(torch.cat([e_rgb, e_alpha], -1).max())


def _field(queue, cfg, state_dict, dtype):
    return mlp.ConditionalRadianceField.from_state_dict(queue, state_dict, dtype=dtype, **cfg)


# (config, points, images, dtype, backward too)
NET_CASES = [
    ("small", NET_SMALL, 61, 3, np.float64, True),   # 61 rows at 21 per image: a short last image
    ("small", NET_SMALL, 61, 3, np.float32, False),
    ("cub", NET_CUB, 33, 2, np.float64, True),
    ("graf", NET_GRAF, 300, 3, np.float64, True),
    ("graf", NET_GRAF, 300, 3, np.float32, False),
]


@pytest.mark.parametrize("case", NET_CASES, ids=lambda c: f"{c[0]}-{np.dtype(c[4]).name}")
def test_conditional_radiance_field(oracle, case):
    """Forward (raw rgb logits + sigma) equals torch's concatenated-input module;
    backward from random d_raw gives every dW/db of torch autograd.

    The backward is checked in float64 only: a float32 forward differs from
    float64 by ~1e-7 relative, which flips the ReLU mask of any unit whose
    pre-activation is that close to 0 (expected about once per 10⁶ units), and
    a flipped mask changes the gradient by O(1), not by rounding. The float32
    arithmetic of every backward kernel is checked above, layer by layer, on
    given masks."""
    _, cfg, M, B, dtype, with_backward = case
    R = -(-M // B)
    net = _torch_net(cfg, oracle.seed, dtype)
    field = _field(oracle.queue, cfg, net.state_dict(), dtype)
    inputs = _net_inputs(oracle, cfg, M, B)

    def run_forward(pe_x, z_s, z_a, raw, pe_d=None):
        field.forward(pe_x, z_s, pe_d, z_a, rows_per_image=R, out=raw)

    def ref_forward(pe_x, z_s, z_a, pe_d=None):
        return {"raw": net(_concat_input(pe_x, z_s, z_a, pe_d, R))}

    r = {n: _t(v, dtype) for n, v in inputs.items()}
    x = _concat_input(r["pe_x"], r["z_s"], r["z_a"], r.get("pe_d"), R)
    rtol = TOLERANCES[(np.dtype(dtype).name, "forward")][0]
    oracle.check(run_forward, ref_forward, inputs, {"raw": (M, 4)}, dtype=dtype,
                 tol=(rtol, _forward_error_bound(net, x, dtype)))
    if not with_backward:
        return

    names = {n: n.replace(".", "__") for n, _ in net.named_parameters()}
    shapes = {names[n]: tuple(p.shape) for n, p in net.named_parameters()}
    inputs["d_raw"] = oracle.randn(M, 4)

    def run_backward(pe_x, z_s, z_a, d_raw, pe_d=None, **grads):
        field.forward(pe_x, z_s, pe_d, z_a, rows_per_image=R)
        field.backward(d_raw, grads={n: grads[k] for n, k in names.items()})

    def ref_backward(pe_x, z_s, z_a, d_raw, pe_d=None):
        net.zero_grad()
        net(_concat_input(pe_x, z_s, z_a, pe_d, R)).backward(d_raw)
        return {names[n]: p.grad for n, p in net.named_parameters()}

    oracle.check(run_backward, ref_backward, inputs, shapes, dtype=dtype, kind="gradient")


def test_field_rejects_bad_state_dict(queue):
    sd = _torch_net(NET_SMALL, 0, np.float64).state_dict()
    with pytest.raises(KeyError, match="rgb_linear.bias"):
        _field(queue, NET_SMALL, {k: v for k, v in sd.items() if k != "rgb_linear.bias"},
               np.float64)
    # pts_linears.0 takes input_ch + z_shape_dim = 9 + 5 columns, not 10 + 5
    with pytest.raises(ValueError, match="'pts_linears.0.weight' is \\[32, 14\\], needs \\[32, 15\\]"):
        _field(queue, dict(NET_SMALL, input_ch=10), sd, np.float64)
    with pytest.raises(ValueError, match="skips"):
        mlp.ConditionalRadianceField(queue, depth=4, skips=(3,))
