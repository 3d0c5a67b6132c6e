"""The C discriminator (host/include/graf_cl/discriminator.h) against float64
torch (tests/discriminator_torch.py), through tests/c/discriminator_probe.c:
GRAF's D step (logits, BCE losses and d_logits, u/v after each training
forward, weight gradients, d_x for D and G), evaluation mode with the flip,
imsize 32 (small ndf, and GRAF's ndf 64), 64 and 128, exact R1 for both
normalisations (torch's double backward), the finite-difference R1 with its
error measured against it, float32 and float64, checkpoint round trips,
config_from_checkpoint, and bad inputs.

The reference runs with the probe's LeakyReLU masks (its saved float32
pre-activations; discriminator_torch.check_masks asserts each differs from
float64 torch's own sign only within the rounding bound and counts them), so
comparisons are strict.

Tolerances (the issue's, as test_discriminator.py): kind "model" (logits,
losses, d_logits) 4 × the forward rtol (four spectrally-normalised convs in
series, each held to 1e-5 float32 / 1e-12 float64, errors adding through
Lipschitz-1 layers and instance norm's renormalisation); u, v "forward" (one
power iteration: two matrix-vector products and norms, 1e-5); gradients,
d_x, R1 and its parameter gradient "gradient" (1e-4 / 1e-11). Every bound is
element-wise rtol·(|want| + max|want|): sums of thousands of cancelling
products put single elements near 0 with an error set by the tensor's
scale (norm-wise relative). The finite-difference R1 is an approximation:
its bound is stated where it is tested.
"""
import os
import subprocess

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from safetensors.numpy import load_file
from safetensors.torch import save_file

from discriminator_torch import (assert_close, logit_floor, check_masks, lrelu_indices, rel_err, run_torch,
                                 torch_discriminator, torch_r1)
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NORMS = {"pixel": "graf", "image": "image"}  # probe name -> torch_r1 name


def _probe():
    return build_path("tests", "discriminator_probe")


class Case:
    """A torch model (float64, values rounded to dtype), its checkpoint, and
    the probe run on it."""

    def __init__(self, tmp, seed, imsize=32, ndf=8, dtype=np.float32):
        torch.manual_seed(seed)
        self.tmp, self.dtype, self.imsize, self.ndf = tmp, np.dtype(dtype), imsize, ndf
        self.m = torch_discriminator(imsize, ndf)
        tdt = torch.float32 if self.dtype == np.float32 else torch.float64
        with torch.no_grad():  # torch sees our dtype-rounded values
            for v in self.m.state_dict().values():
                v.copy_(v.to(tdt).double())
        self.sd0 = {k: v.clone() for k, v in self.m.state_dict().items()}
        self.ckpt = str(tmp / "d.safetensors")
        save_file({"discriminator." + k: v.to(tdt).contiguous() for k, v in self.m.state_dict().items()},
                  self.ckpt)
        self.out = tmp / "out"
        self.out.mkdir(exist_ok=True)

    def array(self, name, a):
        path = str(self.tmp / f"{name}.npy")
        np.save(path, np.ascontiguousarray(a, dtype=self.dtype))
        return path

    def run(self, *cmds, ckpt=None, fail=False):
        tag = "f64" if self.dtype == np.float64 else "f32"
        r = subprocess.run([_probe(), ckpt or self.ckpt, tag, str(self.out), *cmds],
                           capture_output=True, text=True)
        if fail:
            assert r.returncode != 0, "the probe accepted bad input"
            msg = r.stderr.strip()
            assert msg.count("\n") == 0 and msg.startswith("discriminator_probe: "), msg
            return msg
        assert r.returncode == 0, r.stderr
        assert r.stdout.split("\n")[0] == \
            f"config imsize {self.imsize} ndf {self.ndf} nc 3", r.stdout  # config_from_checkpoint
        return r.stdout

    def load(self, k, what):
        return np.load(str(self.out / f"{k}_{what}.npy")).astype(np.float64)

    def grads(self, k):
        return {n[5:]: v.astype(np.float64) for n, v in load_file(str(self.out / f"{k}_grads.safetensors")).items()}

    def state(self, k):
        return {n[len("discriminator."):]: v for n, v in load_file(str(self.out / f"{k}_state.safetensors")).items()}

    def masks(self, k):
        return {li: self.load(k, f"act{n}") > 0 for n, li in enumerate(lrelu_indices(self.m))}


def _bce(logits, t):
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, t))


