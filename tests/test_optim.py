"""kernels/optim.cl against torch.optim (float64): RMSprop, Adam, SGD over
several steps with fresh random gradients, state compared too; the EMA
against its formula. Each case runs through pygraf_cl and, for a subset,
through the C host wrappers (libgraf_cl via ctypes) on the same buffers.

Tolerances. One step's arithmetic rounds each intermediate with a relative
error of a few eps; over S steps the absolute error of a result is bounded
by about C·S·eps·M, where M is the largest magnitude any quantity in its
chain reaches (|p|, lr·|update|, |g|, |state|). Where a result cancels to
near 0 (a parameter crossing 0, a momentum buffer of mixed-sign gradients)
that absolute bound, not rtol·|result|, is what holds, so each output gets
atol = C·S·eps·M with M measured on the float64 torch run (C = 4: ~2
roundings per step in each of the two float64/dtype computations), and the
default rtol (oracle.TOLERANCES, forward).
"""
import ctypes
import os

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.optim as opt
from oracle import TOLERANCES, build_path

DTYPES = (np.float32, np.float64)
SIZES = (1, 7, 33, 65, 1000)
STEPS = 5
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ------------------------------------------------------- C wrappers (ctypes)

class GrafTensor(ctypes.Structure):
    _fields_ = [("buffer", ctypes.c_void_p), ("offset", ctypes.c_size_t), ("dtype", ctypes.c_int),
                ("ndim", ctypes.c_int), ("shape", ctypes.c_size_t * 4),
                ("strides", ctypes.c_ssize_t * 4)]


class RMSpropParams(ctypes.Structure):
    _fields_ = [(f, ctypes.c_double) for f in ("lr", "alpha", "eps", "weight_decay", "momentum")]


class AdamParams(ctypes.Structure):
    _fields_ = [(f, ctypes.c_double) for f in ("lr", "beta1", "beta2", "eps", "weight_decay")]


class SGDParams(ctypes.Structure):
    _fields_ = [(f, ctypes.c_double) for f in ("lr", "momentum", "dampening", "weight_decay")] + \
               [("nesterov", ctypes.c_int)]


class CLib:
    """libgraf_cl's wrappers on the test queue's own cl_context and queue."""
    P, D, T, E = ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(GrafTensor), ctypes.c_void_p

    def __init__(self, queue):
        path = build_path("libgraf_cl.so")
        self.lib = lib = ctypes.CDLL(path)
        P, D, T, E = self.P, self.D, self.T, self.E
        sigs = {
            "graf_context_create": [P, P, P, ctypes.POINTER(P)],
            "graf_rmsprop_step": [P, ctypes.POINTER(RMSpropParams), T, T, T, T, E],
            "graf_adam_step": [P, ctypes.POINTER(AdamParams), ctypes.c_uint64, T, T, T, T, E],
            "graf_sgd_step": [P, ctypes.POINTER(SGDParams), ctypes.c_int, T, T, T, E],
            "graf_ema_update": [P, D, T, T, E],
            "graf_bce_with_logits_forward": [P, T, T, D, D, T, E],
            "graf_bce_with_logits_backward": [P, T, T, D, T, D, T, E],
            "graf_mse_forward": [P, T, T, D, D, T, E],
            "graf_mse_backward": [P, T, T, D, T, D, T, E],
        }
        for name, argtypes in sigs.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = argtypes, ctypes.c_int
        lib.graf_context_last_error.argtypes, lib.graf_context_last_error.restype = [P], ctypes.c_char_p
        lib.graf_context_release.argtypes, lib.graf_context_release.restype = [P], None
        lib.graf_status_string.argtypes, lib.graf_status_string.restype = [ctypes.c_int], ctypes.c_char_p
        self.ctx = P()
        st = lib.graf_context_create(queue.context.int_ptr, queue.device.int_ptr, queue.int_ptr,
                                     ctypes.byref(self.ctx))
        assert st == 0, f"graf_context_create: {st}"

    def tensor(self, a):
        if a is None:
            return None
        t = GrafTensor(a.base_data.int_ptr, a.offset, 1 if a.dtype == np.float64 else 0, 1)
        t.shape[0] = a.size
        return ctypes.pointer(t)

    def call(self, name, *args):
        """Calls graf_<name>(ctx, ...) with arrays turned into descriptors;
        raises on a non-zero status, naming it and the library's message."""
        conv = [self.tensor(a) if isinstance(a, cla.Array) else a for a in args]
        st = getattr(self.lib, "graf_" + name)(self.ctx, *conv, None)
        if st != 0:
            raise GrafError(st, self.lib.graf_status_string(st).decode(),
                            self.lib.graf_context_last_error(self.ctx).decode())

    def close(self):
        self.lib.graf_context_release(self.ctx)


