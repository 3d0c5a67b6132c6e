"""What accuracy costs in time: each hot path as float32, float32 + fast math
and float64 (and the GRAF/stable compositing modes, exact/finite-difference
R1), timed and compared with a float64 torch reference on the same inputs.

    python bench/bench_accuracy.py                 # everything, median of 5
    python bench/bench_accuracy.py --repeats 7 --only mlp_fwd,conv
    python bench/bench_accuracy.py --markdown out.md

Cases (--only takes these names): mlp_fwd, mlp_bwd (one 256→256 layer of
GRAF's trunk, 8192 rows), posenc (65536 points, L = 10), comp_fwd, comp_bwd
(4096 rays × 64 samples, GRAF and stable mode), pdf (sample_pdf, 4096 rays,
62 bins, 128 samples), conv (the four forward convolutions of GRAF's 32×32
discriminator, ndf 64, batch 8), norm (instance norm forward + backward at
the discriminator's three shapes), render (the pygraf_cl chain rays →
points → encodings → 8×256 field → compositing for a 16×16 patch of a 32×32
image, 32 samples, white background), r1 (R1 gradient of the discriminator,
batch 4, exact and finite difference).

Timing: every variant of a case is warmed up twice (builds excluded), then
the variants run round-robin, --repeats times each, so all of them see the
same load on this shared machine; each timed call is preceded by a 20 ms
sleep (PoCL's and torch's worker threads spin for milliseconds after their
work: docs/performance-discriminator.md) and ends with queue.finish().
"ms" is the median; "x f32" the ratio to the float32 row of the same case in
the same run; "torch f32 ms" the float32 torch reference timed the same way
(context only: it is a different implementation).

Errors: the reference is float64 torch on the inputs exactly as the variant
received them (rounded to its dtype), so the error is the kernel's own.
"err/scale" = max |got − ref| / scale, the scale being max |ref| of that
output (for sample_pdf: far − near); several outputs: the worst one is
named. "hard" is the same measure on the case's hard input (see each case);
"nonfinite" counts NaN/Inf where the reference is finite.

Fast math. kernels/graf_common.clh maps GRAF_EXP/GRAF_LOG to native_exp/log
and the option builder adds -cl-fast-relaxed-math (every kernel: FMA
contraction, reassociation, finite-math-only). The encoding, compositing and
sampling wrappers take BuildOptions; mlp, conv, norm, spectral_norm and the
discriminator build with fixed options, so for those this bench forces the
flag by wrapping BuildOptions.to_string (force_fast_math below) — the same
option string a caller of the C builder would get. Each float32+fast row
says whether its outputs are bit-identical to the float32 row's: where they
are, fast math changed nothing in that kernel and its time difference is noise.
"""
import argparse
import contextlib
import dataclasses
import datetime
import math
import os
import platform
import sys
import time

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import torch
import torch.nn.functional as F

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, _ROOT)
sys.path.insert(0, os.path.join(_ROOT, "tests"))

import graf_torch as gt  # noqa: E402
import pygraf_cl.compositing as comp  # noqa: E402
import pygraf_cl.conv as conv  # noqa: E402
import pygraf_cl.discriminator as dsc  # noqa: E402
import pygraf_cl.encoding as enc  # noqa: E402
import pygraf_cl.mlp as mlp  # noqa: E402
import pygraf_cl.norm as norm  # noqa: E402
import pygraf_cl.rays as rays  # noqa: E402
import pygraf_cl.sampling as smp  # noqa: E402
import pygraf_cl.spectral_norm as spn  # noqa: E402
from pygraf_cl.options import BuildOptions  # noqa: E402
from pygraf_cl import program  # noqa: E402
from pygraf_cl.program import default_queue  # noqa: E402
from test_compositing import composite_ref  # noqa: E402
from test_encoding import posenc_ref  # noqa: E402
from test_sampling import sample_pdf_ref  # noqa: E402
from discriminator_torch import torch_discriminator  # noqa: E402

F32, F64 = np.dtype(np.float32), np.dtype(np.float64)

# ------------------------------------------------------------ fast math forcing
_FORCE = {"on": False}
_to_string = BuildOptions.to_string
_memos = {}  # flag -> program.cached_kernel's memo for that flag


def _forced_to_string(self):
    if _FORCE["on"] and not self.fast_math:
        self = dataclasses.replace(self, fast_math=True)
    return _to_string(self)


BuildOptions.to_string = _forced_to_string


@contextlib.contextmanager
def force_fast_math(on):
    """Builds every kernel with GRAF_FAST_MATH inside the block.
    program.cached_kernel's memo is keyed by BuildOptions (which does not
    change), so each flag value gets its own memo dict."""
    prev = _FORCE["on"]
    _memos[prev] = program._fast
    program._fast = _memos.setdefault(on, {})
    _FORCE["on"] = on
    try:
        yield
    finally:
        _memos[on] = program._fast
        program._fast = _memos[prev]
        _FORCE["on"] = prev


# ------------------------------------------------------------------ helpers
@dataclasses.dataclass
class Variant:
    label: str
    dtype: np.dtype
    fast: bool = False
    mode: str = ""  # "graf"/"stable" (compositing), "exact"/"fd" (R1)


BASIC = [Variant("float32", F32), Variant("float32+fast", F32, True), Variant("float64", F64)]


