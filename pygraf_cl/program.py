"""Kernel sources, include resolution and the program cache.

Sources come from ``$GRAF_CL_KERNEL_DIR`` when set, else the ``kernels/``
folder installed inside this package, else the source tree's ``kernels/``.
``#include "x.clh"`` lines are replaced by that header, once each, exactly as
host/src/program.c does, so both sides compile identical text.
"""
import contextlib
import hashlib
import os
import re
import threading

import numpy as np
import pyopencl as cl

from .options import BuildOptions

_HERE = os.path.dirname(os.path.abspath(__file__))
_INCLUDE = re.compile(r'^[ \t]*#include "([^"]{1,63})"')
_override = threading.local()


def _find_default_dir():
    packaged = os.path.join(_HERE, "kernels")
    return packaged if os.path.isdir(packaged) else os.path.join(os.path.dirname(_HERE), "kernels")


# The kernels/ folder installed inside this package, else the source tree's
# (fixed for the life of the process; looked up once: kernel_dir() runs on
# every launch).
_DEFAULT_DIR = _find_default_dir()


def kernel_dir():
    """The folder kernel sources are read from."""
    return getattr(_override, "path", None) or os.environ.get("GRAF_CL_KERNEL_DIR") or _DEFAULT_DIR


@contextlib.contextmanager
def kernel_dir_override(path):
    """Builds kernels from another folder inside the block (tests use this to
    plant broken kernels). Headers missing there come from the usual place."""
    previous = getattr(_override, "path", None)
    _override.path = path
    try:
        yield
    finally:
        _override.path = previous


def _read(name):
    for folder in dict.fromkeys([kernel_dir(), _DEFAULT_DIR]):
        path = os.path.join(folder, name)
        if os.path.exists(path):
            with open(path, "rb") as f:
                return f.read().decode()
    raise FileNotFoundError(f"kernel source '{name}' not found in {kernel_dir()}")


def _signature(names):
    """(path, mtime, size) of the files a source was assembled from."""
    sig = []
    for name in names:
        for folder in dict.fromkeys([kernel_dir(), _DEFAULT_DIR]):
            try:
                st = os.stat(os.path.join(folder, name))
            except OSError:
                continue
            sig.append((folder, name, st.st_mtime_ns, st.st_size))
            break
    return tuple(sig)


# (kernel folder, file) → (files read, their signature, text, sha256 of the
# text): wrappers ask for their source on every call, and reading + scanning
# it costs ~1 ms, hashing it ~30 us.
_source_cache = {}


def load_source(file_name):
    """The text the compiler sees for kernels/<file_name> (re-read when any
    of its files changes)."""
    return _source_entry(file_name)[2]


def _source_entry(file_name):
    key = (kernel_dir(), file_name)
    hit = _source_cache.get(key)
    if hit is not None and _signature(hit[0]) == hit[1]:
        return hit
    out, seen = [], set()
    for line in _read(file_name).splitlines(keepends=True):
        m = _INCLUDE.match(line)
        if not m:
            out.append(line)
            continue
        header = m.group(1)
        if header not in seen and len(seen) < 16:
            seen.add(header)
            out.append(_read(header) + "\n")
    text = "".join(out)
    names = [file_name] + sorted(seen)
    entry = (names, _signature(names), text, hashlib.sha256(text.encode()).hexdigest())
    _source_cache[key] = entry
    return entry


_cache = {}
_cache_lock = threading.Lock()


def random123_dir():
    """Where Random123/philox.h lives: $GRAF_CL_RANDOM123_DIR, else the usual
    system folders. Like the C library, this is an include path, not part
    of the option string."""
    candidates = [os.environ.get("GRAF_CL_RANDOM123_DIR"), "/usr/include", "/usr/local/include"]
    for folder in filter(None, candidates):
        if os.path.exists(os.path.join(folder, "Random123", "philox.h")):
            return folder
    raise FileNotFoundError("Random123/philox.h not found (install librandom123-dev or set "
                            "GRAF_CL_RANDOM123_DIR)")