# ---------------------------------------------------------------- D step
# B >= 2 in float32: the logits' norm-wise scale is their largest |value|, and a single logit
# within ~1e-2 of 0 (1 seed in ~60) would make it smaller than its own float32 rounding,
# set by the last conv's term mass (seen: logit -8.1e-3, error 8.4e-7 = 0.02 u·Σ|W||h|).
# The batch of one is exercised by the R1 test (no logits compared there).
TRAIN_CASES = [  # (imsize, ndf, B, dtype)
    (16, 8, 3, np.float32), (16, 4, 2, np.float64),  # libgraf_cl's CPU-sized patches
    (32, 8, 3, np.float32), (32, 8, 3, np.float64), (32, 64, 2, np.float32),
    (64, 8, 2, np.float32), (128, 8, 2, np.float32), (128, 4, 1, np.float64)]


@pytest.mark.parametrize("imsize,ndf,B,dtype", TRAIN_CASES,
                         ids=[f"{i}-ndf{n}-B{b}-{np.dtype(t).name}" for i, n, b, t in TRAIN_CASES])
def test_train_step_matches_torch(tmp_path, oracle, imsize, ndf, B, dtype):
    """GRAF's D step: real forward (u, v updated), BCE(·, 1), backward; fake
    forward (updated again), BCE(·, 0), backward; then the G loss's d_x."""
    seed, rng = oracle.seed, oracle.rng
    c = Case(tmp_path, seed, imsize, ndf, dtype)
    xr, xf = (rng.uniform(-1, 1, (B, 3, imsize, imsize)) for _ in range(2))
    pr, pf = c.array("xr", xr), c.array("xf", xf)
    c.run(f"fwd,{pr},1", "gan,1", "zero", "bwd,@,dx", "grads",
          f"fwd,{pf},1", "gan,0", "zero", "bwd,@,dx", "grads", "gan,1", "bwd,@,dx")
    m, kind = c.m, c.dtype
    txr = torch.from_numpy(xr.astype(dtype).astype(np.float64)).requires_grad_()
    txf = torch.from_numpy(xf.astype(dtype).astype(np.float64)).requires_grad_()
    params = list(m.parameters())
    m.train()
    tlr = run_torch(m, txr, c.masks(0), terms=(terms_r := {}))
    check_masks("C real", m, txr.detach(), c.masks(0), dtype, seed)
    uv_real = {k: v.clone() for k, v in m.state_dict().items() if not k.endswith("orig")}
    lr = _bce(tlr, 1.0)
    g_r = torch.autograd.grad(lr, params + [txr, tlr])
    tlf = run_torch(m, txf, c.masks(5), terms=(terms_f := {}))
    check_masks("C fake", m, txf.detach(), c.masks(5), dtype, seed)
    lf, lg = _bce(tlf, 0.0), _bce(tlf, 1.0)
    g_f = torch.autograd.grad(lf, params + [txf, tlf], retain_graph=True)
    g_g = torch.autograd.grad(lg, [txf, tlf])

    assert_close("logits real", c.load(0, "logits"), tlr, kind, "model", seed, logit_floor(terms_r))
    assert_close("logits fake", c.load(5, "logits"), tlf, kind, "model", seed, logit_floor(terms_f))
    assert_close("loss real", c.load(1, "loss"), lr.reshape(1), kind, "model", seed)
    assert_close("loss fake", c.load(6, "loss"), lf.reshape(1), kind, "model", seed)
    assert_close("loss G", c.load(10, "loss"), lg.reshape(1), kind, "model", seed)
    assert_close("d_logits real", c.load(1, "dlogits"), g_r[-1], kind, "model", seed)
    assert_close("d_logits fake", c.load(6, "dlogits"), g_f[-1], kind, "model", seed)
    assert_close("d_logits G", c.load(10, "dlogits"), g_g[-1], kind, "model", seed)
    s0, s5 = c.state(0), c.state(5)
    for k, v in m.state_dict().items():
        if k.endswith("orig"):
            np.testing.assert_array_equal(s5[k], c.sd0[k].numpy().astype(dtype))  # forward never writes w
        else:
            assert_close(k + " after real", s0[k], uv_real[k], kind, "forward", seed)
            assert_close(k + " after fake", s5[k], v, kind, "forward", seed)
    gr, gf = c.grads(4), c.grads(9)
    for (name, _), a, b in zip(m.named_parameters(), g_r, g_f):
        assert_close("real grad " + name, gr[name], a, kind, "gradient", seed)
        assert_close("fake grad " + name, gf[name], b, kind, "gradient", seed)
    assert_close("d_x real", c.load(3, "dx"), g_r[-2], kind, "gradient", seed)
    assert_close("d_x fake", c.load(8, "dx"), g_f[-2], kind, "gradient", seed)
    assert_close("d_x G", c.load(11, "dx"), g_g[0], kind, "gradient", seed)