def errors(got, want, scales=None):
    """{name: (max abs, max abs / scale, nonfinite)} over the outputs."""
    out = {}
    for name, w in want.items():
        g = np.asarray(got[name], dtype=np.float64)
        w = np.asarray(w, dtype=np.float64)
        fin = np.isfinite(w)
        bad = int(np.count_nonzero(fin & ~np.isfinite(g)))
        d = np.abs(g[fin] - w[fin])
        a = float(d.max()) if d.size else 0.0
        s = (scales or {}).get(name) or (float(np.abs(w[fin]).max()) if fin.any() else 1.0) or 1.0
        out[name] = (a, a / s, bad)
    return out


def worst(errs):
    name = max(errs, key=lambda k: (errs[k][2], errs[k][1]))
    a, r, bad = errs[name]
    return name, a, r, sum(e[2] for e in errs.values())


def dev(q, a, dtype):
    return cla.to_device(q, np.ascontiguousarray(a, dtype=dtype))


def r64(a, dtype):
    """a rounded to dtype, as float64 (what the reference sees)."""
    return np.asarray(a, dtype=dtype).astype(np.float64)


def t64(a, dtype=None):
    return torch.from_numpy(np.ascontiguousarray(a if dtype is None else r64(a, dtype)))


def mass_ratio(got, want, mass, dtype):
    """max |got − ref| / (eps · mass): the error in units of the rounding bound
    of a sum, eps·Σ|terms| (a few units at most when the sum is well done)."""
    d = np.abs(np.asarray(got, np.float64) - want)
    return float((d / (np.finfo(dtype).eps * np.maximum(mass, 1e-300))).max())


def timed(q, fn, fast):
    time.sleep(0.02)  # let spinning worker threads settle (docs/performance-discriminator.md)
    with force_fast_math(fast):
        t = time.perf_counter()
        fn()
        q.finish()
        return time.perf_counter() - t


def timed_torch(fn):
    time.sleep(0.02)
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


@dataclasses.dataclass
class Prepared:
    """One variant of a case: run() enqueues the timed work; result() gives
    the outputs of the last run as numpy; ref the float64 reference; hard()
    → (got, ref, scales) on the hard input."""
    run: object
    result: object
    ref: dict
    scales: dict = None
    hard: object = None


# --------------------------------------------------------------------- cases
def case_mlp_fwd(q, rng, v):
    M, K, N = 8192, 256, 256
    x = rng.uniform(0, 1, (M, K))  # a ReLU layer's inputs
    w = rng.uniform(-1 / 16, 1 / 16, (N, K))  # torch's Linear init at fan-in 256
    b = rng.uniform(-1 / 16, 1 / 16, N)
    dt = v.dtype

    def setup(x, w, b):
        xd, bd = dev(q, x, dt), dev(q, b, dt)
        wt = mlp.linear_transpose(dev(q, w, dt))
        y = cla.empty(q, (M, N), dt)
        return lambda: mlp.linear_forward(xd, wt, b=bd, relu=True, out=y), y

    def ref(x, w, b):
        return {"y": F.relu(F.linear(t64(x, dt), t64(w, dt), t64(b, dt))).numpy()}

    run, y = setup(x, w, b)

    def hard():
        # cancellation: inputs 100 + U(0,1) against weight rows with zero sum,
        # so |y| is ~1e-2 of Σ|x||w|
        xh = 100 + rng.uniform(0, 1, (M, K))
        wh = w - w.mean(axis=1, keepdims=True)
        rh, yh = setup(xh, wh, b)
        with force_fast_math(v.fast):
            rh()
        want = ref(xh, wh, b)
        got = {"y": yh.get()}
        mass = (t64(xh, dt).abs() @ t64(wh, dt).abs().T + t64(b, dt).abs()).numpy()
        pos = want["y"] > 0  # where the ReLU passes the sum
        p.hard_note = f"err = {mass_ratio(got['y'][pos], want['y'][pos], mass[pos], dt):.2f} eps·Σ|x||w|"
        return got, want, None
    p = Prepared(run, lambda: {"y": y.get()}, ref(x, w, b), hard=hard)
    return p


def torch_mlp_fwd(rng):
    x, w, b = (torch.rand(8192, 256), torch.rand(256, 256) / 8 - 1 / 16, torch.rand(256) / 8 - 1 / 16)
    return lambda: F.relu(F.linear(x, w, b))