class GrafError(RuntimeError):
    def __init__(self, status, name, message):
        super().__init__(f"{name}: {message}")
        self.status, self.name, self.message = status, name, message


@pytest.fixture(scope="session")
def clib(queue):
    lib = CLib(queue)
    yield lib
    lib.close()


# ------------------------------------------------------------------ helpers

def _copy(queue, dst, src):
    cl.enqueue_copy(queue, dst.base_data, src.base_data, byte_count=src.nbytes,
                    src_offset=src.offset, dst_offset=dst.offset)


def _atol(dtype, magnitude):
    return 4 * STEPS * float(np.finfo(dtype).eps) * float(magnitude)


def _tol(dtype, magnitudes):
    rtol = TOLERANCES[(np.dtype(dtype).name, "forward")][0]
    return {name: (rtol, _atol(dtype, m)) for name, m in magnitudes.items()}


def _torch_run(make, p0, grads, state_names, weight_decay=0.0):
    """torch float64: S steps of make([p]) with fresh grads. Returns the final
    tensors and, per output, the largest magnitude met along the way."""
    p = torch.tensor(p0, dtype=torch.float64, requires_grad=True)
    o = make([p])
    mags = {name: 0.0 for name in ("p",) + state_names}
    prev = p.detach().clone()
    for g in grads:
        p.grad = torch.tensor(g, dtype=torch.float64)
        o.step()
        now = p.detach()
        step = (now - prev).abs().max().item()
        mags["p"] = max(mags["p"], prev.abs().max().item(), step, now.abs().max().item())
        for name in state_names:
            g_eff = np.abs(g).max() + weight_decay * prev.abs().max().item()  # the decayed gradient
            mags[name] = max(mags[name], o.state[p][name].abs().max().item(), g_eff)
        prev = now.clone()
    out = {"p": p.detach().clone()}
    out.update({name: o.state[p][name].clone() for name in state_names})
    return out, mags


def _inputs(oracle, n, dtype):
    p0 = oracle.randn(n).astype(dtype).astype(np.float64)
    grads = oracle.randn(STEPS, n).astype(dtype).astype(np.float64)
    return p0, grads


# ------------------------------------------------------------------ RMSprop

RMSPROP = {
    "graf": dict(lr=5e-4, alpha=0.99, eps=1e-8),
    "large_lr": dict(lr=0.3, alpha=0.9, eps=1e-3),
    "wd": dict(lr=0.05, alpha=0.99, eps=1e-8, weight_decay=0.1),
    "momentum": dict(lr=0.05, alpha=0.95, eps=1e-6, momentum=0.9),
    "momentum_wd": dict(lr=0.2, alpha=0.5, eps=1e-8, momentum=0.5, weight_decay=0.3),
}


