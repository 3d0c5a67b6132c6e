"""The per-device tuning table of the linear-layer GEMMs, as
host/src/ops/linear_tuning.c (graf_cl/mlp.h "Tuning"; tests/test_mlp.py
checks that the two tables hold the same rows).

Rows are tried in order: the first whose device type, vendor and native float
vector width match wins; the last row, "default", matches every device.
GRAF_CL_LINEAR_TUNING overrides: a row name, or "TMxTN,WXxWY" for every op.
"""
import os
import re
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

OPS = ("forward", "backward_input", "backward_weight")


@dataclass(frozen=True)
class LinearTuning:
    """Register tile (tile_m rows × tile_n columns per work-item) and work-group
    (wg_x column tiles × wg_y row tiles). Zero fields take the defaults."""
    tile_m: int = 0
    tile_n: int = 0
    wg_x: int = 0
    wg_y: int = 0


@dataclass(frozen=True)
class TuningRow:
    name: str
    device_type: int   # cl.device_type bits, 0: any
    vendor: str        # substring of the device vendor (case-insensitive), None: any
    vector_width: int  # native float vector width, 0: any
    ops: tuple         # per op in OPS: (float32, float64) LinearTuning


T = LinearTuning
CPU, GPU = cl.device_type.CPU, cl.device_type.GPU
TABLE = (
    TuningRow("cpu-avx512", CPU, None, 16, ((T(8, 32, 8, 4), T(8, 16, 8, 4)),
                                           (T(8, 32, 8, 4), T(8, 16, 8, 4)),
                                           (T(8, 32, 8, 32), T(8, 16, 16, 16)))),
    TuningRow("cpu-avx2", CPU, None, 8, ((T(6, 16, 8, 4), T(6, 8, 8, 4)),
                                        (T(6, 16, 8, 4), T(6, 8, 8, 4)),
                                        (T(6, 16, 16, 43), T(6, 8, 32, 43)))),
    TuningRow("gpu", GPU, None, 0, ((T(4, 4, 16, 8), T(2, 4, 16, 8)),
                                   (T(4, 4, 16, 8), T(2, 4, 16, 8)),
                                   (T(4, 4, 16, 16), T(2, 4, 16, 16)))),
    TuningRow("default", 0, None, 0, ((T(4, 16, 8, 4), T(4, 8, 8, 4)),
                                     (T(4, 16, 8, 4), T(4, 8, 8, 4)),
                                     (T(4, 16, 16, 64), T(4, 8, 32, 64)))),
)
ROW_NAMES = tuple(r.name for r in TABLE)


def match(device_type, vendor, vector_width):
    """The first row matching these device properties."""
    for r in TABLE:
        if r.device_type and not (r.device_type & device_type):
            continue
        if r.vendor and not (vendor and r.vendor.lower() in vendor.lower()):
            continue
        if r.vector_width and r.vector_width != vector_width:
            continue
        return r
    return TABLE[-1]


def _override():
    """(row or None, LinearTuning for every op or None) from GRAF_CL_LINEAR_TUNING."""
    env = os.environ.get("GRAF_CL_LINEAR_TUNING", "")
    if not env:
        return None, None
    for r in TABLE:
        if env == r.name:
            return r, None
    m = re.fullmatch(r"(\d+)x(\d+),(\d+)x(\d+)", env)
    if m:
        t = T(*map(int, m.groups()))
        if all((t.tile_m, t.tile_n, t.wg_x, t.wg_y)) and t.tile_m <= 64 and t.tile_n <= 64:
            return None, t
    raise ValueError(f"GRAF_CL_LINEAR_TUNING='{env}': neither a row name "
                     f"({', '.join(ROW_NAMES)}) nor TMxTN,WXxWY (tiles 1..64)")


def row_for(device):
    """The row the ops use on this pyopencl device, after GRAF_CL_LINEAR_TUNING."""
    row, _ = _override()
    return row or match(device.type, device.vendor, device.native_vector_width_float)


def _narrow_heads(op, cols, t):
    """The 1- and 3-wide heads: a wide tile would gather clamped columns."""
    if cols > 4:
        return t
    return T(t.tile_m, 4, 1, 32 if op == "backward_weight" else 16)


def device_tuning(device, op, dtype, cols):
    """As graf_linear_device_tuning: what `op` uses on `device` for `cols`
    output columns of its GEMM when no tuning is given."""
    if op not in OPS:
        raise ValueError(f"op must be one of {OPS}, got {op!r}")
    row, every = _override()
    row = row or match(device.type, device.vendor, device.native_vector_width_float)
    t = every or row.ops[OPS.index(op)][np.dtype(dtype) == np.float64]
    return _narrow_heads(op, cols, t)


def default_tuning(op, dtype, cols):
    """As graf_linear_default_tuning: the "default" row, for no particular device."""
    if op not in OPS:
        raise ValueError(f"op must be one of {OPS}, got {op!r}")
    return _narrow_heads(op, cols, TABLE[-1].ops[OPS.index(op)][np.dtype(dtype) == np.float64])