def case_mlp_bwd(q, rng, v):
    M, K, N = 8192, 256, 256
    dt = v.dtype
    x = rng.uniform(0, 1, (M, K))
    w = rng.uniform(-1 / 16, 1 / 16, (N, K))
    y = np.maximum(rng.standard_normal((M, N)), 0)  # forward output: its zeros are the ReLU mask
    dy = rng.standard_normal((M, N))

    def setup(x, w, y, dy):
        xd, wd, yd, dyd = (dev(q, a, dt) for a in (x, w, y, dy))
        dx = cla.empty(q, (M, K), dt)
        dw, db = cla.empty(q, (N, K), dt), cla.empty(q, (N,), dt)
        scratch = cla.empty(q, (mlp.linear_backward_weight_scratch_elements(M, N, K),), dt)

        def run():
            mlp.linear_backward_input(dyd, wd, y=yd, relu=True, out=dx)
            mlp.linear_backward_weight(dyd, x=xd, y=yd, relu=True, dw=dw, db=db, scratch=scratch)
        return run, lambda: {"dx": dx.get(), "dw": dw.get(), "db": db.get()}

    def ref(x, w, y, dy):
        g = t64(dy, dt) * (t64(y, dt) > 0)
        return {"dx": (g @ t64(w, dt)).numpy(), "dw": (g.T @ t64(x, dt)).numpy(), "db": g.sum(0).numpy()}

    run, res = setup(x, w, y, dy)

    def hard():
        # cancelling sums over 8192 rows: dy = ±100 alternating by row + N(0, 1),
        # so db and dw are ~1e-2 of the mass they sum
        dyh = 100 * np.where(np.arange(M) % 2, 1.0, -1.0)[:, None] + rng.standard_normal((M, N))
        yh = np.ones((M, N))
        rh, resh = setup(x, w, yh, dyh)
        with force_fast_math(v.fast):
            rh()
        got, want = resh(), ref(x, w, yh, dyh)
        g = t64(dyh, dt).abs()
        k = max(mass_ratio(got["dw"], want["dw"], (g.T @ t64(x, dt).abs()).numpy(), dt),
                mass_ratio(got["db"], want["db"], g.sum(0).numpy(), dt))
        p.hard_note = f"err = {k:.2f} eps·Σ|G||x| (dw, db)"
        return got, want, None
    p = Prepared(run, res, ref(x, w, y, dy), hard=hard)
    return p


def torch_mlp_bwd(rng):
    x, w = torch.rand(8192, 256), torch.rand(256, 256) / 8 - 1 / 16
    y, dy = torch.relu(torch.randn(8192, 256)), torch.randn(8192, 256)

    def run():
        g = dy * (y > 0)
        return g @ w, g.T @ x, g.sum(0)
    return run


def case_posenc(q, rng, v):
    M, L = 65536, 10
    dt = v.dtype
    opts = BuildOptions(fast_math=v.fast)
    x = rng.uniform(-12, 12, (M, 3))  # GRAF's points reach |x| ≈ 12.5 (radius 10, far 12.5)

    def setup(x):
        xd, out = dev(q, x, dt), cla.empty(q, (x.shape[0], 3 + 6 * L), dt)
        return lambda: enc.posenc_forward(xd, L, out=out, options=opts), out

    run, out = setup(x)

    def hard():
        # |x| up to 1e4: arguments 2^9·x up to 5e6, far beyond GRAF's range
        xh = rng.uniform(-1e4, 1e4, (4096, 3))
        rh, oh = setup(xh)
        rh()
        return {"out": oh.get()}, {"out": posenc_ref(t64(xh, dt), L).numpy()}, {"out": 1.0}
    p = Prepared(run, lambda: {"out": out.get()}, {"out": posenc_ref(t64(x, dt), L).numpy()},
                 {"out": 1.0}, hard)
    # end to end: against the unrounded points (float32 cannot hold 2^9·x to better than ~3e-4)
    p.e2e = lambda: float(np.abs(out.get() - posenc_ref(torch.from_numpy(x), L).numpy()).max())
    return p


def torch_posenc(rng):
    x = torch.rand(65536, 3) * 24 - 12
    return lambda: posenc_ref(x, 10)


def _rays(rng, r, n):
    """GRAF-like rays as tests/test_compositing.py's ray_inputs: z sorted in
    [7.5, 12.5], |d| ≈ 1–1.4, logits N(0, 2²), σ_raw N(0.5, 2²), 10 % exact zeros."""
    raw = rng.standard_normal((r, n, 4)) * 2.0
    raw[..., 3] += 0.5
    raw[..., 3][rng.random((r, n)) < 0.1] = 0.0
    z = np.sort(rng.uniform(7.5, 12.5, (r, n)), axis=1)
    d = np.concatenate([rng.uniform(-0.4, 0.4, (r, 2)), -np.ones((r, 1))], axis=1)
    return raw, z, d


def _hard_rays(rng, r, n):
    """Rays in blocks of 6: σ_raw = 1e4 (α = 1 at once), 1e30 (σ·δ overflows
    float32 at the last sample), empty (σ_raw ≤ 0), thin (σ ~ 1e-3), and the
    last sample at σ_last ∈ [1e-11, 5e-10] (σ·1e10·|d| = O(1): GRAF's ~1e10
    gradient spike) or within 1e-7 of 0."""
    raw, z, d = _rays(rng, r, n)
    s = raw[..., 3]
    s[0::6] = 1e4
    s[1::6, ::3] = 1e30
    s[2::6] = -np.abs(s[2::6])
    s[3::6] = rng.uniform(0, 2e-3, s[3::6].shape)
    s[4::6] = rng.uniform(0, 0.2, s[4::6].shape)
    s[4::6, -1] = rng.uniform(1e-11, 5e-10, s[4::6, -1].shape)
    s[5::6, -1] = rng.uniform(-1e-7, 1e-7, s[5::6, -1].shape)
    return raw, z, d


def _comp_opts(v):
    return BuildOptions(fast_math=v.fast, features=frozenset(
        {"white_background"} | ({"stable_compositing"} if v.mode == "stable" else set())))