def _check_rmsprop(oracle, n, dtype, hp, clib=None):
    p0, grads = _inputs(oracle, n, dtype)
    states = ("square_avg",) + (("momentum_buffer",) if hp.get("momentum", 0) > 0 else ())
    want, mags = _torch_run(lambda ps: torch.optim.RMSprop(ps, **hp), p0, grads, states,
                             hp.get("weight_decay", 0.0))

    def run(p0, grads, p, square_avg, momentum_buffer=None):
        _copy(oracle.queue, p, p0)
        square_avg.fill(0)
        if momentum_buffer is not None:
            momentum_buffer.fill(0)
        for k in range(STEPS):
            if clib:
                c_hp = RMSpropParams(hp["lr"], hp.get("alpha", 0.99), hp.get("eps", 1e-8),
                                     hp.get("weight_decay", 0.0), hp.get("momentum", 0.0))
                clib.call("rmsprop_step", ctypes.byref(c_hp), p, grads[k], square_avg, momentum_buffer)
            else:
                opt.rmsprop_step(p, grads[k], square_avg, momentum_buffer, **hp)

    outputs = {"p": (n,), **{s: (n,) for s in states}}
    oracle.check(run, lambda p0, grads: want, {"p0": p0, "grads": grads}, outputs, dtype=dtype,
                 tol=_tol(dtype, mags))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("config", sorted(RMSPROP))
def test_rmsprop(oracle, config, n, dtype):
    _check_rmsprop(oracle, n, dtype, RMSPROP[config])


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("config", ["graf", "momentum_wd"])
def test_rmsprop_c_wrapper(oracle, clib, config, dtype):
    _check_rmsprop(oracle, 33, dtype, RMSPROP[config], clib)


# --------------------------------------------------------------------- Adam

ADAM = {
    "chairs": dict(lr=5e-4, betas=(0.9, 0.999), eps=1e-6),
    "default": dict(),
    "large_lr": dict(lr=0.2, betas=(0.8, 0.99), eps=1e-8),
    "wd": dict(lr=0.05, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.2),
    "beta1_small": dict(lr=0.1, betas=(0.3, 0.5), eps=1e-4),  # lerp weight ≥ 0.5 branch
}