def test_eval_mode_and_hflip(tmp_path, oracle):
    """Evaluation mode reads u, v only; images with U[b] < 0.5 are mirrored
    (and d_x mirrored back); arbitrary d_logits. u, v come from one training
    forward first, as in GRAF (at init σ = u·Wv of random u, v is a cancelling
    sum near 0, and W/σ would amplify its rounding: see test_discriminator.py);
    torch gets the C model's updated u, v."""
    seed, rng = oracle.seed, oracle.rng
    B = 5
    c = Case(tmp_path, seed, 32, 16)
    x, dl = rng.uniform(-1, 1, (B, 3, 32, 32)), rng.standard_normal(B)
    u = np.array([0.1, 0.7, 0.49, 0.5, 0.0])  # mirrored: 0, 2, 4 (u < p, strictly)
    px = c.array('x', x)
    c.run(f"fwd,{px},1", f"fwd,{px},0,{c.array('u', u)},0.5", "zero", f"bwd,{c.array('dl', dl)},dx", "grads")
    m = c.m
    with torch.no_grad():
        for k, v in m.state_dict().items():
            v.copy_(torch.from_numpy(c.state(0)[k].astype(np.float64)))
    tx = torch.from_numpy(x.astype(np.float32).astype(np.float64)).requires_grad_()
    flip = torch.from_numpy(u < 0.5).view(B, 1, 1, 1)
    txf = torch.where(flip, tx.flip(-1), tx)
    m.eval()
    tl = run_torch(m, txf, c.masks(1), terms=(terms := {}))
    check_masks("C eval hflip", m, txf.detach(), c.masks(1), np.float32, seed)
    (tl * torch.from_numpy(dl.astype(np.float32).astype(np.float64))).sum().backward()
    s0 = c.state(0)
    for k, v in c.state(1).items():
        np.testing.assert_array_equal(v, s0[k])
    assert_close("logits", c.load(1, "logits"), tl, np.float32, "model", seed, logit_floor(terms))
    assert_close("d_x", c.load(3, "dx"), tx.grad, np.float32, "gradient", seed)
    g = c.grads(4)
    for name, p in m.named_parameters():
        assert_close("grad " + name, g[name], p.grad, np.float32, "gradient", seed)


# -------------------------------------------------------------------- R1
def _torch_real_and_r1(m, x, gamma, norm, masks):
    """GRAF's graph: one training forward of the real batch, the BCE(·, 1)
    gradient, then R1 through the same graph (torch's double backward)."""
    m.train()
    x = x.clone().requires_grad_()
    out = run_torch(m, x, masks)
    params = list(m.parameters())
    g_real = torch.autograd.grad(_bce(out, 1.0), params, retain_graph=True)
    g = torch.autograd.grad(out.sum(), x, create_graph=True)[0]
    B, K = x.shape[0], x.shape[-1]
    if norm == "pixel":
        R = gamma * g.permute(0, 2, 3, 1).reshape(B * K * K, -1).pow(2).sum(1).mean()
    else:
        R = gamma * g.pow(2).reshape(B, -1).sum(1).mean()
    names = [n for n, _ in m.named_parameters()]
    return dict(zip(names, g_real)), R, dict(zip(names, torch.autograd.grad(R, params)))


R1_CASES = [  # (imsize, ndf, B, dtype, norm, flip)
    (32, 8, 3, np.float64, "pixel", False), (32, 8, 3, np.float64, "image", True),
    (64, 4, 2, np.float64, "pixel", False), (32, 64, 4, np.float32, "pixel", False),
    (32, 16, 3, np.float32, "image", True), (128, 4, 1, np.float32, "pixel", False)]


@pytest.mark.parametrize("imsize,ndf,B,dtype,norm,flip", R1_CASES,
                         ids=[f"{i}-ndf{n}-B{b}-{np.dtype(t).name}-{r}{'-flip' if f else ''}"
                              for i, n, b, t, r, f in R1_CASES])