def case_comp_fwd(q, rng, v):
    R, N = 4096, 64
    dt, opts = v.dtype, _comp_opts(v)

    def setup(raw, z, d):
        a = [dev(q, t, dt) for t in (raw, z, d)]
        r = raw.shape[0]
        o = {"rgb": cla.empty(q, (r, 3), dt), "depth": cla.empty(q, (r,), dt),
             "acc": cla.empty(q, (r,), dt), "weights": cla.empty(q, (r, N), dt)}

        def run():
            comp.composite_forward(*a, options=opts, rgb=o["rgb"], depth=o["depth"], acc=o["acc"],
                                   disp=False, weights=o["weights"])
        return run, lambda: {k: t.get() for k, t in o.items()}

    def ref(raw, z, d):
        out = composite_ref(t64(raw, dt), t64(z, dt), t64(d, dt), stable=v.mode == "stable", white=True)
        return {k: out[k].numpy() for k in ("rgb", "depth", "acc", "weights")}

    inputs = _rays(rng, R, N)
    run, res = setup(*inputs)

    def hard():
        hi = _hard_rays(rng, 600, N)
        rh, resh = setup(*hi)
        rh()
        return resh(), ref(*hi), None
    return Prepared(run, res, ref(*inputs), hard=lambda: _wrap_fast(v, hard))


def _wrap_fast(v, fn):
    with force_fast_math(v.fast):
        return fn()


def torch_comp_fwd(rng):
    raw, z, d = (torch.from_numpy(a).float() for a in _rays(rng, 4096, 64))
    return lambda: composite_ref(raw, z, d, white=True)


def case_comp_bwd(q, rng, v):
    R, N = 4096, 64
    dt, opts = v.dtype, _comp_opts(v)
    stable = v.mode == "stable"

    def grads(r):
        return {"rgb": rng.standard_normal((r, 3)), "depth": rng.standard_normal(r) * 0.1,
                "acc": rng.standard_normal(r)}

    def ref(raw, z, d, g):
        rw = t64(raw, dt).requires_grad_(True)
        out = composite_ref(rw, t64(z, dt), t64(d, dt), stable=stable, white=True)
        sum((out[k] * t64(g[k], dt)).sum() for k in g).backward()
        return {"d_raw": rw.grad.numpy()}

    def setup(raw, z, d, g):
        a = [dev(q, t, dt) for t in (raw, z, d)]
        gd = {k: dev(q, t, dt) for k, t in g.items()}
        out = cla.empty(q, (raw.shape[0], N, 4), dt)

        def run():
            comp.composite_backward(*a, d_rgb=gd["rgb"], d_depth=gd["depth"], d_acc=gd["acc"],
                                    options=opts, out=out)
        return run, lambda: {"d_raw": out.get()}

    inputs = _rays(rng, R, N) + (grads(R),)
    run, res = setup(*inputs)

    def hard():
        hi = _hard_rays(rng, 600, N) + (grads(600),)
        rh, resh = setup(*hi)
        rh()
        return resh(), ref(*hi), None
    return Prepared(run, res, ref(*inputs), hard=lambda: _wrap_fast(v, hard))


def torch_comp_bwd(rng):
    raw, z, d = (torch.from_numpy(a).float() for a in _rays(rng, 4096, 64))
    g = torch.randn(4096, 3)

    def run():
        rw = raw.clone().requires_grad_(True)
        (composite_ref(rw, z, d, white=True)["rgb"] * g).sum().backward()
    return run


