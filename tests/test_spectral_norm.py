"""kernels/spectral_norm.cl against a torch module wrapped in
torch.nn.utils.spectral_norm (float64): its weight_orig, weight_u, weight_v are
copied into our buffers; after one (or several) training forwards we compare
the updated u, v, sigma and the scaled weight, and dW_orig from autograd;
evaluation mode too.

Tolerances: first-order rounding-error bounds propagated through the power
iteration (bounds()), from the dtype-rounded inputs in float64. Each dot
product / matrix-vector product of n terms is a pairwise sum over vector
leaves with a binary-counter stack, then a lane tree and a short tail: at most
D = 2*ceil(log2 n) + 20 roundings deep, so its error is <= gamma_D * sum|terms|
(gamma_D = D*u/(1 - D*u), u the unit roundoff). Normalising t gives
|dv| <= (|dt| + |v|*||dt||)/||t|| + u|v|; these propagate through W v, the
second normalisation, sigma = u.(W v) and W/sigma, and a factor 2 covers the
second-order terms. rtol is 0 and the largest element bound is the atol.
"""
import math

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.spectral_norm as sn

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731
EPS = 1e-12


def _copy(queue, dst, src):
    cl.enqueue_copy(queue, dst.base_data, src.base_data, byte_count=src.nbytes,
                    src_offset=src.offset, dst_offset=dst.offset)


def module_for(w, u, v, training):
    """A bias-free conv (or linear) with spectral_norm and our buffers' values."""
    w = torch.as_tensor(w, dtype=torch.float64)
    if w.dim() == 4:
        m = torch.nn.Conv2d(w.shape[1], w.shape[0], tuple(w.shape[2:]), bias=False)
    else:
        m = torch.nn.Linear(w.shape[1], w.shape[0], bias=False)
    m = torch.nn.utils.spectral_norm(m.double())
    with torch.no_grad():
        m.weight_orig.copy_(w)
        m.weight_u.copy_(torch.as_tensor(u))
        m.weight_v.copy_(torch.as_tensor(v))
    m.train(training)
    return m


def torch_run(w, u, v, g, iterations, training):
    """weight_u, weight_v, sigma, weight and weight_orig.grad after `iterations`
    forwards (the last one differentiated with upstream gradient g)."""
    m = module_for(w, u, v, training)
    x = torch.zeros((1,) + tuple(w.shape[1:]), dtype=torch.float64)
    for _ in range(iterations):
        m(x)  # the pre-forward hook runs one power iteration in training mode
    wmat = m.weight_orig.detach().reshape(w.shape[0], -1)
    sigma = torch.dot(m.weight_u, wmat @ m.weight_v)
    (m.weight * torch.as_tensor(g)).sum().backward()
    return {"u": m.weight_u.clone(), "v": m.weight_v.clone(), "sigma": sigma.reshape(1),
            "w_sn": m.weight.detach().clone(), "dw": m.weight_orig.grad.clone()}


def _depth(n):
    return 2 * math.ceil(math.log2(max(n, 2))) + 20


