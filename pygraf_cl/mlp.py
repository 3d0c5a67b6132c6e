"""Wrappers of kernels/mlp.cl (C: host/src/ops/mlp.c), and GRAF's conditional
radiance field assembled from them (:class:`ConditionalRadianceField`).

Matrices are 2-D ``pyopencl.array.Array`` whose rows are contiguous; the row
stride may exceed the width, so column slices of a wider array (``a[:, 3:7]``)
are valid operands and outputs. Weights ``w`` are in PyTorch layout [out, in];
the forward takes the transposed ``wt`` [in, out] (``linear_transpose``).
Semantics, layouts and determinism are documented in graf_cl/mlp.h.
"""
from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from .options import BuildOptions
from .program import get_kernel, round_up
from .tuning import OPS, LinearTuning, default_tuning, device_tuning, row_for  # noqa: F401

CHUNK_ROWS = 4096     # GRAF_LINEAR_CHUNK_ROWS
BIAS_SEG_ROWS = 1024  # as host/src/ops/mlp.c
HELPER_WG = 64

ACCUMULATE, RELU, BIAS, IMG_BIAS, MASK_OUT = 1, 2, 4, 8, 16  # kernel flag bits

_u64, _u32 = np.uint64, np.uint32


def _resolve(op, queue, dtype, cols, tuning):
    t = device_tuning(queue.device, op, dtype, cols)
    if tuning is not None:
        t = LinearTuning(tuning.tile_m or t.tile_m, tuning.tile_n or t.tile_n,
                         tuning.wg_x or t.wg_x, tuning.wg_y or t.wg_y)
    if not (0 < t.tile_m <= 64 and 0 < t.tile_n <= 64):
        raise ValueError(f"tuning: tile {t.tile_m}x{t.tile_n} must be within 1..64")
    return t, BuildOptions(dtype=dtype, tile_m=t.tile_m, tile_n=t.tile_n, wg_x=t.wg_x, wg_y=t.wg_y)


