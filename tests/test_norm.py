"""kernels/norm.cl against torch (float64): instance normalisation forward
(y, and the saved mean and rstd), backward, and the second-order term of exact
R1 (instance_norm_second_order, against torch's double backward; tolerances
in its section below).

Tolerances: the default rtol (oracle.TOLERANCES) with an atol raised, where
needed, to a first-order rounding-error bound derived from the data (see
bounds()): the plane sums cancel (mean near 0 against the spread, xhat near 0,
dy - mean(dy) near 0), so their error scales with the sums of |terms|, not
with the result. Each sum of n terms has error <= gamma_n * sum|terms|
(gamma_n = n*u/(1 - n*u), u the unit roundoff); a factor 2 covers the
second-order terms.

F.instance_norm refuses a 1x1 plane in training mode ("Expected more than 1
spatial element"); there the reference is the same formula written out in
torch (var = 0, y = 0, dx = 0), which test_reference_formula_matches_torch
proves equal to F.instance_norm wherever torch accepts the input.
"""
import ctypes

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import torch
import torch.nn.functional as F

import pygraf_cl.norm as nm
from pygraf_cl.options import BuildOptions
from oracle import TOLERANCES
from test_optim import GrafError, GrafTensor, clib  # noqa: F401  (clib: the C-wrapper fixture)

DTYPES = (np.float32, np.float64)
ids_dtype = lambda d: np.dtype(d).name  # noqa: E731
EPS = 1e-5


def formula(x, eps=EPS):
    """nn.InstanceNorm2d(affine=False) in training mode, written out (differentiable)."""
    dims = tuple(range(2, x.dim()))
    mean = x.mean(dim=dims, keepdim=True)
    var = ((x - mean) ** 2).mean(dim=dims, keepdim=True)
    return (x - mean) / torch.sqrt(var + eps)


def reference(x, eps=EPS):
    plane = int(np.prod(x.shape[2:]))
    y = F.instance_norm(x, eps=eps) if plane > 1 else formula(x, eps)
    dims = tuple(range(2, x.dim()))
    mean = x.mean(dim=dims)
    var = x.var(dim=dims, unbiased=False)
    return y, mean, 1 / torch.sqrt(var + eps)


def grad(x, dy, eps=EPS):
    x = x.clone().requires_grad_(True)
    y = F.instance_norm(x, eps=eps) if int(np.prod(x.shape[2:])) > 1 else formula(x, eps)
    y.backward(dy)
    return x.grad


def bounds(x, dy, dtype):
    """First-order error bounds (atol) for y, mean, rstd and dx of the kernel's
    algorithm on float64 copies of the dtype-rounded x [N, C, ...], dy."""
    x = torch.from_numpy(np.asarray(x, dtype).astype(np.float64))
    dy = torch.from_numpy(np.asarray(dy, dtype).astype(np.float64))
    x = x.reshape(x.shape[0], x.shape[1], -1)
    dy = dy.reshape(x.shape)
    n = x.shape[2]
    u = float(np.finfo(dtype).eps) / 2
    g = (n + 8) * u / (1 - (n + 8) * u)  # the plane sums plus the few roundings around them
    mean = x.mean(dim=2, keepdim=True)
    r = 1 / torch.sqrt(((x - mean) ** 2).mean(dim=2, keepdim=True) + EPS)
    d = (x - x[:, :, :1]).abs()  # |x - K|, the shifted values the kernel sums
    ad = (x - mean).abs()
    e_mean = g * (d.mean(dim=2, keepdim=True) + mean.abs())
    e_r = g * r  # var = mean of squares of shifted values: relative error ~g, halved by sqrt
    xh = (x - mean) * r
    e_xh = (g * (d + d.mean(dim=2, keepdim=True)) + e_mean) * r + ad * e_r
    # The forward's y = ((x - K) - dmean) * rstd never forms the rounded mean
    # K + dmean (only backward reads it), so y's bound has no e_mean term, no
    # g * |mean|: that is what the shift buys on planes whose mean is large
    # against their spread (and what reassociating the shift loses).
    e_y = g * (d + d.mean(dim=2, keepdim=True)) * r + ad * e_r
    # The backward recomputes the forward's x̂ = ((x − K) − dmean)·rstd (the same
    # shift, the same sum): its x̂ carries e_y, not the rounded mean's e_xh.
    mg, mgx = dy.mean(dim=2, keepdim=True), (dy * xh).mean(dim=2, keepdim=True)
    e_mg = g * dy.abs().mean(dim=2, keepdim=True)
    e_mgx = g * (dy.abs() * xh.abs()).mean(dim=2, keepdim=True) + (dy.abs() * e_y).mean(dim=2, keepdim=True)
    dx = r * (dy - mg - xh * mgx)
    e_dx = (r * (g * (dy.abs() + mg.abs() + xh.abs() * mgx.abs()) + e_mg + e_y * mgx.abs()
                 + xh.abs() * e_mgx) + dx.abs() * e_r / r)
    return {k: 2 * float(v.max()) for k, v in
            (("y", e_xh), ("y_fwd", e_y), ("mean", e_mean), ("rstd", e_r), ("dx", e_dx))}


