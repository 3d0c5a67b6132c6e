"""kernels/rng.cl: Philox4x32-10 against its published known answers and a
pure-numpy re-implementation (bit for bit), plus distribution tests.

Statistical thresholds. Every test below is on fresh seeds, so each check
can raise a false alarm. Under the null hypothesis a KS p-value is uniform
on [0, 1] (our values lie on a 2^-24 or 2^-53 grid, which moves the KS
statistic by at most 2^-24, far below its 1/sqrt(n) ≈ 2e-3 scale), so
rejecting at p < KS_P_MIN = 1e-8 false-alarms with probability 1e-8 per
test. Moment checks reject beyond Z_MAX = 6 standard errors: P(|Z| > 6) =
2.0e-9 for a normal statistic (n = 2^18 makes the CLT accurate; the heavier
tail of the kurtosis estimate is covered by the margin). This file and
the statistical tests of test_poses.py and test_rays.py (same thresholds)
make fewer than 20 KS checks and fewer than 300 moment/correlation checks,
so by the union bound a false alarm anywhere in them is rarer than
20·1e-8 + 300·2e-9 = 8e-7 < 1e-6 per run.
"""
import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest
import scipy.stats
import torch

import pygraf_cl.rng as rng
from oracle import POISON_BITS, Placed
from pygraf_cl.options import BuildOptions
from pygraf_cl.program import load_source, random123_dir

KS_P_MIN = 1e-8
Z_MAX = 6.0
DTYPES = (np.float32, np.float64)
SIZES = (1, 2, 3, 7, 33, 63, 65, 1000, 4097)
U32 = np.uint64(0xFFFFFFFF)

# ------------------------------------------------------------ numpy Philox
M0, M1 = np.uint64(0xD2511F53), np.uint64(0xCD9E8D57)
W0, W1 = np.uint64(0x9E3779B9), np.uint64(0xBB67AE85)


def philox4x32_10(ctr, key):
    """ctr (..., 4), key (..., 2): uint32 values → (..., 4) uint32 words."""
    c = [np.asarray(ctr, np.uint64)[..., i] for i in range(4)]
    k0, k1 = (np.asarray(key, np.uint64)[..., i] for i in range(2))
    for rnd in range(10):
        if rnd:
            k0, k1 = (k0 + W0) & U32, (k1 + W1) & U32
        p0, p1 = M0 * c[0], M1 * c[2]  # < 2^64: exact in uint64
        c = [(p1 >> np.uint64(32)) ^ c[1] ^ k0, p1 & U32, (p0 >> np.uint64(32)) ^ c[3] ^ k1, p0 & U32]
    return np.stack(c, -1).astype(np.uint32)


def blocks(seed, stream, block):
    """The 4 words of Philox blocks `block` (uint64 array) of a draw."""
    block = np.asarray(block, np.uint64)
    ctr = np.stack([block & U32, block >> np.uint64(32), np.full_like(block, stream), np.zeros_like(block)], -1)
    key = np.broadcast_to(np.array([seed & 0xFFFFFFFF, seed >> 32], np.uint64), ctr.shape[:-1] + (2,))
    return philox4x32_10(ctr, key).astype(np.uint64)


def elements(counter, n):
    return np.uint64(counter) + np.arange(n, dtype=np.uint64)  # wraps mod 2^64, like the kernel


def ref_raw(seed, stream, counter, n):
    e = elements(counter, n)
    word = (e & np.uint64(3)).astype(np.int64)[:, None]
    return np.take_along_axis(blocks(seed, stream, e >> np.uint64(2)), word, 1)[:, 0].astype(np.uint32)


def _bits53(lo, hi):
    return (hi << np.uint64(21)) | (lo >> np.uint64(11))


def ref_uniform(seed, stream, counter, n, dtype):
    e = elements(counter, n)
    if np.dtype(dtype) == np.float32:
        return (ref_raw(seed, stream, counter, n) >> 8).astype(np.float64) * 2.0 ** -24
    w = blocks(seed, stream, e >> np.uint64(1))
    h = (e & np.uint64(1)).astype(np.int64)[:, None] * 2
    lo, hi = np.take_along_axis(w, h, 1)[:, 0], np.take_along_axis(w, h + 1, 1)[:, 0]
    return _bits53(lo, hi).astype(np.float64) * 2.0 ** -53


