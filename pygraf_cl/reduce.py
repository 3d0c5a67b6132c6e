"""Wrappers of kernels/reduce.cl (C: host/src/ops/reduce.c)."""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, round_up

REDUCE_WG = 64      # as host/src/ops/reduce.c
REDUCE_CHUNK = 4096


def reduce_sum_scratch_elements(n):
    return max(1, -(-n // REDUCE_CHUNK))


def _partial(k, queue, x, n, chunk, out, wg):
    groups = max(1, -(-n // chunk))
    k(queue, (groups * wg,), (wg,), np.uint64(n), np.uint64(chunk),
      *buffer_and_offset(x, "x"), *buffer_and_offset(out, "out"))


def reduce_sum(x, out=None, scratch=None, wg=REDUCE_WG):
    """The sum of all of x as a 1-element array (pairwise, two passes).
    wg: the work-group size (any size the device allows; the C library uses 64)."""
    if out is None:
        out = cla.empty(x.queue, (1,), x.dtype)
    n = x.size
    groups = reduce_sum_scratch_elements(n)
    if scratch is None:
        scratch = cla.empty(x.queue, (groups,), x.dtype)
    if scratch.size < groups:
        raise ValueError(f"reduce_sum: scratch needs {groups} elements for n={n}, has {scratch.size}")
    if out.size != 1:
        raise ValueError(f"reduce_sum: out must hold 1 element, has {out.size}")
    if n == 0:
        out.fill(0)
        return out
    k = get_kernel(x.context, "reduce", "reduce_sum_partial", BuildOptions(dtype=x.dtype, wg_x=wg))
    _partial(k, x.queue, x, n, REDUCE_CHUNK, scratch, wg)
    _partial(k, x.queue, scratch, groups, groups, out, wg)
    return out


def reduce_sum_rows(x, out=None):
    """x [rows, cols] → [rows]: each row's sum."""
    if x.ndim != 2:
        raise ValueError(f"reduce_sum_rows: x must be 2-D, is {x.ndim}-D")
    rows, cols = x.shape
    if out is None:
        out = cla.empty(x.queue, (rows,), x.dtype)
    if out.size != rows:
        raise ValueError(f"reduce_sum_rows: out has {out.size} elements, x {rows} rows")
    k = get_kernel(x.context, "reduce", "reduce_sum_rows", BuildOptions(dtype=x.dtype))
    if rows:
        k(x.queue, (round_up(rows, 64),), (64,), np.uint64(rows), np.uint64(cols),
          *buffer_and_offset(x, "x"), *buffer_and_offset(out, "out"))
    return out
