"""Wrappers of kernels/augment.cl (C: host/src/ops/augment.c, graf_cl/augment.h):
the chairs generator's target augmentation driven by θ [B, 8].

theta [B, 8] = dx, dy, angle, log zoom_x, log zoom_y, log saturation,
log brightness, hue (θ = 0: identity). images [N, H, H, 4] NHWC (RGB in
[0, 1], mask as channel 3), float of theta's dtype or uint8 (u/255);
indices [B] uint32 or None. Outputs rgb [B, 3, S, S], mask [B, CM, S, S].
No backward: targets are data.
"""
import math

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up

WG = 64
PARAMS = 8
BLACK, WHITE = 0, 1
# dx, dy, angle, log zoom, log squeeze, log saturation, log brightness, hue
# (chairs.md §A.1, the authors' 64- and 128-px configs).
DEFAULT_SPREADS = (0.1, 0.1, 0.2, 0.3, 0.1, 0.7, 0.7, 1.5)


def schedule(c0, c1, gamma, iteration):
    """The authors' ramp: c0 + (c1 − c0)·(2/(1 + e^(−γ·iteration)) − 1)."""
    return c0 + (c1 - c0) * (2.0 / (1.0 + math.exp(-gamma * iteration)) - 1.0)


def augment_theta(u, spread=DEFAULT_SPREADS, coeff=1.0, out=None):
    """theta [B, 8] from uniforms u [B, 8] (out may be u: in place)."""
    if u.dtype not in (np.float32, np.float64):
        raise TypeError(f"augment_theta: 'u' must be float32 or float64, is {u.dtype}")
    if u.ndim != 2 or u.shape[1] != PARAMS:
        raise ValueError(f"augment_theta: 'u' must be [B, 8], is {u.shape}")
    spread = [float(s) for s in spread]
    if len(spread) != PARAMS:
        raise ValueError(f"augment_theta: 'spread' needs 8 values, got {len(spread)}")
    for k, s in enumerate(spread):
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"augment_theta: spread[{k}] must be finite and >= 0, got {s}")
    coeff = float(coeff)
    if not (math.isfinite(coeff) and coeff >= 0):
        raise ValueError(f"augment_theta: 'coeff' must be finite and >= 0, got {coeff}")
    out = cla.empty_like(u) if out is None else out
    if out.shape != u.shape or out.dtype != u.dtype:
        raise ValueError(f"augment_theta: 'out' must be {u.shape} {u.dtype}, is {out.shape} {out.dtype}")
    B = u.shape[0]
    if B:
        k = get_kernel(u.context, "augment", "augment_theta", BuildOptions(dtype=u.dtype))
        k(u.queue, (round_up(B, WG),), (WG,), np.uint64(B), real(u.dtype, coeff),
          *(real(u.dtype, s) for s in spread), *buffer_and_offset(u, "u"), *buffer_and_offset(out, "out"))
    return out


def augment_target(images, theta, size, indices=None, mask_channels=3, background=BLACK,
                   rgb=None, mask=None):
    """Returns (rgb [B, 3, size, size], mask [B, mask_channels, size, size])."""
    dt = theta.dtype
    if dt not in (np.float32, np.float64):
        raise TypeError(f"augment: 'theta' must be float32 or float64, is {dt}")
    if images.dtype == np.uint8:
        kernel = "augment_target_u8"
    elif images.dtype == dt:
        kernel = "augment_target"
    else:
        raise TypeError(f"augment: 'images' must be uint8 or {dt} (theta's dtype), is {images.dtype}")
    if images.ndim != 4 or images.shape[2] != images.shape[1] or images.shape[3] != 4 or min(images.shape) < 1:
        raise ValueError(f"augment: 'images' must be [N, H, H, 4] (square RGB + mask), is {images.shape}")
    if theta.ndim != 2 or theta.shape[1] != PARAMS:
        raise ValueError(f"augment: 'theta' must be [B, 8], is {theta.shape}")
    if not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"augment: 'size' must be an integer >= 1, got {size}")
    if mask_channels not in (1, 3):
        raise ValueError(f"augment: 'mask_channels' must be 1 or 3, got {mask_channels}")
    if background not in (BLACK, WHITE):
        raise ValueError(f"augment: 'background' must be BLACK (0) or WHITE (1), got {background}")
    N, H = images.shape[0], images.shape[1]
    B = theta.shape[0]
    if indices is None:
        if B > N:
            raise ValueError(f"augment: without 'indices' target b reads image b, but B={B} > N={N}")
    elif indices.dtype != np.uint32 or indices.shape != (B,):
        raise ValueError(f"augment: 'indices' must be uint32 [{B}], is {indices.dtype} {indices.shape}")
    shapes = {"rgb": (B, 3, size, size), "mask": (B, mask_channels, size, size)}
    rgb = cla.empty(theta.queue, shapes["rgb"], dt) if rgb is None else rgb
    mask = cla.empty(theta.queue, shapes["mask"], dt) if mask is None else mask
    for name, a in (("rgb", rgb), ("mask", mask)):
        if a.shape != shapes[name] or a.dtype != dt:
            raise ValueError(f"augment: '{name}' must be {shapes[name]} {dt}, is {a.shape} {a.dtype}")
    if B:
        idx = buffer_and_offset(indices, "indices") if indices is not None else (None, np.uint64(0))
        k = get_kernel(theta.context, "augment", kernel, BuildOptions(dtype=dt))
        k(theta.queue, (round_up(B * size * size, WG),), (WG,),
          *(np.uint64(v) for v in (B, N, H, size, mask_channels)), np.uint32(background),
          *buffer_and_offset(images, "images"), *idx, np.uint32(indices is not None),
          *buffer_and_offset(theta, "theta"), *buffer_and_offset(rgb, "rgb"), *buffer_and_offset(mask, "mask"))
    return rgb, mask
