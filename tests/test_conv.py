"""kernels/conv.cl against torch (float64): conv2d forward, input and weight
gradients (and the bias gradient), at odd shapes, every GRAF discriminator
layer at full channel count, several tilings, and hard cases; and
conv_transpose2d (the chairs generator's up-conv) against F.conv_transpose2d
and its autograd (end of file).

Tolerances. Every output element is one sum of n products, accumulated by
n fused multiply-adds in one work-item (plus the bias add). The classic
bound for a recursive sum, |computed − exact| ≤ γ_n·Σ|terms|, γ_n = n·u/(1 − n·u)
with u the unit roundoff (2^-24 float32, 2^-53 float64), holds for any order
of the n additions; Σ|terms| is computed here in float64 from the
dtype-rounded inputs (e.g. conv2d(|x|, |w|) + |b| for the forward) and its
largest element gives the atol (rtol 0). The inputs the kernels see are
exactly those rounded values (the oracle rounds them), so this is the whole
error. In float64 the bound is ~1e-13 relative to Σ|terms|.

The bound is per element (each output element's own Σ|terms|), and for long
sums it is the random-walk estimate 2·√n·eps·Σ|terms| rather than γ_n·Σ|terms|
(n·u): on GRAF's 512 → 1 logits layer the worst-case form is ~23× the random
walk's, wide enough for one dropped product to pass (tests/planted/ holds a
conv that skips one tap; tests/test_harness.py shows these bounds reject it).
"""
import ctypes

import numpy as np
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.conv as conv
from oracle import build_path

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731


def _pair(v):
    return tuple(v) if isinstance(v, (tuple, list)) else (v, v)


def _gamma(n, dtype):
    u = float(np.finfo(dtype).eps) / 2
    return n * u / (1 - n * u)


def _t(a, dtype):
    """A float64 torch tensor of the dtype-rounded values (what the kernel sees)."""
    return torch.from_numpy(np.asarray(a, dtype=dtype).astype(np.float64))


def _atol(n, dtype, abs_terms):
    """Per element: its own Σ|terms| times min(γ_n, 2·√n·eps) (the worst case, or the
    random-walk model's with 2× margin: rounding errors of random sign grow as √n),
    plus the float64 reference's own γ_n (it matters only for float64 kernels). A
    bound from the tensor's largest Σ|terms| would let a dropped term pass."""
    eps = float(np.finfo(dtype).eps)
    factor = min(_gamma(n, dtype), 2.0 * np.sqrt(n) * eps) + _gamma(n, np.float64)
    terms = torch.as_tensor(abs_terms).detach().numpy()
    return (0.0, factor * terms + float(np.finfo(dtype).tiny))


def _grad_input(x_shape, w, dy, s, p):
    return torch.nn.grad.conv2d_input(x_shape, w, dy, stride=s, padding=p)


def _grad_weight(x, w_shape, dy, s, p):
    return torch.nn.grad.conv2d_weight(x, w_shape, dy, stride=s, padding=p)


