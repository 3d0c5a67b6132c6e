"""kernels/elementwise.cl against torch (float64): axpby and image_hflip,
through pygraf_cl and through the C wrappers (graf_axpby, graf_image_hflip
via ctypes, test_optim.CLib's library and context).

Tolerances.
- axpby: the kernel computes fma(beta, y, fl(alpha x)) on dtype-rounded
  alpha, beta, x, y (the reference gets the same rounded scalars), so
  |err| <= u|alpha x| + u|result| (u the unit roundoff). The default forward
  rtol (>> u) covers u|result|; atol = max(default, 2u max|alpha x|) covers the
  first term where the sum cancels (the factor 2 for the higher-order terms).
- image_hflip moves data and computes nothing: it must be bit-exact, tol (0, 0).
"""
import ctypes

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.elementwise as ew
from oracle import ODD_SIZES, TOLERANCES
from test_optim import GrafError, GrafTensor, clib  # noqa: F401  (clib: the C-wrapper fixture)

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731
EXACT = (0.0, 0.0)


# ----------------------------------------------------------- C wrappers
def _c_tensor(a):
    """A dense graf_tensor of a pyopencl array, its own shape (up to 4-D)."""
    t = GrafTensor(a.base_data.int_ptr, a.offset, 1 if a.dtype == np.float64 else 0, a.ndim)
    for d, s in enumerate(a.shape):
        t.shape[d] = s
    return ctypes.pointer(t)


_SIGS = {
    "graf_axpby": ["P", "D", "T", "D", "T", "P"],
    "graf_image_hflip": ["P", "T", "T", "D", "T", "P"],
}


def c_call(clib, name, *args):  # noqa: F811
    """graf_<name>(ctx, *args, NULL event); arrays become descriptors.
    Raises GrafError with the library's message on a non-zero status."""
    fn = getattr(clib.lib, "graf_" + name)
    kinds = {"P": ctypes.c_void_p, "D": ctypes.c_double, "T": ctypes.POINTER(GrafTensor)}
    fn.argtypes, fn.restype = [kinds[k] for k in _SIGS["graf_" + name]], ctypes.c_int
    conv = [_c_tensor(a) if isinstance(a, cla.Array) else a for a in args]
    st = fn(clib.ctx, *conv, None)
    if st != 0:
        raise GrafError(st, clib.lib.graf_status_string(st).decode(),
                        clib.lib.graf_context_last_error(clib.ctx).decode())


def _copy(queue, dst, src):
    cl.enqueue_copy(queue, dst.base_data, src.base_data, byte_count=src.nbytes,
                    src_offset=src.offset, dst_offset=dst.offset)


# --------------------------------------------------------------- axpby
def _scalar(dtype, v):
    return float(np.dtype(dtype).type(v))  # what the kernel receives as `real`


def _axpby_tol(dtype, alpha, x):
    rtol, atol = TOLERANCES[(np.dtype(dtype).name, "forward")]
    u = float(np.finfo(dtype).eps) / 2
    ax = np.abs(alpha * np.asarray(x, dtype).astype(np.float64))
    return rtol, max(atol, 2 * u * float(ax.max()))


def _check_axpby(oracle, queue, call, shape, dtype, alpha, beta):
    alpha, beta = _scalar(dtype, alpha), _scalar(dtype, beta)
    x = oracle.randn(*shape, scale=3.0)
    tol = _axpby_tol(dtype, alpha, x)
    if beta == 0.0:
        # y stays poisoned (the oracle's NaN payload): beta 0 must not read it.
        oracle.check(lambda x, y: call(alpha, x, beta, y), lambda x: {"y": alpha * x},
                     {"x": x}, {"y": shape}, dtype=dtype, tol=tol)
        return

    def run(x, y0, y):
        _copy(queue, y, y0)
        call(alpha, x, beta, y)

    oracle.check(run, lambda x, y0: {"y": alpha * x + beta * y0},
                 {"x": x, "y0": oracle.randn(*shape)}, {"y": shape}, dtype=dtype, tol=tol)


