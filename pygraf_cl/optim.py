"""Wrappers of kernels/optim.cl (C: host/src/ops/optim.c, graf_cl/optim.h).

One kernel launch per step over flat pyopencl arrays: ``param`` and the
state arrays are updated in place, ``grad`` is only read. torch.optim's
semantics (torch 2.x single-tensor path); state arrays start zero-filled as
in torch, and SGD's momentum buffer is taken from the gradient when
``first_step`` is true (torch's buffer is None then). Hyperparameters are
checked like torch's constructors and rejected with ValueError naming them.
"""
import math

import numpy as np

from ._launch import WG
from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up


def _non_negative(op, name, value):
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{op}: {name} must be finite and >= 0, got {value}")


def _launch(kernel, uints, reals, tensors, optional=("momentum_buffer",)):
    """tensors: (name, array or None); the first is the parameter array. An
    absent (optional) state array is passed as the parameter buffer, which
    the kernel then never touches."""
    for name, a in tensors:
        if a is None and name not in optional:
            raise ValueError(f"{kernel}: '{name}' is required")
    name0, p = tensors[0]
    if p.dtype not in (np.float32, np.float64):
        raise TypeError(f"'{name0}' must be float32 or float64, is {p.dtype}")
    for name, a in tensors[1:]:
        if a is None:
            continue
        if a.size != p.size:
            raise ValueError(f"'{name}' has {a.size} elements, '{name0}' has {p.size}")
        if a.dtype != p.dtype:
            raise TypeError(f"'{name}' is {a.dtype}, '{name0}' is {p.dtype}")
    if p.size == 0:
        return
    k = get_kernel(p.context, "optim", kernel, BuildOptions(dtype=p.dtype))
    args = [np.uint64(p.size)] + [np.uint32(u) for u in uints] + [real(p.dtype, r) for r in reals]
    for name, a in tensors:
        args.extend(buffer_and_offset(a if a is not None else p, name))
    k(p.queue, (round_up(p.size, WG),), (WG,), *args)


def rmsprop_step(param, grad, square_avg, momentum_buffer=None, lr=1e-2, alpha=0.99, eps=1e-8,
                 weight_decay=0.0, momentum=0.0):
    """torch.optim.RMSprop(centered=False) step; momentum_buffer needed iff momentum > 0."""
    op = "rmsprop_step"
    for name, v in (("lr", lr), ("alpha", alpha), ("eps", eps), ("weight_decay", weight_decay),
                    ("momentum", momentum)):
        _non_negative(op, name, v)
    use_momentum = momentum > 0
    if use_momentum and momentum_buffer is None:
        raise ValueError(f"{op}: momentum_buffer is required when momentum > 0")
    _launch(op, [use_momentum], [lr, alpha, 1.0 - alpha, eps, weight_decay, momentum],
            [("param", param), ("grad", grad), ("square_avg", square_avg),
             ("momentum_buffer", momentum_buffer if use_momentum else None)])


def adam_step(param, grad, exp_avg, exp_avg_sq, step, lr=1e-3, betas=(0.9, 0.999), eps=1e-8,
              weight_decay=0.0):
    """torch.optim.Adam (L2 weight decay, amsgrad=False) step; `step` is the
    step count including this one (1 on the first call)."""
    op = "adam_step"
    beta1, beta2 = betas
    for name, v in (("lr", lr), ("eps", eps), ("weight_decay", weight_decay)):
        _non_negative(op, name, v)
    for name, b in (("beta1", beta1), ("beta2", beta2)):
        if not 0.0 <= b < 1.0:
            raise ValueError(f"{op}: {name} must be in [0, 1), got {b}")
    if int(step) != step or step < 1:
        raise ValueError(f"{op}: step must be an integer >= 1 (count including this step), got {step}")
    # As torch, in double on the host.
    bc1 = 1 - beta1 ** step
    bc2 = 1 - beta2 ** step
    _launch(op, [], [1 - beta1, beta2, 1 - beta2, lr / bc1, bc2 ** 0.5, eps, weight_decay],
            [("param", param), ("grad", grad), ("exp_avg", exp_avg), ("exp_avg_sq", exp_avg_sq)])


def sgd_step(param, grad, momentum_buffer=None, first_step=False, lr=1e-3, momentum=0.0,
             dampening=0.0, weight_decay=0.0, nesterov=False):
    """torch.optim.SGD step; momentum_buffer needed iff momentum != 0."""
    op = "sgd_step"
    for name, v in (("lr", lr), ("momentum", momentum), ("weight_decay", weight_decay)):
        _non_negative(op, name, v)
    if not math.isfinite(dampening):
        raise ValueError(f"{op}: dampening must be finite, got {dampening}")
    if nesterov and (momentum <= 0 or dampening != 0):
        raise ValueError(f"{op}: nesterov requires momentum > 0 and dampening 0 "
                         f"(got {momentum}, {dampening})")
    use_momentum = momentum != 0
    if use_momentum and momentum_buffer is None:
        raise ValueError(f"{op}: momentum_buffer is required when momentum != 0")
    _launch(op, [use_momentum, bool(first_step), bool(nesterov)],
            [lr, momentum, 1.0 - dampening, weight_decay],
            [("param", param), ("grad", grad),
             ("momentum_buffer", momentum_buffer if use_momentum else None)])


def ema_update(param_ema, param, beta):
    """param_ema ← beta·param_ema + (1 − beta)·param, 0 ≤ beta ≤ 1."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"ema_update: beta must be in [0, 1], got {beta}")
    _launch("ema_update", [], [beta, 1.0 - beta], [("param_ema", param_ema), ("param", param)])