def check_all(oracle, N, Cin, H, W, Cout, KH, KW, s, p, dtype, bias=True, tile=None, scale=1.0,
              w_scale=1.0):
    """Forward (with and without bias), backward input, backward weight + bias,
    each against torch through the oracle."""
    s, p = _pair(s), _pair(p)
    x = oracle.randn(N, Cin, H, W, scale=scale)
    w = oracle.randn(Cout, Cin, KH, KW, scale=w_scale)
    b = oracle.randn(Cout)
    tx, tw, tb = _t(x, dtype), _t(w, dtype), _t(b, dtype)
    OH, OW = (H + 2 * p[0] - KH) // s[0] + 1, (W + 2 * p[1] - KW) // s[1] + 1
    dy = oracle.randn(N, Cout, OH, OW)
    tdy = _t(dy, dtype)
    K = Cin * KH * KW

    # forward
    terms = F.conv2d(tx.abs(), tw.abs(), tb.abs() if bias else None, stride=s, padding=p)
    inputs = {"x": x, "w": w, "b": b} if bias else {"x": x, "w": w}

    def run_fwd(x, w, y, b=None):
        conv.conv2d_forward(x, w, b, s, p, out=y, tile=tile)

    oracle.check(run_fwd, lambda x, w, b=None: {"y": F.conv2d(x, w, b, stride=s, padding=p)},
                 inputs, {"y": (N, Cout, OH, OW)}, dtype=dtype,
                 tol=_atol(K + 1, dtype, terms))

    # backward input: at most Cout*KH*KW terms per element
    terms = _grad_input((N, Cin, H, W), tw.abs(), tdy.abs(), s, p)
    oracle.check(lambda dy, w, dx: conv.conv2d_backward_input(dy, w, (N, Cin, H, W), s, p, out=dx,
                                                             tile=tile),
                 lambda dy, w: {"dx": _grad_input((N, Cin, H, W), w, dy, s, p)},
                 {"dy": dy, "w": w}, {"dx": (N, Cin, H, W)}, dtype=dtype, kind="gradient",
                 tol=_atol(Cout * KH * KW, dtype, terms))

    # backward weight (+ bias): N*OH*OW terms per element
    terms_w = _grad_weight(tx.abs(), (Cout, Cin, KH, KW), tdy.abs(), s, p)
    terms_b = tdy.abs().sum(dim=(0, 2, 3))
    n = N * OH * OW
    oracle.check(lambda x, dy, dw, db: conv.conv2d_backward_weight(x, dy, (Cout, Cin, KH, KW), s, p,
                                                                  out=dw, bias_out=db, tile=tile),
                 lambda x, dy: {"dw": _grad_weight(x, (Cout, Cin, KH, KW), dy, s, p),
                                "db": dy.sum(dim=(0, 2, 3))},
                 {"x": x, "dy": dy}, {"dw": (Cout, Cin, KH, KW), "db": (Cout,)}, dtype=dtype,
                 kind="gradient", tol={"dw": _atol(n, dtype, terms_w), "db": _atol(n, dtype, terms_b)})