def bounds(w, u, v, g, iterations, training, dtype):
    """First-order error bounds of each output (see the module docstring)."""
    uu = float(np.finfo(dtype).eps) / 2
    gam = lambda n: _depth(n) * uu / (1 - _depth(n) * uu)  # noqa: E731
    W = torch.from_numpy(np.asarray(w, dtype).astype(np.float64)).reshape(w.shape[0], -1)
    G = torch.from_numpy(np.asarray(g, dtype).astype(np.float64)).reshape(W.shape)
    rows, cols = W.shape
    U = torch.from_numpy(np.asarray(u, dtype).astype(np.float64))
    V = torch.from_numpy(np.asarray(v, dtype).astype(np.float64))
    A = W.abs()
    eu, ev = torch.zeros(rows, dtype=torch.float64), torch.zeros(cols, dtype=torch.float64)

    def normalise(t, et):
        nt = t.norm()
        d = max(float(nt), EPS)
        en = float(et.norm()) + gam(t.numel()) * float(nt) if float(nt) >= EPS else 0.0
        out = t / d
        return out, (et + out.abs() * en) / d + uu * out.abs()

    if training:
        for _ in range(iterations):
            t = W.t() @ U
            et = A.t() @ eu + gam(rows) * (A.t() @ U.abs())
            V, ev = normalise(t, et)
            s = W @ V
            es = A @ ev + gam(cols) * (A @ V.abs())
            U, eu = normalise(s, es)
    s = W @ V
    es = A @ ev + gam(cols) * (A @ V.abs())
    sigma = U @ s  # tensors from here on: sigma = 0 (a zero weight) gives inf/NaN, not an error
    e_sigma = eu @ s.abs() + U.abs() @ es + gam(rows) * (U.abs() @ s.abs())
    w_sn = W / sigma
    e_wsn = W.abs() * e_sigma / sigma ** 2 + uu * w_sn.abs()
    c = (G * W).sum() / sigma ** 2
    e_c = gam(W.numel()) * (G * W).abs().sum() / sigma ** 2 + 2 * c.abs() * e_sigma / sigma.abs()
    e_dw = (G.abs() * (uu / sigma.abs() + e_sigma / sigma ** 2) + e_c * torch.outer(U.abs(), V.abs())
            + c.abs() * (torch.outer(eu, V.abs()) + torch.outer(U.abs(), ev))
            + 4 * uu * c.abs() * torch.outer(U.abs(), V.abs()))
    out = {"u": eu, "v": ev, "sigma": e_sigma.reshape(1), "w_sn": e_wsn, "dw": e_dw}
    return {k: (0.0, 2 * float(b.max()) + float(np.finfo(dtype).tiny)) for k, b in out.items()}


def init(oracle, shape):
    """Weight and normalised u, v as torch's spectral_norm initialises them."""
    w = oracle.randn(*shape, scale=0.1)
    rows, cols = shape[0], int(np.prod(shape[1:]))
    u, v = oracle.randn(rows), oracle.randn(cols)
    return w, u / max(np.linalg.norm(u), EPS), v / max(np.linalg.norm(v), EPS)


def check_train(oracle, queue, w, u, v, dtype, iterations=1):
    rows, cols = w.shape[0], w.size // w.shape[0]
    g = oracle.randn(*w.shape)

    def run(w, u, v, g, u_out, v_out, sigma, w_sn, dw):
        # u_out, v_out are the persistent buffers: start from the inputs, then
        # every training forward updates them in place.
        _copy(queue, u_out, u)
        _copy(queue, v_out, v)
        for _ in range(iterations):
            sn.spectral_norm_forward_train(w, u_out, v_out, out=w_sn, sigma=sigma)
        sn.spectral_norm_backward(w, u_out, v_out, sigma, g, out=dw)

    def ref(w, u, v, g):
        r = torch_run(w.numpy(), u.numpy(), v.numpy(), g.numpy(), iterations, True)
        return {"u_out": r["u"], "v_out": r["v"], "sigma": r["sigma"], "w_sn": r["w_sn"],
                "dw": r["dw"]}

    b = bounds(w, u, v, g, iterations, True, dtype)
    oracle.check(run, ref, {"w": w, "u": u, "v": v, "g": g},
                 {"u_out": (rows,), "v_out": (cols,), "sigma": (1,), "w_sn": w.shape,
                  "dw": w.shape},
                 dtype=dtype, tol={"u_out": b["u"], "v_out": b["v"], "sigma": b["sigma"],
                                   "w_sn": b["w_sn"], "dw": b["dw"]})


