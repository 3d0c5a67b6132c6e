"""Wrappers of kernels/spectral_norm.cl (C: host/src/ops/spectral_norm.c).

torch.nn.utils.spectral_norm semantics for a weight W of shape [Cout, ...],
viewed as the matrix [Cout, K] (K = the product of the other dims), with
persistent vectors u [Cout] and v [K] (torch's weight_u, weight_v):

* ``spectral_norm_forward_train`` runs ONE power iteration and OVERWRITES u
  and v in place (v = normalize(W^T u), u = normalize(W v)), then returns
  w_sn = W / sigma with sigma = u . (W v);
* ``spectral_norm_forward_eval`` only reads u and v;
* ``spectral_norm_backward`` gives dL/dW from dL/dw_sn with u, v, sigma held
  constant, as autograd does.

sigma is a 1-element device array; nothing waits for the device.
"""
import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, cached_kernel, real, round_up

WG = 8  # local size of the parallel kernels (as host/src/ops/spectral_norm.c)
EPS = 1e-12

def vector_width(dtype):
    return 8 if np.dtype(dtype) == np.float64 else 16


def _shape(w):
    if w.dtype not in (np.float32, np.float64):
        raise TypeError(f"spectral_norm: 'weight' must be float32 or float64, is {w.dtype}")
    if w.ndim < 1 or w.size == 0:
        raise ValueError(f"spectral_norm: 'weight' must be non-empty with a leading Cout dim, "
                         f"shape {tuple(w.shape)}")
    if w.size > 2**32 - 1:
        raise ValueError("spectral_norm: 'weight' too large for 32-bit indexing")
    rows = int(w.shape[0])
    return rows, w.size // rows


def _check(a, name, n, dtype):
    if a.dtype != dtype:
        raise TypeError(f"spectral_norm: '{name}' is {a.dtype}, expected {dtype}")
    if a.size != n:
        raise ValueError(f"spectral_norm: '{name}' has {a.size} elements, expected {n}")


def _k(w, name):
    return cached_kernel(w.context, "spectral_norm", name, BuildOptions(dtype=w.dtype, wg_x=WG))


def _forward(w, u, v, update, eps, out, sigma, workspace):
    rows, cols = _shape(w)
    dt, q = w.dtype, w.queue
    _check(u, "u", rows, dt)
    _check(v, "v", cols, dt)
    if not eps > 0:
        raise ValueError(f"spectral_norm: eps must be > 0, got {eps}")
    out = cla.empty_like(w) if out is None else out
    sigma = cla.empty(q, (1,), dt) if sigma is None else sigma
    workspace = cla.empty(q, (rows,), dt) if workspace is None else workspace
    _check(out, "w_sn", w.size, dt)
    _check(sigma, "sigma", 1, dt)
    if workspace.dtype != dt or workspace.size < rows:
        raise ValueError(f"spectral_norm: 'workspace' needs {rows} elements of {dt}")
    W, U, V = (buffer_and_offset(a, n) for a, n in ((w, "weight"), (u, "u"), (v, "v")))
    S, SG = buffer_and_offset(workspace, "workspace"), buffer_and_offset(sigma, "sigma")
    ru, rc = np.uint32(rows), np.uint32(cols)
    if update:
        blocks = -(-cols // vector_width(dt))
        _k(w, "spectral_norm_wt_u")(q, (round_up(blocks, WG),), (WG,), ru, rc, *W, *U, *V)
        _k(w, "spectral_norm_normalize")(q, (1,), (1,), rc, real(dt, eps), *V)
    _k(w, "spectral_norm_w_v")(q, (round_up(rows, WG),), (WG,), ru, rc, *W, *V, *S)
    _k(w, "spectral_norm_sigma")(q, (1,), (1,), ru, real(dt, eps), np.uint32(bool(update)),
                                 *S, *U, *SG)
    n = w.size
    chunks = -(-n // vector_width(dt))
    _k(w, "spectral_norm_scale")(q, (round_up(chunks, WG),), (WG,), np.uint32(n), *W, *SG,
                                 *buffer_and_offset(out, "w_sn"))
    return out, sigma


def spectral_norm_forward_train(w, u, v, eps=EPS, out=None, sigma=None, workspace=None):
    """One power iteration: UPDATES u and v IN PLACE. Returns (w_sn, sigma).
    workspace: >= Cout elements of w's dtype (allocated when None)."""
    return _forward(w, u, v, True, eps, out, sigma, workspace)


def spectral_norm_forward_eval(w, u, v, out=None, sigma=None, workspace=None):
    """No update: u and v are only read. Returns (w_sn, sigma)."""
    return _forward(w, u, v, False, EPS, out, sigma, workspace)


def spectral_norm_backward(w, u, v, sigma, dw_sn, out=None, workspace=None):
    """dL/dW = G/sigma - (<G, W>/sigma^2) u v^T with G = dw_sn, u, v, sigma as
    the forward left them. workspace: >= Cout + 1 elements."""
    rows, cols = _shape(w)
    dt, q = w.dtype, w.queue
    _check(u, "u", rows, dt)
    _check(v, "v", cols, dt)
    _check(sigma, "sigma", 1, dt)
    _check(dw_sn, "dw_sn", w.size, dt)
    out = cla.empty_like(w) if out is None else out
    _check(out, "dw", w.size, dt)
    workspace = cla.empty(q, (rows + 1,), dt) if workspace is None else workspace
    if workspace.dtype != dt or workspace.size < rows + 1:
        raise ValueError(f"spectral_norm: 'workspace' needs {rows + 1} elements of {dt}")
    G, W = buffer_and_offset(dw_sn, "dw_sn"), buffer_and_offset(w, "weight")
    R, SG = buffer_and_offset(workspace, "workspace"), buffer_and_offset(sigma, "sigma")
    ru, rc = np.uint32(rows), np.uint32(cols)
    _k(w, "spectral_norm_row_dot")(q, (round_up(rows, WG),), (WG,), ru, rc, *G, *W, *R)
    _k(w, "spectral_norm_coefficient")(q, (1,), (1,), ru, *R, *SG)
    blocks = -(-cols // vector_width(dt))
    _k(w, "spectral_norm_backward_apply")(q, (round_up(blocks, WG), rows), (WG, 1), ru, rc, *G,
                                          *buffer_and_offset(u, "u"), *buffer_and_offset(v, "v"),
                                          *SG, *R, *buffer_and_offset(out, "dw"))
    return out