def test_r1_exact_matches_double_backward(tmp_path, oracle, imsize, ndf, B, dtype, norm, flip):
    """In GRAF's order (real loss backward, then R1 on the same forward):
    R and ∂R/∂weight_orig equal torch's autograd.grad(create_graph=True)
    then backward, with the real-loss gradient before it."""
    seed, rng = oracle.seed, oracle.rng
    c = Case(tmp_path, seed, imsize, ndf, dtype)
    x = rng.uniform(-1, 1, (B, 3, imsize, imsize))
    u = rng.uniform(0, 1, B)
    fwd = f"fwd,{c.array('x', x)},1" + (f",{c.array('u', u)},0.5" if flip else "")
    c.run(fwd, "gan,1", "zero", "bwd,@", "grads", "zero", f"r1,10,{norm},exact,0", "grads")
    tx = torch.from_numpy(x.astype(dtype).astype(np.float64))
    if flip:
        tx = torch.where(torch.from_numpy(u < 0.5).view(B, 1, 1, 1), tx.flip(-1), tx)
    g_real, R, g_r1 = _torch_real_and_r1(c.m, tx, 10.0, norm, c.masks(0))
    check_masks("C R1", c.m, tx, c.masks(0), dtype, seed)
    assert_close("R1", c.load(6, "r1"), R.reshape(1), dtype, "gradient", seed)
    got_real, got = c.grads(4), c.grads(7)
    for k in g_r1:
        assert_close("real grad " + k, got_real[k], g_real[k], dtype, "gradient", seed)
        assert_close("R1 grad " + k, got[k], g_r1[k], dtype, "gradient", seed)


@pytest.mark.parametrize("dtype", (np.float64, np.float32), ids=lambda d: np.dtype(d).name)
def test_r1_finite_difference_error(tmp_path, oracle, dtype):
    """The finite-difference option against torch's double backward, its
    error measured and printed beside the exact method's. float64 (ndf 8):
    the error is the approximation's, O(ε²): step 1e-3 is ≥ 25× better than
    1e-2 (order ≥ 1.4) and ≤ 1e-4 of the gradient's scale (measured ~1e-5,
    as pygraf_cl's). float32 (GRAF's ndf 64, B 8, default step 5e-3): ≤ 1e-2
    of the scale (truncation + u/ε rounding, measured 2e-4..1e-3)."""
    seed, rng = oracle.seed, oracle.rng
    ndf, B, steps = (8, 4, ("1e-2", "1e-3")) if dtype == np.float64 else (64, 8, ("0",))
    c = Case(tmp_path, seed, 32, ndf, dtype)
    x = rng.uniform(-1, 1, (B, 3, 32, 32))
    px = c.array("x", x)
    cmds = []
    for i, s in enumerate(steps + ("exact",)):
        # one training forward (one power iteration, as GRAF's D step), then evaluation-mode
        # forwards: they read the updated u, v, so every R1 sees the same W/σ
        cmds += [f"fwd,{px},{int(i == 0)}", "zero",
                 f"r1,10,pixel,{'exact' if s == 'exact' else 'fd'},{0 if s == 'exact' else s}", "grads"]
    c.run(*cmds)
    tx = torch.from_numpy(x.astype(dtype).astype(np.float64))
    c.m.train()
    R, tg = torch_r1(c.m, tx, 10.0, "graf", c.masks(0))
    check_masks("C R1 FD", c.m, tx, c.masks(0), dtype, seed)
    errs = {}
    for i, s in enumerate(steps):
        assert_close("R1", c.load(4 * i + 2, "r1"), R.reshape(1), dtype, "gradient", seed)
        errs[s] = rel_err(c.grads(4 * i + 3), tg)
    exact = rel_err(c.grads(4 * len(steps) + 3), tg)
    print(f"\nC R1 {np.dtype(dtype).name} ndf {ndf} B {B}: finite-difference max rel error by step "
          f"{errs}, exact {exact:.3e}")
    if dtype == np.float64:
        assert errs["1e-3"] <= errs["1e-2"] / 25, f"FD R1 not O(eps^2): {errs} [seed {seed}]"
        assert errs["1e-3"] <= 1e-4, f"FD R1 error {errs} [seed {seed}]"
    else:
        assert errs["0"] <= 1e-2, f"FD R1 error {errs} [seed {seed}]"
    for k in tg:
        assert_close("exact R1 grad " + k, c.grads(4 * len(steps) + 3)[k], tg[k], dtype, "gradient", seed)


