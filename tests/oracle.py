"""The torch oracle: proves that a kernel equals torch, not merely that it runs.

``Oracle.check`` runs a kernel wrapper and a torch reference **in float64** on
the same (dtype-rounded) inputs, and then insists on all of:

* every input buffer, guard bands included, is bit-for-bit unchanged;
* every output buffer sits at a random non-zero offset inside a larger
  buffer whose guard bands before and after are poisoned and must stay so
  (catches out-of-bounds writes);
* the output itself starts poisoned and no poison may survive (catches
  elements the kernel never wrote);
* shapes agree; NaN and ±Inf sit at the same positions as in torch;
* finite values agree: |got − want| ≤ atol + rtol·|want| element-wise.

Tolerances are stated per dtype and kind (``TOLERANCES``); a test that needs
another one passes it explicitly with a comment saying why.

Inputs are fresh random numbers each run. The seed is printed in every
failure message; ``GRAF_TEST_SEED=<n>`` replays a run.
"""
import os
import secrets

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import torch

# (rtol, atol) against float64 torch. float32: the bar (forward 1e-5,
# gradients 1e-4 relative); atol covers results that cancel to ~0.
TOLERANCES = {
    ("float32", "forward"): (1e-5, 1e-6),
    ("float32", "gradient"): (1e-4, 1e-5),
    ("float64", "forward"): (1e-12, 1e-13),
    ("float64", "gradient"): (1e-11, 1e-12),
}

# NaN bit patterns with a payload no arithmetic produces: a kernel's own NaN
# is canonical (0x7fc00000), so "still poison" means "never written".
POISON_BITS = {np.dtype(np.float32): np.uint32(0x7FA5A5A5),
               np.dtype(np.float64): np.uint64(0x7FF4A5A5A5A5A5A5)}
UINT_OF = {np.dtype(np.float32): np.uint32, np.dtype(np.float64): np.uint64}
MAX_GUARD = 19  # guard band lengths are drawn in [1, MAX_GUARD] elements


def fresh_seed():
    env = os.environ.get("GRAF_TEST_SEED")
    return int(env) if env else secrets.randbits(32)


class HarnessFailure(AssertionError):
    """Raised when a kernel disagrees with torch or breaks a buffer rule."""


class Placed:
    """A device array at an offset inside a bigger, guarded buffer."""

    def __init__(self, queue, host, guard_before, guard_after, poison_body):
        dtype = host.dtype
        self.dtype, self.shape = dtype, host.shape
        self.before, self.n = guard_before, host.size
        total = guard_before + host.size + guard_after
        whole = np.full(total, POISON_BITS[dtype], dtype=UINT_OF[dtype]).view(dtype)
        if not poison_body:
            whole[guard_before:guard_before + host.size] = host.ravel()
        self.initial = whole.copy()
        self.whole = cla.to_device(queue, whole)
        # A view with a non-zero byte offset, exactly what a user's slice gives.
        self.array = self.whole[guard_before:guard_before + host.size].reshape(host.shape)

    def read(self):
        return self.whole.get()

    def body(self, whole):
        return whole[self.before:self.before + self.n].reshape(self.shape)


def _bits(a):
    return a.view(UINT_OF[a.dtype])


