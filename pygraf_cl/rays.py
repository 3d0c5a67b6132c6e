"""Wrappers of kernels/rays.cl (C: host/src/ops/rays.c): GRAF's pinhole rays
and FlexGridRaySampler patches. kernels/rays.cl states the conventions.
No gradients: rays depend only on sampled poses and patch parameters.
"""
import math

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up

WG = 64


def _check_c2w(c2w):
    if c2w.dtype not in (np.float32, np.float64):
        raise TypeError(f"rays: 'c2w' must be float32 or float64, is {c2w.dtype}")
    if c2w.ndim != 3 or c2w.shape[1] not in (3, 4) or c2w.shape[2] != 4:
        raise ValueError(f"rays: 'c2w' must be [B, 3, 4] or [B, 4, 4], is {c2w.shape}")


def _check_sizes(**sizes):
    for name, value in sizes.items():
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"rays: '{name}' must be an integer >= 1, got {value}")


def _check_focal(focal):
    if not (math.isfinite(focal) and focal > 0):
        raise ValueError(f"rays: 'focal' must be finite and > 0, got {focal}")


def _outputs(queue, shape, dtype, named):
    result = []
    for name, a in named:
        if a is None:
            a = cla.empty(queue, shape, dtype)
        if a.shape != shape:
            raise ValueError(f"rays: '{name}' must be {shape}, is {a.shape}")
        if a.dtype != dtype:
            raise TypeError(f"rays: '{name}' is {a.dtype}, 'c2w' is {np.dtype(dtype)}")
        result.append(a)
    return result


def rays_full(c2w, H, W, focal, rays_o=None, rays_d=None):
    """All H·W rays of each camera: (rays_o, rays_d), each [B, H·W, 3], pixel
    p = j·W + i (row j, column i)."""
    _check_c2w(c2w)
    _check_sizes(H=H, W=W)
    _check_focal(focal)
    B = c2w.shape[0]
    rays_o, rays_d = _outputs(c2w.queue, (B, H * W, 3), c2w.dtype, (("rays_o", rays_o), ("rays_d", rays_d)))
    n = B * H * W
    if n:
        k = get_kernel(c2w.context, "rays", "rays_full", BuildOptions(dtype=c2w.dtype))
        k(c2w.queue, (round_up(n, WG),), (WG,), np.uint64(B), np.uint64(H), np.uint64(W),
          np.uint32(c2w.shape[1]), real(c2w.dtype, focal), *buffer_and_offset(c2w, "c2w"),
          *buffer_and_offset(rays_o, "rays_o"), *buffer_and_offset(rays_d, "rays_d"))
    return rays_o, rays_d


def rays_patch(c2w, params, H, W, focal, K, rays_o=None, rays_d=None):
    """K×K rays per camera at the patch params [B, 3] = (s, dx, dy) give:
    (rays_o, rays_d), each [B, K·K, 3], ray p = j·K + i (patch row j, column i)."""
    _check_c2w(c2w)
    _check_sizes(H=H, W=W, K=K)
    _check_focal(focal)
    B = c2w.shape[0]
    if params.shape != (B, 3):
        raise ValueError(f"rays: 'params' must be {(B, 3)}, is {params.shape}")
    if params.dtype != c2w.dtype:
        raise TypeError(f"rays: 'params' is {params.dtype}, 'c2w' is {c2w.dtype}")
    rays_o, rays_d = _outputs(c2w.queue, (B, K * K, 3), c2w.dtype, (("rays_o", rays_o), ("rays_d", rays_d)))
    n = B * K * K
    if n:
        k = get_kernel(c2w.context, "rays", "rays_patch", BuildOptions(dtype=c2w.dtype))
        k(c2w.queue, (round_up(n, WG),), (WG,), np.uint64(B), np.uint64(K), np.uint64(H), np.uint64(W),
          np.uint32(c2w.shape[1]), real(c2w.dtype, focal), *buffer_and_offset(c2w, "c2w"),
          *buffer_and_offset(params, "params"), *buffer_and_offset(rays_o, "rays_o"),
          *buffer_and_offset(rays_d, "rays_d"))
    return rays_o, rays_d


def _check_scales(min_scale, max_scale):
    if not (math.isfinite(min_scale) and math.isfinite(max_scale) and 0 < min_scale <= max_scale <= 1):
        raise ValueError(f"rays: scales must satisfy 0 < min_scale <= max_scale <= 1, got "
                         f"min_scale={min_scale}, max_scale={max_scale}")


def patch_params(uniforms, min_scale, max_scale=1.0, out=None):
    """uniforms [B, 3] in [0, 1) → params [B, 3] = (s, dx, dy):
    s = min + (max − min)·U0, d = (1 − s)·(2U − 1) per axis."""
    if uniforms.dtype not in (np.float32, np.float64):
        raise TypeError(f"rays: 'uniforms' must be float32 or float64, is {uniforms.dtype}")
    if uniforms.ndim != 2 or uniforms.shape[1] != 3:
        raise ValueError(f"rays: 'uniforms' must be [B, 3], is {uniforms.shape}")
    _check_scales(min_scale, max_scale)
    if out is None:
        out = cla.empty_like(uniforms)
    if out.shape != uniforms.shape:
        raise ValueError(f"rays: 'params' must be {uniforms.shape}, is {out.shape}")
    if out.dtype != uniforms.dtype:
        raise TypeError(f"rays: 'params' is {out.dtype}, 'uniforms' is {uniforms.dtype}")
    B = uniforms.shape[0]
    if B:
        dt = uniforms.dtype
        k = get_kernel(uniforms.context, "rays", "patch_params", BuildOptions(dtype=dt))
        k(uniforms.queue, (round_up(B, WG),), (WG,), np.uint64(B), real(dt, min_scale), real(dt, max_scale),
          *buffer_and_offset(uniforms, "uniforms"), *buffer_and_offset(out, "params"))
    return out


def patch_min_scale(iteration, min_scale, max_scale=1.0, scale_anneal=-1.0):
    """GRAF's annealed lower bound of the patch scale at `iteration`:
    min(0.9, max(min_scale, max_scale·exp(−k·scale_anneal))), k = 3·(it // 1000),
    when scale_anneal > 0; else min_scale (no 0.9 cap, as GRAF)."""
    if not isinstance(iteration, (int, np.integer)) or iteration < 0:
        raise ValueError(f"rays: 'iteration' must be an integer >= 0, got {iteration}")
    _check_scales(min_scale, max_scale)
    if not math.isfinite(scale_anneal):
        raise ValueError(f"rays: 'scale_anneal' must be finite, got {scale_anneal}")
    if scale_anneal <= 0:
        return float(min_scale)
    k = int(iteration) // 1000 * 3
    return min(0.9, max(float(min_scale), max_scale * math.exp(-k * scale_anneal)))