# ------------------------------------------------------------ checkpoints
@pytest.mark.parametrize("imsize,dtype", ((32, np.float32), (128, np.float64)),
                         ids=("32-float32", "128-float64"))
def test_checkpoint_round_trip(tmp_path, oracle, imsize, dtype):
    """save writes torch's keys, shapes and values exactly (in the model's
    dtype); init, save, load, save gives identical files' tensors; init
    draws torch's distributions (bounds, unit u and v)."""
    c = Case(tmp_path, oracle.seed, imsize, 8, dtype)
    p1, p2, p3 = (str(tmp_path / f"s{i}.safetensors") for i in range(3))
    c.run(f"save,{p1}", f"init,{oracle.seed % 1000}", f"save,{p2}", f"load,{p2}", f"save,{p3}")
    s1, s2, s3 = load_file(p1), load_file(p2), load_file(p3)
    want = {"discriminator." + k: v for k, v in c.m.state_dict().items()}
    assert set(s1) == set(want)
    for k, v in want.items():
        assert s1[k].dtype == np.dtype(dtype) and s1[k].shape == tuple(v.shape), k
        np.testing.assert_array_equal(s1[k], v.numpy().astype(dtype))
        np.testing.assert_array_equal(s2[k], s3[k])
        if k.endswith("orig"):
            bound = 1 / np.sqrt(v.shape[1] * 16)
            assert np.all(np.abs(s2[k]) <= bound) and np.std(s2[k]) > 0.4 * bound, k
        else:
            assert abs(np.linalg.norm(s2[k].astype(np.float64)) - 1) < 1e-6, k


# -------------------------------------------------------------- bad input
def test_bad_inputs(tmp_path, oracle):
    c = Case(tmp_path, oracle.seed, 32, 8)
    sd = {"discriminator." + k: v.float().contiguous() for k, v in c.m.state_dict().items()}

    def ckpt(name, d):
        path = str(tmp_path / f"{name}.safetensors")
        save_file(d, path)
        return path

    missing = ckpt("missing", {k: v for k, v in sd.items() if k != "discriminator.main.3.weight_u"})
    assert "'discriminator.main.3.weight_u'" in c.run(ckpt=missing, fail=True)
    bad_v = ckpt("bad_v", {**sd, "discriminator.main.6.weight_v": torch.zeros(5)})
    assert "'discriminator.main.6.weight_v'" in c.run(ckpt=bad_v, fail=True)
    bad_w = ckpt("bad_w", {**sd, "discriminator.main.3.weight_orig": torch.zeros(32, 15, 4, 4)})
    assert "discriminator.main.3.weight_orig" in c.run(ckpt=bad_w, fail=True)
    # 3 convs are the 16² variant: a 32² D without its last conv has the wrong shapes for it …
    three = ckpt("three", {k: v for k, v in sd.items() if not k.startswith("discriminator.main.9.")})
    assert "must be [1, 32, 4, 4] for imsize 16" in c.run(ckpt=three, fail=True)
    # … and 2 convs fit no GRAF discriminator.
    two = ckpt("two", {k: v for k, v in sd.items()
                       if not k.startswith(("discriminator.main.9.", "discriminator.main.6."))})
    assert "2 'discriminator.main.<i>.weight_orig'" in c.run(ckpt=two, fail=True)
    nan = ckpt("nan", {**sd, "discriminator.main.0.weight_orig": torch.full_like(sd["discriminator.main.0.weight_orig"], float("nan"))})
    assert "non-finite" in c.run(ckpt=nan, fail=True)
    x16 = c.array("x16", np.zeros((2, 3, 16, 16)))
    msg = c.run(f"fwd,{x16},1", fail=True)
    assert "'x' has shape [2, 3, 16, 16]" in msg and "[B, 3, 32, 32]" in msg, msg
    x = c.array("x", np.zeros((2, 3, 32, 32)))
    assert "no saved forward" in c.run("bwd,@", fail=True)
    assert "r1 consumes" in c.run(f"fwd,{x},1", "r1,10,pixel,exact,0", "bwd,@", fail=True)
    assert "gamma -1" in c.run(f"fwd,{x},1", "r1,-1,pixel,exact,0", fail=True)
    assert "normalisation 7" in c.run(f"fwd,{x},1", "r1,10,rows,exact,0", fail=True)
    assert "'d_logits' has 3 elements, expected 2" in c.run(f"fwd,{x},1", f"bwd,{c.array('d3', np.ones(3))}", fail=True)