def _mat(a, name, dtype=None):
    """(buffer, element offset, leading dimension) of a row-contiguous 2-D array."""
    if not isinstance(a, cla.Array):
        raise TypeError(f"'{name}' must be a pyopencl array, is {type(a).__name__}")
    if a.ndim != 2:
        raise ValueError(f"'{name}' must be 2-D, is {a.ndim}-D")
    if a.dtype not in (np.float32, np.float64):
        raise TypeError(f"'{name}' must be float32 or float64, is {a.dtype}")
    if dtype is not None and a.dtype != dtype:
        raise TypeError(f"'{name}' is {a.dtype}, the input is {np.dtype(dtype)}")
    item = a.dtype.itemsize
    rows, cols = a.shape
    if cols > 1 and a.strides[1] != item:
        raise ValueError(f"'{name}' rows must be contiguous (column stride {a.strides[1]} bytes)")
    if a.strides[0] % item or a.offset % item:
        raise ValueError(f"'{name}': strides/offset are not multiples of the element size")
    ld = a.strides[0] // item
    if rows > 1 and ld < cols:
        raise ValueError(f"'{name}': row stride {ld} is less than its {cols} columns")
    if a.size and a.base_data is None:
        raise ValueError(f"'{name}' has no device buffer")
    return a.base_data, _u64(a.offset // item), _u64(max(ld, cols))


def _vec(a, name, n, dtype):
    if not isinstance(a, cla.Array):
        raise TypeError(f"'{name}' must be a pyopencl array")
    if a.dtype != dtype:
        raise TypeError(f"'{name}' is {a.dtype}, the input is {np.dtype(dtype)}")
    if a.size != n:
        raise ValueError(f"'{name}' has {a.size} elements, needs {n}")
    if not a.flags.c_contiguous:
        raise ValueError(f"'{name}' must be contiguous")
    return a.base_data, _u64(a.offset // a.dtype.itemsize)


def _shape(a, name, rows, cols):
    if tuple(a.shape) != (rows, cols):
        raise ValueError(f"'{name}' is {list(a.shape)}, needs [{rows}, {cols}]")


_NULL = (None, _u64(0), _u64(0))


def _launch_tiled(k, queue, t, rows, cols, depth, args):
    gx = round_up(-(-cols // t.tile_n), t.wg_x)
    gy = round_up(-(-rows // t.tile_m), t.wg_y)
    if gx and gy and depth:
        k(queue, (gx, gy, depth), (t.wg_x, t.wg_y, 1), *args)


def _launch_2d(k, queue, d0, d1, args):
    if d0 and d1:
        k(queue, (round_up(d0, HELPER_WG), d1), (HELPER_WG, 1), *args)


def linear_transpose(w, out=None):
    """wt [K, N] = w [N, K]ᵀ."""
    N, K = w.shape if w.ndim == 2 else (0, 0)
    wb = _mat(w, "w")
    if out is None:
        out = cla.empty(w.queue, (K, N), w.dtype)
    _shape(out, "wt", K, N)
    ob = _mat(out, "wt", w.dtype)
    k = get_kernel(w.context, "mlp", "linear_transpose", BuildOptions(dtype=w.dtype))
    _launch_2d(k, w.queue, N, K, (_u64(N), _u64(K), *wb, *ob))
    return out


def linear_forward(x, wt, b=None, img_bias=None, rows_per_image=None, relu=False,
                   accumulate=False, out=None, tuning=None):
    """out[m, n] = act(prev + Σ_k x[m, k]·wt[k, n] + b[n] + img_bias[m // rows_per_image, n]).

    prev is out's contents with accumulate=True, else 0; act = ReLU of the whole
    sum when relu=True. x [M, K], wt [K, N], b [N] or None, img_bias [B, N] or None.
    """
    xb = _mat(x, "x")
    M, K = x.shape
    wb = _mat(wt, "wt", x.dtype)
    if wt.shape[0] != K:
        raise ValueError(f"'wt' is {list(wt.shape)}, needs [{K}, N] for x of {K} columns")
    N = wt.shape[1]
    if out is None:
        if accumulate:
            raise ValueError("accumulate=True needs out=")
        out = cla.empty(x.queue, (M, N), x.dtype)
    _shape(out, "y", M, N)
    yb = _mat(out, "y", x.dtype)
    flags = (ACCUMULATE if accumulate else 0) | (RELU if relu else 0)
    bb = (None, _u64(0))
    if b is not None:
        bb = _vec(b, "b", N, x.dtype)
        flags |= BIAS
    ib, rpi = _NULL, 1
    if img_bias is not None:
        if not rows_per_image or rows_per_image < 1:
            raise ValueError("rows_per_image must be >= 1 with img_bias")
        ib = _mat(img_bias, "img_bias", x.dtype)
        need = -(-M // rows_per_image)
        if img_bias.shape[1] != N or img_bias.shape[0] < need:
            raise ValueError(f"'img_bias' is {list(img_bias.shape)}, needs [>= {need}, {N}]")
        flags |= IMG_BIAS
        rpi = rows_per_image
    t, o = _resolve("forward", x.queue, x.dtype, N, tuning)
    k = get_kernel(x.context, "mlp", "linear_forward", o)
    _launch_tiled(k, x.queue, t, M, N, 1,
                  (_u64(M), _u64(N), _u64(K), _u32(flags), *xb, *wb, *bb, *ib, _u64(rpi), *yb))
    return out


def linear_backward_input(dy, w, y=None, x_mask=None, relu=False, accumulate=False, out=None,
                          tuning=None):
    """out[m, k] = mask·(prev + Σ_n G[m, n]·w[n, k]).

    G = dy, or dy where y > 0 with relu=True (y: the layer's forward output).
    mask = 1[x_mask > 0] when x_mask is given (the layer's input, itself a ReLU
    output: out is then that layer's G). prev = out's contents with accumulate.
    """
    db_ = _mat(dy, "dy")
    M, N = dy.shape
    wb = _mat(w, "w", dy.dtype)
    if w.shape[0] != N:
        raise ValueError(f"'w' is {list(w.shape)}, needs [{N}, K] for dy of {N} columns")
    K = w.shape[1]
    if out is None:
        if accumulate:
            raise ValueError("accumulate=True needs out=")
        out = cla.empty(dy.queue, (M, K), dy.dtype)
    _shape(out, "dx", M, K)
    ob = _mat(out, "dx", dy.dtype)
    flags = ACCUMULATE if accumulate else 0
    yb = _NULL
    if relu:
        if y is None:
            raise ValueError("relu=True needs y (the forward output)")
        _shape(y, "y", M, N)
        yb = _mat(y, "y", dy.dtype)
        flags |= RELU
    mb = _NULL
    if x_mask is not None:
        _shape(x_mask, "x_mask", M, K)
        mb = _mat(x_mask, "x_mask", dy.dtype)
        flags |= MASK_OUT
    t, o = _resolve("backward_input", dy.queue, dy.dtype, K, tuning)
    k = get_kernel(dy.context, "mlp", "linear_backward_input", o)
    _launch_tiled(k, dy.queue, t, M, K, 1,
                  (_u64(M), _u64(N), _u64(K), _u32(flags), *db_, *yb, *wb, *mb, *ob))
    return out


def _bias_layout(M, rows_per_image):
    r = M if not rows_per_image or rows_per_image > M else rows_per_image
    r = max(r, 1)
    return r, -(-M // r), -(-r // BIAS_SEG_ROWS)


def linear_backward_weight_scratch_elements(M, N, K, rows_per_image=0):
    _, images, segs = _bias_layout(M, rows_per_image)
    chunks = max(1, -(-M // CHUNK_ROWS))
    return max(chunks * K * N, images * segs * N, 1)


def linear_backward_weight(dy, x=None, y=None, relu=False, dw=None, db=None, d_img_bias=None,
                           rows_per_image=0, accumulate=False, scratch=None, tuning=None,
                           outputs=None):
    """Parameter gradients, G as in linear_backward_input:
    dw [N, K] = Gᵀ·x, db [N] = Σ_m G, d_img_bias [B, N] = per-image sums of G
    (B = ceil(M / rows_per_image); rows_per_image=0: one image).

    outputs: names to compute among "dw", "db", "d_img_bias" (default: those
    passed in, or ("dw", "db") when none is). Missing arrays are allocated.
    Returns (dw, db, d_img_bias), None for those not computed.
    """
    dyb = _mat(dy, "dy")
    M, N = dy.shape
    dt = dy.dtype
    given = {"dw": dw, "db": db, "d_img_bias": d_img_bias}
    if outputs is None:
        outputs = [n for n, v in given.items() if v is not None] or ["dw", "db"]
    unknown = set(outputs) - set(given)
    if unknown:
        raise ValueError(f"unknown outputs {sorted(unknown)}")
    if accumulate and any(given[n] is None for n in outputs):
        raise ValueError("accumulate=True needs every output passed in")
    rpi, images, segs = _bias_layout(M, rows_per_image)
    K = 0
    if "dw" in outputs:
        if x is None:
            raise ValueError("dw needs x")
        xb = _mat(x, "x", dt)
        if x.shape[0] != M:
            raise ValueError(f"'x' has {x.shape[0]} rows, 'dy' {M}")
        K = x.shape[1]
        if dw is None:
            dw = cla.empty(dy.queue, (N, K), dt)
        _shape(dw, "dw", N, K)
        dwb = _mat(dw, "dw", dt)
    else:
        dw = None
    if "db" in outputs:
        if db is None:
            db = cla.empty(dy.queue, (N,), dt)
        dbb = _vec(db, "db", N, dt)
    else:
        db, dbb = None, (None, _u64(0))
    if "d_img_bias" in outputs:
        if d_img_bias is None:
            d_img_bias = cla.empty(dy.queue, (images, N), dt)
        if M:
            _shape(d_img_bias, "d_img_bias", images, N)
        dib = _mat(d_img_bias, "d_img_bias", dt)
    else:
        d_img_bias, dib = None, _NULL
    yb = _NULL
    if relu:
        if y is None:
            raise ValueError("relu=True needs y (the forward output)")
        _shape(y, "y", M, N)
        yb = _mat(y, "y", dt)
    need = linear_backward_weight_scratch_elements(M, N, K, rows_per_image)
    if scratch is None:
        scratch = cla.empty(dy.queue, (need,), dt)
    if scratch.size < need or scratch.dtype != dt or not scratch.flags.c_contiguous:
        raise ValueError(f"'scratch' needs {need} contiguous {np.dtype(dt).name} elements")
    sb = (scratch.base_data, _u64(scratch.offset // scratch.dtype.itemsize))
    q = dy.queue
    acc = ACCUMULATE if accumulate else 0
    rl = RELU if relu else 0

    if dw is not None:
        t, o = _resolve("backward_weight", q, dt, N, tuning)
        chunks = max(1, -(-M // CHUNK_ROWS))
        k = get_kernel(dy.context, "mlp", "linear_backward_weight", o)
        _launch_tiled(k, q, t, K, N, chunks, (_u64(M), _u64(N), _u64(K), _u32(rl), _u64(CHUNK_ROWS),
                                              *xb, *dyb, *yb, *sb))
        k = get_kernel(dy.context, "mlp", "linear_backward_weight_reduce", o)
        _launch_2d(k, q, K, N, (_u64(N), _u64(K), _u64(chunks), _u32(acc), *sb, *dwb))
    if db is not None or d_img_bias is not None:
        o = BuildOptions(dtype=dt)
        k = get_kernel(dy.context, "mlp", "linear_bias_grad_partial", o)
        bias_vw = 8 if dt == np.float64 else 16  # MLP_VMAX: columns per work-item
        _launch_2d(k, q, -(-N // bias_vw), images * segs if M else 0,
                   (_u64(M), _u64(N), _u32(rl), _u64(rpi), _u64(BIAS_SEG_ROWS), _u64(segs),
                    *dyb, *yb, *sb))
        flags = acc | (BIAS if db is not None else 0) | (IMG_BIAS if d_img_bias is not None else 0)
        k = get_kernel(dy.context, "mlp", "linear_bias_grad_reduce", o)
        _launch_2d(k, q, N, 1, (_u64(N), _u64(images if M else 0), _u64(segs), _u32(flags),
                                *sb, *dbb, *dib))
    return dw, db, d_img_bias


# --------------------------------------------------------------------------
# GRAF's conditional radiance field (graf.md §1.3–1.4) on these kernels.

_LATENT = ("z_shape", "z_app")      # per-image sources: they enter as img_bias
_RELU_OUTPUTS_PREFIX = ("h", "hv")  # activations that are ReLU outputs


@dataclass(frozen=True)
class _Layer:
    name: str      # state-dict prefix, e.g. "pts_linears.5"
    out: int       # output width
    relu: bool
    parts: tuple   # ((source, first column of the torch weight, width), ...)
    output: str    # activation name, or "raw_rgb" / "raw_alpha"


class ConditionalRadianceField:
    """GRAF's NeRF MLP (``run_nerf_helpers_mod.NeRF`` with use_viewdirs) with the
    latent codes folded into per-image biases.

    GRAF feeds every point [PE(x), z_shape, PE(d), z_app]; the trunk sees
    [PE(x), z_shape] at layer 0 and again (before h) after each skip, the colour
    branch [feature, PE(d), z_app]. Since z is constant per image, each such
    layer computes ``z·W_zᵀ + b`` once per image ([B, out]) and passes it as
    img_bias; only the per-point columns go through the [M, ·] GEMMs, each as
    one ``linear_forward`` call (the first plain, the rest accumulating, the
    last with bias and ReLU).

    Weights use GRAF's state-dict names and layout (``pts_linears.<i>``,
    ``views_linears.0``, ``alpha_linear``, ``feature_linear``, ``rgb_linear``;
    ``.weight`` [out, in], ``.bias`` [out]). ``input_ch_views=0`` is GRAF's
    no-view-direction variant (CUB): the colour branch sees [feature, z_app].

    ``forward`` returns raw [M, 4] = [rgb logits (3), sigma (1)], GRAF's order,
    and keeps the activations; ``backward(d_raw)`` then returns every
    parameter's gradient by state-dict name. Points are grouped by image:
    row m belongs to image m // rows_per_image.

    ``tuning``: None (each op's defaults), a LinearTuning for every op, or a
    dict op name ("forward", "backward_input", "backward_weight") → LinearTuning.
    It applies to the wide layers; the 1- and 3-wide heads keep their defaults.
    """

    def __init__(self, queue, depth=8, width=256, skips=(4,), input_ch=63, z_shape_dim=128,
                 input_ch_views=27, z_app_dim=128, dtype=np.float32, tuning=None):
        if depth < 1 or width < 2:
            raise ValueError(f"depth {depth} and width {width} must be >= 1 and >= 2")
        if any(not 0 <= s < depth - 1 for s in skips):
            raise ValueError(f"skips {tuple(skips)} must lie in 0..{depth - 2}")
        if input_ch < 1:
            raise ValueError("input_ch must be >= 1 (the positional encoding of x)")
        self.queue, self.dtype = queue, np.dtype(dtype)
        if tuning is None or isinstance(tuning, LinearTuning):
            tuning = {op: tuning for op in OPS}
        unknown = set(tuning) - set(OPS)
        if unknown:
            raise ValueError(f"tuning: unknown ops {sorted(unknown)}; known: {OPS}")
        self.tuning = dict(tuning)
        self.depth, self.width, self.skips = depth, width, tuple(skips)
        self.input_ch, self.z_shape_dim = input_ch, z_shape_dim
        self.input_ch_views, self.z_app_dim = input_ch_views, z_app_dim
        self.layers = self._plan()
        self._params = {}   # name → (w device [out, in], b device [out])
        self._wt = {}       # (layer name, source) → transposed weight part
        self._cache = None

    # ---------------------------------------------------------------- plan
    def _plan(self):
        ic, zs, w = self.input_ch, self.z_shape_dim, self.width
        pts = [("pe_x", 0, ic)] + ([("z_shape", ic, zs)] if zs else [])
        layers = []
        for i in range(self.depth):
            if i == 0:
                parts = pts
            elif i - 1 in self.skips:  # torch.cat([input_pts, h], -1)
                parts = pts + [(f"h{i - 1}", ic + zs, w)]
            else:
                parts = [(f"h{i - 1}", 0, w)]
            layers.append(_Layer(f"pts_linears.{i}", w, True, tuple(parts), f"h{i}"))
        top = f"h{self.depth - 1}"
        layers.append(_Layer("alpha_linear", 1, False, ((top, 0, w),), "raw_alpha"))
        layers.append(_Layer("feature_linear", w, False, ((top, 0, w),), "feature"))
        views = [("feature", 0, w)]
        if self.input_ch_views:
            views.append(("pe_d", w, self.input_ch_views))
        if self.z_app_dim:
            views.append(("z_app", w + self.input_ch_views, self.z_app_dim))
        layers.append(_Layer("views_linears.0", w // 2, True, tuple(views), "hv"))
        layers.append(_Layer("rgb_linear", 3, False, (("hv", 0, w // 2),), "raw_rgb"))
        return layers

    def _tune(self, op, cols):
        return self.tuning.get(op) if cols > 4 else None

    def parameter_shapes(self):
        """state-dict name → shape, as torch's NeRF module has them."""
        shapes = {}
        for L in self.layers:
            fan_in = sum(p[2] for p in L.parts)
            shapes[L.name + ".weight"] = (L.out, fan_in)
            shapes[L.name + ".bias"] = (L.out,)
        return shapes

    # ------------------------------------------------------------- weights
    @classmethod
    def from_state_dict(cls, queue, state_dict, **kwargs):
        """A field with GRAF's state dict loaded (torch tensors or numpy arrays);
        kwargs as the constructor (depth, width, skips, input dims, z dims, dtype)."""
        net = cls(queue, **kwargs)
        net.load_state_dict(state_dict)
        return net

    def load_state_dict(self, state_dict):
        """Uploads the weights and rebuilds the transposed parts the forward reads.
        Call again after every weight update."""
        shapes = self.parameter_shapes()
        missing = sorted(set(shapes) - set(state_dict))
        if missing:
            raise KeyError(f"state dict lacks {missing}")
        for L in self.layers:
            host = {}
            for kind in ("weight", "bias"):
                v = state_dict[f"{L.name}.{kind}"]
                v = v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)
                if v.shape != shapes[f"{L.name}.{kind}"]:
                    raise ValueError(f"'{L.name}.{kind}' is {list(v.shape)}, needs "
                                     f"{list(shapes[L.name + '.' + kind])}")
                host[kind] = np.ascontiguousarray(v, dtype=self.dtype)
            w = cla.to_device(self.queue, host["weight"])
            self._params[L.name] = (w, cla.to_device(self.queue, host["bias"]))
            for src, c0, n in L.parts:
                self._wt[(L.name, src)] = linear_transpose(w[:, c0:c0 + n])
        self._cache = None

    # ------------------------------------------------------------- forward
    def forward(self, pe_x, z_shape=None, pe_d=None, z_app=None, rows_per_image=None, out=None):
        """raw [M, 4] = [rgb logits, sigma] for points pe_x [M, input_ch] (and
        pe_d [M, input_ch_views]) of images with codes z_shape [B, z_shape_dim]
        and z_app [B, z_app_dim]; rows_per_image defaults to M / B."""
        if not self._params:
            raise RuntimeError("no weights: call load_state_dict first")
        M = pe_x.shape[0]
        acts = {"pe_x": pe_x, "pe_d": pe_d, "z_shape": z_shape, "z_app": z_app}
        B = next((a.shape[0] for a in (z_shape, z_app) if a is not None), 1)
        R = rows_per_image or max(1, -(-M // B))
        if -(-M // R) > B:
            raise ValueError(f"{M} points at {R} per image need {-(-M // R)} codes, got {B}")
        for name, want in (("pe_x", self.input_ch), ("pe_d", self.input_ch_views),
                           ("z_shape", self.z_shape_dim), ("z_app", self.z_app_dim)):
            a = acts[name]
            if want and (a is None or a.shape[1] != want):
                raise ValueError(f"'{name}' must have {want} columns")
            if want and name.startswith("pe") and a.shape[0] != M:
                raise ValueError(f"'{name}' has {a.shape[0]} rows, pe_x {M}")
        if out is None:
            out = cla.empty(self.queue, (M, 4), self.dtype)
        _shape(out, "out", M, 4)
        acts["raw_rgb"], acts["raw_alpha"] = out[:, 0:3], out[:, 3:4]
        for L in self.layers:
            t = self._tune("forward", L.out)
            w, b = self._params[L.name]
            points = [p for p in L.parts if p[0] not in _LATENT]
            latent = [p for p in L.parts if p[0] in _LATENT]
            bias, ib = b, None
            if latent:  # img_bias = z·W_zᵀ + b, [B, out], once per image
                src = latent[0][0]
                ib = linear_forward(acts[src], self._wt[(L.name, src)], b=b, tuning=t)
                bias = None
            dest = acts.get(L.output)
            if dest is None:
                dest = cla.empty(self.queue, (M, L.out), self.dtype)
            for j, (src, _, _) in enumerate(points):
                last = j == len(points) - 1
                linear_forward(acts[src], self._wt[(L.name, src)], b=bias if last else None,
                               img_bias=ib if last else None, rows_per_image=R,
                               relu=L.relu and last, accumulate=j > 0, out=dest, tuning=t)
            acts[L.output] = dest
        self._cache = (acts, M, R)
        return out

    # ------------------------------------------------------------ backward
    def backward(self, d_raw, grads=None):
        """Gradients of sum(raw ⊙ d_raw) for the last forward: state-dict name →
        device array (grads: preallocated arrays to fill, by the same names)."""
        if self._cache is None:
            raise RuntimeError("backward needs a forward first")
        acts, M, R = self._cache
        _shape(d_raw, "d_raw", M, 4)
        grads = dict(grads or {})
        shapes = self.parameter_shapes()
        for name, shape in shapes.items():
            if name not in grads:
                grads[name] = cla.empty(self.queue, shape, self.dtype)
            elif tuple(grads[name].shape) != shape:
                raise ValueError(f"grads['{name}'] is {list(grads[name].shape)}, needs {list(shape)}")
        dG = {"raw_rgb": d_raw[:, 0:3], "raw_alpha": d_raw[:, 3:4]}
        need = 1
        for L in self.layers:
            for src, _, n in L.parts:
                rows = M if src not in _LATENT else acts[src].shape[0]
                need = max(need, linear_backward_weight_scratch_elements(rows, L.out, n, R))
        scratch = cla.empty(self.queue, (need,), self.dtype)
        for L in reversed(self.layers):
            tw = self._tune("backward_weight", L.out)
            G = dG[L.output]  # this layer's output gradient, already masked by its consumers
            w, _ = self._params[L.name]
            dw = grads[L.name + ".weight"]
            points = [p for p in L.parts if p[0] not in _LATENT]
            latent = [p for p in L.parts if p[0] in _LATENT]
            dib = cla.empty(self.queue, (-(-M // R), L.out), self.dtype) if latent else None
            for j, (src, c0, n) in enumerate(points):
                linear_backward_weight(G, x=acts[src], dw=dw[:, c0:c0 + n],
                                       db=grads[L.name + ".bias"] if j == 0 else None,
                                       d_img_bias=dib if j == 0 else None, rows_per_image=R,
                                       scratch=scratch, tuning=tw)
            for src, c0, n in latent:  # dW_z = d_img_biasᵀ · z
                z = acts[src][: dib.shape[0]]
                linear_backward_weight(dib, x=z, dw=dw[:, c0:c0 + n], scratch=scratch, tuning=tw)
            for src, c0, n in points:
                if src.startswith("pe"):
                    continue  # encodings of x and d need no gradient
                relu_src = src.startswith(_RELU_OUTPUTS_PREFIX)
                prev = dG.get(src)
                dG[src] = linear_backward_input(G, w[:, c0:c0 + n],
                                                x_mask=acts[src] if relu_src else None,
                                                accumulate=prev is not None, out=prev,
                                                tuning=self._tune("backward_input", n))
        return grads
