"""Wrappers of kernels/elementwise.cl (C: graf_axpby, graf_image_hflip in
host/src/ops/elementwise.c): a scaled add and the per-image horizontal flip.

Scalars are rounded to the arrays' dtype, in which the kernels compute.
"""
import math

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up
from ._launch import WG, check_same

_F32_MAX = float(np.finfo(np.float32).max)


def _overlaps(a, b):
    """True when two arrays share bytes of one cl_mem."""
    if a.base_data is None or b.base_data is None or a.base_data.int_ptr != b.base_data.int_ptr:
        return False
    return a.offset < b.offset + b.nbytes and b.offset < a.offset + a.nbytes


def _finite_in(v, dtype):
    return math.isfinite(v) and (dtype == np.float64 or abs(v) <= _F32_MAX)


def axpby(alpha, x, beta, y):
    """y = alpha * x + beta * y in place on y (returns y). beta == 0 does not
    read y (NaN in y is overwritten), as BLAS. y may not alias x."""
    check_same([x, y], ["x", "y"])
    alpha, beta = float(alpha), float(beta)
    for name, v in (("alpha", alpha), ("beta", beta)):
        if not _finite_in(v, x.dtype):
            raise ValueError(f"axpby: '{name}' must be finite in {x.dtype}, got {v}")
    if _overlaps(x, y):
        raise ValueError("axpby: 'y' overlaps 'x' (y may not alias x)")
    if x.size == 0:
        return y
    k = get_kernel(x.context, "elementwise", "axpby", BuildOptions(dtype=x.dtype))
    k(x.queue, (round_up(x.size, WG),), (WG,), np.uint64(x.size), real(x.dtype, alpha),
      real(x.dtype, beta), *buffer_and_offset(x, "x"), *buffer_and_offset(y, "y"))
    return y


def image_hflip(x, u, p, out=None):
    """out[b] = x[b] mirrored along the last axis where u[b] < p, copied
    otherwise. x [B, ..., W] (>= 2-D), u B values of x's dtype (uniforms:
    p = 0.5 is GRAF's random flip; or 0/1). Its own inverse and transpose.
    Returns out (new, or the given array, which may not alias x or u)."""
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"image_hflip: 'x' must be float32 or float64, is {x.dtype}")
    if x.ndim < 2:
        raise ValueError(f"image_hflip: 'x' must be [B, ..., W] (>= 2-D), is {x.ndim}-D")
    images, w = int(x.shape[0]), int(x.shape[-1])
    if u.dtype != x.dtype:
        raise TypeError(f"image_hflip: 'u' is {u.dtype}, 'x' is {x.dtype}")
    if u.size != images:
        raise ValueError(f"image_hflip: 'u' has {u.size} elements, expected one per image ({images})")
    p = float(p)
    if math.isnan(p):
        raise ValueError("image_hflip: 'p' is NaN")
    if not _finite_in(p, x.dtype):  # past float32's range: the comparison's own infinity
        p = math.copysign(math.inf, p)
    out = cla.empty_like(x) if out is None else out
    check_same([x, out], ["x", "out"])
    for other, name in ((x, "x"), (u, "u")):
        if _overlaps(out, other):
            raise ValueError(f"image_hflip: 'out' overlaps '{name}'")
    if x.size == 0:
        return out
    k = get_kernel(x.context, "elementwise", "image_hflip", BuildOptions(dtype=x.dtype))
    k(x.queue, (round_up(x.size, WG),), (WG,), np.uint64(x.size), np.uint64(x.size // images),
      np.uint64(w), real(x.dtype, p), *buffer_and_offset(x, "x"), *buffer_and_offset(u, "u"),
      *buffer_and_offset(out, "out"))
    return out


def _layout(name, src, P, C, alpha, beta, out, src_name, dst_name):
    if src.dtype not in (np.float32, np.float64):
        raise TypeError(f"{name}: '{src_name}' must be float32 or float64, is {src.dtype}")
    P, C = int(P), int(C)
    if P < 1 or C < 1:
        raise ValueError(f"{name}: P and C must be >= 1, got {P}, {C}")
    if src.size % (P * C):
        raise ValueError(f"{name}: '{src_name}' has {src.size} elements, not a multiple of P*C = {P * C}")
    B = src.size // (P * C)
    scalars = (alpha,) if beta is None else (alpha, beta)
    for v in scalars:
        if not _finite_in(float(v), src.dtype):
            raise ValueError(f"{name}: alpha and beta must be finite in {src.dtype}, got {v}")
    out = cla.empty(src.queue, (B, C, P) if dst_name == "y" else (B, P, C), src.dtype) if out is None else out
    check_same([src, out], [src_name, dst_name])
    if _overlaps(out, src):
        raise ValueError(f"{name}: '{dst_name}' overlaps '{src_name}'")
    if src.size == 0:
        return out
    k = get_kernel(src.context, "elementwise", name, BuildOptions(dtype=src.dtype))
    k(src.queue, (round_up(src.size, WG),), (WG,), np.uint64(src.size), np.uint64(P), np.uint64(C),
      *(real(src.dtype, float(v)) for v in scalars), *buffer_and_offset(src, src_name),
      *buffer_and_offset(out, dst_name))
    return out


def rays_to_nchw(x, P, C, alpha=1.0, beta=0.0, out=None):
    """out[b, c, p] = alpha * x[b, p, c] + beta: the generator's rays [B, P, C]
    as discriminator images [B, C, P] (GRAF: alpha 2, beta -1). Returns out."""
    return _layout("rays_to_nchw", x, P, C, alpha, beta, out, "x", "y")


def nchw_to_rays(y, P, C, alpha=1.0, out=None):
    """out[b, p, c] = alpha * y[b, c, p]: rays_to_nchw's backward. Returns out."""
    return _layout("nchw_to_rays", y, P, C, alpha, None, out, "y", "x")
