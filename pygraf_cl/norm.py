"""Wrappers of kernels/norm.cl (C: host/src/ops/norm.c): instance normalisation.

nn.InstanceNorm2d defaults: affine off, biased variance, eps 1e-5, statistics
per (n, c) plane over H*W, always from the input (no running statistics).
x is [N, C, H, W] (NCHW, dense); more generally [N, C, ...] with everything
after the first two dims forming one contiguous plane.
"""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, kernel_dir, real, round_up

WG = 8  # local size of both kernels (as host/src/ops/norm.c)
EPS = 1e-5

_kernels = {}


def _get_kernel(context, name, options):
    """program.get_kernel, memoised per (context, kernel folder, name, options):
    get_kernel re-reads and re-scans the source on every call (about 1 ms for
    norm.cl), which would dominate small layers."""
    key = (context.int_ptr, kernel_dir(), name, options)
    k = _kernels.get(key)
    if k is None:
        k = _kernels[key] = get_kernel(context, "norm", name, options)
    return k


def _geometry(x):
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"instance_norm: 'x' must be float32 or float64, is {x.dtype}")
    if x.ndim < 3:
        raise ValueError(f"instance_norm: 'x' must be [N, C, ...] with a plane, is {x.ndim}-D")
    planes = int(x.shape[0]) * int(x.shape[1])
    hw = x.size // planes if planes else 0
    if hw == 0 or planes == 0:
        raise ValueError(f"instance_norm: 'x' has an empty shape {tuple(x.shape)}")
    if x.size > 2**32 - 1:
        raise ValueError("instance_norm: 'x' too large for 32-bit indexing")
    return planes, hw


def _check(a, name, shape, dtype):
    if a.dtype != dtype:
        raise TypeError(f"instance_norm: '{name}' is {a.dtype}, expected {dtype}")
    if a.size != int(np.prod(shape)):
        raise ValueError(f"instance_norm: '{name}' has {a.size} elements, expected {int(np.prod(shape))}")


def instance_norm_forward(x, eps=EPS, out=None, mean=None, rstd=None):
    """Returns (y, mean, rstd): y like x, mean and rstd = 1/sqrt(var + eps) of
    shape [N, C] (saved for backward and for second-order passes)."""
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
    k = _get_kernel(x.context, "instance_norm_forward", BuildOptions(dtype=dt, wg_x=WG))
    k(q, (round_up(planes, WG),), (WG,), np.uint32(planes), np.uint32(hw), real(dt, eps),
      *buffer_and_offset(x, "x"), *buffer_and_offset(out, "y"),
      *buffer_and_offset(mean, "mean"), *buffer_and_offset(rstd, "rstd"))
    return out, mean, rstd


def instance_norm_backward(x, mean, rstd, dy, out=None):
    """dx from the forward input x, its saved mean and rstd, and dy."""
    planes, hw = _geometry(x)
    dt = x.dtype
    _check(mean, "mean", x.shape[:2], dt)
    _check(rstd, "rstd", x.shape[:2], dt)
    _check(dy, "dy", x.shape, dt)
    out = cla.empty_like(x) if out is None else out
    _check(out, "dx", x.shape, dt)
    k = _get_kernel(x.context, "instance_norm_backward", BuildOptions(dtype=dt, wg_x=WG))
    k(x.queue, (round_up(planes, WG),), (WG,), np.uint32(planes), np.uint32(hw),
      *buffer_and_offset(x, "x"), *buffer_and_offset(mean, "mean"),
      *buffer_and_offset(rstd, "rstd"), *buffer_and_offset(dy, "dy"), *buffer_and_offset(out, "dx"))
    return out