def _tol(dtype, kind, atol):
    rtol, default = TOLERANCES[(np.dtype(dtype).name, kind)]
    return rtol, max(default, atol)


def check(oracle, x, dtype, dy=None):
    shape = x.shape
    stats = shape[:2]
    dy = oracle.randn(*shape) if dy is None else dy
    b = bounds(x, dy, dtype)
    oracle.check(lambda x, y, mean, rstd: nm.instance_norm_forward(x, out=y, mean=mean, rstd=rstd),
                 lambda x: dict(zip(("y", "mean", "rstd"), reference(x))),
                 {"x": x}, {"y": shape, "mean": stats, "rstd": stats}, dtype=dtype,
                 tol={k: _tol(dtype, "forward", b[k]) for k in ("y", "mean", "rstd")})
    # Backward from the kernel's own saved statistics, as training uses it.

    def run(x, dy, dx):
        _, mean, rstd = nm.instance_norm_forward(x)
        nm.instance_norm_backward(x, mean, rstd, dy, out=dx)

    oracle.check(run, lambda x, dy: {"dx": grad(x, dy)}, {"x": x, "dy": dy}, {"dx": shape},
                 dtype=dtype, kind="gradient", tol=_tol(dtype, "gradient", b["dx"]))


SHAPES = [(1, 1, 1, 1), (3, 5, 1, 1), (2, 3, 7, 5), (1, 7, 33, 33), (3, 2, 1, 33), (2, 3, 4, 4),
          (1, 1, 2, 2), (2, 128, 16, 16), (2, 512, 4, 4), (1, 3, 17, 16)]


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_instance_norm(oracle, shape, dtype):
    x = oracle.randn(*shape, scale=2.0) + oracle.uniform(-2, 2, shape[0], shape[1], 1, 1)
    check(oracle, x, dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_constant_planes_stay_finite(oracle, dtype):
    """Hard case: planes of one repeated value (any value, not only exactly
    representable sums) have variance 0: rstd = 1/sqrt(eps), y = 0, finite dx.
    The kernel gets them exactly; torch's float64 mean carries a rounding
    residue that rstd amplifies to ~1e-12 in y, so on those planes the
    reference is the exact answer: y = 0, mean = the value, rstd = eps^-1/2,
    dx = rstd * (dy - mean(dy))."""
    shape = (3, 6, 5, 7)
    x = oracle.randn(*shape)
    x[:, ::2] = oracle.uniform(-3, 3, 3, 3, 1, 1)  # every other plane constant
    const = torch.zeros(shape[:2], dtype=torch.bool)
    const[:, ::2] = True
    check_constant_planes(oracle, x, oracle.randn(*shape), const, dtype)


def check_constant_planes(oracle, x, dy, const, dtype, options=None, y_bound="y"):
    """check() with the exact reference on the planes marked const ([N, C]
    bool; see test_constant_planes_stay_finite), both kernels built with
    options; y_bound: the bounds() key y is held to. torch gets each plane
    minus its first element (y, rstd and dx are exactly invariant to a
    plane's shift; the mean gets it back): on planes with mean 1e3 and spread
    1e-2, torch's own float64 y is off by ~u |mean| rstd = 1e-11, beyond
    float64's y_fwd, while x - K is exact (Sterbenz) or below that bound."""
    shape = x.shape
    dims = tuple(range(2, x.ndim))

    def shift(x):
        return x.reshape(shape[0], shape[1], -1)[:, :, 0].reshape(shape[:2] + (1,) * (x.dim() - 2))

    def ref(x):
        K = shift(x)
        y, mean, rstd = reference(x - K)
        mean += K.reshape(shape[:2])
        y[const] = 0.0
        mean[const] = K.reshape(shape[:2])[const]
        rstd[const] = 1 / np.sqrt(EPS)
        return {"y": y, "mean": mean, "rstd": rstd}

    b = bounds(x, dy, dtype)
    tol = {k: _tol(dtype, "forward", b[k]) for k in ("mean", "rstd")}
    tol["y"] = _tol(dtype, "forward", b[y_bound])
    oracle.check(lambda x, y, mean, rstd: nm.instance_norm_forward(x, out=y, mean=mean, rstd=rstd,
                                                                   options=options),
                 ref, {"x": x}, {"y": shape, "mean": shape[:2], "rstd": shape[:2]}, dtype=dtype, tol=tol)

    def run(x, dy, dx):
        _, mean, rstd = nm.instance_norm_forward(x, options=options)
        nm.instance_norm_backward(x, mean, rstd, dy, out=dx, options=options)

    def ref_dx(x, dy):
        dx = grad(x - shift(x), dy)
        exact = (dy - dy.mean(dim=dims, keepdim=True)) / np.sqrt(EPS)
        dx[const] = exact[const]
        return {"dx": dx}

    oracle.check(run, ref_dx, {"x": x, "dy": dy}, {"dx": shape}, dtype=dtype, kind="gradient",
                 tol=_tol(dtype, "gradient", b["dx"]))


@pytest.mark.parametrize("fast", (False, True), ids=("plain", "fast_math"))
@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_ill_conditioned_planes_keep_the_shift(oracle, dtype, fast):
    """Hard case (bench_accuracy's norm case): plane means 1e3 U(-1, 1) with
    spread 1e-2 (condition 1e5), every fourth plane constant. The shifted
    statistics keep y within bounds()'s y_fwd, which has no g |mean| term
    (measured <= 0.008 of it over 10 seeds, either dtype, plain or fast).
    With GRAF_FAST_MATH the compiler's reassociation of (x - K) - dmean into
    x - (K + dmean) put that term back (42x y_fwd in float32, 62x in
    float64; y 1e-3 of its scale) until norm.cl's NORM_KEEP_ORDER pragma.
    Same bounds with and without fast math: contraction only removes
    roundings, and the pragma forbids the reordering the bound rests on."""
    shape = (2, 8, 8, 8)
    x = oracle.uniform(-1e3, 1e3, *shape[:2], 1, 1) + oracle.randn(*shape, scale=1e-2)
    x[:, ::4] = oracle.uniform(-1e3, 1e3, shape[0], shape[1] // 4, 1, 1)
    const = torch.zeros(shape[:2], dtype=torch.bool)
    const[:, ::4] = True
    check_constant_planes(oracle, x, oracle.randn(*shape), const, dtype,
                          options=BuildOptions(fast_math=fast), y_bound="y_fwd")


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_extreme_scales(oracle, dtype):
    """Hard cases: a spread far below sqrt(eps) (eps dominates the variance)
    and one near 1e15 (squares ~1e30, still finite in float32). dy is scaled
    so that dx is O(1) and the default gradient tolerance is meaningful."""
    tiny = oracle.randn(2, 3, 6, 6, scale=1e-20)
    check(oracle, tiny, dtype)
    huge = oracle.randn(2, 3, 6, 6, scale=1e15)
    check(oracle, huge, dtype, dy=oracle.randn(2, 3, 6, 6, scale=1e15))


def test_reference_formula_matches_torch(oracle):
    x = torch.from_numpy(oracle.randn(2, 3, 5, 4))
    assert torch.allclose(formula(x), F.instance_norm(x, eps=EPS), rtol=1e-12, atol=1e-12)
    dy = torch.from_numpy(oracle.randn(2, 3, 5, 4))
    a = x.clone().requires_grad_(True)
    formula(a).backward(dy)
    assert torch.allclose(a.grad, grad(x, dy), rtol=1e-10, atol=1e-12)


def test_wrapper_rejects_bad_arguments(queue):
    x = cla.zeros(queue, (2, 3, 4, 4), np.float32)
    with pytest.raises(ValueError, match="must be \\[N, C, ...\\]"):
        nm.instance_norm_forward(cla.zeros(queue, (6, 16), np.float32))
    with pytest.raises(ValueError, match="eps must be > 0"):
        nm.instance_norm_forward(x, eps=0.0)
    with pytest.raises(TypeError, match="'options' must be a BuildOptions, is str"):
        nm.instance_norm_forward(x, options="-cl-fast-relaxed-math")
    with pytest.raises(ValueError, match="'mean' has 5 elements"):
        nm.instance_norm_forward(x, mean=cla.zeros(queue, (5,), np.float32))
    with pytest.raises(TypeError, match="'dy' is float64"):
        nm.instance_norm_backward(x, cla.zeros(queue, (2, 3), np.float32),
                                  cla.zeros(queue, (2, 3), np.float32),
                                  cla.zeros(queue, (2, 3, 4, 4), np.float64))


# ------------------------------------------------- second-order term (exact R1)
# term = d/dh <a, J(h) hdot> from torch's double backward of F.instance_norm in
# float64 (the formula above where torch refuses a 1-pixel plane), against the
# kernel fed, as r1_exact feeds it, with the device forward's y and rstd and
# the device backward's ydot = J hdot and abar = J a of the dtype-rounded h.
# Tolerance: the default gradient one (oracle.TOLERANCES), unchanged. Measured
# worst |err| / (atol + rtol |want|) is ~0.03 in float32 and ~2e-3 in float64
# on these shapes (256-pixel planes the worst): every sum is per plane about
# shifts, so its error is ~sqrt(HW) u times the plane's spread.

SO_SHAPES = [(3, 5, 1, 1), (2, 3, 1, 3), (2, 3, 4, 4), (1, 7, 1, 17), (2, 5, 8, 8), (2, 4, 16, 16),
             (2, 3, 5, 7), (2, 512, 4, 4), (1, 128, 16, 16)]


def second_order_reference(h, hdot, a, eps=EPS):
    h = h.clone().requires_grad_(True)
    y = F.instance_norm(h, eps=eps) if int(np.prod(h.shape[2:])) > 1 else formula(h, eps)
    g = torch.autograd.grad(y, h, a, create_graph=True)[0]  # J a (= J^T a)
    (term,) = torch.autograd.grad((g * hdot).sum(), h, allow_unused=True)
    return torch.zeros_like(h) if term is None else term.detach()


def _device_so_inputs(queue, h, hdot, a, dtype, eps=EPS):
    """The kernel's inputs from the device forward and backward of the dtype-rounded h, as numpy."""
    d = {n: cla.to_device(queue, np.ascontiguousarray(v, dtype))
         for n, v in (("h", h), ("hdot", hdot), ("a", a))}
    y, mean, rstd = nm.instance_norm_forward(d["h"], eps=eps)
    ydot = nm.instance_norm_backward(d["h"], mean, rstd, d["hdot"])
    abar = nm.instance_norm_backward(d["h"], mean, rstd, d["a"])
    return {"y": y.get(), "rstd": rstd.get(), "ydot": ydot.get(), "abar": abar.get()}


def _copy(queue, dst, src):
    cl.enqueue_copy(queue, dst.base_data, src.base_data, byte_count=src.nbytes,
                    src_offset=src.offset, dst_offset=dst.offset)


def _centred(v):
    return v - v.mean(dim=tuple(range(2, v.dim())), keepdim=True)


def check_second_order(oracle, queue, h, hdot, a, dtype, accumulate, call=None, exact_zero=None,
                       kernel_inputs=None, centre=False):
    """oracle.check of the term (accumulate: onto a random out0). Every kernel
    input is placed (offsets, guards, checked unmodified); the reference uses
    h, hdot, a only. exact_zero: [N, C] bool of constant planes, where the
    exact term is 0 (see test_second_order_constant_planes). centre: torch
    gets hdot and a minus their plane means (see test_second_order_large_means)."""
    if call is None:
        call = nm.instance_norm_second_order
    shape = h.shape
    ins = {"h": h, "hdot": hdot, "a": a}
    ins.update(kernel_inputs if kernel_inputs is not None else _device_so_inputs(queue, h, hdot, a, dtype))
    if accumulate:
        ins["out0"] = oracle.randn(*shape)

    def run(h, hdot, a, y, rstd, ydot, abar, out, out0=None):
        if accumulate:
            _copy(queue, out, out0)
        call(y, rstd, hdot, ydot, a, abar, out=out, accumulate=accumulate)

    def ref(h, hdot, a, y, rstd, ydot, abar, out0=None):
        term = second_order_reference(h, _centred(hdot), _centred(a)) if centre else \
            second_order_reference(h, hdot, a)
        if exact_zero is not None:
            term[exact_zero] = 0.0
        return {"out": term + out0 if accumulate else term}

    oracle.check(run, ref, ins, {"out": shape}, dtype=dtype, kind="gradient")


def _plane_offsets(oracle, shape, spread):
    return oracle.uniform(-spread, spread, shape[0], shape[1], *([1] * (len(shape) - 2)))


@pytest.mark.parametrize("accumulate", (False, True), ids=("set", "accumulate"))
@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", SO_SHAPES, ids=lambda s: "x".join(map(str, s)))
def test_instance_norm_second_order(oracle, queue, shape, dtype, accumulate):
    h = oracle.randn(*shape, scale=2.0) + _plane_offsets(oracle, shape, 2.0)
    hdot = oracle.randn(*shape) + _plane_offsets(oracle, shape, 1.0)
    a = oracle.randn(*shape, scale=0.5) + _plane_offsets(oracle, shape, 1.0)
    check_second_order(oracle, queue, h, hdot, a, dtype, accumulate)


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_second_order_constant_planes(oracle, queue, dtype):
    """Hard case: constant planes (xhat = 0 exactly, rstd = eps^-1/2) give
    term = 0 exactly; torch's float64 mean carries a rounding residue that
    rstd^2 = 1e5 amplifies to ~1e-8 there, so on those planes the reference
    is the exact 0 (elsewhere torch's double backward as usual)."""
    shape = (3, 6, 5, 7)
    h = oracle.randn(*shape)
    h[:, ::2] = oracle.uniform(-3, 3, 3, 3, 1, 1)
    const = torch.zeros(shape[:2], dtype=torch.bool)
    const[:, ::2] = True
    for accumulate in (False, True):
        check_second_order(oracle, queue, h, oracle.randn(*shape), oracle.randn(*shape), dtype,
                           accumulate, exact_zero=const)


@pytest.mark.parametrize("fast", (False, True), ids=("plain", "fast_math"))
@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_second_order_large_means(oracle, queue, dtype, fast):
    """Hard case for the kernel's own sums: tangent and adjoint with means 1e3
    times their spread. y, rstd, ydot, abar come from float64 torch (rounded
    to dtype), so that only this kernel's arithmetic is measured (the
    backward kernel's mean(dy xhat) is unshifted and would dominate). Sums
    taken about no shift would lose ~1e3 sqrt(HW) u relative and fail.
    torch itself cancels those means in float64 (~1e6 u = 1e-10 absolute,
    past the float64 tolerance), so it gets hdot and a centred per plane:
    the term is exactly invariant to their plane means (J 1 = 0 and J is
    symmetric, so <a + c, J(h)(hdot + d)> = <a, J(h) hdot> for every h), and
    so are ydot = J hdot and abar = J a. Also with GRAF_FAST_MATH (same
    tolerance): this kernel's output was bit-identical to plain math even
    before norm.cl's NORM_KEEP_ORDER pragma; the test keeps it so."""
    shape = (2, 4, 16, 16)
    h = oracle.randn(*shape) + _plane_offsets(oracle, shape, 2.0)
    hdot = oracle.randn(*shape) + 1e3 * np.sign(_plane_offsets(oracle, shape, 1.0))
    a = oracle.randn(*shape) - 1e3
    hr = [torch.from_numpy(np.asarray(v, dtype).astype(np.float64)) for v in (h, hdot, a)]
    y, _, rstd = reference(hr[0])
    ydot, abar = grad(hr[0], _centred(hr[1])), grad(hr[0], _centred(hr[2]))
    exact = {"y": y.numpy(), "rstd": rstd.numpy(), "ydot": ydot.numpy(), "abar": abar.numpy()}
    opts = BuildOptions(fast_math=fast)
    check_second_order(oracle, queue, h, hdot, a, dtype, False, kernel_inputs=exact, centre=True,
                       call=lambda *args, **kw: nm.instance_norm_second_order(*args, **kw, options=opts))


@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
def test_second_order_extreme_scales(oracle, queue, dtype):
    """Hard cases: a spread far below sqrt(eps) (rstd ~ eps^-1/2, xhat ~ 1e-18)
    and h, hdot, a near 1e15 (sums of squares ~1e32, still finite in float32;
    the term is O(1) there, so the default tolerance is meaningful)."""
    shape = (2, 3, 6, 6)
    check_second_order(oracle, queue, oracle.randn(*shape, scale=1e-20), oracle.randn(*shape),
                       oracle.randn(*shape), dtype, True)
    big = lambda: oracle.randn(*shape, scale=1e15)  # noqa: E731
    check_second_order(oracle, queue, big(), big(), big(), dtype, False)


# C wrapper (ctypes on test_optim.CLib's library and context).
_SO_ARGTYPES = [ctypes.c_void_p] + [ctypes.POINTER(GrafTensor)] * 6 + [ctypes.c_int,
                ctypes.POINTER(GrafTensor), ctypes.c_void_p]


def _c_tensor(a):
    if a is None:
        return None
    t = GrafTensor(a.base_data.int_ptr, a.offset, 1 if a.dtype == np.float64 else 0, a.ndim)
    for d, n in enumerate(a.shape):
        t.shape[d] = n
    return ctypes.pointer(t)


def c_second_order(clib, y, rstd, hdot, ydot, a, abar, out=None, accumulate=False):  # noqa: F811
    fn = clib.lib.graf_instance_norm_second_order
    fn.argtypes, fn.restype = _SO_ARGTYPES, ctypes.c_int
    st = fn(clib.ctx, *map(_c_tensor, (y, rstd, hdot, ydot, a, abar)), int(accumulate), _c_tensor(out),
            None)
    if st != 0:
        raise GrafError(st, clib.lib.graf_status_string(st).decode(),
                        clib.lib.graf_context_last_error(clib.ctx).decode())


@pytest.mark.parametrize("accumulate", (False, True), ids=("set", "accumulate"))
@pytest.mark.parametrize("dtype", DTYPES, ids=ids_dtype)
@pytest.mark.parametrize("shape", [(2, 3, 1, 17), (2, 5, 8, 8)], ids=lambda s: "x".join(map(str, s)))
def test_c_instance_norm_second_order(oracle, queue, clib, shape, dtype, accumulate):  # noqa: F811
    h = oracle.randn(*shape, scale=2.0) + _plane_offsets(oracle, shape, 2.0)
    check_second_order(oracle, queue, h, oracle.randn(*shape), oracle.randn(*shape), dtype, accumulate,
                       call=lambda *args, **kw: c_second_order(clib, *args, **kw))


def _so_args(queue, dtype=np.float32):
    z = lambda *s, dt=dtype: cla.zeros(queue, s, dt)  # noqa: E731
    shape = (2, 3, 4, 4)
    return dict(y=z(*shape), rstd=z(2, 3), hdot=z(*shape), ydot=z(*shape), a=z(*shape), abar=z(*shape),
                out=z(*shape)), z


def test_c_second_order_rejects_bad_arguments(queue, clib):  # noqa: F811
    base, z = _so_args(queue)
    cases = [
        (dict(rstd=z(5)), 0, -2009, "'rstd' has 5 elements"),
        (dict(hdot=z(2, 3, 4, 5)), 0, -2009, "'hdot' has 120 elements, expected 96"),
        (dict(ydot=z(2, 3, 4, 4, dt=np.float64)), 0, -2010, "'ydot' dtype differs from y's"),
        (dict(a=None), 0, -2002, "'a'"),
        (dict(abar=z(2, 3, 4, 3)), 0, -2009, "'abar'"),
        (dict(out=z(7)), 0, -2009, "'out' has 7 elements"),
        (dict(y=z(6, 16)), 0, -2009, "y must be [N][C][...]"),
        (dict(out=base["ydot"]), 1, -2001, "'out' overlaps 'ydot'"),
        (dict(out=base["y"]), 0, -2001, "'out' overlaps 'y'"),
        ({}, 2, -2001, "accumulate must be 0 or 1"),
    ]
    for change, accumulate, status, words in cases:
        args = dict(base, **change)
        with pytest.raises(GrafError) as info:
            c_second_order(clib, *(args[k] for k in ("y", "rstd", "hdot", "ydot", "a", "abar")),
                           out=args["out"], accumulate=accumulate)
        assert info.value.status == status, (change, info.value)
        assert words in info.value.message, (change, info.value.message)


def test_python_second_order_rejects_bad_arguments(queue):
    base, z = _so_args(queue)
    so = nm.instance_norm_second_order
    names = ("y", "rstd", "hdot", "ydot", "a", "abar")
    call = lambda **kw: so(*(dict(base, **kw)[k] for k in names), out=dict(base, **kw)["out"],  # noqa: E731
                           accumulate=kw.get("accumulate", False))
    with pytest.raises(ValueError, match="'rstd' has 5 elements"):
        call(rstd=z(5))
    with pytest.raises(TypeError, match="'abar' is float64"):
        call(abar=z(2, 3, 4, 4, dt=np.float64))
    with pytest.raises(ValueError, match="'y' must be \\[N, C, ...\\]"):
        call(y=z(6, 16))
    with pytest.raises(ValueError, match="'out' overlaps 'a'"):
        call(out=base["a"])
    with pytest.raises(ValueError, match="accumulate=True needs 'out'"):
        so(*(base[k] for k in names), accumulate=True)