def _check_adam(oracle, n, dtype, hp, clib=None):
    p0, grads = _inputs(oracle, n, dtype)
    states = ("exp_avg", "exp_avg_sq")
    want, mags = _torch_run(lambda ps: torch.optim.Adam(ps, **hp), p0, grads, states,
                             hp.get("weight_decay", 0.0))
    full = dict(lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
    full.update(hp)

    def run(p0, grads, p, exp_avg, exp_avg_sq):
        _copy(oracle.queue, p, p0)
        exp_avg.fill(0)
        exp_avg_sq.fill(0)
        for k in range(STEPS):
            if clib:
                c_hp = AdamParams(full["lr"], full["betas"][0], full["betas"][1], full["eps"],
                                  full["weight_decay"])
                clib.call("adam_step", ctypes.byref(c_hp), k + 1, p, grads[k], exp_avg, exp_avg_sq)
            else:
                opt.adam_step(p, grads[k], exp_avg, exp_avg_sq, k + 1, **hp)

    outputs = {"p": (n,), "exp_avg": (n,), "exp_avg_sq": (n,)}
    oracle.check(run, lambda p0, grads: want, {"p0": p0, "grads": grads}, outputs, dtype=dtype,
                 tol=_tol(dtype, mags))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("config", sorted(ADAM))
def test_adam(oracle, config, n, dtype):
    _check_adam(oracle, n, dtype, ADAM[config])


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("config", ["chairs", "wd"])
def test_adam_c_wrapper(oracle, clib, config, dtype):
    _check_adam(oracle, 33, dtype, ADAM[config], clib)


# ---------------------------------------------------------------------- SGD

SGD = {
    "plain": dict(lr=0.1),
    "wd": dict(lr=0.1, weight_decay=0.05),
    "momentum": dict(lr=0.05, momentum=0.9),
    "dampening": dict(lr=0.05, momentum=0.8, dampening=0.3, weight_decay=0.01),
    "nesterov": dict(lr=0.05, momentum=0.9, nesterov=True, weight_decay=0.1),
    "chairs_caffe": dict(lr=2e-4, momentum=0.9),
}


def _check_sgd(oracle, n, dtype, hp, clib=None):
    p0, grads = _inputs(oracle, n, dtype)
    states = ("momentum_buffer",) if hp.get("momentum", 0) else ()
    want, mags = _torch_run(lambda ps: torch.optim.SGD(ps, **hp), p0, grads, states,
                             hp.get("weight_decay", 0.0))

    def run(p0, grads, p, momentum_buffer=None):
        _copy(oracle.queue, p, p0)
        if momentum_buffer is not None:
            momentum_buffer.fill(123.0)  # garbage: the first step must overwrite it
        for k in range(STEPS):
            if clib:
                c_hp = SGDParams(hp["lr"], hp.get("momentum", 0.0), hp.get("dampening", 0.0),
                                 hp.get("weight_decay", 0.0), int(hp.get("nesterov", False)))
                clib.call("sgd_step", ctypes.byref(c_hp), int(k == 0), p, grads[k], momentum_buffer)
            else:
                opt.sgd_step(p, grads[k], momentum_buffer, first_step=k == 0, **hp)

    outputs = {"p": (n,), **{s: (n,) for s in states}}
    oracle.check(run, lambda p0, grads: want, {"p0": p0, "grads": grads}, outputs, dtype=dtype,
                 tol=_tol(dtype, mags))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("config", sorted(SGD))
def test_sgd(oracle, config, n, dtype):
    _check_sgd(oracle, n, dtype, SGD[config])


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("config", ["plain", "dampening", "nesterov"])
def test_sgd_c_wrapper(oracle, clib, config, dtype):
    _check_sgd(oracle, 33, dtype, SGD[config], clib)


# ---------------------------------------------------------------------- EMA

def _check_ema(oracle, n, dtype, beta, clib=None):
    """S updates p_ema ← β·p_ema + (1−β)·p_k against the formula in float64;
    β = 1 must leave p_ema bit-for-bit, β = 0 must copy p."""
    ema0 = oracle.randn(n)
    params = oracle.randn(STEPS, n)

    def run(ema0, params, ema):
        _copy(oracle.queue, ema, ema0)
        for k in range(STEPS):
            if clib:
                clib.call("ema_update", beta, ema, params[k])
            else:
                opt.ema_update(ema, params[k], beta)

    def reference(ema0, params):
        e = ema0.clone()
        for k in range(STEPS):
            e = beta * e + (1 - beta) * params[k]
        return {"ema": e}

    mag = max(np.abs(ema0).max(), np.abs(params).max())
    tol = (0.0, 0.0) if beta in (0.0, 1.0) else _tol(dtype, {"ema": mag})["ema"]
    oracle.check(run, reference, {"ema0": ema0, "params": params}, {"ema": (n,)}, dtype=dtype, tol=tol)


EMA_BETAS = (0.999, 0.9, 0.0, 1.0)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("beta", EMA_BETAS)
def test_ema(oracle, beta, n, dtype):
    _check_ema(oracle, n, dtype, beta)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 33))
@pytest.mark.parametrize("beta", EMA_BETAS)
def test_ema_c_wrapper(oracle, clib, beta, n, dtype):
    _check_ema(oracle, n, dtype, beta, clib)


# ----------------------------------------------------------- bad arguments

