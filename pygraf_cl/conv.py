"""Wrappers of kernels/conv.cl (C: host/src/ops/conv.c): 2-D convolution, and
the transposed convolution that runs the same kernels with the roles swapped
(conv_transpose2d_*, end of file).

Layouts as PyTorch: x [N, Cin, H, W], weight [Cout, Cin, KH, KW], y [N, Cout,
OH, OW], OH = (H + 2*ph - KH) // sh + 1; zero padding, no dilation or groups.

Each op packs its operands into a workspace first (zero-padded copies of the
activations, weight panels; see kernels/conv.cl for which op uses which) and
then runs one register-tiled kernel; ``workspace_elements`` says how big the
workspace must be; a call that passes none uses a scratch array kept per
thread and queue (see _scratch_workspace), grown as needed. Outputs that are
not passed come from the input's allocator (pyopencl's convention).
``tile=(tile_m, tile_n, wg_x)`` overrides the compile-time tiling
(benchmarks); None takes the defaults (``default_tile``), which is what
host/src/ops/conv.c uses too: both sides compute the same geometry.
"""
import threading
from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, cached_kernel, round_up

PACK_WG = 64  # local size of the packing kernels (as host/src/ops/conv.c)
TILE_WG = 16  # local size (along dim 1) of the register-tile packing kernels
DEFAULT_WG_X = 4
COLS_WG = 16  # local size (dim 0) of conv2d_pack_cols
MAX_INDEX = 2**32 - 1  # the kernels index with 32-bit unsigned integers

def vector_width(dtype):
    return 8 if np.dtype(dtype) == np.float64 else 16


