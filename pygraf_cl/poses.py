"""Wrappers of kernels/poses.cl (C: host/src/ops/poses.c): GRAF's camera poses.

Output c2w [B, rows, 4] (rows 3, or 4 with a last row 0 0 0 1), row-major,
[R | eye] with R's columns the camera's x, y, z axes (kernels/poses.cl has
the formulas). No gradients: poses are sampled inputs of the generator.
"""
import math

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up
from .rng import rng_uniform

WG = 64


def _finite(name, value):
    if not math.isfinite(value):
        raise ValueError(f"poses: '{name}' must be finite, got {value}")
    return float(value)


def _ranges(range_u, range_v, radius):
    """GRAF's config: range_u, range_v pairs; radius a number or (rmin, rmax)."""
    umin, umax = (_finite("range_u", x) for x in range_u)
    vmin, vmax = (_finite("range_v", x) for x in range_v)
    rmin, rmax = (radius, radius) if np.isscalar(radius) else radius
    rmin, rmax = _finite("radius", rmin), _finite("radius", rmax)
    if umin > umax:
        raise ValueError(f"poses: range_u must have umin <= umax, got {range_u}")
    if not 0.0 <= vmin <= vmax <= 1.0:
        raise ValueError(f"poses: range_v must satisfy 0 <= vmin <= vmax <= 1, got {range_v}")
    if not 0.0 < rmin <= rmax:
        raise ValueError(f"poses: radius must satisfy 0 < rmin <= rmax, got {radius}")
    return umin, umax, vmin, vmax, rmin, rmax


def _c2w(out, queue, batch, dtype, rows, ref_name):
    if rows not in (3, 4):
        raise ValueError(f"poses: rows must be 3 or 4, got {rows}")
    if out is None:
        out = cla.empty(queue, (batch, rows, 4), dtype)
    if out.shape != (batch, rows, 4):
        raise ValueError(f"poses: 'c2w' must be {(batch, rows, 4)} for {batch} poses, is {out.shape}")
    if out.dtype != dtype:
        raise TypeError(f"poses: 'c2w' is {out.dtype}, '{ref_name}' is {np.dtype(dtype)}")
    return out


def _rows_of(out, rows):
    return out.shape[1] if out is not None and out.ndim == 3 else rows


def poses_from_uniforms(uniforms, range_u=(0.0, 1.0), range_v=(0.0, 1.0), radius=1.0, out=None, rows=3):
    """uniforms [B, 3] (the u, v, r draws in [0, 1)) → c2w [B, rows, 4]."""
    if uniforms.dtype not in (np.float32, np.float64):
        raise TypeError(f"poses: 'uniforms' must be float32 or float64, is {uniforms.dtype}")
    if uniforms.ndim != 2 or uniforms.shape[1] != 3:
        raise ValueError(f"poses: 'uniforms' must be [B, 3], is {uniforms.shape}")
    umin, umax, vmin, vmax, rmin, rmax = _ranges(range_u, range_v, radius)
    batch, dt = uniforms.shape[0], uniforms.dtype
    rows = _rows_of(out, rows)
    out = _c2w(out, uniforms.queue, batch, dt, rows, "uniforms")
    if batch:
        k = get_kernel(uniforms.context, "poses", "poses_from_uniforms", BuildOptions(dtype=dt))
        k(uniforms.queue, (round_up(batch, WG),), (WG,), np.uint64(batch), np.uint32(rows),
          *(real(dt, x) for x in (umin, umax, vmin, vmax, rmin, rmax)),
          *buffer_and_offset(uniforms, "uniforms"), *buffer_and_offset(out, "c2w"))
    return out


def poses_from_angles(azimuth_deg, polar_deg, radius, out=None, rows=3):
    """azimuth, polar (degrees, polar from +z) and radius, each [B] → c2w."""
    arrays = (azimuth_deg, polar_deg, radius)
    names = ("azimuth_deg", "polar_deg", "radius")
    dt = azimuth_deg.dtype
    if dt not in (np.float32, np.float64):
        raise TypeError(f"poses: 'azimuth_deg' must be float32 or float64, is {dt}")
    for a, n in zip(arrays, names):
        if a.ndim != 1 or a.shape != azimuth_deg.shape:
            raise ValueError(f"poses: '{n}' must be [B] like 'azimuth_deg' {azimuth_deg.shape}, is {a.shape}")
        if a.dtype != dt:
            raise TypeError(f"poses: '{n}' is {a.dtype}, 'azimuth_deg' is {dt}")
    batch = azimuth_deg.shape[0]
    rows = _rows_of(out, rows)
    out = _c2w(out, azimuth_deg.queue, batch, dt, rows, "azimuth_deg")
    if batch:
        k = get_kernel(azimuth_deg.context, "poses", "poses_from_angles", BuildOptions(dtype=dt))
        args = [np.uint64(batch), np.uint32(rows)]
        for a, n in zip(arrays, names):
            args.extend(buffer_and_offset(a, n))
        k(azimuth_deg.queue, (round_up(batch, WG),), (WG,), *args, *buffer_and_offset(out, "c2w"))
    return out


def poses_sample(queue, batch, seed, stream=0, counter=0, range_u=(0.0, 1.0), range_v=(0.0, 1.0),
                 radius=1.0, dtype=np.float32, out=None, scratch=None, rows=3):
    """B random poses: rng_uniform into scratch [B, 3] (elements counter …
    counter + 3B − 1: pose b uses counter + 3b + (0, 1, 2) for u, v, r),
    then poses_from_uniforms. Continue the stream at counter + 3B."""
    _ranges(range_u, range_v, radius)  # fail before drawing anything
    if scratch is None:
        scratch = cla.empty(queue, (batch, 3), dtype)
    if scratch.shape != (batch, 3) or scratch.dtype != np.dtype(dtype):
        raise ValueError(f"poses: 'scratch' must be {(batch, 3)} {np.dtype(dtype)}, is {scratch.shape} {scratch.dtype}")
    rng_uniform(seed, stream, counter, out=scratch)
    return poses_from_uniforms(scratch, range_u, range_v, radius, out=out, rows=rows)
