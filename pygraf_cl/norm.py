"""Wrappers of kernels/norm.cl (C: host/src/ops/norm.c): instance normalisation,
forward, backward and the second-order term of exact R1's forward-over-reverse pass.

nn.InstanceNorm2d defaults: affine off, biased variance, eps 1e-5, statistics
per (n, c) plane over H*W, always from the input (no running statistics).
x is [N, C, H, W] (NCHW, dense); more generally [N, C, ...] with everything
after the first two dims forming one contiguous plane.
"""
import dataclasses

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, cached_kernel, real, round_up

WG = 8  # local size of both kernels (as host/src/ops/norm.c)
EPS = 1e-5

def _options(options, dtype):
    """The caller's BuildOptions (fast_math; tiles and features are unused by
    norm.cl) with dtype and wg_x forced: the kernels' dtype is the arrays' and
    the local size is the wrapper's launch shape."""
    if options is None:
        options = BuildOptions()
    elif not isinstance(options, BuildOptions):
        raise TypeError(f"instance_norm: 'options' must be a BuildOptions, is {type(options).__name__}")
    return dataclasses.replace(options, dtype=np.dtype(dtype), wg_x=WG)


def _geometry(x, name="x"):
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"instance_norm: '{name}' must be float32 or float64, is {x.dtype}")
    if x.ndim < 3:
        raise ValueError(f"instance_norm: '{name}' must be [N, C, ...] with a plane, is {x.ndim}-D")
    planes = int(x.shape[0]) * int(x.shape[1])
    hw = x.size // planes if planes else 0
    if hw == 0 or planes == 0:
        raise ValueError(f"instance_norm: '{name}' has an empty shape {tuple(x.shape)}")
    if x.size > 2**32 - 1:
        raise ValueError(f"instance_norm: '{name}' too large for 32-bit indexing")
    return planes, hw


def _check(a, name, shape, dtype):
    if a.dtype != dtype:
        raise TypeError(f"instance_norm: '{name}' is {a.dtype}, expected {dtype}")
    if a.size != int(np.prod(shape)):
        raise ValueError(f"instance_norm: '{name}' has {a.size} elements, expected {int(np.prod(shape))}")


def instance_norm_forward(x, eps=EPS, out=None, mean=None, rstd=None, options=None):
    """Returns (y, mean, rstd): y like x, mean and rstd = 1/sqrt(var + eps) of
    shape [N, C] (saved for backward and for second-order passes).
    options: a BuildOptions (fast_math), dtype and wg_x forced (all three kernels)."""
    planes, hw = _geometry(x)
    if not eps > 0:
        raise ValueError(f"instance_norm: eps must be > 0, got {eps}")
    q, dt = x.queue, x.dtype
    out = cla.empty_like(x) if out is None else out
    mean = cla.empty(q, x.shape[:2], dt) if mean is None else mean
    rstd = cla.empty(q, x.shape[:2], dt) if rstd is None else rstd
    _check(out, "y", x.shape, dt)
    _check(mean, "mean", x.shape[:2], dt)
    _check(rstd, "rstd", x.shape[:2], dt)
    k = cached_kernel(x.context, "norm", "instance_norm_forward", _options(options, dt))
    k(q, (round_up(planes, WG),), (WG,), np.uint32(planes), np.uint32(hw), real(dt, eps),
      *buffer_and_offset(x, "x"), *buffer_and_offset(out, "y"),
      *buffer_and_offset(mean, "mean"), *buffer_and_offset(rstd, "rstd"))
    return out, mean, rstd


def instance_norm_backward(x, mean, rstd, dy, out=None, options=None):
    """dx from the forward input x, its saved mean and rstd, and dy."""
    planes, hw = _geometry(x)
    dt = x.dtype
    _check(mean, "mean", x.shape[:2], dt)
    _check(rstd, "rstd", x.shape[:2], dt)
    _check(dy, "dy", x.shape, dt)
    out = cla.empty_like(x) if out is None else out
    _check(out, "dx", x.shape, dt)
    k = cached_kernel(x.context, "norm", "instance_norm_backward", _options(options, dt))
    k(x.queue, (round_up(planes, WG),), (WG,), np.uint32(planes), np.uint32(hw),
      *buffer_and_offset(x, "x"), *buffer_and_offset(mean, "mean"),
      *buffer_and_offset(rstd, "rstd"), *buffer_and_offset(dy, "dy"), *buffer_and_offset(out, "dx"))
    return out


def _overlaps(a, b):
    """True when two arrays share bytes of one cl_mem."""
    if a.base_data is None or b.base_data is None or a.base_data.int_ptr != b.base_data.int_ptr:
        return False
    return a.offset < b.offset + b.nbytes and b.offset < a.offset + a.nbytes


def instance_norm_second_order(y, rstd, hdot, ydot, a, abar, out=None, accumulate=False, options=None):
    """The instance norm's term of a second-order (forward-over-reverse) pass,
    per (n, c) plane (J = the Jacobian at the forward's input, symmetric):
        term = d/dh <a, J(h) hdot> = -r (q ydot + p abar) - r^2 y (M - p q),
        p = mean(y hdot), q = mean(a y), M = mean(a hdot) - mean(a) mean(hdot),
    r = rstd and y = xhat (the forward's output and saved rstd), hdot the
    input tangent, ydot = J hdot, a the output tangent's adjoint, abar = J a.
    out = term, or out += term with accumulate=True (then out is required).
    Returns out, which may not alias the inputs."""
    planes, hw = _geometry(y, "y")
    dt = y.dtype
    _check(rstd, "rstd", y.shape[:2], dt)
    ins = {"hdot": hdot, "ydot": ydot, "a": a, "abar": abar}
    for name, t in ins.items():
        _check(t, name, y.shape, dt)
    if out is None:
        if accumulate:
            raise ValueError("instance_norm_second_order: accumulate=True needs 'out'")
        out = cla.empty_like(y)
    _check(out, "out", y.shape, dt)
    for name, t in dict(y=y, rstd=rstd, **ins).items():
        if _overlaps(out, t):
            raise ValueError(f"instance_norm_second_order: 'out' overlaps '{name}'")
    k = cached_kernel(y.context, "norm", "instance_norm_second_order", _options(options, dt))
    k(y.queue, (round_up(planes, WG),), (WG,), np.uint32(planes), np.uint32(hw),
      np.int32(1 if accumulate else 0), *buffer_and_offset(y, "y"), *buffer_and_offset(rstd, "rstd"),
      *buffer_and_offset(hdot, "hdot"), *buffer_and_offset(ydot, "ydot"), *buffer_and_offset(a, "a"),
      *buffer_and_offset(abar, "abar"), *buffer_and_offset(out, "out"))
    return out
