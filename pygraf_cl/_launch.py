"""Shared plumbing of the element-wise wrappers."""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up

WG = 64  # matches BuildOptions().wg_x, the local size the kernels are built for


def check_same(arrays, names):
    first = arrays[0]
    if first.dtype not in (np.float32, np.float64):
        raise TypeError(f"'{names[0]}' must be float32 or float64, is {first.dtype}")
    for a, n in zip(arrays[1:], names[1:]):
        if a.size != first.size:
            raise ValueError(f"'{n}' has {a.size} elements, '{names[0]}' has {first.size}")
        if a.dtype != first.dtype:
            raise TypeError(f"'{n}' is {a.dtype}, '{names[0]}' is {first.dtype}")


def elementwise(family, kernel, scalars, inputs, names, out, out_name):
    """Enqueues `kernel`(n, scalars..., inputs..., out) and returns out."""
    x = inputs[0]
    if out is None:
        out = cla.empty_like(x)
    check_same(list(inputs) + [out], list(names) + [out_name])
    if x.size == 0:  # pyopencl gives empty arrays no buffer; nothing to do
        return out
    k = get_kernel(x.context, family, kernel, BuildOptions(dtype=x.dtype))
    args = [np.uint64(x.size)] + [real(x.dtype, s) for s in scalars]
    for a, n in zip(list(inputs) + [out], list(names) + [out_name]):
        args.extend(buffer_and_offset(a, n))
    k(x.queue, (round_up(x.size, WG),), (WG,), *args)
    return out
