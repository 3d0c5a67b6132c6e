"""Wrappers of kernels/sampling.cl (C: host/src/ops/sampling.c, graf_cl/sampling.h).

Depths and points along rays, NeRF semantics; uniforms come in as arrays
(``u``), so every call is deterministic. No backward (samples are detached).

* ``sample_stratified(rays_o, rays_d, n_samples, near, far, ...)`` →
  ``(z_vals [R,N], pts [R,N,3], viewdirs [R,3])``
* ``sample_points(rays_o, rays_d, z_vals)`` → pts [R,N,3]
* ``sample_midpoints(z_vals)`` → mids [R,N−1]
* ``sample_pdf(bins, weights, u=None, n_importance=None)`` → [R,Ni]
  (weights may be a strided view such as ``w[:, 1:-1]``)
* ``sample_merge(a, b)`` → sorted ``cat([a, b], -1)`` [R,Na+Nb]
"""
import dataclasses

import numpy as np
import pyopencl.array as cla

from .encoding import row_view
from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up


def _options(options, dtype):
    base = options if options is not None else BuildOptions()
    return dataclasses.replace(base, dtype=np.dtype(dtype), features=frozenset())


def _check(a, name, shape, dtype):
    if a.dtype != dtype:
        raise TypeError(f"'{name}' is {a.dtype}, expected {np.dtype(dtype)}")
    if a.shape != tuple(shape):
        raise ValueError(f"'{name}' must have shape {tuple(shape)}, has {a.shape}")


def _dtype_of(a, name):
    if a.dtype not in (np.float32, np.float64):
        raise TypeError(f"'{name}' must be float32 or float64, is {a.dtype}")
    return a.dtype


def _launch(like, name, rays, options, args):
    if rays == 0:
        return
    opts = _options(options, like.dtype)
    k = get_kernel(like.context, "sampling", name, opts)
    wg = opts.wg_x or 64
    k(like.queue, (round_up(rays, wg),), (wg,), np.uint64(rays), *args)


def sample_stratified(rays_o, rays_d, n_samples, near, far, lindisp=False, r_max=0.0, u=None,
                      options=None, z_vals=None, pts=None, viewdirs=None):
    """NeRF's stratified depths (perturbed within midpoint intervals by u
    [R,N] when given) with GRAF's variable-radius shift when r_max > 0."""
    dt = _dtype_of(rays_o, "rays_o")
    r = rays_o.shape[0] if rays_o.ndim == 2 else -1
    _check(rays_o, "rays_o", (r, 3), dt)
    _check(rays_d, "rays_d", (r, 3), dt)
    if n_samples < 1:
        raise ValueError(f"sample_stratified: n_samples must be >= 1, got {n_samples}")
    if not all(np.isfinite(v) for v in (near, far, r_max)):
        raise ValueError(f"sample_stratified: near, far, r_max must be finite, got {near}, {far}, {r_max}")
    q = rays_o.queue
    z_vals = cla.empty(q, (r, n_samples), dt) if z_vals is None else z_vals
    pts = cla.empty(q, (r, n_samples, 3), dt) if pts is None else pts
    viewdirs = cla.empty(q, (r, 3), dt) if viewdirs is None else viewdirs
    _check(z_vals, "z_vals", (r, n_samples), dt)
    _check(pts, "pts", (r, n_samples, 3), dt)
    _check(viewdirs, "viewdirs", (r, 3), dt)
    if u is not None:
        _check(u, "u", (r, n_samples), dt)
    if r:
        _launch(rays_o, "sample_stratified", r, options, [
            np.uint32(n_samples), real(dt, near), real(dt, far), np.int32(bool(lindisp)),
            real(dt, r_max), np.int32(u is not None),
            *buffer_and_offset(rays_o, "rays_o"), *buffer_and_offset(rays_d, "rays_d"),
            *buffer_and_offset(u if u is not None else rays_o, "u"),
            *buffer_and_offset(z_vals, "z_vals"), *buffer_and_offset(pts, "pts"),
            *buffer_and_offset(viewdirs, "viewdirs")])
    return z_vals, pts, viewdirs