def ref_normal(seed, stream, counter, n, dtype):
    e = elements(counter, n)
    odd = (e & np.uint64(1)).astype(bool)
    if np.dtype(dtype) == np.float32:
        w = blocks(seed, stream, e >> np.uint64(2))
        p = (e & np.uint64(2)).astype(np.int64)[:, None]  # first word of this element's pair
        a, b = np.take_along_axis(w, p, 1)[:, 0], np.take_along_axis(w, p + 1, 1)[:, 0]
        u1 = ((a >> np.uint64(8)) + np.uint64(1)).astype(np.float64) * 2.0 ** -24
        u2 = (b >> np.uint64(8)).astype(np.float64) * 2.0 ** -24
    else:
        w = blocks(seed, stream, e >> np.uint64(1))
        u1 = (_bits53(w[:, 0], w[:, 1]) + np.uint64(1)).astype(np.float64) * 2.0 ** -53
        u2 = _bits53(w[:, 2], w[:, 3]).astype(np.float64) * 2.0 ** -53
    r, t = torch.from_numpy(np.sqrt(-2.0 * np.log(u1))), torch.from_numpy(2.0 * np.pi * u2)
    return torch.where(torch.from_numpy(odd), r * torch.sin(t), r * torch.cos(t)).numpy()


# ------------------------------------------------------------ known answers
# Random123's kat_vectors for philox4x32_10: (ctr, key) → result.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


def _draw_keys(oracle):
    """(seed, stream, counter) triples: random, plus counters about to wrap."""
    r = oracle.rng
    keys = [(int(r.integers(0, 2**63)) * 2 + int(r.integers(2)), int(r.integers(0, 2**32)),
             int(r.integers(0, 2**63)) * 2 + int(r.integers(2))) for _ in range(2)]
    keys.append((int(r.integers(0, 2**32)), 0, 2**64 - int(r.integers(1, 9))))  # crosses 2^64
    keys.append((0, int(r.integers(0, 2**32)), int(r.integers(0, 13))))  # small offsets
    return keys


def test_numpy_reference_matches_known_answers():
    for ctr, key, want in KAT:
        assert philox4x32_10(ctr, key).tolist() == list(want)


def test_opencl_philox_matches_known_answers(queue):
    """The Random123 header as this runtime compiles it (same source, flags
    and include path as the rng family), on all three vectors."""
    src = load_source("rng.cl") + """
__kernel void kat_philox(__global const uint *c, __global const uint *k, __global uint *out) {
    philox4x32_ctr_t cc = {{c[0], c[1], c[2], c[3]}};
    philox4x32_key_t kk = {{k[0], k[1]}};
    philox4x32_ctr_t r = philox4x32_R(10, cc, kk);
    for (int i = 0; i < 4; ++i) out[i] = r.v[i];
}"""
    prog = cl.Program(queue.context, src).build(options=BuildOptions().to_string() + f" -I {random123_dir()}")
    kernel = cl.Kernel(prog, "kat_philox")
    for ctr, key, want in KAT:
        c = cla.to_device(queue, np.array(ctr, np.uint32))
        k = cla.to_device(queue, np.array(key, np.uint32))
        out = cla.empty(queue, 4, np.uint32)
        kernel(queue, (1,), None, c.data, k.data, out.data)
        assert out.get().tolist() == list(want)


def test_raw_first_block_is_the_zero_vector(queue):
    # seed 0, stream 0, counter 0 → block 0 has ctr = key = 0.
    assert rng.rng_philox_raw(0, 0, 0, queue=queue, shape=(4,)).get().tolist() == list(KAT[0][2])


# ---------------------------------------------------------- bit-exact draws
def _placed_uint32(oracle, n):
    g1, g2 = oracle._guards()
    p = Placed(oracle.queue, np.empty(n, np.float32), g1, g2, poison_body=True)
    return p, p.array.view(np.uint32)


@pytest.mark.parametrize("n", SIZES)
def test_raw_matches_numpy(oracle, n):
    for seed, stream, counter in _draw_keys(oracle):
        p, view = _placed_uint32(oracle, n)
        rng.rng_philox_raw(seed, stream, counter, out=view)
        whole = p.read().view(np.uint32)
        poison = POISON_BITS[np.dtype(np.float32)]
        assert np.all(whole[:p.before] == poison) and np.all(whole[p.before + n:] == poison), \
            f"write outside the output [seed {oracle.seed}]"
        want = ref_raw(seed, stream, counter, n)
        assert np.array_equal(whole[p.before:p.before + n], want), \
            f"key {(seed, stream, counter)} n={n} [seed {oracle.seed}]"


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
def test_uniform_matches_numpy(oracle, n, dtype):
    # Bit-exact (tol 0): k·2^-24 and k·2^-53 are exact in both dtypes.
    for seed, stream, counter in _draw_keys(oracle):
        oracle.check(lambda out: rng.rng_uniform(seed, stream, counter, out=out),
                     lambda: {"out": torch.from_numpy(ref_uniform(seed, stream, counter, n, dtype))},
                     {}, {"out": (n,)}, dtype=dtype, tol=(0.0, 0.0))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", SIZES)