def _pdf_inputs(rng, r, nb, hard=False):
    z = np.sort(rng.uniform(7.5, 12.5, (r, nb + 2)), axis=1)
    bins = 0.5 * (z[:, 1:] + z[:, :-1])  # NeRF's z_vals_mid
    raw = rng.standard_normal((r, nb + 2, 4)) * 2.0
    raw[..., 3] += 0.5
    w = composite_ref(torch.from_numpy(raw), torch.from_numpy(z),
                      torch.from_numpy(np.tile([0.0, 0.0, -1.0], (r, 1))))["weights"].numpy()[:, 1:-1]
    if hard:
        # nearly empty rays: every weight 1e-7…1e-4, Σw within a few times NeRF's
        # Σ 1e-5 padding (62e-5), plus one-hot rays (a hard surface in one bin)
        w = rng.uniform(0, 1, w.shape) * 10.0 ** rng.uniform(-7, -4, (r, 1))
        w[::4] = 0.0
        w[::4, rng.integers(0, nb, r // 4 + (r % 4 > 0))] = 1.0
    return bins, w, rng.uniform(0, 1, (r, 128))


def case_pdf(q, rng, v):
    R, NB = 4096, 62
    dt, opts = v.dtype, BuildOptions(fast_math=v.fast)
    scale = {"z": 5.0}  # far − near: sample error in units of the depth range

    def setup(bins, w, u):
        a = [dev(q, t, dt) for t in (bins, w, u)]
        out = cla.empty(q, u.shape, dt)
        return lambda: smp.sample_pdf(a[0], a[1], u=a[2], out=out, options=opts), lambda: {"z": out.get()}

    def ref(bins, w, u):
        return {"z": sample_pdf_ref(t64(bins, dt), t64(w, dt), t64(u, dt))[0].numpy()}

    def conditioned(got, bins, w, u):
        """error in units of eps·(|z| + Δ/p): the rounding of the sample itself
        plus its sensitivity to the cdf's rounding (Δ the bin width, p its pdf;
        tests/test_sampling.py bounds the kernel's cdf error by ~8 eps)"""
        want, _, denom, width = sample_pdf_ref(t64(bins, dt), t64(w, dt), t64(u, dt))
        want = want.numpy()
        unit = np.finfo(dt).eps * (np.abs(want) + (width.abs() / denom).numpy())
        return float((np.abs(got - want) / unit).max())

    inputs = _pdf_inputs(rng, R, NB)
    run, res = setup(*inputs)

    def hard():
        hi = _pdf_inputs(rng, 1024, NB, hard=True)
        rh, resh = setup(*hi)
        rh()
        got = resh()
        p.hard_note = f"err = {conditioned(got['z'], *hi):.1f} eps·(|z|+Δ/p)"
        return got, ref(*hi), scale
    p = Prepared(run, res, ref(*inputs), scale, lambda: _wrap_fast(v, hard))
    p.note = lambda: f"err = {conditioned(res()['z'], *inputs):.1f} eps·(|z|+Δ/p)"
    return p


def torch_pdf(rng):
    bins, w, u = (torch.from_numpy(a).float() for a in _pdf_inputs(rng, 4096, 62))
    return lambda: sample_pdf_ref(bins, w, u)


CONV_LAYERS = [(3, 128, 32, 2, 1), (128, 256, 16, 2, 1), (256, 512, 8, 2, 1), (512, 1, 4, 1, 0)]
CONV_B = 8


def _conv_inputs(rng):
    out = []
    for cin, cout, hw, s, p in CONV_LAYERS:
        x = rng.uniform(-1, 1, (CONV_B, cin, hw, hw)) if cin == 3 else rng.standard_normal((CONV_B, cin, hw, hw))
        bound = 1 / math.sqrt(cin * 16)
        out.append((x, rng.uniform(-bound, bound, (cout, cin, 4, 4)), s, p))
    return out


def case_conv(q, rng, v):
    dt = v.dtype

    def setup(layers):
        devs = [(dev(q, x, dt), dev(q, w, dt), s, p) for x, w, s, p in layers]
        outs = [None] * len(devs)

        def run():
            for i, (x, w, s, p) in enumerate(devs):
                outs[i] = conv.conv2d_forward(x, w, stride=s, padding=p, out=outs[i])
        return run, lambda: {f"y{i}": o.get() for i, o in enumerate(outs)}

    def ref(layers):
        return {f"y{i}": F.conv2d(t64(x, dt), t64(w, dt), stride=s, padding=p).numpy()
                for i, (x, w, s, p) in enumerate(layers)}

    layers = _conv_inputs(rng)
    run, res = setup(layers)

    def hard():
        # cancellation over the 512→1 layer's 8192 taps: x = 100 + U(0,1),
        # weights with zero sum (no padding in that layer, so no border terms)
        x = 100 + rng.uniform(0, 1, (CONV_B, 512, 4, 4))
        w = rng.uniform(-1, 1, (1, 512, 4, 4)) / 90
        w -= w.mean()
        rh, resh = setup([(x, w, 1, 0)])
        rh()
        got, want = resh(), ref([(x, w, 1, 0)])
        mass = F.conv2d(t64(x, dt).abs(), t64(w, dt).abs()).numpy()
        p.hard_note = f"err = {mass_ratio(got['y0'], want['y0'], mass, dt):.2f} eps·Σ|x||w|"
        return got, want, None
    p = Prepared(run, res, ref(layers), hard=lambda: _wrap_fast(v, hard))
    return p


def torch_conv(rng):
    layers = [(torch.from_numpy(x).float(), torch.from_numpy(w).float(), s, p) for x, w, s, p in _conv_inputs(rng)]
    return lambda: [F.conv2d(x, w, stride=s, padding=p) for x, w, s, p in layers]


NORM_SHAPES = [(8, 128, 16, 16), (8, 256, 8, 8), (8, 512, 4, 4)]


def _norm_ref(x, dy, dt):
    xt = t64(x, dt).requires_grad_(True)
    y = F.instance_norm(xt, eps=norm.EPS)
    y.backward(t64(dy, dt))
    return y.detach().numpy(), xt.grad.numpy()


def case_norm(q, rng, v):
    dt = v.dtype

    def setup(pairs):
        devs = [(dev(q, x, dt), dev(q, dy, dt)) for x, dy in pairs]
        outs = [None] * len(devs)

        def run():
            for i, (x, dy) in enumerate(devs):
                y, mean, rstd = norm.instance_norm_forward(x)
                outs[i] = (y, norm.instance_norm_backward(x, mean, rstd, dy))
        return run, lambda: {f"{n}{i}": a.get() for i, o in enumerate(outs) for n, a in zip(("y", "dx"), o)}

    def ref(pairs):
        out = {}
        for i, (x, dy) in enumerate(pairs):
            out[f"y{i}"], out[f"dx{i}"] = _norm_ref(x, dy, dt)
        return out

    pairs = [(rng.standard_normal(s) * 2 + 0.5, rng.standard_normal(s)) for s in NORM_SHAPES]
    run, res = setup(pairs)

    def hard():
        # large mean, small spread: planes at 1e3·U(−1, 1) with std 1e-2 (the
        # variance is 1e-10 of the mean square: E[x²] − E[x]² would lose it),
        # every fourth plane constant (var 0, eps alone)
        s = (8, 64, 8, 8)
        x = rng.uniform(-1e3, 1e3, s[:2] + (1, 1)) + rng.standard_normal(s) * 1e-2
        x[:, ::4] = rng.uniform(-1e3, 1e3, (8, 16, 1, 1))
        dy = rng.standard_normal(s)
        rh, resh = setup([(x, dy)])
        rh()
        return resh(), ref([(x, dy)]), None
    return Prepared(run, res, ref(pairs), hard=lambda: _wrap_fast(v, hard))


def torch_norm(rng):
    xs = [(torch.randn(s).requires_grad_(True), torch.randn(s)) for s in NORM_SHAPES]

    def run():
        for x, dy in xs:
            F.instance_norm(x, eps=norm.EPS).backward(dy)
    return run


# ------------------------------------------------------------ generator render
RENDER = dict(size=32, K=16, N=32, near=7.5, far=12.5, L=10, LV=4, z=(128, 128))


def _render_setup(rng):
    """GRAF's default field with torch's random init, a code, a pose and a
    patch. A freshly initialised field is empty (σ_raw ≈ −0.05 ± 0.01 for
    every point), so its density head is rescaled to σ_raw ≈ N(0.3, 3²) and
    its colour head ×20: a scene with opaque, translucent and empty stretches.
    The hard net is the empty one re-centred (σ_raw ≈ N(0, 0.01²)): nearly
    empty rays, half the samples on either side of σ = 0."""
    import copy
    torch.manual_seed(int(rng.integers(1 << 31)))
    zs, za = RENDER["z"]
    net = gt.NeRF().double()  # GRAF's default 8×256, skip at 4, inputs 63+128 / 27+128
    z = rng.standard_normal(zs + za)
    c2w = gt.pose_from_angles(rng.uniform(0, 360), rng.uniform(20, 85), 10.0).numpy()
    focal = RENDER["size"] / 2 / math.tan(math.radians(15))
    params = np.array([[0.8, 0.1, -0.05]])
    _, s_all = _render_ref(net, z, c2w, params, focal, F64, False, all_sigma=True)
    mean, std = float(s_all.mean()), float(s_all.std())
    hard = copy.deepcopy(net)
    with torch.no_grad():
        a = 3.0 / std
        net.alpha_linear.weight.mul_(a)
        net.alpha_linear.bias.copy_((net.alpha_linear.bias - mean) * a + 0.3)
        net.rgb_linear.weight.mul_(20.0)
        net.rgb_linear.bias.mul_(20.0)
        hard.alpha_linear.bias.sub_(mean)
    return net, hard, z, c2w, params, focal


def _render_ref(net, z, c2w, params, focal, dt, stable, all_sigma=False):
    """float64 torch on the variant's rounded weights, code, pose and patch."""
    net = net if dt == F64 else _rounded(net, dt)
    size, K, N = RENDER["size"], RENDER["K"], RENDER["N"]
    ro, rd = gt.patch_rays(size, focal, t64(c2w, dt), [float(v) for v in r64(params[0], dt)], K)
    t = torch.linspace(0.0, 1.0, N, dtype=torch.float64)
    zv = (RENDER["near"] * (1 - t) + RENDER["far"] * t).expand(K * K, N)
    with torch.no_grad():
        raw = gt._query(net, t64(z, dt), ro, rd, zv, RENDER["z"][1], RENDER["L"], RENDER["LV"], True)
        out = composite_ref(raw, zv, rd, stable=stable, white=True)
    return out["rgb"].numpy(), (raw[..., 3] if all_sigma else raw[:, -1, 3]).numpy()


def _rounded(net, dt):
    import copy
    n = copy.deepcopy(net)
    with torch.no_grad():
        for p in n.parameters():
            p.copy_(torch.from_numpy(r64(p.numpy(), dt)))
    return n


def case_render(q, rng, v, _cache={}):
    dt = v.dtype
    if "net" not in _cache:
        _cache["net"] = _render_setup(rng)
    net, hard_net, z, c2w, params, focal = _cache["net"]
    size, K, N, L, LV = (RENDER[k] for k in ("size", "K", "N", "L", "LV"))
    zs, za = RENDER["z"]
    copts = _comp_opts(v)
    M = K * K * N

    def setup(net):
        field = mlp.ConditionalRadianceField.from_state_dict(
            q, {k: t.numpy() for k, t in net.state_dict().items()}, dtype=dt)
        c2wd, pd = dev(q, c2w[None], dt), dev(q, params, dt)
        zsd, zad = dev(q, z[None, :zs], dt), dev(q, z[None, zs:], dt)
        raw = cla.empty(q, (M, 4), dt)
        rgb = cla.empty(q, (K * K, 3), dt)

        def run():
            ro, rd = rays.rays_patch(c2wd, pd, size, size, focal, K)
            ro, rd = ro.reshape(K * K, 3), rd.reshape(K * K, 3)
            z_vals, pts, viewdirs = smp.sample_stratified(ro, rd, N, RENDER["near"], RENDER["far"])
            pe_x = enc.posenc_forward(pts.reshape(M, 3), L, options=BuildOptions(fast_math=v.fast))
            # one view direction per point (host repeat: 8192×3, ~0.1 ms)
            vd = cla.to_device(q, np.repeat(viewdirs.get(), N, axis=0))
            pe_d = enc.posenc_forward(vd, LV, options=BuildOptions(fast_math=v.fast))
            field.forward(pe_x, z_shape=zsd, pe_d=pe_d, z_app=zad, out=raw)
            comp.composite_forward(raw.reshape(K * K, N, 4), z_vals, rd, options=copts, rgb=rgb,
                                   depth=False, acc=False, disp=False)
        return run, lambda: {"rgb": rgb.get()}

    run, res = setup(net)
    want, sigma_last = _render_ref(net, z, c2w, params, focal, dt, v.mode == "stable")
    p = Prepared(run, res, {"rgb": want}, {"rgb": 1.0})
    p.unstable = int(gt.last_sample_unstable(torch.from_numpy(sigma_last)).sum())

    def hard():
        rh, resh = setup(hard_net)
        rh()
        wh, sl = _render_ref(hard_net, z, c2w, params, focal, dt, v.mode == "stable")
        got = resh()
        bad = np.abs(got["rgb"] - wh).max(axis=1) > 1e-3
        p.hard_note = (f"{int(bad.sum())}/{K * K} pixels off by > 1e-3, "
                       f"{int(gt.last_sample_unstable(torch.from_numpy(sl)).sum())} rays |σ_last| < 2e-5")
        return got, {"rgb": wh}, {"rgb": 1.0}
    p.hard = lambda: _wrap_fast(v, hard)
    return p


def torch_render(rng):
    net, _, z, c2w, params, focal = _render_setup(rng)
    net = net.float()
    K, N = RENDER["K"], RENDER["N"]
    ro, rd = gt.patch_rays(RENDER["size"], focal, torch.from_numpy(c2w).float(), [float(v) for v in params[0]], K)
    t = torch.linspace(0.0, 1.0, N)
    zv = (RENDER["near"] * (1 - t) + RENDER["far"] * t).expand(K * K, N)
    zt = torch.from_numpy(z).float()

    def run():
        with torch.no_grad():
            raw = gt._query(net, zt, ro, rd, zv, RENDER["z"][1], RENDER["L"], RENDER["LV"], True)
            gt.raw2outputs(raw, zv, rd, True)
    return run


# ---------------------------------------------------------------------- R1
R1_B = 4


def _r1_torch_model(ndf=64):
    return torch_discriminator(32, ndf).float()


def case_r1(q, rng, v, _cache={}):
    dt = v.dtype
    if "x" not in _cache:
        d0 = dsc.Discriminator(q, 32, 64, seed=int(rng.integers(1 << 31)), dtype=np.float64)
        _cache["sd"] = d0.state_dict()
        _cache["x"] = rng.uniform(-1, 1, (R1_B, 3, 32, 32))
    sd, x = _cache["sd"], _cache["x"]
    with force_fast_math(v.fast):
        d = dsc.Discriminator(q, 32, 64, dtype=dt)
        d.load_state_dict(sd)
        xd = dev(q, x, dt)
        d.forward(xd, train=False)
    fn = d.r1_exact if v.mode == "exact" else d.r1_finite_difference
    last = {}

    def run():
        last["g"] = fn(xd, 10.0, "graf")[1]

    key = ("ref", dt.name)
    if key not in _cache:
        m = _r1_torch_model().double()
        m.load_state_dict({k: torch.from_numpy(r64(a, dt)) for k, a in sd.items()})
        m.eval()
        xt = t64(x, dt).requires_grad_(True)
        g = torch.autograd.grad(m.main(xt).sum(), xt, create_graph=True)[0]
        (10.0 * g.permute(0, 2, 3, 1).reshape(-1, 3).pow(2).sum(1).mean()).backward()
        _cache[key] = {n: p.grad.numpy() for n, p in m.named_parameters()}
    return Prepared(run, lambda: dict(last["g"]), _cache[key])


def torch_r1(rng):
    m = _r1_torch_model().eval()
    x = torch.rand(R1_B, 3, 32, 32) * 2 - 1

    def run():
        xt = x.clone().requires_grad_(True)
        g = torch.autograd.grad(m.main(xt).sum(), xt, create_graph=True)[0]
        (10.0 * g.permute(0, 2, 3, 1).reshape(-1, 3).pow(2).sum(1).mean()).backward()
    return run


def _modes(modes):
    return [dataclasses.replace(b, label=f"{b.label} {m}", mode=m) for m in modes for b in BASIC]


CASES = {
    "mlp_fwd": ("linear_forward 8192×256→256 +bias+ReLU", case_mlp_fwd, torch_mlp_fwd, BASIC),
    "mlp_bwd": ("linear_backward input+weight+bias, 8192×256→256", case_mlp_bwd, torch_mlp_bwd, BASIC),
    "posenc": ("posenc_forward 65536×3, L=10", case_posenc, torch_posenc, BASIC),
    "comp_fwd": ("composite_forward 4096×64, white bg", case_comp_fwd, torch_comp_fwd, _modes(("graf", "stable"))),
    "comp_bwd": ("composite_backward 4096×64 (d_rgb, d_depth, d_acc)", case_comp_bwd, torch_comp_bwd,
                 _modes(("graf", "stable"))),
    "pdf": ("sample_pdf 4096 rays, 62 bins → 128", case_pdf, torch_pdf, BASIC),
    "conv": ("conv2d_forward, D's 4 layers, batch 8", case_conv, torch_conv, BASIC),
    "norm": ("instance norm fwd+bwd, D's 3 shapes, batch 8", case_norm, torch_norm, BASIC),
    "render": ("render: 16×16 patch, 32 samples, 8×256 field", case_render, torch_render,
               _modes(("graf", "stable"))),
    "r1": ("R1 gradient, D batch 4 (after one forward)", case_r1, torch_r1, _modes(("exact", "fd"))),
}


def bits_equal(a, b):
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k]), equal_nan=True) for k in a)


