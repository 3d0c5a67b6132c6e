"""Wrapper of kernels/encoding.cl (C: host/src/ops/encoding.c, graf_cl/encoding.h).

``posenc_forward(x, n_freqs)``: x [M,3] → [M, 3 + 6·n_freqs] in GRAF's order
(x, then sin(2^k x), cos(2^k x) for k = 0 … n_freqs−1; no π). ``x`` may be a
column slice of a wider array (``a[:, 0:3]``) and ``out`` a column range of a
wider row-major array (``mlp_in[:, 0:63]``): rows are read and written with
their strides. No backward (GRAF's points and directions need no gradient).
"""
import dataclasses

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import get_kernel, round_up

MAX_FREQS = 64  # as host/src/ops/encoding.c


def row_view(a, name, rows, cols):
    """(buffer, element offset, row stride) of a 2-D array whose rows are
    contiguous and do not overlap."""
    if a.ndim != 2 or a.shape != (rows, cols):
        raise ValueError(f"'{name}' must have shape ({rows}, {cols}), has {a.shape}")
    if a.base_data is None:
        raise ValueError(f"'{name}' has no device buffer")
    item = a.dtype.itemsize
    if a.offset % item:
        raise ValueError(f"'{name}': byte offset {a.offset} is not a multiple of {item}")
    if a.flags.c_contiguous:
        stride = cols
    else:
        s0, s1 = a.strides
        if (cols > 1 and s1 != item) or s0 % item or (rows > 1 and s0 < cols * item):
            raise ValueError(f"'{name}' needs contiguous, non-overlapping rows; strides {a.strides}")
        stride = s0 // item if rows > 1 else cols
    return a.base_data, np.uint64(a.offset // item), np.uint64(stride)


def _options(options, dtype):
    base = options if options is not None else BuildOptions()
    return dataclasses.replace(base, dtype=np.dtype(dtype), features=frozenset())


def posenc_forward(x, n_freqs, out=None, options=None):
    """Positional encoding of x [M,3]; returns out [M, 3 + 6·n_freqs].

    options: a BuildOptions (wg_x, fast_math); its dtype is x's, features are
    ignored. fast_math uses native_sin/native_cos (no accuracy guarantee at
    the large arguments 2^(L−1)·x reaches)."""
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"'x' must be float32 or float64, is {x.dtype}")
    if not 0 <= n_freqs <= MAX_FREQS:
        raise ValueError(f"posenc_forward: n_freqs must be in 0 … {MAX_FREQS}, got {n_freqs}")
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"'x' must have shape (M, 3), has {x.shape}")
    m, width = x.shape[0], 3 + 6 * n_freqs
    if out is None:
        out = cla.empty(x.queue, (m, width), x.dtype)
    if out.dtype != x.dtype:
        raise TypeError(f"'out' is {out.dtype}, 'x' is {x.dtype}")
    if m == 0:
        return out
    opts = _options(options, x.dtype)
    k = get_kernel(x.context, "encoding", "posenc_forward", opts)
    wg = opts.wg_x or 64
    k(x.queue, (round_up(m, wg),), (wg,), np.uint64(m), np.uint32(n_freqs),
      *row_view(x, "x", m, 3), *row_view(out, "out", m, width))
    return out