BAD_PY = [
    (lambda p, g, s: opt.rmsprop_step(p, g, s, lr=-1.0), "lr"),
    (lambda p, g, s: opt.rmsprop_step(p, g, s, alpha=float("nan")), "alpha"),
    (lambda p, g, s: opt.rmsprop_step(p, g, s, eps=-1e-8), "eps"),
    (lambda p, g, s: opt.rmsprop_step(p, g, s, momentum=0.9), "momentum_buffer"),
    (lambda p, g, s: opt.adam_step(p, g, s, s, 1, betas=(1.0, 0.999)), "beta1"),
    (lambda p, g, s: opt.adam_step(p, g, s, s, 1, betas=(0.9, -0.1)), "beta2"),
    (lambda p, g, s: opt.adam_step(p, g, s, s, 0), "step"),
    (lambda p, g, s: opt.adam_step(p, g, s, s, 1, weight_decay=-1), "weight_decay"),
    (lambda p, g, s: opt.sgd_step(p, g, s, nesterov=True), "nesterov"),
    (lambda p, g, s: opt.sgd_step(p, g, s, momentum=0.9, dampening=0.1, nesterov=True), "nesterov"),
    (lambda p, g, s: opt.sgd_step(p, g, None, momentum=0.9), "momentum_buffer"),
    (lambda p, g, s: opt.ema_update(p, g, 1.5), "beta"),
    (lambda p, g, s: opt.rmsprop_step(p, g, None), "square_avg"),
    (lambda p, g, s: opt.adam_step(p, None, s, s, 1), "grad"),
]


@pytest.mark.parametrize("case", range(len(BAD_PY)))
def test_python_rejects_bad_hyperparameters(queue, case):
    fn, word = BAD_PY[case]
    a = [cla.zeros(queue, 5, np.float32) for _ in range(3)]
    with pytest.raises(ValueError, match=word):
        fn(*a)


def test_python_rejects_mismatched_arrays(queue):
    z = lambda n, dt=np.float32: cla.zeros(queue, n, dt)  # noqa: E731
    with pytest.raises(ValueError, match="'grad' has 4 elements"):
        opt.rmsprop_step(z(5), z(4), z(5))
    with pytest.raises(TypeError, match="'exp_avg_sq' is float64"):
        opt.adam_step(z(5), z(5), z(5), z(5, np.float64), 1)


INVALID_ARGUMENT, NULL_HANDLE, SHAPE_MISMATCH = -2001, -2002, -2009


def test_c_rejects_bad_hyperparameters(queue, clib):
    z = lambda n, dt=np.float32: cla.zeros(queue, n, dt)  # noqa: E731
    p, g, s, b = z(5), z(5), z(5), z(5)
    cases = [
        (("rmsprop_step", ctypes.byref(RMSpropParams(-1, 0.99, 1e-8, 0, 0)), p, g, s, None),
         INVALID_ARGUMENT, "lr"),
        (("rmsprop_step", ctypes.byref(RMSpropParams(0.1, 0.99, 1e-8, 0, 0.9)), p, g, s, None),
         NULL_HANDLE, "momentum_buffer"),
        (("rmsprop_step", ctypes.byref(RMSpropParams(0.1, 0.99, 1e-8, 0, 0)), p, z(4), s, None),
         SHAPE_MISMATCH, "grad"),
        (("adam_step", ctypes.byref(AdamParams(0.1, 0.9, 1.0, 1e-8, 0)), 1, p, g, s, b),
         INVALID_ARGUMENT, "beta2"),
        (("adam_step", ctypes.byref(AdamParams(0.1, 0.9, 0.999, 1e-8, 0)), 0, p, g, s, b),
         INVALID_ARGUMENT, "step"),
        (("sgd_step", ctypes.byref(SGDParams(0.1, 0.0, 0.0, 0.0, 1)), 1, p, g, None),
         INVALID_ARGUMENT, "nesterov"),
        (("sgd_step", ctypes.byref(SGDParams(0.1, 0.9, 0.0, 0.0, 0)), 1, p, g, None),
         NULL_HANDLE, "momentum_buffer"),
        (("ema_update", -0.5, p, g), INVALID_ARGUMENT, "beta"),
        (("ema_update", 0.5, p, z(5, np.float64)), -2010, "param"),
    ]
    for args, status, word in cases:
        with pytest.raises(GrafError) as info:
            clib.call(*args)
        assert info.value.status == status, (args[0], info.value)
        assert word in info.value.message, (args[0], info.value.message)