# Every GRAF discriminator weight at 32x32 (Cout=1 included), odd shapes, a
# 2-D weight, K = 1, and column counts off the vector width (45, 17).
SHAPES = [(128, 3, 4, 4), (256, 128, 4, 4), (512, 256, 4, 4), (1, 512, 4, 4), (7, 3, 3, 3),
          (5, 1, 1, 1), (33, 17), (3, 5, 3, 3), (1, 1)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_spectral_norm_train(oracle, queue, shape, dtype):
    check_train(oracle, queue, *init(oracle, shape), dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", [(256, 128, 4, 4), (7, 3, 3, 3), (1, 512, 4, 4)],
                         ids=lambda s: "x".join(map(str, s)))
def test_spectral_norm_several_iterations(oracle, queue, shape, dtype):
    """Five training forwards in a row, u and v carried in place between them."""
    check_train(oracle, queue, *init(oracle, shape), dtype, iterations=5)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", [(256, 128, 4, 4), (7, 3, 3, 3), (33, 17)],
                         ids=lambda s: "x".join(map(str, s)))
def test_spectral_norm_eval(oracle, shape, dtype):
    """Evaluation mode: sigma from the stored u, v, which stay untouched (the
    oracle checks that every input buffer is bit-identical afterwards)."""
    w, u, v = init(oracle, shape)
    g = oracle.randn(*w.shape)

    def run(w, u, v, g, sigma, w_sn, dw):
        sn.spectral_norm_forward_eval(w, u, v, out=w_sn, sigma=sigma)
        sn.spectral_norm_backward(w, u, v, sigma, g, out=dw)

    def ref(w, u, v, g):
        r = torch_run(w.numpy(), u.numpy(), v.numpy(), g.numpy(), 1, False)
        return {"sigma": r["sigma"], "w_sn": r["w_sn"], "dw": r["dw"]}

    b = bounds(w, u, v, g, 1, False, dtype)
    oracle.check(run, ref, {"w": w, "u": u, "v": v, "g": g},
                 {"sigma": (1,), "w_sn": w.shape, "dw": w.shape}, dtype=dtype,
                 tol={k: b[k] for k in ("sigma", "w_sn", "dw")})


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_spectral_norm_tiny_weight_hits_eps(oracle, queue, dtype):
    """Hard case: ||W^T u|| ~ 1e-14, below eps = 1e-12, so normalize divides
    by eps (v and u are then not unit vectors), as torch does; sigma ~ 1e-21
    and W/sigma ~ 1e6 stay finite, in float32 too."""
    w, u, v = init(oracle, (6, 2, 3, 3))
    check_train(oracle, queue, w * 1e-14, u, v, dtype)


def test_spectral_norm_zero_weight_matches_torch(oracle, queue):
    """Hard case: W = 0 gives t = 0, v = 0, u = 0, sigma = 0 (finite), and
    W/sigma = 0/0 = NaN in w_sn and dw, exactly where torch has them."""
    w = np.zeros((4, 3, 2, 2))
    _, u, v = init(oracle, (4, 3, 2, 2))
    check_train(oracle, queue, w, u, v, np.float64)


def test_wrapper_rejects_bad_arguments(queue):
    w = cla.zeros(queue, (4, 3, 2, 2), np.float32)
    u, v = cla.zeros(queue, (4,), np.float32), cla.zeros(queue, (12,), np.float32)
    with pytest.raises(ValueError, match="'u' has 5 elements"):
        sn.spectral_norm_forward_train(w, cla.zeros(queue, (5,), np.float32), v)
    with pytest.raises(TypeError, match="'v' is float64"):
        sn.spectral_norm_forward_eval(w, u, cla.zeros(queue, (12,), np.float64))
    with pytest.raises(ValueError, match="'workspace' needs 5"):
        sn.spectral_norm_backward(w, u, v, cla.zeros(queue, (1,), np.float32), w,
                                  workspace=cla.zeros(queue, (4,), np.float32))
    with pytest.raises(ValueError, match="eps must be > 0"):
        sn.spectral_norm_forward_train(w, u, v, eps=0.0)
