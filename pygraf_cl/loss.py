"""Wrappers of kernels/loss.cl (C: host/src/ops/loss.c, graf_cl/loss.h).

``target`` is a pyopencl array of x's size or a Python number (the same
target for every element: 1 for real, 0 for fake in GRAF's GAN loss).

* ``*_forward(x, target, scale=1.0, out=None)`` → per-element loss·scale.
* ``*_backward(x, target, dy=1.0, out=None)`` → ∂loss/∂x · dy, where dy is an
  array (upstream gradient of a "none" reduction) or a number (1/N for a
  mean, 1 for a sum, times the upstream scalar).
* ``bce_with_logits(x, target, reduction)`` and ``mse(...)`` add torch's
  reductions ("none", "mean", "sum"); mean and sum come back as 1-element
  arrays from the reduce family (``scale`` folds in 1/N before the sum).
"""
import numbers

import numpy as np
import pyopencl.array as cla

from ._launch import WG
from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up
from .reduce import reduce_sum

REDUCTIONS = ("none", "mean", "sum")


def _check(x, others):
    if x.dtype not in (np.float32, np.float64):
        raise TypeError(f"'x' must be float32 or float64, is {x.dtype}")
    for name, a in others:
        if a.size != x.size:
            raise ValueError(f"'{name}' has {a.size} elements, 'x' has {x.size}")
        if a.dtype != x.dtype:
            raise TypeError(f"'{name}' is {a.dtype}, 'x' is {x.dtype}")


def _scalar_or_array(value, name):
    """(is_tensor, scalar, array or None) for a number or an array argument."""
    if isinstance(value, cla.Array):
        return 1, 0.0, value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        if not np.isfinite(value):
            raise ValueError(f"'{name}' must be finite, got {value}")
        return 0, float(value), None
    raise TypeError(f"'{name}' must be a pyopencl array or a number, is {type(value).__name__}")


def _launch(kernel, x, target, scale, dy, out, out_name):
    backward = dy is not None
    t_is, t_val, t_arr = _scalar_or_array(target, "target")
    g_is, g_arr = 0, None
    if backward:  # a number dy was folded into scale by the caller
        g_is, _, g_arr = _scalar_or_array(dy, "dy")
    if not np.isfinite(scale):
        raise ValueError(f"'scale' must be finite, got {scale}")
    if out is None:
        out = cla.empty_like(x)
    _check(x, [(n, a) for n, a in (("target", t_arr), ("dy", g_arr), (out_name, out)) if a is not None])
    if x.size == 0:  # pyopencl gives empty arrays no buffer; nothing to do
        return out
    k = get_kernel(x.context, "loss", kernel, BuildOptions(dtype=x.dtype))
    args = [np.uint64(x.size), np.uint32(t_is), real(x.dtype, t_val)]
    if backward:
        args += [np.uint32(g_is)]
    args += [real(x.dtype, scale)]
    args += [*buffer_and_offset(x, "x")]
    # An absent tensor is never read: x's buffer stands in (as in the C wrapper).
    args += [*buffer_and_offset(t_arr if t_arr is not None else x, "target")]
    if backward:
        args += [*buffer_and_offset(g_arr if g_arr is not None else x, "dy")]
    args += [*buffer_and_offset(out, out_name)]
    k(x.queue, (round_up(x.size, WG),), (WG,), *args)
    return out


def bce_with_logits_forward(x, target, scale=1.0, out=None):
    """scale · (max(x,0) − x·t + log1p(exp(−|x|))) per element."""
    return _launch("bce_with_logits_forward", x, target, scale, None, out, "y")


def bce_with_logits_backward(x, target, dy=1.0, scale=1.0, out=None):
    """(sigmoid(x) − t) · g, g = scale·dy (dy an array or a number)."""
    if not isinstance(dy, cla.Array):
        dy, scale = 1.0, float(scale) * float(dy)
    return _launch("bce_with_logits_backward", x, target, scale, dy, out, "dx")


def mse_forward(x, target, scale=1.0, out=None):
    """scale · (x − t)² per element."""
    return _launch("mse_forward", x, target, scale, None, out, "y")


def mse_backward(x, target, dy=1.0, scale=1.0, out=None):
    """2·(x − t) · g, g = scale·dy (dy an array or a number)."""
    if not isinstance(dy, cla.Array):
        dy, scale = 1.0, float(scale) * float(dy)
    return _launch("mse_backward", x, target, scale, dy, out, "dx")


def _reduced(forward, x, target, reduction, out):
    if reduction not in REDUCTIONS:
        raise ValueError(f"'reduction' must be one of {REDUCTIONS}, got {reduction!r}")
    if reduction == "none":
        return forward(x, target, out=out)
    scale = 1.0 / x.size if reduction == "mean" and x.size else 1.0
    per_element = forward(x, target, scale=scale)
    if x.size == 0:  # torch: mean of nothing is NaN, sum is 0
        result = cla.empty(x.queue, (1,), x.dtype) if out is None else out
        result.fill(np.nan if reduction == "mean" else 0)
        return result
    return reduce_sum(per_element, out=out)


def bce_with_logits(x, target, reduction="mean", out=None):
    """torch.nn.functional.binary_cross_entropy_with_logits (no weights)."""
    return _reduced(bce_with_logits_forward, x, target, reduction, out)


def mse(x, target, reduction="mean", out=None):
    """torch.nn.functional.mse_loss."""
    return _reduced(mse_forward, x, target, reduction, out)