def fmt(x):
    return "0" if x == 0 else f"{x:.1e}"


def run_case(q, name, repeats, seed):
    title, make, make_torch, variants = CASES[name]
    preps = []
    for v in variants:
        with force_fast_math(v.fast):
            p = make(q, np.random.default_rng(seed), v)  # the same inputs for every variant
            for _ in range(2):  # warm-up: builds, first-touch pages
                p.run()
            q.finish()
        preps.append(p)
    tfn = make_torch(np.random.default_rng(seed))
    for _ in range(2):
        tfn()
    times, ttimes = [[] for _ in preps], []
    for rep in range(repeats):
        # every other repeat in reverse order, so no variant always follows the same one
        order = list(range(len(preps)))[::1 if rep % 2 == 0 else -1]
        if rep % 2:
            ttimes.append(timed_torch(tfn))
        for i in order:
            times[i].append(timed(q, preps[i].run, variants[i].fast))
        if rep % 2 == 0:
            ttimes.append(timed_torch(tfn))
    tmed = float(np.median(ttimes)) * 1e3
    rows, base, outs = [], {}, {}
    for v, p, ts in zip(variants, preps, times):
        ms = float(np.median(ts)) * 1e3
        got = p.result()
        e = worst(errors(got, p.ref, p.scales))
        h = None
        if p.hard is not None:
            hg, hr, hs = p.hard()
            h = worst(errors(hg, hr, hs))
        key = (v.mode, v.dtype.name)
        if not v.fast:
            base.setdefault(v.mode, ms)
            outs[key] = got
        notes = []
        same = False
        if v.fast:
            same = bits_equal(got, outs[(v.mode, "float32")])
            notes.append("same bits as float32: fast math changes nothing here, Δt is noise" if same
                         else "bits differ from float32")
        if hasattr(p, "note"):
            notes.append(p.note())
        if hasattr(p, "e2e"):
            notes.append(f"vs unrounded x {fmt(p.e2e())}")
        if hasattr(p, "unstable"):
            notes.append(f"{p.unstable} rays |σ_last|<2e-5")
        if getattr(p, "hard_note", None):
            notes.append("hard: " + p.hard_note)
        rows.append(dict(case=name, title=title, variant=v.label, ms=ms, ratio=ms / base[v.mode], err=e, hard=h,
                         torch_ms=tmed, notes="; ".join(notes), same=same))
    return rows