def default_tile(dtype, lanes):
    """(tile_m, tile_n, wg_x) for an op whose vector lanes run over `lanes`
    channels (Cout for forward and weight gradient, Cin for input gradient):
    up to 4 vectors of channels, no more than needed, and as many pixels as
    keep the accumulators in registers (20 at 64 x 5). As host/src/ops/conv.c."""
    vw = vector_width(dtype)
    vectors = min(4, -(-lanes // vw))
    return vw * vectors, (8, 8, 6, 5)[vectors - 1], DEFAULT_WG_X


def _pair(v, name):
    if isinstance(v, (tuple, list)):
        if len(v) != 2:
            raise ValueError(f"conv2d: '{name}' must be an int or a pair, got {v!r}")
        a, b = int(v[0]), int(v[1])
    else:
        a = b = int(v)
    return a, b


@dataclass(frozen=True)
class Geometry:
    N: int
    Cin: int
    H: int
    W: int
    Cout: int
    KH: int
    KW: int
    sh: int
    sw: int
    ph: int
    pw: int
    OH: int
    OW: int
    tile_m: int
    tile_n: int
    wg_x: int
    vw: int  # vector width of the dtype

    @property
    def dx_rows(self):
        """The input gradient runs with lanes over pixels of a row (few Cin)."""
        return self.Cin < self.vw

    # backward-input, rows mode: dy packed NCHW [N][Cout][OHp][OWq]
    @property
    def col_blocks(self):
        return -(-(-(-self.W // self.sw)) // self.vw)

    @property
    def OWq(self):
        return self.PL + (self.sw - 1 + self.pw) // self.sw + self.col_blocks * self.vw

    # forward / backward-weight packed input [N][Hp][Wp][Cin]
    @property
    def Hp(self):
        return (self.OH - 1) * self.sh + self.KH

    @property
    def Wp(self):
        return (self.OW - 1) * self.sw + self.KW

    # backward-input packed dy [N][OHp][OWp][Cout]
    @property
    def PT(self):
        return max(0, self.KH - 1 - self.ph) // self.sh

    @property
    def PL(self):
        return max(0, self.KW - 1 - self.pw) // self.sw

    @property
    def OHp(self):
        return self.PT + max(self.OH, (self.H - 1 + self.ph) // self.sh + 1)

    @property
    def OWp(self):
        return self.PL + max(self.OW, (self.W - 1 + self.pw) // self.sw + 1)

    @property
    def cout_blocks(self):
        return -(-self.Cout // self.tile_m)

    @property
    def cin_blocks(self):
        return -(-self.Cin // self.tile_m)

    @property
    def cin_padded(self):
        return self.cin_blocks * self.tile_m

    # weight gradient: patch-matrix columns, k = (ci, kh, kw) padded to tile_m
    @property
    def Kp(self):
        return -(-(self.Cin * self.KH * self.KW) // self.tile_m) * self.tile_m

    def parts(self, op):
        """Element counts of the workspace parts, in order."""
        t = self.tile_m
        if op == "forward":
            return (self.N * self.Hp * self.Wp * self.Cin,
                    self.cout_blocks * self.KH * self.KW * self.Cin * t)
        if op == "backward_input":
            if self.dx_rows:  # padded NCHW dy only; the weight is read as it is
                return (self.N * self.Cout * self.OHp * self.OWq, 0)
            return (self.N * self.OHp * self.OWp * self.Cout,
                    self.cin_blocks * self.KH * self.KW * self.Cout * t)
        if op == "backward_weight":  # the patch matrix [Kp / tile_m][P][tile_m]; dy as it is
            return (self.N * self.OH * self.OW * self.Kp, 0)
        raise ValueError(f"conv2d: unknown op '{op}'")

    def options(self, dtype):
        return BuildOptions(dtype=dtype, wg_x=self.wg_x, tile_m=self.tile_m, tile_n=self.tile_n)


OPS = ("forward", "backward_input", "backward_weight")


def geometry(x_shape, w_shape, stride=1, padding=0, dtype=np.float32, tile=None, op="forward"):
    """Checks shapes and returns the Geometry of `op` (raises ValueError naming
    the argument). tile None: default_tile for the op's lane channels."""
    if op not in OPS:
        raise ValueError(f"conv2d: unknown op '{op}', expected one of {OPS}")
    if len(x_shape) != 4:
        raise ValueError(f"conv2d: 'x' must be 4-D [N, Cin, H, W], is {len(x_shape)}-D")
    if len(w_shape) != 4:
        raise ValueError(f"conv2d: 'weight' must be 4-D [Cout, Cin, KH, KW], is {len(w_shape)}-D")
    N, Cin, H, W = (int(v) for v in x_shape)
    Cout, Cin_w, KH, KW = (int(v) for v in w_shape)
    if Cin_w != Cin:
        raise ValueError(f"conv2d: 'weight' has {Cin_w} input channels, 'x' has {Cin}")
    if min(N, Cin, H, W, Cout, KH, KW) < 1:
        raise ValueError(f"conv2d: empty shape x {tuple(x_shape)}, weight {tuple(w_shape)}")
    sh, sw = _pair(stride, "stride")
    ph, pw = _pair(padding, "padding")
    if sh < 1 or sw < 1:
        raise ValueError(f"conv2d: 'stride' must be >= 1, got {(sh, sw)}")
    if ph < 0 or pw < 0:
        raise ValueError(f"conv2d: 'padding' must be >= 0, got {(ph, pw)}")
    if H + 2 * ph < KH or W + 2 * pw < KW:
        raise ValueError(f"conv2d: kernel {KH}x{KW} larger than the padded input "
                         f"{H + 2 * ph}x{W + 2 * pw}")
    vw = vector_width(dtype)
    lanes = {"forward": Cout, "backward_input": Cin, "backward_weight": Cin * KH * KW}[op]
    if tile is None:
        tm, tn, wg = default_tile(dtype, lanes)
        if op == "forward" and Cin * KH * KW < 128 and tm > 2 * vw:
            tm, tn = 2 * vw, 8  # a short reduction: more, smaller tiles (measured on 3->128)
        if op == "backward_input" and Cin < vw:  # rows mode: 4 rows x min(Cin, 8) channels
            tm, tn = 4 * vw, min(Cin, 8)
    else:
        tm, tn, wg = tile
    if tm < vw or tm % vw or tm > 64 or not 1 <= tn <= 64 or not 1 <= wg <= 1024:
        raise ValueError(f"conv2d: tile {(tm, tn, wg)}: tile_m must be a multiple of {vw} "
                         f"up to 64, tile_n 1..64, wg_x 1..1024")
    g = Geometry(N, Cin, H, W, Cout, KH, KW, sh, sw, ph, pw,
                 (H + 2 * ph - KH) // sh + 1, (W + 2 * pw - KW) // sw + 1, tm, tn, wg, vw)
    for o in OPS:
        if sum(g.parts(o)) > MAX_INDEX:
            raise ValueError(f"conv2d: shapes too large for 32-bit indexing ({o} workspace)")
    if N * max(Cin * H * W, Cout * g.OH * g.OW) > MAX_INDEX or Cout * Cin * KH * KW > MAX_INDEX:
        raise ValueError("conv2d: shapes too large for 32-bit indexing")
    return g


def workspace_elements(op, x_shape, w_shape, stride=1, padding=0, dtype=np.float32, tile=None):
    """Elements (of the op's dtype) the workspace of `op` needs:
    op is "forward", "backward_input" or "backward_weight"."""
    return sum(geometry(x_shape, w_shape, stride, padding, dtype, tile, op).parts(op))


def _check(arr, name, shape, dtype):
    if arr.dtype != dtype:
        raise TypeError(f"conv2d: '{name}' is {arr.dtype}, expected {dtype}")
    if tuple(arr.shape) != tuple(shape):
        raise ValueError(f"conv2d: '{name}' has shape {tuple(arr.shape)}, expected {tuple(shape)}")


def _dtype(x):
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"conv2d: 'x' must be float32 or float64, is {x.dtype}")
    return x.dtype


_scratch = threading.local()  # per thread: {queue.int_ptr: (queue, array)}


def _scratch_workspace(queue, need, dtype):
    """The workspace of a call that passed none: one array per (thread,
    in-order queue), grown to the largest need and reused. Safe because
    every op enqueues its packing and compute kernels on this queue, which
    runs them in order, and no two threads share the array; it saves an
    allocation and its first-touch page faults per call (~0.1-0.3 ms at
    GRAF's layers, measured). Out-of-order queues get a fresh array."""
    if queue.properties & cl.command_queue_properties.OUT_OF_ORDER_EXEC_MODE_ENABLE:
        return cla.empty(queue, (need,), dtype)
    table = getattr(_scratch, "table", None)
    if table is None:
        table = _scratch.table = {}
    key = (queue.int_ptr, np.dtype(dtype).str)
    entry = table.get(key)
    if entry is None or entry[1].size < need:
        if entry is None and len(table) >= 4:  # holds its queue alive: keep few
            table.clear()
        entry = table[key] = (queue, cla.empty(queue, (need,), dtype))
    return entry[1]


def _workspace(queue, g, op, dtype, workspace):
    need = sum(g.parts(op))
    if workspace is None:
        return _scratch_workspace(queue, max(need, 1), dtype)
    if workspace.dtype != dtype:
        raise TypeError(f"conv2d: 'workspace' is {workspace.dtype}, expected {dtype}")
    if workspace.size < need:
        raise ValueError(f"conv2d: 'workspace' has {workspace.size} elements, {op} needs {need}")
    return workspace


def _parts(ws, g, op):
    """(buffer, element offset) of each workspace part."""
    buf, off = buffer_and_offset(ws, "workspace")
    out, start = [], int(off)
    for n in g.parts(op):
        out.append((buf, np.uint64(start)))
        start += n
    return out


def _u(*vals):
    return [np.uint32(v) for v in vals]


def _pack_nhwc(queue, opts, src, C, H, W, Hp, Wp, Cp, pt, pl, N, dst):
    """NCHW src -> zero-padded NHWC dst [N][Hp][Wp][Cp]. Through register
    tiles when there are at least a vector's worth of channels, then the zero
    border / padding channels filled by a second kernel if there are any."""
    vw = 8 if np.dtype(opts.dtype) == np.float64 else 16
    if C < vw:
        pixels = N * Hp * Wp
        k = cached_kernel(queue.context, "conv", "conv2d_pack_nhwc", opts)
        k(queue, (round_up(pixels, PACK_WG),), (PACK_WG,), *_u(pixels, C, H, W, Hp, Wp, Cp, pt, pl),
          *src, *dst)
        return
    k = cached_kernel(queue.context, "conv", "conv2d_pack_nhwc_tiles", opts)
    k(queue, (-(-C // vw), round_up(-(-(H * W) // vw), TILE_WG), N), (1, TILE_WG, 1),
      *_u(C, H, W, Hp, Wp, Cp, pt, pl), *src, *dst)
    if (Hp, Wp, Cp, pt, pl) != (H, W, C, 0, 0):
        pixels = N * Hp * Wp
        k = cached_kernel(queue.context, "conv", "conv2d_pack_nhwc_fill", opts)
        k(queue, (round_up(pixels, PACK_WG),), (PACK_WG,), *_u(pixels, C, H, W, Hp, Wp, Cp, pt, pl),
          *dst)


def _pack_weight(queue, opts, name, w, g, lanes_padded, others, dst):
    """A weight panel: work-items of CONV_VW lanes x one other channel, the
    work-group along dim 1 (PoCL then does not try to vectorise the kernel's
    vector code across work-items)."""
    k = cached_kernel(queue.context, "conv", name, opts)
    k(queue, (lanes_padded // g.vw, round_up(others, PACK_WG)), (1, PACK_WG),
      *_u(g.Cout, g.Cin, g.KH, g.KW, lanes_padded), *buffer_and_offset(w, "weight"), *dst)


def conv2d_forward(x, weight, bias=None, stride=1, padding=0, out=None, workspace=None, tile=None):
    """y = conv2d(x, weight, bias) as torch.nn.functional.conv2d (bias optional)."""
    dtype = _dtype(x)
    g = geometry(x.shape, weight.shape, stride, padding, dtype, tile, "forward")
    _check(weight, "weight", (g.Cout, g.Cin, g.KH, g.KW), dtype)
    if bias is not None:
        _check(bias, "bias", (g.Cout,), dtype)
    if out is None:
        out = cla.empty(x.queue, (g.N, g.Cout, g.OH, g.OW), dtype, allocator=x.allocator)
    _check(out, "y", (g.N, g.Cout, g.OH, g.OW), dtype)
    q, opts = x.queue, g.options(dtype)
    ws = _workspace(q, g, "forward", dtype, workspace)
    xp, wp = _parts(ws, g, "forward")
    _pack_nhwc(q, opts, buffer_and_offset(x, "x"), g.Cin, g.H, g.W, g.Hp, g.Wp, g.Cin, g.ph, g.pw,
               g.N, xp)
    _pack_weight(q, opts, "conv2d_pack_weight_forward", weight, g, g.cout_blocks * g.tile_m, g.Cin,
                 wp)
    k = cached_kernel(q.context, "conv", "conv2d_forward", opts)
    P = g.N * g.OH * g.OW
    gx = round_up(-(-P // g.tile_n), g.wg_x)
    b = buffer_and_offset(bias, "bias") if bias is not None else (None, np.uint64(0))
    k(q, (gx, g.cout_blocks), (g.wg_x, 1),
      *_u(g.N, g.Cin, g.Hp, g.Wp, g.Cout, g.OH, g.OW, g.KH, g.KW, g.sh, g.sw, bias is not None),
      *xp, *wp, *b, *buffer_and_offset(out, "y"))
    return out


def conv2d_backward_input(dy, weight, x_shape, stride=1, padding=0, out=None, workspace=None,
                          tile=None):
    """dx = ∂L/∂x given dy = ∂L/∂y, as torch.nn.grad.conv2d_input."""
    return _backward_input(dy, weight, x_shape, stride, padding, out, workspace, tile)


def _backward_input(dy, weight, x_shape, stride, padding, out, workspace, tile, bias=None,
                    names=("dy", "dx")):
    """conv2d_backward_input, plus bias [Cin] added in the kernel's store
    (conv_transpose2d_forward's epilogue); `names` name dy and dx in errors."""
    dtype = _dtype(dy)
    g = geometry(x_shape, weight.shape, stride, padding, dtype, tile, "backward_input")
    _check(weight, "weight", (g.Cout, g.Cin, g.KH, g.KW), dtype)
    _check(dy, names[0], (g.N, g.Cout, g.OH, g.OW), dtype)
    if bias is not None:
        _check(bias, "bias", (g.Cin,), dtype)
    if out is None:
        out = cla.empty(dy.queue, (g.N, g.Cin, g.H, g.W), dtype, allocator=dy.allocator)
    _check(out, names[1], (g.N, g.Cin, g.H, g.W), dtype)
    b = buffer_and_offset(bias, "bias") if bias is not None else (None, np.uint64(0))
    q, opts = dy.queue, g.options(dtype)
    ws = _workspace(q, g, "backward_input", dtype, workspace)
    dyp, wd = _parts(ws, g, "backward_input")
    if g.dx_rows:
        rows = g.N * g.Cout * g.OHp
        kp = cached_kernel(q.context, "conv", "conv2d_pack_nchw", opts)
        kp(q, (round_up(rows, PACK_WG),), (PACK_WG,), *_u(rows, g.OH, g.OW, g.OHp, g.OWq, g.PT, g.PL),
           *buffer_and_offset(dy, "dy"), *dyp)
        hc = -(-g.H // g.sh)
        nrb = -(-hc // (g.tile_m // g.vw))
        total = g.sh * g.sw * g.N * nrb * g.col_blocks
        k = cached_kernel(q.context, "conv", "conv2d_backward_input_rows", opts)
        k(q, (round_up(total, g.wg_x), -(-g.Cin // g.tile_n)), (g.wg_x, 1),
          *_u(g.N, g.Cin, g.H, g.W, g.Cout, g.OHp, g.OWq, g.KH, g.KW, g.sh, g.sw, g.ph, g.pw,
              g.PT, g.PL, hc, nrb, g.col_blocks, bias is not None),
          *dyp, *buffer_and_offset(weight, "weight"), *b, *buffer_and_offset(out, "dx"))
        return out
    _pack_nhwc(q, opts, buffer_and_offset(dy, "dy"), g.Cout, g.OH, g.OW, g.OHp, g.OWp, g.Cout,
               g.PT, g.PL, g.N, dyp)
    _pack_weight(q, opts, "conv2d_pack_weight_backward_input", weight, g, g.cin_padded, g.Cout,
                 wd)
    hc, wc = -(-g.H // g.sh), -(-g.W // g.sw)
    nqb = -(-(g.N * hc * wc) // g.tile_n)  # tiles of tile_n pixels per phase class
    k = cached_kernel(q.context, "conv", "conv2d_backward_input", opts)
    k(q, (round_up(g.sh * g.sw * nqb, g.wg_x), g.cin_blocks), (g.wg_x, 1),
      *_u(g.N, g.Cin, g.H, g.W, g.Cout, g.OHp, g.OWp, g.KH, g.KW, g.sh, g.sw, g.ph, g.pw,
          g.PT, g.PL, hc, wc, nqb, bias is not None),
      *dyp, *wd, *b, *buffer_and_offset(out, "dx"))
    return out


def conv2d_backward_weight(x, dy, w_shape, stride=1, padding=0, out=None, bias_out=None,
                           workspace=None, tile=None):
    """dw = ∂L/∂weight (and db = ∂L/∂bias into bias_out when given), as
    torch.nn.grad.conv2d_weight. Returns dw."""
    return _backward_weight(x, dy, w_shape, stride, padding, out, bias_out, dy, workspace, tile)


def _backward_weight(x, dy, w_shape, stride, padding, out, bias_out, bias_of, workspace, tile,
                     names=("x", "dy")):
    """conv2d_backward_weight; bias_out = the sum of bias_of [N, C, H, W] over
    n and pixels (dy for conv2d, the other operand for the transposed op)."""
    dtype = _dtype(x)
    g = geometry(x.shape, w_shape, stride, padding, dtype, tile, "backward_weight")
    _check(dy, names[1], (g.N, g.Cout, g.OH, g.OW), dtype)
    if out is None:
        out = cla.empty(x.queue, (g.Cout, g.Cin, g.KH, g.KW), dtype, allocator=x.allocator)
    _check(out, "dw", (g.Cout, g.Cin, g.KH, g.KW), dtype)
    if bias_out is not None:
        _check(bias_out, "db", (bias_of.shape[1],), dtype)
    q, opts = x.queue, g.options(dtype)
    ws = _workspace(q, g, "backward_weight", dtype, workspace)
    cols, _ = _parts(ws, g, "backward_weight")
    taps = g.KH * g.KW
    kp = cached_kernel(q.context, "conv", "conv2d_pack_cols", opts)
    kp(q, (round_up(-(-g.Kp // taps), COLS_WG), g.N * g.OH), (COLS_WG, 1),
       *_u(g.N, g.Cin, g.H, g.W, g.OH, g.OW, g.KH, g.KW, g.sh, g.sw, g.ph, g.pw, g.Kp),
       *buffer_and_offset(x, "x"), *cols)
    k = cached_kernel(q.context, "conv", "conv2d_backward_weight", opts)
    k(q, (round_up(-(-g.Cout // g.tile_n), g.wg_x), g.Kp // g.tile_m), (g.wg_x, 1),
      *_u(g.N, g.Cout, g.OH * g.OW, g.Cin * taps, g.Kp), *cols, *buffer_and_offset(dy, "dy"),
      *buffer_and_offset(out, "dw"))
    if bias_out is not None:
        kb = cached_kernel(q.context, "conv", "conv2d_backward_bias", opts)
        Nb, Cb, Hb, Wb = bias_of.shape
        kb(q, (round_up(Cb, PACK_WG),), (PACK_WG,), *_u(Nb, Cb, Hb * Wb),
           *buffer_and_offset(bias_of, "dy"), *buffer_and_offset(bias_out, "db"))
    return out


# ------------------------------------------------------------ conv transpose
# torch.nn.functional.conv_transpose2d (no dilation or groups): x [N, C1, H, W],
# weight [C1, C2, KH, KW], y [N, C2, OH, OW], OH = (H-1)*sh - 2*ph + KH + oph.
# No kernels of their own (host/include/graf_cl/conv.h): they run the conv2d
# ops with the roles swapped, for the convolution of a y-shaped input with the
# same weight (Cout = C1, Cin = C2), whose output is H x W for output_padding <
# stride: forward = conv2d_backward_input (bias added in its store), input
# gradient = conv2d_forward, weight gradient = conv2d_backward_weight(x=dy, dy=x).
_T = "conv_transpose2d"
_T_RUNS = {"forward": "backward_input", "backward_input": "forward",
           "backward_weight": "backward_weight"}


def transpose_output_shape(x_shape, w_shape, stride=1, padding=0, output_padding=0):
    """y's shape [N, C2, OH, OW]; checks the arguments (ValueError naming the value)."""
    if len(x_shape) != 4:
        raise ValueError(f"{_T}: 'x' must be 4-D [N, C1, H, W], is {len(x_shape)}-D")
    if len(w_shape) != 4:
        raise ValueError(f"{_T}: 'weight' must be 4-D [C1, C2, KH, KW], is {len(w_shape)}-D")
    N, C1, H, W = (int(v) for v in x_shape)
    C1w, C2, KH, KW = (int(v) for v in w_shape)
    if min(N, C1, H, W, C1w, C2, KH, KW) < 1:
        raise ValueError(f"{_T}: empty shape x {tuple(x_shape)}, weight {tuple(w_shape)}")
    if C1w != C1:
        raise ValueError(f"{_T}: 'weight' has {C1w} input channels (dim 0), 'x' has {C1}")
    sh, sw = _pair(stride, "stride")
    ph, pw = _pair(padding, "padding")
    oph, opw = _pair(output_padding, "output_padding")
    if sh < 1 or sw < 1:
        raise ValueError(f"{_T}: 'stride' must be >= 1, got {(sh, sw)}")
    if ph < 0 or pw < 0:
        raise ValueError(f"{_T}: 'padding' must be >= 0, got {(ph, pw)}")
    if oph < 0 or opw < 0 or oph >= sh or opw >= sw:
        raise ValueError(f"{_T}: 'output_padding' {(oph, opw)} must be >= 0 and smaller than "
                         f"the stride {(sh, sw)}")
    OH, OW = (H - 1) * sh - 2 * ph + KH + oph, (W - 1) * sw - 2 * pw + KW + opw
    if OH < 1 or OW < 1:
        raise ValueError(f"{_T}: output would be empty ({OH} x {OW}) with padding {(ph, pw)}")
    return N, C2, OH, OW


def conv_transpose2d_workspace_elements(op, x_shape, w_shape, stride=1, padding=0,
                                        output_padding=0, dtype=np.float32, tile=None):
    """Elements the transposed op `op` ("forward", "backward_input",
    "backward_weight") needs: those of the conv2d op it runs."""
    if op not in _T_RUNS:
        raise ValueError(f"{_T}: unknown op '{op}', expected one of {OPS}")
    y_shape = transpose_output_shape(x_shape, w_shape, stride, padding, output_padding)
    return workspace_elements(_T_RUNS[op], y_shape, w_shape, stride, padding, dtype, tile)


def _t_check(arr, name, shape, dtype):
    if arr.dtype != dtype:
        raise TypeError(f"{_T}: '{name}' is {arr.dtype}, expected {dtype}")
    if tuple(arr.shape) != tuple(shape):
        raise ValueError(f"{_T}: '{name}' has shape {tuple(arr.shape)}, expected {tuple(shape)}")


def conv_transpose2d_forward(x, weight, bias=None, stride=1, padding=0, output_padding=0,
                             out=None, workspace=None, tile=None):
    """y = conv_transpose2d(x, weight, bias) as torch.nn.functional.conv_transpose2d."""
    dtype = _dtype(x)
    y_shape = transpose_output_shape(x.shape, weight.shape, stride, padding, output_padding)
    _t_check(weight, "weight", weight.shape, dtype)
    if bias is not None:
        _t_check(bias, "bias", (y_shape[1],), dtype)
    if out is not None:
        _t_check(out, "y", y_shape, dtype)
    return _backward_input(x, weight, y_shape, stride, padding, out, workspace, tile, bias,
                           names=("x", "y"))


def conv_transpose2d_backward_input(dy, weight, x_shape, stride=1, padding=0, output_padding=0,
                                    out=None, workspace=None, tile=None):
    """dx = ∂L/∂x [N, C1, H, W] given dy = ∂L/∂y: conv2d_forward(dy, weight)."""
    dtype = _dtype(dy)
    y_shape = transpose_output_shape(x_shape, weight.shape, stride, padding, output_padding)
    _t_check(weight, "weight", weight.shape, dtype)
    _t_check(dy, "dy", y_shape, dtype)
    if out is not None:
        _t_check(out, "dx", tuple(x_shape), dtype)
    return conv2d_forward(dy, weight, None, stride, padding, out=out, workspace=workspace,
                          tile=tile)


def conv_transpose2d_backward_weight(x, dy, w_shape, stride=1, padding=0, output_padding=0,
                                     out=None, bias_out=None, workspace=None, tile=None):
    """dw = ∂L/∂weight [C1, C2, KH, KW] (and db = ∂L/∂bias [C2], the sum of dy
    over n and pixels, into bias_out when given): conv2d_backward_weight with
    x and dy swapped. Returns dw."""
    dtype = _dtype(x)
    y_shape = transpose_output_shape(x.shape, w_shape, stride, padding, output_padding)
    _t_check(dy, "dy", y_shape, dtype)
    if out is not None:
        _t_check(out, "dw", tuple(w_shape), dtype)
    if bias_out is not None:
        _t_check(bias_out, "db", (y_shape[1],), dtype)
    return _backward_weight(dy, x, w_shape, stride, padding, out, bias_out, dy, workspace, tile,
                            names=("dy", "x"))