# (N, Cin, H, W, Cout, KH, KW, stride, padding): odd sizes, H != W, stride
# 1/2/3, padding 0/1/2, 1x1 inputs, kernels larger than the input, channel
# counts that straddle the 32-lane tile (33, 40) and pixel counts that do
# not fill the 12-pixel tile.
ODD = [
    (1, 1, 1, 1, 1, 1, 1, 1, 0),
    (3, 3, 7, 5, 7, 3, 3, 1, 1),
    (1, 5, 33, 33, 7, 4, 4, 2, 1),
    (3, 3, 9, 13, 1, 3, 2, 3, 2),
    (1, 1, 2, 3, 5, 4, 4, 1, 2),
    (3, 5, 12, 11, 7, 2, 2, 2, 0),
    (1, 3, 33, 20, 7, 4, 4, 3, 1),
    (3, 1, 1, 1, 7, 3, 3, 2, 1),
    (2, 40, 6, 5, 33, 3, 3, 1, 1),
    (2, 3, 10, 9, 5, 3, 4, (2, 1), (1, 2)),
    (1, 7, 17, 1, 3, 5, 1, (3, 1), (2, 0)),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", ODD, ids=lambda s: "x".join(map(str, s[:7])) + f"-s{s[7]}-p{s[8]}")
def test_conv_odd_shapes(oracle, shape, dtype):
    check_all(oracle, *shape, dtype=dtype)


def test_conv_without_bias(oracle):
    check_all(oracle, 2, 3, 8, 7, 5, 4, 4, 2, 1, np.float32, bias=False)


# Shapes aimed at the tiling of the two deep-layer kernels.
# conv2d_backward_input (Cin >= 16): tiles of tile_n pixels of one stride
# phase class run across rows and images; classes with fewer rows or columns
# than others (H, W not multiples of the stride) and empty classes (H or W
# below the stride). conv2d_backward_weight: the patch matrix's 4x4 fast path
# next to the border path, padding columns (Cin*KH*KW not a multiple of the
# tile), a single output pixel, and Cout not a multiple of tile_n.
TILING = [
    (3, 16, 7, 5, 9, 4, 4, 3, 1),       # phase rows of 2-3 pixels, uneven classes
    (3, 16, 1, 2, 5, 3, 3, 2, 1),       # H = 1 < stride: half the classes empty
    (5, 17, 5, 6, 3, 4, 4, 2, 1),       # 17*16 = 272 columns: 48 padding columns
    (2, 33, 4, 4, 7, 4, 4, 1, 0),       # one output pixel per image
    (1, 16, 9, 11, 13, 4, 4, (2, 3), (0, 2)),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", TILING, ids=lambda s: "x".join(map(str, s[:7])) + f"-s{s[7]}-p{s[8]}")
def test_conv_tiles_across_rows_and_patch_columns(oracle, shape, dtype):
    check_all(oracle, *shape, dtype=dtype)


# The 32x32 discriminator (graf/models/discriminator.py) at full channel
# counts, and the first layer of the 64x64 one; batch 2.
GRAF = [
    (2, 3, 32, 32, 128, 4, 4, 2, 1),
    (2, 128, 16, 16, 256, 4, 4, 2, 1),
    (2, 256, 8, 8, 512, 4, 4, 2, 1),
    (2, 512, 4, 4, 1, 4, 4, 1, 0),
    (2, 3, 64, 64, 64, 4, 4, 2, 1),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", GRAF, ids=lambda s: f"{s[1]}to{s[4]}-{s[2]}px")
def test_conv_graf_layers(oracle, shape, dtype):
    # DCGAN-like init scale, so activations stay O(1) as in training.
    check_all(oracle, *shape, dtype=dtype, w_scale=0.05)


# Tilings are compile-time options; every legal one must give the same answers.
TILES = [((16, 1, 1), np.float32), ((48, 5, 3), np.float32), ((64, 13, 2), np.float32),
         ((8, 3, 1), np.float64), ((24, 7, 2), np.float64)]


@pytest.mark.parametrize("tile,dtype", TILES, ids=lambda v: str(v))
def test_conv_tilings(oracle, tile, dtype):
    check_all(oracle, 3, 37, 9, 8, 50, 4, 4, 2, 1, dtype, tile=tile)
    check_all(oracle, 2, 5, 6, 7, 3, 3, 3, 1, 2, dtype, tile=tile)


def test_conv_zero_weights_and_inputs(oracle):
    """Hard cases: zero weights give exactly the bias and zero gradients;
    an all-zero input gives a zero weight gradient."""
    N, Cin, H, W, Cout = 2, 4, 9, 9, 6
    x = oracle.randn(N, Cin, H, W)
    b = oracle.randn(Cout)
    oracle.check(lambda x, w, b, y: conv.conv2d_forward(x, w, b, 2, 1, out=y),
                 lambda x, w, b: {"y": F.conv2d(x, w, b, stride=2, padding=1)},
                 {"x": x, "w": np.zeros((Cout, Cin, 4, 4)), "b": b}, {"y": (N, Cout, 4, 4)},
                 tol=(0.0, 0.0))
    oracle.check(lambda dy, w, dx: conv.conv2d_backward_input(dy, w, (N, Cin, H, W), 2, 1, out=dx),
                 lambda dy, w: {"dx": torch.zeros(N, Cin, H, W, dtype=torch.float64)},
                 {"dy": oracle.randn(N, Cout, 4, 4), "w": np.zeros((Cout, Cin, 4, 4))},
                 {"dx": (N, Cin, H, W)}, tol=(0.0, 0.0))
    oracle.check(lambda x, dy, dw: conv.conv2d_backward_weight(x, dy, (Cout, Cin, 4, 4), 2, 1, out=dw),
                 lambda x, dy: {"dw": torch.zeros(Cout, Cin, 4, 4, dtype=torch.float64)},
                 {"x": np.zeros((N, Cin, H, W)), "dy": oracle.randn(N, Cout, 4, 4)},
                 {"dw": (Cout, Cin, 4, 4)}, tol=(0.0, 0.0))


def test_conv_extreme_magnitudes_stay_finite(oracle):
    """Hard case: |x| ~ 1e18 and |w| ~ 1e18 in float32 (products ~1e36, sums of
    48 of them just below the float32 maximum): finite and within the bound."""
    check_all(oracle, 2, 3, 8, 8, 4, 4, 4, 2, 1, np.float32, bias=False, scale=1e18, w_scale=1e18 / 8)


def test_conv_workspace_at_an_offset(queue, oracle):
    """A caller's workspace may be a view at a non-zero offset, reused by all three ops."""
    x_shape, w_shape = (2, 5, 11, 10), (7, 5, 4, 4)
    need = max(conv.workspace_elements(op, x_shape, w_shape, 2, 1)
               for op in ("forward", "backward_input", "backward_weight"))
    whole = cla.empty(queue, (need + 13,), np.float32)
    ws = whole[13:]
    x, w = oracle.randn(*x_shape), oracle.randn(*w_shape)
    tx, tw = _t(x, np.float32), _t(w, np.float32)
    terms = F.conv2d(tx.abs(), tw.abs(), stride=2, padding=1)
    oracle.check(lambda x, w, y: conv.conv2d_forward(x, w, None, 2, 1, out=y, workspace=ws),
                 lambda x, w: {"y": F.conv2d(x, w, stride=2, padding=1)},
                 {"x": x, "w": w}, {"y": (2, 7, 5, 5)}, tol=_atol(80, np.float32, terms))
    dy = oracle.randn(2, 7, 5, 5)
    terms = _grad_weight(tx.abs(), w_shape, _t(dy, np.float32).abs(), 2, 1)
    oracle.check(lambda x, dy, dw: conv.conv2d_backward_weight(x, dy, w_shape, 2, 1, out=dw,
                                                              workspace=ws),
                 lambda x, dy: {"dw": _grad_weight(x, w_shape, dy, 2, 1)},
                 {"x": x, "dy": dy}, {"dw": w_shape}, kind="gradient",
                 tol=_atol(50, np.float32, terms))


class _Conv2dParams(ctypes.Structure):
    _fields_ = [(f, ctypes.c_uint) for f in ("stride_h", "stride_w", "pad_h", "pad_w", "tile_m", "tile_n", "wg_x")]


class _ConvTranspose2dParams(ctypes.Structure):
    _fields_ = [(f, ctypes.c_uint) for f in ("stride_h", "stride_w", "pad_h", "pad_w", "output_padding_h",
                                             "output_padding_w", "tile_m", "tile_n", "wg_x")]


C_OPS = {"forward": 0, "backward_input": 1, "backward_weight": 2}  # graf_conv2d_op
WORKSPACE_CASES = [  # (x_shape, conv2d w_shape, stride, padding): GRAF's layers, odd shapes; each also as a
    ((16, 128, 16, 16), (256, 128, 4, 4), 2, 1),  # transposed conv of x with weight [Cin][Cout][KH][KW]
    ((16, 3, 32, 32), (128, 3, 4, 4), 2, 1),
    ((2, 5, 9, 9), (7, 5, 3, 3), 1, 0),
    ((3, 3, 9, 13), (1, 3, 3, 2), 3, 2),
    ((1, 40, 6, 5), (33, 40, 3, 3), 1, 1),
]
TRANSPOSE_CASES = [  # (x_shape, w_shape [C1][C2][KH][KW], stride, padding, output_padding): chairs, odd
    ((2, 256, 8, 8), (256, 92, 5, 5), 2, 2, 1),
    ((2, 7, 5, 4), (7, 17, 2, 2), 3, 1, 2),
    ((1, 3, 1, 1), (3, 5, 3, 3), 2, 1, 1),
]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_conv_workspace_sizes_match_the_c_library(dtype):
    """pygraf_cl.conv's workspace sizes equal graf_conv2d_workspace_elements and
    graf_conv_transpose2d_workspace_elements of libgraf_cl.so (through ctypes),
    for every op, default tiling, on GRAF's layers and odd shapes."""
    lib = ctypes.CDLL(build_path("libgraf_cl.so"))
    size4 = ctypes.c_size_t * 4
    for fn in (lib.graf_conv2d_workspace_elements, lib.graf_conv_transpose2d_workspace_elements):
        fn.restype = ctypes.c_int
    c_dtype = 0 if dtype == np.float32 else 1
    transposes = list(TRANSPOSE_CASES)
    for x_shape, w_shape, s, p in WORKSPACE_CASES:
        transposes.append((x_shape, (w_shape[1], w_shape[0]) + w_shape[2:], s, p, 0))
        for op, code in C_OPS.items():
            n = ctypes.c_size_t(0)
            params = _Conv2dParams(s, s, p, p, 0, 0, 0)
            st = lib.graf_conv2d_workspace_elements(code, c_dtype, size4(*x_shape), size4(*w_shape),
                                                    ctypes.byref(params), ctypes.byref(n))
            assert st == 0, f"graf_conv2d_workspace_elements({op}, {x_shape}, {w_shape}) returned {st}"
            want = conv.workspace_elements(op, x_shape, w_shape, s, p, dtype=dtype)
            assert n.value == want, f"conv2d {op} {x_shape} {w_shape}: C {n.value}, Python {want}"
    for x_shape, w_shape, s, p, op_pad in transposes:
        for op, code in C_OPS.items():
            n = ctypes.c_size_t(0)
            params_t = _ConvTranspose2dParams(s, s, p, p, op_pad, op_pad, 0, 0, 0)
            st = lib.graf_conv_transpose2d_workspace_elements(code, c_dtype, size4(*x_shape), size4(*w_shape),
                                                              ctypes.byref(params_t), ctypes.byref(n))
            assert st == 0, f"graf_conv_transpose2d_workspace_elements({op}, {x_shape}, {w_shape}) returned {st}"
            want = conv.conv_transpose2d_workspace_elements(op, x_shape, w_shape, s, p, op_pad, dtype=dtype)
            assert n.value == want, f"conv_transpose2d {op} {x_shape} {w_shape}: C {n.value}, Python {want}"


def test_conv_workspace_formula(queue):
    """Spot checks of the workspace formula itself (the C library agrees: above)."""
    # forward, k4 s2 p1 at 16x16, 128 -> 256 channels, float32 tiles of 32:
    # packed input 16*18*18*128 plus a panel of 256*16*128.
    assert conv.workspace_elements("forward", (16, 128, 16, 16), (256, 128, 4, 4), 2, 1) == \
        16 * 18 * 18 * 128 + 256 * 16 * 128
    # backward input: dy padded by PT = (4-1-1)//2 = 1 before, 8 rows after the
    # top pad plus one ((16-1+1)//2+1 = 9): [16][10][10][256]; panel [128/32*32][4][4][256].
    assert conv.workspace_elements("backward_input", (16, 128, 16, 16), (256, 128, 4, 4), 2, 1) == \
        16 * 10 * 10 * 256 + 128 * 16 * 256
    # backward weight: the patch matrix, 16*8*8 output pixels x 128*4*4 columns
    # (a multiple of the 64-lane tile: no padding columns); dy is read as it is.
    assert conv.workspace_elements("backward_weight", (16, 128, 16, 16), (256, 128, 4, 4), 2, 1) == \
        16 * 8 * 8 * 128 * 16
    # 3 -> 128: 48 columns, one tile of 48 lanes.
    assert conv.workspace_elements("backward_weight", (16, 3, 32, 32), (128, 3, 4, 4), 2, 1) == \
        16 * 16 * 16 * 48
    # 5 input channels of 3x3 taps: 45 columns padded to the 48-lane tile.
    assert conv.workspace_elements("backward_weight", (2, 5, 9, 9), (7, 5, 3, 3), 1, 0) == \
        2 * 7 * 7 * 48


def test_conv_wrapper_rejects_bad_arguments(queue):
    x = cla.zeros(queue, (2, 3, 8, 8), np.float32)
    w = cla.zeros(queue, (4, 3, 3, 3), np.float32)
    with pytest.raises(ValueError, match="'weight' has 5 input channels"):
        conv.conv2d_forward(x, cla.zeros(queue, (4, 5, 3, 3), np.float32))
    with pytest.raises(ValueError, match="'stride' must be >= 1"):
        conv.conv2d_forward(x, w, stride=0)
    with pytest.raises(ValueError, match="larger than the padded input"):
        conv.conv2d_forward(x, cla.zeros(queue, (4, 3, 11, 11), np.float32))
    with pytest.raises(TypeError, match="'weight' is float64"):
        conv.conv2d_forward(x, cla.zeros(queue, (4, 3, 3, 3), np.float64))
    with pytest.raises(ValueError, match="'y' has shape"):
        conv.conv2d_forward(x, w, out=cla.zeros(queue, (2, 4, 5, 5), np.float32))
    with pytest.raises(ValueError, match="'workspace' has 10 elements"):
        conv.conv2d_forward(x, w, workspace=cla.zeros(queue, (10,), np.float32))
    with pytest.raises(ValueError, match="'dy' has shape"):
        conv.conv2d_backward_input(cla.zeros(queue, (2, 4, 5, 5), np.float32), w, x.shape)
    with pytest.raises(ValueError, match="tile"):
        conv.conv2d_forward(x, w, tile=(24, 12, 4))
    with pytest.raises(ValueError, match="'bias' has shape"):
        conv.conv2d_forward(x, w, bias=cla.zeros(queue, (5,), np.float32))


# ------------------------------------------------------------ conv transpose
# conv_transpose2d_* run the conv2d kernels with the roles swapped
# (host/include/graf_cl/conv.h); here they are checked against torch float64
# F.conv_transpose2d and its autograd. Same bound, with n the terms of each sum:
#   forward (conv2d_backward_input over C1 channels): a y pixel gets the taps
#     kh = (oh + ph) mod sh + sh*i, at most ceil(KH/sh) x ceil(KW/sw) of them,
#     C1 products each, plus the bias add;
#   input gradient (conv2d_forward of dy): C2*KH*KW products;
#   weight gradient (conv2d_backward_weight, x and dy swapped): N*H*W products;
#   bias gradient: N*OH*OW terms.

def _t_out(H, K, s, p, op):
    return (H - 1) * s - 2 * p + K + op


def _cdiv(a, b):
    return -(-a // b)


def check_transpose(oracle, N, C1, H, W, C2, KH, KW, s, p, op, dtype, bias=True, tile=None,
                    w_scale=1.0):
    """conv_transpose2d forward (with or without bias), input, weight and bias
    gradients against torch float64 autograd, through the oracle."""
    s, p, op = _pair(s), _pair(p), _pair(op)
    x = oracle.randn(N, C1, H, W)
    w = oracle.randn(C1, C2, KH, KW, scale=w_scale)
    b = oracle.randn(C2)
    OH, OW = _t_out(H, KH, s[0], p[0], op[0]), _t_out(W, KW, s[1], p[1], op[1])
    dy = oracle.randn(N, C2, OH, OW)
    tx, tw, tb, tdy = _t(x, dtype), _t(w, dtype), _t(b, dtype), _t(dy, dtype)
    kw = dict(stride=s, padding=p, output_padding=op)

    def ref_grads(x, w, b, dy):
        x, w, b = (t.clone().requires_grad_(True) for t in (x, w, b))
        F.conv_transpose2d(x, w, b, **kw).backward(dy)
        return x.grad, w.grad, b.grad

    # forward
    terms = F.conv_transpose2d(tx.abs(), tw.abs(), tb.abs() if bias else None, **kw)
    n = C1 * _cdiv(KH, s[0]) * _cdiv(KW, s[1]) + 1
    inputs = {"x": x, "w": w, "b": b} if bias else {"x": x, "w": w}

    def run_fwd(x, w, y, b=None):
        conv.conv_transpose2d_forward(x, w, b, s, p, op, out=y, tile=tile)

    oracle.check(run_fwd, lambda x, w, b=None: {"y": F.conv_transpose2d(x, w, b, **kw)},
                 inputs, {"y": (N, C2, OH, OW)}, dtype=dtype, tol=_atol(n, dtype, terms))

    # input gradient: autograd's x.grad
    terms = F.conv2d(tdy.abs(), tw.abs(), stride=s, padding=p)
    oracle.check(lambda dy, w, b, dx: conv.conv_transpose2d_backward_input(
                     dy, w, (N, C1, H, W), s, p, op, out=dx, tile=tile),
                 lambda dy, w, b: {"dx": ref_grads(tx, w, b, dy)[0]},
                 {"dy": dy, "w": w, "b": b}, {"dx": (N, C1, H, W)}, dtype=dtype, kind="gradient",
                 tol=_atol(C2 * KH * KW, dtype, terms))

    # weight and bias gradients: autograd's w.grad, b.grad
    terms_w = _grad_weight(tdy.abs(), (C1, C2, KH, KW), tx.abs(), s, p)
    terms_b = tdy.abs().sum(dim=(0, 2, 3))

    def ref_wb(x, dy):
        _, gw, gb = ref_grads(x, tw, tb, dy)
        return {"dw": gw, "db": gb}

    oracle.check(lambda x, dy, dw, db: conv.conv_transpose2d_backward_weight(
                     x, dy, (C1, C2, KH, KW), s, p, op, out=dw, bias_out=db, tile=tile),
                 ref_wb, {"x": x, "dy": dy}, {"dw": (C1, C2, KH, KW), "db": (C2,)}, dtype=dtype,
                 kind="gradient", tol={"dw": _atol(N * H * W, dtype, terms_w),
                                       "db": _atol(N * OH * OW, dtype, terms_b)})


# (N, C1, H, W, C2, KH, KW, stride, padding, output_padding)
TRANSPOSE = [
    (2, 256, 8, 8, 92, 5, 5, 2, 2, 1),   # chairs generator up-conv: 8x8 -> 16x16
    (2, 92, 8, 8, 3, 5, 5, 2, 2, 1),     # chairs RGB layer: C2 < VW, the rows kernel
    (2, 64, 8, 8, 32, 4, 4, 2, 1, 0),    # GRAF-like k4 s2 p1: 8x8 -> 16x16
    (3, 5, 7, 6, 7, 3, 3, 1, 0, 0),      # k3 s1 p0: 9x8
    (2, 7, 5, 4, 17, 2, 2, 3, 1, 2),     # k2 s3 p1 op2: taps miss some phases (zeros)
    (1, 3, 1, 1, 5, 3, 3, 2, 1, 1),      # 1x1 input
    (2, 17, 3, 5, 20, 4, 3, (2, 3), (1, 0), (1, 2)),
]


def _t_id(s):
    return f"{s[1]}to{s[4]}-{s[2]}x{s[3]}-k{s[5]}x{s[6]}-s{s[7]}-p{s[8]}-op{s[9]}"


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", TRANSPOSE, ids=_t_id)
def test_conv_transpose(oracle, shape, dtype):
    check_transpose(oracle, *shape, dtype=dtype, w_scale=0.05 if shape[1] >= 64 else 1.0)


def test_conv_transpose_without_bias(oracle):
    check_transpose(oracle, 2, 20, 5, 6, 18, 5, 5, 2, 2, 1, np.float32, bias=False)
    check_transpose(oracle, 2, 6, 5, 6, 3, 5, 5, 2, 2, 1, np.float64, bias=False)


def test_conv_transpose_tilings(oracle):
    check_transpose(oracle, 2, 37, 4, 5, 50, 5, 5, 2, 2, 1, np.float32, tile=(48, 5, 3))
    check_transpose(oracle, 2, 11, 4, 5, 9, 4, 4, 2, 1, 0, np.float64, tile=(24, 7, 2))


def test_conv_transpose_is_conv2d_input_gradient_and_bias_epilogue(oracle, queue):
    """Without bias the transposed forward is bit-for-bit conv2d_backward_input
    (same kernels, has_bias = 0); zero weights give exactly the bias in both
    input-gradient kernels (C2 >= VW and C2 < VW)."""
    N, C1, H, W, C2 = 2, 6, 4, 5, 20
    dy = oracle.randn(N, C1, H, W)
    w = oracle.randn(C1, C2, 5, 5)
    a = cla.to_device(queue, dy.astype(np.float32))
    wd = cla.to_device(queue, w.astype(np.float32))
    y1 = conv.conv_transpose2d_forward(a, wd, None, 2, 2, 1).get()
    y2 = conv.conv2d_backward_input(a, wd, (N, C2, 8, 10), 2, 2).get()
    assert np.array_equal(y1.view(np.uint32), y2.view(np.uint32))
    b = oracle.randn(C2)
    for c2 in (C2, 3):  # both input-gradient kernels
        oracle.check(lambda x, w, b, y: conv.conv_transpose2d_forward(x, w, b, 2, 2, 1, out=y),
                     lambda x, w, b: {"y": b.view(1, -1, 1, 1).expand(N, c2, 8, 10)},
                     {"x": dy, "w": np.zeros((C1, c2, 5, 5)), "b": b[:c2]},
                     {"y": (N, c2, 8, 10)}, tol=(0.0, 0.0))


def test_conv_transpose_workspace_at_an_offset_and_sizes(queue, oracle):
    x_shape, w_shape = (2, 20, 5, 4), (20, 17, 5, 5)
    need = max(conv.conv_transpose2d_workspace_elements(op, x_shape, w_shape, 2, 2, 1)
               for op in ("forward", "backward_input", "backward_weight"))
    # each size is that of the conv2d op run on the y-shaped input
    assert conv.conv_transpose2d_workspace_elements("forward", x_shape, w_shape, 2, 2, 1) == \
        conv.workspace_elements("backward_input", (2, 17, 10, 8), w_shape, 2, 2)
    assert conv.conv_transpose2d_workspace_elements("backward_input", x_shape, w_shape, 2, 2, 1) == \
        conv.workspace_elements("forward", (2, 17, 10, 8), w_shape, 2, 2)
    whole = cla.empty(queue, (need + 11,), np.float32)
    ws = whole[11:]
    x, w, b = oracle.randn(*x_shape), oracle.randn(*w_shape), oracle.randn(17)
    tx, tw, tb = _t(x, np.float32), _t(w, np.float32), _t(b, np.float32)
    kw = dict(stride=2, padding=2, output_padding=1)
    terms = F.conv_transpose2d(tx.abs(), tw.abs(), tb.abs(), **kw)
    oracle.check(lambda x, w, b, y: conv.conv_transpose2d_forward(x, w, b, 2, 2, 1, out=y,
                                                                  workspace=ws),
                 lambda x, w, b: {"y": F.conv_transpose2d(x, w, b, **kw)},
                 {"x": x, "w": w, "b": b}, {"y": (2, 17, 10, 8)},
                 tol=_atol(20 * 9 + 1, np.float32, terms))


def test_conv_transpose_rejects_bad_arguments(queue):
    x = cla.zeros(queue, (2, 6, 4, 4), np.float32)
    w = cla.zeros(queue, (6, 3, 5, 5), np.float32)
    with pytest.raises(ValueError, match=r"'output_padding' \(2, 2\) must be >= 0 and smaller "
                                         r"than the stride \(2, 2\)"):
        conv.conv_transpose2d_forward(x, w, None, 2, 2, 2)
    with pytest.raises(ValueError, match=r"'output_padding' \(1, 1\).*stride \(1, 1\)"):
        conv.conv_transpose2d_forward(x, w, None, 1, 0, 1)
    with pytest.raises(ValueError, match="'weight' has 5 input channels"):
        conv.conv_transpose2d_forward(x, cla.zeros(queue, (5, 3, 5, 5), np.float32))
    with pytest.raises(ValueError, match=r"output would be empty \(-1 x -1\)"):
        conv.conv_transpose2d_forward(cla.zeros(queue, (1, 6, 1, 1), np.float32), w, None, 1, 3)
    with pytest.raises(ValueError, match=r"'y' has shape \(2, 3, 8, 8\), expected \(2, 3, 8, 7\)"):
        conv.conv_transpose2d_forward(x, w, None, 2, 2, (1, 0),
                                      out=cla.zeros(queue, (2, 3, 8, 8), np.float32))
    with pytest.raises(ValueError, match=r"'bias' has shape \(6,\), expected \(3,\)"):
        conv.conv_transpose2d_forward(x, w, cla.zeros(queue, (6,), np.float32), 2, 2, 1)
    with pytest.raises(TypeError, match="'weight' is float64"):
        conv.conv_transpose2d_forward(x, cla.zeros(queue, (6, 3, 5, 5), np.float64))
    with pytest.raises(ValueError, match=r"'dy' has shape \(2, 3, 7, 7\), expected \(2, 3, 8, 8\)"):
        conv.conv_transpose2d_backward_input(cla.zeros(queue, (2, 3, 7, 7), np.float32), w,
                                             x.shape, 2, 2, 1)
    with pytest.raises(ValueError, match=r"'db' has shape \(6,\), expected \(3,\)"):
        conv.conv_transpose2d_backward_weight(x, cla.zeros(queue, (2, 3, 8, 8), np.float32),
                                              w.shape, 2, 2, 1,
                                              bias_out=cla.zeros(queue, (6,), np.float32))
    with pytest.raises(ValueError, match="'workspace' has 10 elements"):
        conv.conv_transpose2d_forward(x, w, None, 2, 2, 1,
                                      workspace=cla.zeros(queue, (10,), np.float32))
    with pytest.raises(ValueError, match="unknown op 'sideways'"):
        conv.conv_transpose2d_workspace_elements("sideways", x.shape, w.shape)