def test_normal_matches_numpy(oracle, n, dtype):
    # Default tolerances: the angle is reduced to a quarter turn exactly, so
    # every factor (log, sqrt, sin/cos) keeps a few-ulp relative error.
    for seed, stream, counter in _draw_keys(oracle):
        oracle.check(lambda out: rng.rng_normal(seed, stream, counter, out=out),
                     lambda: {"out": torch.from_numpy(ref_normal(seed, stream, counter, n, dtype))},
                     {}, {"out": (n,)}, dtype=dtype)


def test_any_shape(oracle):
    seed = int(oracle.rng.integers(0, 2**63))
    oracle.check(lambda out: rng.rng_uniform(seed, 5, 3, out=out),
                 lambda: {"out": torch.from_numpy(ref_uniform(seed, 5, 3, 33, np.float32).reshape(3, 11))},
                 {}, {"out": (3, 11)}, tol=(0.0, 0.0))


@pytest.mark.parametrize("kind", ["uniform", "normal", "raw"])
def test_independent_of_work_group_size(queue, oracle, kind):
    seed, stream = int(oracle.rng.integers(0, 2**63)), int(oracle.rng.integers(0, 2**32))
    results = []
    for dtype in ((np.uint32,) if kind == "raw" else DTYPES):
        for wg in (1, 7, 64, 256):
            for n, counter in ((1, 5), (333, 2), (1031, 2**64 - 3)):
                out = cla.empty(queue, n, dtype)
                if kind == "raw":
                    rng.rng_philox_raw(seed, stream, counter, out=out, wg_x=wg)
                else:
                    getattr(rng, "rng_" + kind)(seed, stream, counter, out=out, wg_x=wg)
                results.append(((np.dtype(dtype).name, n, counter), wg, out.get()))
    by_case = {}
    for case, wg, values in results:
        by_case.setdefault(case, []).append((wg, values))
    for case, runs in by_case.items():
        for wg, values in runs[1:]:
            assert np.array_equal(values.view(np.uint8), runs[0][1].view(np.uint8)), \
                f"{kind} {case}: work-group {wg} differs from {runs[0][0]} [seed {oracle.seed}]"


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_split_draws_equal_one_draw(queue, oracle, dtype):
    """Element i depends on counter + i only: a draw cut anywhere and
    continued at counter + cut is the same draw."""
    seed, n = int(oracle.rng.integers(0, 2**63)), 101
    counter = int(oracle.rng.integers(0, 2**62))
    for fn in (rng.rng_uniform, rng.rng_normal):
        whole = fn(seed, 9, counter, queue=queue, shape=(n,), dtype=dtype).get()
        for cut in (1, 2, 3, 5, 50):
            a = fn(seed, 9, counter, queue=queue, shape=(cut,), dtype=dtype).get()
            b = fn(seed, 9, counter + cut, queue=queue, shape=(n - cut,), dtype=dtype).get()
            assert np.array_equal(np.concatenate([a, b]), whole), f"cut {cut} [seed {oracle.seed}]"


def test_empty_draw(queue):
    assert rng.rng_uniform(1, queue=queue, shape=(0,)).size == 0


# --------------------------------------------------------------- statistics
N_STAT = 1 << 18