def get_program(context, family, options=BuildOptions()):
    """Builds (or reuses) kernels/<family>.cl for context's first device."""
    _, _, source, digest = _source_entry(family + ".cl")
    flags = options.to_string()
    if "<Random123/" in source:
        flags += f" -I {random123_dir()}"
    device = context.devices[0]
    key = (context.int_ptr, device.int_ptr, digest, flags)
    with _cache_lock:
        prog = _cache.get(key)
        if prog is None:
            prog = cl.Program(context, source).build(options=flags)
            _cache[key] = prog
    return prog


class TypedKernel:
    """A cl.Kernel whose scalar argument types are declared
    (set_scalar_arg_dtypes) on its first launch, from the numpy scalars the
    wrappers pass (every scalar must be a numpy scalar, as pyopencl requires
    of undeclared kernels; buffers and None get no type). Measured with
    pyopencl 2026.1: an undeclared numpy scalar costs ~13 us in set_arg, so
    a 14-argument launch took ~120-180 us of host time, the declared one
    ~4 us. Called like a cl.Kernel: k(queue, global_size, local_size, *args)."""

    __slots__ = ("kernel", "typed")

    def __init__(self, kernel):
        self.kernel, self.typed = kernel, False

    def __call__(self, queue, global_size, local_size, *args):
        if not self.typed:
            self.kernel.set_scalar_arg_dtypes(
                [type(a) if isinstance(a, np.generic) else None for a in args])
            self.typed = True
        return self.kernel(queue, global_size, local_size, *args)


_kernels = {}


def get_kernel(context, family, name, options=BuildOptions()):
    """One TypedKernel per (program, name): launches are then cheap."""
    prog = get_program(context, family, options)
    key = (id(prog), name)
    entry = _kernels.get(key)
    if entry is None:
        entry = (prog, TypedKernel(cl.Kernel(prog, name)))  # holding prog keeps id(prog) unique
        _kernels[key] = entry
    return entry[1]


_fast = {}


def cached_kernel(context, family, name, options=BuildOptions()):
    """get_kernel, memoised per (context, kernel folder, family, name,
    options) without get_kernel's check that the source files are unchanged
    (~20 us a call: it stat()s them), for the small, frequent launches of the
    layer wrappers. A changed kernel folder (kernel_dir_override, as the
    planted-kernel tests use) is a new key."""
    key = (context.int_ptr, kernel_dir(), family, name, options)
    k = _fast.get(key)
    if k is None:
        k = _fast[key] = get_kernel(context, family, name, options)
    return k


def default_queue(selector=None):
    """A queue on the device $GRAF_CL_DEVICE selects (same grammar as C:
    "P:D", indices or case-insensitive name substrings), else the first."""
    selector = os.environ.get("GRAF_CL_DEVICE", "") if selector is None else selector
    # Split at the first ':' like host/src/context.c; a bare "D" is a device.
    pp, _, dp = selector.partition(":") if ":" in selector else ("", "", selector)

    def matches(part, index, name):
        return not part or (part.isdigit() and int(part) == index) or part.lower() in name.lower()

    for pi, platform in enumerate(cl.get_platforms()):
        if not matches(pp, pi, platform.name):
            continue
        for di, device in enumerate(platform.get_devices()):
            if matches(dp, di, device.name):
                return cl.CommandQueue(cl.Context([device]))
    raise RuntimeError(f"no OpenCL device matches selector '{selector}' (GRAF_CL_DEVICE)")


def buffer_and_offset(array, name):
    """(cl.Buffer, element offset) of a pyopencl array, as kernels take them."""
    if array.base_data is None:
        raise ValueError(f"'{name}' has no device buffer")
    if array.offset % array.dtype.itemsize:
        raise ValueError(f"'{name}': byte offset {array.offset} is not a multiple of {array.dtype.itemsize}")
    if not array.flags.c_contiguous:
        raise ValueError(f"'{name}' must be C-contiguous")
    return array.base_data, np.uint64(array.offset // array.dtype.itemsize)


def real(dtype, value):
    """A scalar as the kernels' `real`."""
    return np.dtype(dtype).type(value)


def round_up(n, m):
    return (n + m - 1) // m * m