def markdown(rows):
    lines = ["| case | variant | ms | × f32 | torch f32 ms | max abs err (output) | err/scale | nonfinite "
             "| hard: err/scale | hard nonfinite | notes |",
             "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---|"]
    last = None
    for r in rows:
        name, a, rel, bad = r["err"]
        h = r["hard"]
        lines.append(f"| {r['case'] if r['case'] != last else ''} | {r['variant']} | {r['ms']:.2f} | "
                     f"{('(%.2f)' if r['same'] else '%.2f') % r['ratio']} | {r['torch_ms']:.2f} | {fmt(a)} ({name}) | {fmt(rel)} | {bad} | "
                     f"{fmt(h[2]) + ' (' + h[0] + ')' if h else '—'} | {h[3] if h else '—'} | {r['notes']} |")
        last = r["case"]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", default="", help="comma-separated case names: " + ",".join(CASES))
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--markdown", default="", help="also write the table to this file")
    args = ap.parse_args()
    names = [n for n in args.only.split(",") if n] or list(CASES)
    unknown = set(names) - set(CASES)
    if unknown:
        ap.error(f"unknown cases {sorted(unknown)}; known: {', '.join(CASES)}")
    seed = args.seed if args.seed is not None else int.from_bytes(os.urandom(4), "little")
    q = default_queue()
    torch.set_num_threads(q.device.max_compute_units)
    load0 = os.getloadavg()
    head = (f"bench_accuracy {datetime.date.today()} seed {seed}; {platform.processor() or platform.machine()}; "
            f"device {q.device.name.strip()} ({q.device.platform.version.strip()}), "
            f"{q.device.max_compute_units} CU; torch {torch.__version__} threads {torch.get_num_threads()}; "
            f"pyopencl {cl.VERSION_TEXT}; median of {args.repeats}; load average at start "
            f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(head, flush=True)
    rows = []
    for n in names:
        t = time.perf_counter()
        rs = run_case(q, n, args.repeats, seed)
        rows += rs
        print(markdown(rs).split("\n", 2)[2] if rows != rs else markdown(rs), flush=True)
        print(f"  ({n}: {time.perf_counter() - t:.0f} s)", file=sys.stderr, flush=True)
    load1 = os.getloadavg()
    tail = f"load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}"
    print(tail)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(head + "\n\n" + markdown(rows) + "\n\n" + tail + "\n")


if __name__ == "__main__":
    main()
