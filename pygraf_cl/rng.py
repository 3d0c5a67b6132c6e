"""Wrappers of kernels/rng.cl (C: host/src/ops/rng.c): Philox4x32-10 draws.

A draw is keyed by ``seed`` (64-bit), ``stream`` (32-bit) and ``counter``
(64-bit, in elements): output element i is a function of
(seed, stream, counter + i) only (kernels/rng.cl documents which Philox words
feed it), so drawing n elements and then continuing at ``counter + n`` never
repeats a number. No gradients: random numbers are inputs of training.

Each wrapper takes ``out=`` (any shape, C-contiguous) or ``queue`` and
``shape`` (and ``dtype``), and returns the array. ``wg_x`` picks the
work-group size the kernel is built for (results never depend on it).
"""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, round_up

_U64 = (1 << 64) - 1


def _keys(seed, stream, counter):
    for name, value, top in (("seed", seed, _U64), ("stream", stream, 0xFFFFFFFF), ("counter", counter, _U64)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise TypeError(f"rng: '{name}' must be an integer, got {type(value).__name__}")
        if not 0 <= int(value) <= top:
            raise ValueError(f"rng: '{name}' must be in [0, {top}], got {value}")
    return np.uint64(seed), np.uint32(stream), np.uint64(counter)


def _output(out, queue, shape, dtype, allowed):
    if out is None:
        if queue is None or shape is None:
            raise ValueError("rng: pass out=, or queue and shape")
        out = cla.empty(queue, shape, dtype)
    if out.dtype not in allowed:
        raise TypeError(f"rng: 'out' must be {' or '.join(np.dtype(d).name for d in allowed)}, is {out.dtype}")
    return out


def _launch(kernel, per_block, out, seed, stream, counter, wg_x, opts):
    seed, stream, counter = _keys(seed, stream, counter)
    n = out.size
    if n == 0:
        return out
    blocks = (int(counter) % per_block + n + per_block - 1) // per_block
    k = get_kernel(out.context, "rng", kernel, opts)
    k(out.queue, (round_up(blocks, wg_x),), (wg_x,), np.uint64(n), seed, stream, counter,
      *buffer_and_offset(out, "out"))
    return out


def _per_block(dtype):
    return 2 if np.dtype(dtype) == np.float64 else 4


def rng_uniform(seed, stream=0, counter=0, out=None, queue=None, shape=None, dtype=np.float32, wg_x=64):
    """U[0, 1): float32 from 24 random bits (like torch.rand), float64 from 53."""
    out = _output(out, queue, shape, dtype, (np.float32, np.float64))
    return _launch("rng_uniform", _per_block(out.dtype), out, seed, stream, counter, wg_x,
                   BuildOptions(dtype=out.dtype, wg_x=wg_x))


def rng_normal(seed, stream=0, counter=0, out=None, queue=None, shape=None, dtype=np.float32, wg_x=64):
    """N(0, 1) by Box–Muller from uniforms in (0, 1], so log never sees 0."""
    out = _output(out, queue, shape, dtype, (np.float32, np.float64))
    return _launch("rng_normal", _per_block(out.dtype), out, seed, stream, counter, wg_x,
                   BuildOptions(dtype=out.dtype, wg_x=wg_x))


def rng_philox_raw(seed, stream=0, counter=0, out=None, queue=None, shape=None, wg_x=64):
    """The raw uint32 Philox words: element i is word counter + i of the draw."""
    out = _output(out, queue, shape, np.uint32, (np.uint32,))
    return _launch("rng_philox_raw", 4, out, seed, stream, counter, wg_x, BuildOptions(wg_x=wg_x))
