"""Wrappers of kernels/patch.cl (C: host/src/ops/patch.c): bilinear patches
of real images, equal to grid_sample(bilinear, align_corners=True, zeros).

images [N, H, W, C] (NHWC) float32/float64 in [−1, 1], or uint8 (converted
as u/255·2 − 1); params [B, 3] = (s, dx, dy) as for rays.rays_patch;
indices [B] uint32 (image of each patch; None: patch b from image b);
out [B, C, K, K] (NCHW, params' dtype). No backward: real patches need no gradient.
"""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, round_up

WG = 64


def patch_extract(images, params, K, indices=None, out=None):
    """Returns out [B, C, K, K], of params' dtype (float images must share it)."""
    if images.ndim != 4:
        raise ValueError(f"patch: 'images' must be [N, H, W, C], is {images.shape}")
    dt = params.dtype
    if dt not in (np.float32, np.float64):
        raise TypeError(f"patch: 'params' must be float32 or float64, is {dt}")
    if images.dtype == np.uint8:
        kernel = "patch_extract_u8"
    elif images.dtype in (np.float32, np.float64):
        kernel = "patch_extract"
        if images.dtype != dt:
            raise TypeError(f"patch: 'params' is {dt}, 'images' is {images.dtype}")
    else:
        raise TypeError(f"patch: 'images' must be uint8, float32 or float64, is {images.dtype}")
    N, H, W, C = images.shape
    if not isinstance(K, (int, np.integer)) or K < 1:
        raise ValueError(f"patch: 'K' must be an integer >= 1, got {K}")
    if min(N, H, W, C) < 1:
        raise ValueError(f"patch: 'images' must have no empty dimension, is {images.shape}")
    if params.ndim != 2 or params.shape[1] != 3:
        raise ValueError(f"patch: 'params' must be [B, 3], is {params.shape}")
    B = params.shape[0]
    if indices is None:
        if B > N:
            raise ValueError(f"patch: without 'indices' patch b reads image b, but B={B} > N={N}")
    else:
        if indices.dtype != np.uint32:
            raise TypeError(f"patch: 'indices' must be uint32, is {indices.dtype}")
        if indices.shape != (B,):
            raise ValueError(f"patch: 'indices' must be [{B}], is {indices.shape}")
    if out is None:
        out = cla.empty(params.queue, (B, C, K, K), dt)
    if out.shape != (B, C, K, K):
        raise ValueError(f"patch: 'out' must be {(B, C, K, K)}, is {out.shape}")
    if out.dtype != dt:
        raise TypeError(f"patch: 'out' is {out.dtype}, 'params' is {dt}")
    n = out.size
    if n:
        idx = buffer_and_offset(indices, "indices") if indices is not None and B else (None, np.uint64(0))
        k = get_kernel(params.context, "patch", kernel, BuildOptions(dtype=dt))
        k(params.queue, (round_up(n, WG),), (WG,), *(np.uint64(v) for v in (B, N, H, W, C, K)),
          *buffer_and_offset(images, "images"), *buffer_and_offset(params, "params"),
          *idx, np.uint32(indices is not None), *buffer_and_offset(out, "out"))
    return out