def _z(value, mean, se, what, oracle):
    z = (value - mean) / se
    assert abs(z) < Z_MAX, f"{what}: {value!r} is {z:.2f} standard errors from {mean} [seed {oracle.seed}]"


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_uniform_distribution(queue, oracle, dtype):
    seed = int(oracle.rng.integers(0, 2**63))
    x = rng.rng_uniform(seed, 1, int(oracle.rng.integers(0, 2**40)), queue=queue, shape=(N_STAT,),
                        dtype=dtype).get().astype(np.float64)
    assert x.min() >= 0.0 and x.max() < 1.0
    n = x.size
    _z(x.mean(), 0.5, np.sqrt(1 / 12 / n), "mean", oracle)
    # Var of the sample variance of U(0,1): (μ4 − σ⁴)/n = (1/80 − 1/144)/n.
    _z(x.var(), 1 / 12, np.sqrt((1 / 80 - 1 / 144) / n), "variance", oracle)
    p = scipy.stats.kstest(x, "uniform").pvalue
    assert p > KS_P_MIN, f"KS p = {p:.3g} [seed {oracle.seed}]"
    # Each sixteenth of [0, 1) is hit about n/16 times (binomial z-score per bin: 16 checks).
    counts = np.bincount((x * 16).astype(int), minlength=16)
    for c in counts:
        _z(c, n / 16, np.sqrt(n * (1 / 16) * (15 / 16)), "bin count", oracle)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_normal_distribution(queue, oracle, dtype):
    seed = int(oracle.rng.integers(0, 2**63))
    x = rng.rng_normal(seed, 2, int(oracle.rng.integers(0, 2**40)), queue=queue, shape=(N_STAT,),
                       dtype=dtype).get().astype(np.float64)
    assert np.all(np.isfinite(x))
    n = x.size
    _z(x.mean(), 0.0, np.sqrt(1 / n), "mean", oracle)
    _z(x.var(), 1.0, np.sqrt(2 / n), "variance", oracle)
    _z(scipy.stats.skew(x), 0.0, np.sqrt(6 / n), "skewness", oracle)
    _z(scipy.stats.kurtosis(x), 0.0, np.sqrt(24 / n), "excess kurtosis", oracle)
    p = scipy.stats.kstest(x, "norm").pvalue
    assert p > KS_P_MIN, f"KS p = {p:.3g} [seed {oracle.seed}]"
    # Both halves of each Box–Muller pair (cos and sin) are N(0,1) on their own.
    for half in (x[0::2], x[1::2]):
        p = scipy.stats.kstest(half, "norm").pvalue
        assert p > KS_P_MIN, f"KS p = {p:.3g} for one half of the pairs [seed {oracle.seed}]"
    # The pair members are uncorrelated.
    _z(np.corrcoef(x[0::2], x[1::2])[0, 1], 0.0, 1 / np.sqrt(n / 2), "pair correlation", oracle)


def test_streams_and_seeds_are_independent(queue, oracle):
    seed = int(oracle.rng.integers(0, 2**63))
    counter = int(oracle.rng.integers(0, 2**40))
    n = N_STAT

    def draw(s, st):
        return rng.rng_normal(s, st, counter, queue=queue, shape=(n,)).get().astype(np.float64)

    base = draw(seed, 7)
    others = {"next stream": draw(seed, 8), "seed + 1": draw(seed + 1, 7),
              "seed bit 40": draw(seed ^ (1 << 40), 7)}
    for name, other in others.items():
        assert not np.array_equal(base, other)
        for lag in (-2, -1, 0, 1, 2):  # a shifted copy would correlate at some small lag
            a = base[max(lag, 0):n + min(lag, 0)]
            b = other[max(-lag, 0):n - max(lag, 0)]
            _z(np.corrcoef(a, b)[0, 1], 0.0, 1 / np.sqrt(a.size), f"{name} lag {lag} correlation", oracle)
        p = scipy.stats.ks_2samp(base, other).pvalue  # same distribution, as it must be
        assert p > KS_P_MIN, f"{name}: two-sample KS p = {p:.3g} [seed {oracle.seed}]"
    # Within one draw, neighbouring elements are uncorrelated too.
    for lag in (1, 2, 3, 4):
        _z(np.corrcoef(base[:-lag], base[lag:])[0, 1], 0.0, 1 / np.sqrt(n - lag), f"lag {lag}", oracle)


# ----------------------------------------------------------------- wrapper
def test_wrapper_rejects_bad_arguments(queue):
    out = cla.empty(queue, 4, np.float32)
    with pytest.raises(ValueError, match="'seed'"):
        rng.rng_uniform(-1, out=out)
    with pytest.raises(ValueError, match="'stream'"):
        rng.rng_uniform(1, 2**32, out=out)
    with pytest.raises(ValueError, match="'counter'"):
        rng.rng_normal(1, 0, 2**64, out=out)
    with pytest.raises(TypeError, match="'seed'"):
        rng.rng_uniform(1.5, out=out)
    with pytest.raises(TypeError, match="'out'"):
        rng.rng_uniform(1, out=cla.empty(queue, 4, np.int32))
    with pytest.raises(TypeError, match="'out'"):
        rng.rng_philox_raw(1, out=out)
    with pytest.raises(ValueError, match="queue and shape"):
        rng.rng_uniform(1)