class Oracle:
    def __init__(self, queue, seed=None):
        self.queue = queue
        self.seed = fresh_seed() if seed is None else seed
        self.rng = np.random.default_rng(self.seed)

    # ------------------------------------------------------------ inputs
    def randn(self, *shape, scale=1.0):
        return self.rng.standard_normal(shape) * scale

    def uniform(self, low, high, *shape):
        return self.rng.uniform(low, high, shape)

    def _guards(self):
        return int(self.rng.integers(1, MAX_GUARD + 1)), int(self.rng.integers(1, MAX_GUARD + 1))

    # ------------------------------------------------------------- check
    def check(self, run, reference, inputs, outputs, dtype=np.float32, kind="forward",
              tol=None, scalars=None, kinds=None):
        """Runs `run(**device_inputs, **device_outputs, **scalars)` and
        `reference(**torch_float64_inputs, **scalars)` and compares.

        inputs:  name → numpy array (any float dtype; rounded to `dtype`)
        outputs: name → shape; `reference` returns name → torch tensor
        kinds:   name → "forward"/"gradient" per output (default: `kind`)
        tol:     name → (rtol, atol) overrides, or one (rtol, atol) for all;
                 atol may be an array of the output's shape (a per-element bound)
        """
        dtype = np.dtype(dtype)
        scalars = scalars or {}
        placed_in = {}
        for name, host in inputs.items():
            host = np.ascontiguousarray(host, dtype=dtype)
            placed_in[name] = Placed(self.queue, host, *self._guards(), poison_body=False)
        placed_out = {name: Placed(self.queue, np.empty(shape, dtype), *self._guards(), poison_body=True)
                      for name, shape in outputs.items()}

        run(**{n: p.array for n, p in placed_in.items()},
            **{n: p.array for n, p in placed_out.items()}, **scalars)
        self.queue.finish()

        torch_in = {n: torch.from_numpy(p.body(p.initial).astype(np.float64)) for n, p in placed_in.items()}
        want = reference(**torch_in, **scalars)
        missing = set(outputs) - set(want)
        if missing:
            raise HarnessFailure(f"reference returned no {sorted(missing)}")

        for name, p in placed_in.items():
            if not np.array_equal(_bits(p.read()), _bits(p.initial)):
                self._fail(f"input '{name}' was modified (inputs and their guard bands must stay intact)")
        for name, p in placed_out.items():
            whole = p.read()
            self._check_guards(name, p, whole)
            got = p.body(whole)
            w = want[name].detach().to(torch.float64).numpy()
            self._compare(name, got, w, self._tol(name, dtype, kind, kinds, tol))

    def _tol(self, name, dtype, kind, kinds, tol):
        if isinstance(tol, dict) and name in tol:
            return tol[name]
        if isinstance(tol, tuple):
            return tol
        k = (kinds or {}).get(name, kind)
        return TOLERANCES[(dtype.name, k)]

    def _check_guards(self, name, p, whole):
        bits, poison = _bits(whole), POISON_BITS[p.dtype]
        before, after = bits[:p.before], bits[p.before + p.n:]
        if not (np.all(before == poison) and np.all(after == poison)):
            bad = np.flatnonzero(before != poison).tolist() + [p.before + p.n + i for i in np.flatnonzero(after != poison)]
            self._fail(f"output '{name}': write outside its {p.n} elements (guard indices {bad[:8]} "
                       f"relative to a band of {p.before} before)")
        unwritten = np.flatnonzero(bits[p.before:p.before + p.n] == poison)
        if unwritten.size:
            self._fail(f"output '{name}': {unwritten.size} of {p.n} elements never written "
                       f"(first flat indices {unwritten[:8].tolist()})")

    def _compare(self, name, got, want, tol):
        rtol, atol = tol
        if got.shape != want.shape:
            self._fail(f"output '{name}': shape {got.shape}, torch {want.shape}")
        g, w = got.astype(np.float64), want
        for what, fn in (("NaN", np.isnan), ("+Inf", lambda a: np.isposinf(a)), ("-Inf", np.isneginf)):
            if not np.array_equal(fn(g), fn(w)):
                idx = np.flatnonzero(fn(g) != fn(w))[:8]
                self._fail(f"output '{name}': {what} positions differ at flat indices {idx.tolist()} "
                           f"(got {g.ravel()[idx].tolist()}, torch {w.ravel()[idx].tolist()})")
        finite = np.isfinite(w)
        err = np.abs(g[finite] - w[finite])
        # atol may be one number or a per-element bound of the output's shape
        atol = np.broadcast_to(np.asarray(atol, dtype=np.float64), w.shape)[finite]
        bound = atol + rtol * np.abs(w[finite])
        if err.size and not np.all(err <= bound):
            ratio = err / bound
            worst = int(np.argmax(ratio))
            flat = np.flatnonzero(finite)[worst]
            self._fail(f"output '{name}': {int(np.sum(err > bound))} of {err.size} values off; worst at "
                       f"flat index {flat}: got {g.ravel()[flat]!r}, torch {w.ravel()[flat]!r}, "
                       f"|err| {err[worst]:.3e} > {bound[worst]:.3e} (rtol {rtol}, atol {atol})")

    def _fail(self, message):
        raise HarnessFailure(f"{message} [seed {self.seed}; replay with GRAF_TEST_SEED={self.seed}]")


def under_ci():
    """True under meson (which sets GRAF_CL_BUILD_DIR) or CI (CI=true): there a
    missing device, extension or binary is a failure, never a quiet skip."""
    return bool(os.environ.get("GRAF_CL_BUILD_DIR")) or os.environ.get("CI", "").lower() == "true"


def skip_unless_ci(reason):
    """pytest.skip(reason) on a developer's machine; pytest.fail under CI."""
    import pytest
    if under_ci():
        pytest.fail(f"{reason} (a failure, not a skip: GRAF_CL_BUILD_DIR or CI=true is set)")
    pytest.skip(reason)


def build_path(*parts):
    """A file in the build folder (GRAF_CL_BUILD_DIR, default build/), or a skip
    (a failure under CI) saying it is not built."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(root, "build")), *parts)
    if not os.path.exists(path):
        skip_unless_ci(f"{os.path.join(*parts)} not built at {path} (set GRAF_CL_BUILD_DIR)")
    return path


# Sizes every element-wise kernel is tried at: 1, primes, just off multiples
# of the work-group size (64), and one spanning many groups.
ODD_SIZES = (1, 7, 33, 63, 65, 1000, 4097)


def pocl_queue():
    """A queue on the PoCL CPU device (GRAF_CL_DEVICE may pick another)."""
    if os.environ.get("GRAF_CL_DEVICE"):
        from pygraf_cl.program import default_queue
        return default_queue()
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # no ICD at all: PLATFORM_NOT_FOUND_KHR
        return None
    for platform in platforms:
        if "portable" in platform.name.lower() or "pocl" in platform.name.lower():
            return cl.CommandQueue(cl.Context(platform.get_devices()[:1]))
    return None
