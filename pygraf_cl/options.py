"""The option builder: configuration → OpenCL build flags.

Mirrors host/src/options.c byte for byte (tests/test_options.py runs both).
"""
from dataclasses import dataclass

import numpy as np

# Bit order is the order of the C enum graf_feature and of the option string.
FEATURES = (
    "stable_compositing", "white_background", "density_noise",
    "shading_lambert", "shading_specular", "shadows",
    "ambient", "antialias", "background_colour",
)

DTYPES = {np.dtype(np.float32): 0, np.dtype(np.float64): 1}

_MAX_WG_EDGE = 1024
_MAX_TILE = 64


@dataclass(frozen=True)
class BuildOptions:
    """Everything that changes a kernel's compiled code."""
    dtype: object = np.float32
    fast_math: bool = False
    wg_x: int = 64
    wg_y: int = 1
    tile_m: int = 0  # 0: the kernel's own default
    tile_n: int = 0
    features: frozenset = frozenset()

    def to_string(self):
        dt = np.dtype(self.dtype)
        if dt not in DTYPES:
            raise ValueError(f"build options: dtype must be float32 or float64, got {dt}")
        wg_x = self.wg_x or 64
        wg_y = self.wg_y or 1
        if wg_x > _MAX_WG_EDGE or wg_y > _MAX_WG_EDGE or wg_x < 0 or wg_y < 0:
            raise ValueError(f"build options: work-group {wg_x}x{wg_y} exceeds {_MAX_WG_EDGE} per edge")
        if not (0 <= self.tile_m <= _MAX_TILE and 0 <= self.tile_n <= _MAX_TILE):
            raise ValueError(f"build options: tile {self.tile_m}x{self.tile_n} exceeds {_MAX_TILE}")
        unknown = set(self.features) - set(FEATURES)
        if unknown:
            raise ValueError(f"build options: unknown features {sorted(unknown)}; known: {FEATURES}")
        parts = [f"-cl-std=CL1.2 -DGRAF_DTYPE={DTYPES[dt]} -DGRAF_WG_X={wg_x} -DGRAF_WG_Y={wg_y}"]
        if self.tile_m:
            parts.append(f"-DGRAF_TILE_M={self.tile_m}")
        if self.tile_n:
            parts.append(f"-DGRAF_TILE_N={self.tile_n}")
        if self.fast_math:
            parts.append("-DGRAF_FAST_MATH=1 -cl-fast-relaxed-math")
        parts.extend(f"-DGRAF_FEATURE_{name.upper()}=1" for name in FEATURES if name in self.features)
        return " ".join(parts)