COEFFS = [(1.0, 1.0), (-1.7, 0.35), (2.5, 0.0), (1.0, 0.0), (0.0, -1.25), (0.3, 1.0)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("n", ODD_SIZES)
def test_axpby(oracle, queue, n, dtype):
    for alpha, beta in COEFFS:
        _check_axpby(oracle, queue, lambda a, x, b, y: ew.axpby(a, x, b, y), (n,), dtype, alpha, beta)
    # Fresh random coefficients, a multi-dimensional shape (x and y need only agree in count).
    a, b = oracle.uniform(-3, 3, 2)
    _check_axpby(oracle, queue, lambda a, x, b, y: ew.axpby(a, x, b, y), (n, 1, 1), dtype, a, b)


def test_axpby_returns_y(queue):
    x, y = cla.zeros(queue, 5, np.float32) + 1, cla.zeros(queue, 5, np.float32) + 2
    assert ew.axpby(3.0, x, 0.5, y) is y
    assert np.array_equal(y.get(), np.full(5, 4.0, np.float32))


def test_axpby_inf_and_nan_propagate(oracle, queue):
    """Non-finite inputs follow IEEE as torch does (0 * Inf = NaN in x's term;
    beta != 0 reads y's Inf); beta 0 drops y's NaN, as BLAS."""
    x = np.array([np.inf, -np.inf, np.nan, 1.0, 0.0, 2.0])
    y0 = np.array([1.0, 1.0, 1.0, np.inf, np.nan, -np.inf])

    def run(x, y0, y):
        _copy(queue, y, y0)
        ew.axpby(2.0, x, 0.5, y)

    oracle.check(run, lambda x, y0: {"y": 2.0 * x + 0.5 * y0}, {"x": x, "y0": y0}, {"y": (6,)})
    oracle.check(lambda x, y: ew.axpby(0.0, x, 0.0, y), lambda x: {"y": 0.0 * x}, {"x": x}, {"y": (6,)})


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("n", (1, 65, 4097))
def test_c_axpby(oracle, queue, clib, n, dtype):  # noqa: F811
    for alpha, beta in ((-1.7, 0.35), (2.5, 0.0)):
        _check_axpby(oracle, queue, lambda a, x, b, y: c_call(clib, "axpby", a, x, b, y), (n,), dtype,
                     alpha, beta)


# ---------------------------------------------------------- image_hflip
def _hflip_ref(x, u, p):
    flip = (u < p).reshape(-1, *([1] * (x.dim() - 1)))
    return torch.where(flip, torch.flip(x, dims=[-1]), x)


HFLIP_SHAPES = [(1, 1, 1, 1), (1, 3, 4, 4), (3, 3, 5, 7), (2, 3, 32, 32), (5, 1, 1, 33), (4, 9),
                (3, 2, 65), (7, 2, 3, 2), (65, 3, 2, 3)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", HFLIP_SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_image_hflip(oracle, shape, dtype):
    B = shape[0]
    x = oracle.randn(*shape)
    uniforms = oracle.uniform(0, 1, B)
    bits = (oracle.uniform(0, 1, B) < 0.5).astype(np.float64)
    for u, p in ((uniforms, 0.5), (bits, 0.5), (uniforms, 1.0), (uniforms, 0.0), (uniforms, 0.3)):
        pr = _scalar(dtype, p)  # the kernel compares in the dtype
        oracle.check(lambda x, u, y: ew.image_hflip(x, u, p, out=y), lambda x, u: {"y": _hflip_ref(x, u, pr)},
                     {"x": x, "u": u}, {"y": shape}, dtype=dtype, tol=EXACT)


def test_image_hflip_is_its_own_inverse_and_transpose(oracle, queue):
    """flip(flip(x)) = x, and <flip(x), g> = <x, flip(g)> (the backward is the
    same flip), on NaN-free data, bit-exact."""
    x = cla.to_device(queue, oracle.randn(4, 3, 6, 5))
    g = cla.to_device(queue, oracle.randn(4, 3, 6, 5))
    u = cla.to_device(queue, np.array([0.1, 0.9, 0.4, 0.6]))
    fx = ew.image_hflip(x, u, 0.5)
    assert np.array_equal(ew.image_hflip(fx, u, 0.5).get(), x.get())
    lhs = float(np.sum(fx.get() * g.get()))
    rhs = float(np.sum(x.get() * ew.image_hflip(g, u, 0.5).get()))
    assert np.isclose(lhs, rhs, rtol=1e-12, atol=1e-12)  # the same products, summed in another order


def test_image_hflip_boundary_and_nan_copy(oracle):
    """u[b] == p copies (the test is u < p, strict), so does a NaN u[b]."""
    x = oracle.randn(5, 2, 3, 4)
    u = np.array([np.nan, 0.1, 0.5, np.nan, 0.4999999])
    oracle.check(lambda x, u, y: ew.image_hflip(x, u, 0.5, out=y), lambda x, u: {"y": _hflip_ref(x, u, 0.5)},
                 {"x": x, "u": u}, {"y": x.shape}, dtype=np.float32, tol=EXACT)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", [(3, 3, 5, 7), (2, 3, 32, 32), (4, 9)], ids=lambda s: "x".join(map(str, s)))
def test_c_image_hflip(oracle, clib, shape, dtype):  # noqa: F811
    x = oracle.randn(*shape)
    u = oracle.uniform(0, 1, shape[0])
    oracle.check(lambda x, u, y: c_call(clib, "image_hflip", x, u, 0.5, y),
                 lambda x, u: {"y": _hflip_ref(x, u, 0.5)},
                 {"x": x, "u": u}, {"y": shape}, dtype=dtype, tol=EXACT)


# --------------------------------------------------------- bad arguments
def test_python_rejects_bad_arguments(queue):
    z = lambda *s, dt=np.float32: cla.zeros(queue, s, dt)  # noqa: E731
    x, y = z(6), z(6)
    with pytest.raises(ValueError, match="'y' has 5 elements"):
        ew.axpby(1.0, x, 1.0, z(5))
    with pytest.raises(TypeError, match="'y' is float64"):
        ew.axpby(1.0, x, 1.0, z(6, dt=np.float64))
    with pytest.raises(ValueError, match="'alpha' must be finite"):
        ew.axpby(float("nan"), x, 1.0, y)
    with pytest.raises(ValueError, match="'beta' must be finite"):
        ew.axpby(1.0, x, 1e300, y)  # Inf in float32
    with pytest.raises(ValueError, match="'y' overlaps 'x'"):
        ew.axpby(1.0, x, 1.0, x)
    with pytest.raises(ValueError, match="'y' overlaps 'x'"):
        ew.axpby(1.0, x[:4], 1.0, x[2:])
    img, u = z(2, 3, 4, 4), z(2)
    with pytest.raises(ValueError, match=">= 2-D"):
        ew.image_hflip(z(8), u, 0.5)
    with pytest.raises(ValueError, match="'u' has 3 elements"):
        ew.image_hflip(img, z(3), 0.5)
    with pytest.raises(TypeError, match="'u' is float64"):
        ew.image_hflip(img, z(2, dt=np.float64), 0.5)
    with pytest.raises(ValueError, match="'p' is NaN"):
        ew.image_hflip(img, u, float("nan"))
    with pytest.raises(ValueError, match="'out' overlaps 'x'"):
        ew.image_hflip(img, u, 0.5, out=img)
    with pytest.raises(ValueError, match="'out' has 31 elements"):
        ew.image_hflip(img, u, 0.5, out=z(31))


def test_c_rejects_bad_arguments(queue, clib):  # noqa: F811
    z = lambda *s, dt=np.float32: cla.zeros(queue, s, dt)  # noqa: E731
    x, y, img, u = z(6), z(6), z(2, 3, 4, 4), z(2)
    cases = [
        (("axpby", 1.0, x, 1.0, z(5)), -2009, "'y' has 5 elements"),
        (("axpby", 1.0, x, 1.0, z(6, dt=np.float64)), -2010, "'y'"),
        (("axpby", float("inf"), x, 1.0, y), -2001, "alpha"),
        (("axpby", 1.0, x, 1e300, y), -2001, "beta"),  # finite double, Inf in float32
        (("axpby", 1.0, x, 1.0, x), -2001, "'y' overlaps 'x'"),
        (("axpby", 1.0, x[:4], 1.0, x[2:]), -2001, "'y' overlaps 'x'"),
        (("axpby", 1.0, None, 1.0, y), -2002, "'x'"),
        (("image_hflip", z(8), u, 0.5, z(8)), -2009, ">= 2-D"),
        (("image_hflip", img, z(3), 0.5, z(2, 3, 4, 4)), -2009, "'u' has 3 elements"),
        (("image_hflip", img, z(2, dt=np.float64), 0.5, z(2, 3, 4, 4)), -2010, "'u'"),
        (("image_hflip", img, u, 0.5, z(2, 3, 4, 4, dt=np.float64)), -2010, "'y'"),
        (("image_hflip", img, u, 0.5, z(31)), -2009, "'y' has 31 elements"),
        (("image_hflip", img, u, float("nan"), z(2, 3, 4, 4)), -2001, "p is NaN"),
        (("image_hflip", img, u, 0.5, img), -2001, "'y' overlaps 'x'"),
        (("image_hflip", img, u, 0.5, None), -2002, "'y'"),
    ]
    for args, status, words in cases:
        with pytest.raises(GrafError) as info:
            c_call(clib, *args)
        assert info.value.status == status, (args[0], info.value)
        assert words in info.value.message, (args[0], info.value.message)


# ------------------------------------------------ rays <-> NCHW transposes
# Forward: fma(alpha, x, beta) on dtype-rounded scalars: one rounding of the
# result, within the default forward rtol; atol covers cancellation against
# beta (u·|alpha x|, as axpby). Backward: one product, the same bound.
LAYOUTS = [(1, 1, 1), (2, 9, 3), (3, 256, 3), (1, 65, 4), (5, 17, 1), (2, 1024, 3)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("B,P,C", LAYOUTS)
def test_rays_to_nchw_and_back(oracle, B, P, C, dtype):
    x = oracle.randn(B, P, C)
    for alpha, beta in ((2.0, -1.0), (1.0, 0.0), (-0.7, 0.25)):
        a, b = _scalar(dtype, alpha), _scalar(dtype, beta)
        tol = _axpby_tol(dtype, a, x)
        oracle.check(lambda x, y: ew.rays_to_nchw(x, P, C, alpha, beta, out=y),
                     lambda x: {"y": a * x.permute(0, 2, 1) + b}, {"x": x}, {"y": (B, C, P)},
                     dtype=dtype, tol=tol)
        g = oracle.randn(B, C, P)
        oracle.check(lambda g, x: ew.nchw_to_rays(g, P, C, alpha, out=x),
                     lambda g: {"x": a * g.permute(0, 2, 1)}, {"g": g}, {"x": (B, P, C)},
                     dtype=dtype, tol=_axpby_tol(dtype, a, g))


def test_nchw_to_rays_is_the_adjoint(oracle, queue):
    """<rays_to_nchw(x), g> = <x, nchw_to_rays(g)> with alpha 2, beta 0."""
    x = cla.to_device(queue, oracle.randn(3, 20, 3))
    g = cla.to_device(queue, oracle.randn(3, 3, 20))
    lhs = float(np.sum(ew.rays_to_nchw(x, 20, 3, 2.0, 0.0).get() * g.get()))
    rhs = float(np.sum(x.get() * ew.nchw_to_rays(g, 20, 3, 2.0).get()))
    assert np.isclose(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_c_rays_to_nchw(oracle, queue, clib):  # noqa: F811
    fwd = clib.lib.graf_rays_to_nchw
    fwd.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_double,
                    ctypes.c_double, ctypes.POINTER(GrafTensor), ctypes.POINTER(GrafTensor), ctypes.c_void_p]
    bwd = clib.lib.graf_nchw_to_rays
    bwd.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_double,
                    ctypes.POINTER(GrafTensor), ctypes.POINTER(GrafTensor), ctypes.c_void_p]
    B, P, C = 2, 33, 3

    def run_fwd(x, y):
        assert fwd(clib.ctx, B, P, C, 2.0, -1.0, _c_tensor(x), _c_tensor(y), None) == 0

    def run_bwd(g, x):
        assert bwd(clib.ctx, B, P, C, 2.0, _c_tensor(g), _c_tensor(x), None) == 0

    x = oracle.randn(B, P, C)
    oracle.check(run_fwd, lambda x: {"y": 2 * x.permute(0, 2, 1) - 1}, {"x": x}, {"y": (B, C, P)},
                 dtype=np.float32, tol=_axpby_tol(np.float32, 2.0, x))
    g = oracle.randn(B, C, P)
    oracle.check(run_bwd, lambda g: {"x": 2 * g.permute(0, 2, 1)}, {"g": g}, {"x": (B, P, C)},
                 dtype=np.float32, tol=_axpby_tol(np.float32, 2.0, g))
    # A size mismatch is an error naming the tensors, not a launch.
    xd = cla.to_device(queue, x.astype(np.float32))
    short = cla.zeros(queue, (B, C, P - 1), np.float32)
    st = fwd(clib.ctx, B, P, C, 2.0, -1.0, _c_tensor(xd), _c_tensor(short), None)
    assert st != 0 and "'y'" in clib.lib.graf_context_last_error(clib.ctx).decode()