def sample_points(rays_o, rays_d, z_vals, out=None, options=None):
    """pts [R,N,3] = rays_o + rays_d·z_vals."""
    dt = _dtype_of(z_vals, "z_vals")
    if z_vals.ndim != 2:
        raise ValueError(f"'z_vals' must be 2-D, is {z_vals.shape}")
    r, n = z_vals.shape
    _check(rays_o, "rays_o", (r, 3), dt)
    _check(rays_d, "rays_d", (r, 3), dt)
    out = cla.empty(z_vals.queue, (r, n, 3), dt) if out is None else out
    _check(out, "out", (r, n, 3), dt)
    if r and n:
        _launch(z_vals, "sample_points", r, options, [
            np.uint32(n), *buffer_and_offset(rays_o, "rays_o"), *buffer_and_offset(rays_d, "rays_d"),
            *buffer_and_offset(z_vals, "z_vals"), *buffer_and_offset(out, "out")])
    return out


def sample_midpoints(z_vals, out=None, options=None):
    """mids [R,N−1] = (z[:, 1:] + z[:, :-1]) / 2 (NeRF's z_vals_mid, the bins of sample_pdf)."""
    dt = _dtype_of(z_vals, "z_vals")
    if z_vals.ndim != 2 or z_vals.shape[1] < 2:
        raise ValueError(f"'z_vals' must be [R, N >= 2], is {z_vals.shape}")
    r, n = z_vals.shape
    out = cla.empty(z_vals.queue, (r, n - 1), dt) if out is None else out
    _check(out, "out", (r, n - 1), dt)
    _launch(z_vals, "sample_midpoints", r, options, [
        np.uint32(n), *buffer_and_offset(z_vals, "z_vals"), *buffer_and_offset(out, "out")])
    return out


def sample_pdf(bins, weights, u=None, n_importance=None, out=None, options=None):
    """NeRF's sample_pdf: samples [R,Ni] from weights [R,Nb] over bins [R,Nb+1].

    u [R,Ni] of U(0,1) values, or None for det (linspace(0, 1, n_importance)).
    bins and weights may have strided rows (e.g. ``w[:, 1:-1]``)."""
    dt = _dtype_of(weights, "weights")
    if weights.ndim != 2 or weights.shape[1] < 1:
        raise ValueError(f"'weights' must be [R, Nb >= 1], is {weights.shape}")
    r, nb = weights.shape
    if u is not None:
        if u.ndim != 2:
            raise ValueError(f"'u' must be 2-D, is {u.shape}")
        ni = u.shape[1]
        if n_importance is not None and n_importance != ni:
            raise ValueError(f"n_importance {n_importance} differs from u's {ni} columns")
        _check(u, "u", (r, ni), dt)
    elif n_importance is None:
        raise ValueError("sample_pdf: give u or n_importance (det)")
    else:
        ni = n_importance
    if ni < 1:
        raise ValueError(f"sample_pdf: n_importance must be >= 1, got {ni}")
    if bins.dtype != dt:
        raise TypeError(f"'bins' is {bins.dtype}, 'weights' is {dt}")
    out = cla.empty(weights.queue, (r, ni), dt) if out is None else out
    _check(out, "out", (r, ni), dt)
    if r == 0:
        return out
    _launch(weights, "sample_pdf", r, options, [
        np.uint32(nb), np.uint32(ni), np.int32(u is not None),
        *row_view(bins, "bins", r, nb + 1), *row_view(weights, "weights", r, nb),
        *buffer_and_offset(u if u is not None else out, "u"), *buffer_and_offset(out, "out")])
    return out


def sample_merge(a, b, out=None, options=None):
    """torch.sort(cat([a, b], -1), -1).values, per row (neither needs to be sorted)."""
    dt = _dtype_of(a, "a")
    if a.ndim != 2 or b.ndim != 2 or a.shape[0] != b.shape[0]:
        raise ValueError(f"'a' and 'b' must be [R, Na] and [R, Nb], are {a.shape}, {b.shape}")
    r, na, nb = a.shape[0], a.shape[1], b.shape[1]
    _check(b, "b", (r, nb), dt)
    out = cla.empty(a.queue, (r, na + nb), dt) if out is None else out
    _check(out, "out", (r, na + nb), dt)
    if r and na + nb:
        _launch(a, "sample_merge", r, options, [
            np.uint32(na), np.uint32(nb),
            *buffer_and_offset(a if na else out, "a"), *buffer_and_offset(b if nb else out, "b"),
            *buffer_and_offset(out, "out")])
    return out
