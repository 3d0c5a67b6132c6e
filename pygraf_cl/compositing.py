"""Wrappers of kernels/compositing.cl (C: host/src/ops/compositing.c, graf_cl/compositing.h).

NeRF/GRAF volume rendering of raw [R,N,4] (3 rgb logits, σ_raw) at depths
z_vals [R,N] along rays_d [R,3]. The mode and effects are build options:
``BuildOptions(features={"stable_compositing", "white_background",
"density_noise"})``; ``noise`` [R,N] is required with density_noise and
refused without it.

* ``composite_forward(raw, z_vals, rays_d, noise=None, options=None, ...)`` →
  ``Composite(rgb [R,3], depth [R], acc [R], disp [R], weights [R,N] or None)``.
  Pass an array to write into it, ``False`` to skip depth/acc/disp, and
  ``weights=True`` (or an array) to get the weights.
* ``composite_backward(raw, z_vals, rays_d, d_rgb, d_depth, d_acc, d_disp,
  noise=None, options=None, out=None)`` → d_raw [R,N,4]; absent upstream
  gradients are zero.
"""
import dataclasses
from collections import namedtuple

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, round_up

USED_FEATURES = frozenset({"stable_compositing", "white_background", "density_noise"})
OUT_DEPTH, OUT_ACC, OUT_DISP, OUT_WEIGHTS = 1, 2, 4, 8
GRAD_RGB, GRAD_DEPTH, GRAD_ACC, GRAD_DISP = 1, 2, 4, 8

Composite = namedtuple("Composite", "rgb depth acc disp weights")


def _options(options, dtype):
    base = options if options is not None else BuildOptions()
    return dataclasses.replace(base, dtype=np.dtype(dtype),
                               features=frozenset(base.features) & USED_FEATURES)


def _check(a, name, shape, dtype):
    if a.dtype != dtype:
        raise TypeError(f"'{name}' is {a.dtype}, 'raw' is {np.dtype(dtype)}")
    if tuple(shape) != a.shape and not (len(shape) == 1 and a.size == shape[0]):
        raise ValueError(f"'{name}' must have shape {tuple(shape)}, has {a.shape}")


def _inputs(raw, z_vals, rays_d, noise, options):
    if raw.dtype not in (np.float32, np.float64):
        raise TypeError(f"'raw' must be float32 or float64, is {raw.dtype}")
    if raw.ndim != 3 or raw.shape[2] != 4 or raw.shape[1] < 1:
        raise ValueError(f"'raw' must be [R, N >= 1, 4], is {raw.shape}")
    r, n, _ = raw.shape
    opts = _options(options, raw.dtype)
    _check(z_vals, "z_vals", (r, n), raw.dtype)
    _check(rays_d, "rays_d", (r, 3), raw.dtype)
    if "density_noise" in opts.features:
        if noise is None:
            raise ValueError("'noise' is required with the density_noise feature")
        _check(noise, "noise", (r, n), raw.dtype)
    elif noise is not None:
        raise ValueError("'noise' given but the density_noise feature is not set")
    return r, n, opts


def _overlaps(a, b):
    if a is None or b is None or a.base_data is None or a.base_data is not b.base_data:
        return False
    return a.offset < b.offset + b.nbytes and b.offset < a.offset + a.nbytes


def _output(value, queue, shape, dtype, name, default):
    """value: an array to use, None (allocate when `default`), True (allocate), False (skip)."""
    if value is False or (value is None and not default):
        return None
    if value is None or value is True:
        return cla.empty(queue, shape, dtype)
    _check(value, name, shape, dtype)
    return value


def composite_forward(raw, z_vals, rays_d, noise=None, options=None, rgb=None, depth=None,
                      acc=None, disp=None, weights=None):
    r, n, opts = _inputs(raw, z_vals, rays_d, noise, options)
    q, dt = raw.queue, raw.dtype
    rgb = _output(rgb, q, (r, 3), dt, "rgb", True)
    if rgb is None:
        raise ValueError("'rgb' cannot be skipped")
    depth = _output(depth, q, (r,), dt, "depth", True)
    acc = _output(acc, q, (r,), dt, "acc", True)
    disp = _output(disp, q, (r,), dt, "disp", True)
    weights = _output(weights, q, (r, n), dt, "weights", False)
    if r:
        mask = ((OUT_DEPTH if depth is not None else 0) | (OUT_ACC if acc is not None else 0)
                | (OUT_DISP if disp is not None else 0) | (OUT_WEIGHTS if weights is not None else 0))
        k = get_kernel(raw.context, "compositing", "composite_forward", opts)
        wg = opts.wg_x or 64

        def t(a, name):
            return buffer_and_offset(a if a is not None else raw, name)
        k(q, (round_up(r, wg),), (wg,), np.uint64(r), np.uint32(n),
          *t(raw, "raw"), *t(z_vals, "z_vals"), *t(rays_d, "rays_d"), *t(noise, "noise"),
          np.uint32(mask), *t(rgb, "rgb"), *t(depth, "depth"), *t(acc, "acc"), *t(disp, "disp"),
          *t(weights, "weights"))
    return Composite(rgb, depth, acc, disp, weights)


def composite_backward(raw, z_vals, rays_d, d_rgb=None, d_depth=None, d_acc=None, d_disp=None,
                       noise=None, options=None, out=None):
    r, n, opts = _inputs(raw, z_vals, rays_d, noise, options)
    q, dt = raw.queue, raw.dtype
    for a, name, shape in ((d_rgb, "d_rgb", (r, 3)), (d_depth, "d_depth", (r,)),
                           (d_acc, "d_acc", (r,)), (d_disp, "d_disp", (r,))):
        if a is not None:
            _check(a, name, shape, dt)
    out = cla.empty(q, (r, n, 4), dt) if out is None else out
    _check(out, "out", (r, n, 4), dt)
    for a, name in ((raw, "raw"), (z_vals, "z_vals"), (rays_d, "rays_d"), (noise, "noise"),
                    (d_rgb, "d_rgb"), (d_depth, "d_depth"), (d_acc, "d_acc"), (d_disp, "d_disp")):
        if _overlaps(out, a):
            raise ValueError(f"'out' overlaps '{name}' (it is scratch between passes)")
    if r:
        mask = ((GRAD_RGB if d_rgb is not None else 0) | (GRAD_DEPTH if d_depth is not None else 0)
                | (GRAD_ACC if d_acc is not None else 0) | (GRAD_DISP if d_disp is not None else 0))
        k = get_kernel(raw.context, "compositing", "composite_backward", opts)
        wg = opts.wg_x or 64

        def t(a, name):
            return buffer_and_offset(a if a is not None else raw, name)
        k(q, (round_up(r, wg),), (wg,), np.uint64(r), np.uint32(n),
          *t(raw, "raw"), *t(z_vals, "z_vals"), *t(rays_d, "rays_d"), *t(noise, "noise"),
          np.uint32(mask), *t(d_rgb, "d_rgb"), *t(d_depth, "d_depth"), *t(d_acc, "d_acc"),
          *t(d_disp, "d_disp"), *t(out, "out"))
    return out
