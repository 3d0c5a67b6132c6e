"""pygraf_cl.discriminator against a float64 torch transcription of GRAF's
discriminator (graf.md §4, tests/discriminator_torch.py): nn.Sequential of
spectral_norm(Conv2d(bias=False)), InstanceNorm2d, LeakyReLU(0.2), torch's
default init, its state dict copied into ours. Compared: logits, GRAF's D and
G losses, dL/d weight_orig, dL/d input, the updated u, v (training) and
unchanged u, v (evaluation), hflip, and R1 (value; parameter gradient exact
and by finite differences, against torch's double backward).

The reference runs with our LeakyReLU masks (discriminator_torch.py: a
float32 pre-activation within rounding of 0 may take the other slope than
float64 torch; check_masks asserts every such difference lies within the
rounding bound and counts them), so the comparisons below are strict.

Tolerances. Element-wise rtol is the issue's (forward 1e-5, gradients 1e-4 for
float32, oracle.TOLERANCES for float64). Every compared value is a sum of
thousands of products whose terms cancel, so single elements can sit near 0
with an absolute error set by the tensor's scale, not their own: atol is the
same rtol times the tensor's largest |value| (a norm-wise relative bound).
Logits and losses (kind "model") come out of four spectrally-normalised convs
in series, each kernel held to the 1e-5 bar on its own; downstream layers are
Lipschitz <= 1 (W/sigma, LeakyReLU) and instance norm re-normalises each
plane, so the per-layer relative errors add: rtol 4 x 1e-5 (measured on the
ndf 64 model: 1.5e-6..1e-5 of the logits' scale; torch float32 0.4e-6..1.5e-6).
"""
import numpy as np
import pyopencl.array as cla
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

import pygraf_cl.discriminator as dsc
from discriminator_torch import (assert_close, logit_floor, check_masks, masks_of, placed as _placed,
                                 rel_err as _rel_err, run_torch, torch_discriminator, torch_r1)


def make_pair(queue, seed, imsize=32, ndf=64, dtype=np.float32):
    torch.manual_seed(seed)
    m = torch_discriminator(imsize, ndf)
    d = dsc.Discriminator(queue, imsize, ndf, dtype=dtype)
    sd = m.state_dict()
    assert set(sd) == set(d.keys())
    d.load_state_dict(sd)
    # Torch then sees our dtype-rounded values, so both start identical.
    with torch.no_grad():
        for k, v in d.state_dict().items():
            sd[k].copy_(torch.from_numpy(v.astype(np.float64)))
    return m, d


def test_architecture_parameter_counts():
    counts = {32: 2635776, 64: 2763776, 128: 2795008}  # graf.md §4
    for imsize, n in counts.items():
        convs = [l for l in dsc.architecture(imsize, 64) if l[0] == "conv"]
        assert sum(l[2] * l[3] * 16 for l in convs) == n


def test_state_dict_round_trip(queue, oracle):
    m, d = make_pair(queue, oracle.seed)
    sd = d.state_dict()
    assert list(sd) == [k for k in m.state_dict()]
    for k, v in m.state_dict().items():
        assert sd[k].shape == tuple(v.shape) and sd[k].dtype == np.float32
        np.testing.assert_array_equal(sd[k], v.numpy().astype(np.float32))
    with pytest.raises(KeyError):
        d.load_state_dict({k: v for k, v in sd.items() if not k.endswith("weight_u")})
    with pytest.raises(ValueError):
        d.load_state_dict({**sd, "main.0.weight_orig": np.zeros((2, 2))})
    ck = {"discriminator." + k: v for k, v in sd.items()}
    d.load_state_dict(ck, prefix="discriminator.")


# float64 at one batch size keeps the run short.
@pytest.mark.parametrize("B,dtype", [(1, np.float32), (3, np.float32), (8, np.float32), (3, np.float64)],
                         ids=("1-float32", "3-float32", "8-float32", "3-float64"))
def test_train_step_matches_torch(queue, oracle, B, dtype):
    """GRAF's D step (real forward+backward, then fake) and the G loss's
    input gradient, with u, v updated by each training forward."""
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, dtype=dtype)
    xr_h, xf_h = rng.uniform(-1, 1, (2, B, 3, 32, 32))
    xr, xf = _placed(queue, xr_h, rng, dtype), _placed(queue, xf_h, rng, dtype)
    txr = torch.from_numpy(xr.get().astype(np.float64)).requires_grad_()
    txf = torch.from_numpy(xf.get().astype(np.float64)).requires_grad_()

    # ours first: its masks freeze the reference's LeakyReLUs
    lr = d.forward(xr, train=True)
    masks_r = masks_of(d)
    uv_real = {k: v for k, v in d.state_dict().items() if not k.endswith("orig")}
    # the D loss needs both logits; torch's order of updates is kept.
    lr_h = lr.get()
    _, g_r = dsc._bce_mean(lr, 1.0)
    grads_r, dxr = d.backward(g_r)
    grads_r = {k: v.get() for k, v in grads_r.items()}
    lf = d.forward(xf, train=True)
    masks_f = masks_of(d)
    dl, g_r2, g_f = dsc.d_loss(lr, lf)
    np.testing.assert_array_equal(g_r2, g_r)
    grads_f, dxf = d.backward(g_f)
    gl, g_g = dsc.g_loss(lf)
    _, dxg = d.backward(g_g)

    m.train()
    tlr = run_torch(m, txr, masks_r, terms=(terms_r := {}))
    check_masks("real", m, txr.detach(), masks_r, dtype, seed)
    F.binary_cross_entropy_with_logits(tlr, torch.ones_like(tlr)).backward()
    # real and fake gradients are compared apart: their sum cancels heavily
    tgrad_r = {n: p.grad.clone() for n, p in m.named_parameters()}
    for p in m.parameters():
        p.grad = None
    uv_after_real = {k: v.clone() for k, v in m.state_dict().items() if not k.endswith("orig")}
    tlf = run_torch(m, txf, masks_f, terms=(terms_f := {}))
    check_masks("fake", m, txf.detach(), masks_f, dtype, seed)
    F.binary_cross_entropy_with_logits(tlf, torch.zeros_like(tlf)).backward(retain_graph=True)
    tdl = (F.binary_cross_entropy_with_logits(tlr, torch.ones_like(tlr))
           + F.binary_cross_entropy_with_logits(tlf, torch.zeros_like(tlf)))
    tgl = F.binary_cross_entropy_with_logits(tlf, torch.ones_like(tlf))
    tgx = torch.autograd.grad(tgl, txf)[0]

    assert_close("logits real", lr_h, tlr, dtype, "model", seed, logit_floor(terms_r))
    assert_close("logits fake", lf.get(), tlf, dtype, "model", seed, logit_floor(terms_f))
    assert_close("d_loss", dl, tdl, dtype, "model", seed)
    assert_close("g_loss", gl, tgl, dtype, "model", seed)
    for k, v in uv_after_real.items():
        assert_close(k + " after real", uv_real[k], v, dtype, "forward", seed)
    sd = d.state_dict()
    for k, v in m.state_dict().items():
        if not k.endswith("orig"):
            assert_close(k, sd[k], v, dtype, "forward", seed)
    for key, p in m.named_parameters():
        assert_close("real grad " + key, grads_r[key], tgrad_r[key], dtype, "gradient", seed)
        assert_close("fake grad " + key, grads_f[key].get(), p.grad, dtype, "gradient", seed)
    assert_close("d_input real", dxr.get(), txr.grad, dtype, "gradient", seed)
    assert_close("d_input fake", dxf.get(), txf.grad, dtype, "gradient", seed)
    assert_close("d_input G loss", dxg.get(), tgx, dtype, "gradient", seed)


def test_eval_mode_keeps_u_v(queue, oracle):
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed)
    x = _placed(queue, rng.uniform(-1, 1, (3, 3, 32, 32)), rng, np.float32)
    tx = torch.from_numpy(x.get().astype(np.float64)).requires_grad_()
    # Evaluate with u, v after one power iteration, as GRAF does: at init sigma = u.Wv of
    # random unit u, v is a cancelling sum (seen 2e-4 against ||W||_2 = 0.78), and W/sigma
    # then amplifies sigma's own float32 rounding ~4000x. torch gets our updated u, v.
    d.forward(x, train=True)
    before = d.state_dict()
    with torch.no_grad():
        for k, v in m.state_dict().items():
            v.copy_(torch.from_numpy(before[k].astype(np.float64)))
    logits = d.forward(x, train=False)
    masks = masks_of(d)
    grads, dx = d.backward(np.ones(3, np.float32))
    after = d.state_dict()
    m.eval()
    tl = run_torch(m, tx, masks, terms=(terms := {}))
    check_masks("eval", m, tx.detach(), masks, np.float32, seed)
    tl.sum().backward()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k])
    assert_close("logits", logits.get(), tl, np.float32, "model", seed, logit_floor(terms))
    assert_close("d_input", dx.get(), tx.grad, np.float32, "gradient", seed)
    for name, p in m.named_parameters():
        assert_close("grad " + name, grads[name].get(), p.grad, np.float32, "gradient", seed)


def test_hflip(queue, oracle):
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed)
    B = 5
    mask = np.array([True, False, True, True, False])
    x = _placed(queue, rng.uniform(-1, 1, (B, 3, 32, 32)), rng, np.float32)
    tx = torch.from_numpy(x.get().astype(np.float64)).requires_grad_()
    tm = torch.from_numpy(mask).view(B, 1, 1, 1)
    logits = d.forward(x, train=True, hflip=mask)
    masks = masks_of(d)
    grads, dx = d.backward(np.arange(1, B + 1, dtype=np.float32))
    m.train()
    txf = torch.where(tm, tx.flip(-1), tx)
    tl = run_torch(m, txf, masks, terms=(terms := {}))
    check_masks("hflip", m, txf.detach(), masks, np.float32, seed)
    (tl * torch.arange(1.0, B + 1, dtype=torch.float64)).sum().backward()
    assert_close("logits", logits.get(), tl, np.float32, "model", seed, logit_floor(terms))
    assert_close("d_input", dx.get(), tx.grad, np.float32, "gradient", seed)
    for name, p in m.named_parameters():
        assert_close("grad " + name, grads[name].get(), p.grad, np.float32, "gradient", seed)


def test_imsize_64_variant(queue, oracle):
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, imsize=64, ndf=8)
    x = _placed(queue, rng.uniform(-1, 1, (2, 3, 64, 64)), rng, np.float32)
    tx = torch.from_numpy(x.get().astype(np.float64)).requires_grad_()
    logits = d.forward(x)
    masks = masks_of(d)
    grads, dx = d.backward(np.array([0.3, -1.2], np.float32))
    m.train()
    tl = run_torch(m, tx, masks, terms=(terms := {}))
    check_masks("imsize 64", m, tx.detach(), masks, np.float32, seed)
    (tl * torch.tensor([0.3, -1.2], dtype=torch.float64)).sum().backward()
    assert_close("logits", logits.get(), tl, np.float32, "model", seed, logit_floor(terms))
    assert_close("d_input", dx.get(), tx.grad, np.float32, "gradient", seed)
    for name, p in m.named_parameters():
        assert_close("grad " + name, grads[name].get(), p.grad, np.float32, "gradient", seed)


def test_bad_inputs(queue):
    d = dsc.Discriminator(queue, 32, 8)
    with pytest.raises(ValueError):
        d.forward(cla.zeros(queue, (2, 3, 16, 16), np.float32))
    with pytest.raises(TypeError):
        d.forward(cla.zeros(queue, (2, 3, 32, 32), np.float64))
    with pytest.raises(RuntimeError):
        d.backward(np.ones(2, np.float32))
    with pytest.raises(ValueError):
        dsc.architecture(48)


# ------------------------------------------------------------------- R1
@pytest.mark.parametrize("normalisation", dsc.R1_NORMALISATIONS)
def test_r1_finite_difference_converges(queue, oracle, normalisation):
    """float64, so the error measured is the approximation's: R exact, and
    dR/dθ by central differences (LeakyReLU masks frozen) converging as
    O(ε²) to torch's double backward: 10× smaller step, ~100× smaller error
    (asserted ≥ 25×, order ≥ 1.4), and ≤ 1e-5 of the gradient's scale at
    step 1e-3 (measured ~1e-5·(step/1e-3)² over seeds: 1.2e-5 at ndf 16 — the
    bound is the order check; the absolute one is loose by design)."""
    seed, rng = oracle.seed, oracle.rng
    B, gamma = 4, 10.0
    m, d = make_pair(queue, seed, ndf=16, dtype=np.float64)
    x = _placed(queue, rng.uniform(-1, 1, (B, 3, 32, 32)), rng, np.float64)
    tx = torch.from_numpy(x.get())
    d.forward(x, train=True)
    masks = masks_of(d)
    m.train()
    tR, tg = torch_r1(m, tx, gamma, normalisation, masks)
    check_masks("R1 FD float64", m, tx, masks, np.float64, seed)
    errs = {}
    for step in (1e-2, 1e-3):
        R, g = d.r1_finite_difference(x, gamma, normalisation, step=step)
        assert_close("R1", R, tR, np.float64, "gradient", seed)
        errs[step] = _rel_err(g, tg)
    print(f"\nR1 finite-difference float64 ({normalisation}): max rel error by step {errs}")
    assert errs[1e-3] <= errs[1e-2] / 25, f"FD R1 not O(eps^2): {errs} [seed {seed}]"
    assert errs[1e-3] <= 1e-4, f"FD R1 error {errs} [seed {seed}]"


def test_r1_finite_difference_float32(queue, oracle):
    """GRAF's setting (ndf 64, B 8, float32, default step), against torch's
    float64 double backward with our LeakyReLU masks (the FD passes keep the
    masks of the pass at x, so both differentiate the same function). Held
    to 1e-2 of the gradient's scale: truncation O(ε²) plus rounding u/ε at
    the default step (measured 2e-4..1e-3)."""
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, dtype=np.float32)
    x = _placed(queue, rng.uniform(-1, 1, (8, 3, 32, 32)), rng, np.float32)
    tx = torch.from_numpy(x.get().astype(np.float64))
    d.forward(x, train=True)
    masks = masks_of(d)
    m.train()
    tR, tg = torch_r1(m, tx, 10.0, "graf", masks)
    check_masks("R1 FD float32", m, tx, masks, np.float32, seed)
    R, g = d.r1_finite_difference(x, 10.0, "graf")
    assert_close("R1", R, tR, np.float32, "gradient", seed)
    err = _rel_err(g, tg)
    print(f"\nR1 finite-difference float32 (graf, default step): max rel error {err:.3e}")
    assert err <= 1e-2, f"FD R1 error {err} [seed {seed}]"


@pytest.mark.parametrize("normalisation", dsc.R1_NORMALISATIONS)
def test_r1_exact_float64(queue, oracle, normalisation):
    """Forward-over-reverse R1 gradient equals torch's double backward; with
    hflip (R1 through the flipped input)."""
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, ndf=16, dtype=np.float64)
    B = 3
    mask = np.array([True, False, True])
    x = _placed(queue, rng.uniform(-1, 1, (B, 3, 32, 32)), rng, np.float64)
    tx = torch.from_numpy(x.get())
    d.forward(x, train=True)
    masks = masks_of(d)
    m.train()
    tR, tg = torch_r1(m, tx, 10.0, normalisation, masks)
    check_masks("R1 exact float64", m, tx, masks, np.float64, seed)
    R, g = d.r1_exact(x, 10.0, normalisation)
    assert_close("R1", R, tR, np.float64, "gradient", seed)
    for k in tg:
        assert_close("R1 grad " + k, g[k], tg[k], np.float64, "gradient", seed)
    # the flipped pass: u, v as left by the training forward
    d.forward(x, train=False, hflip=mask)
    masks_f = masks_of(d)
    m.eval()
    txf = torch.where(torch.from_numpy(mask).view(B, 1, 1, 1), tx.flip(-1), tx)
    tRf, tgf = torch_r1(m, txf, 10.0, normalisation, masks_f)
    check_masks("R1 exact float64 hflip", m, txf, masks_f, np.float64, seed)
    Rf, gf = d.r1_exact(x, 10.0, normalisation, hflip=mask)
    assert_close("R1 hflip", Rf, tRf, np.float64, "gradient", seed)
    for k in tgf:
        assert_close("R1 hflip grad " + k, gf[k], tgf[k], np.float64, "gradient", seed)


@pytest.mark.parametrize("B", (1, 8))
def test_r1_exact_float32(queue, oracle, B):
    """GRAF's model (ndf 64) in float32 against float64 torch's double
    backward with our LeakyReLU masks, held to the 1e-4 gradient bar
    element-wise (norm-wise atol, see the module docstring); the FD error
    beside it is printed."""
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, dtype=np.float32)
    x = _placed(queue, rng.uniform(-1, 1, (B, 3, 32, 32)), rng, np.float32)
    tx = torch.from_numpy(x.get().astype(np.float64))
    d.forward(x, train=True)
    masks = masks_of(d)
    m.train()
    tR, tg = torch_r1(m, tx, 10.0, "graf", masks)
    check_masks(f"R1 exact float32 B={B}", m, tx, masks, np.float32, seed)
    R, g = d.r1_exact(x, 10.0, "graf")
    _, gfd = d.r1_finite_difference(x, 10.0, "graf")
    assert_close("R1", R, tR, np.float32, "gradient", seed)
    for k in tg:
        assert_close("R1 grad " + k, g[k], tg[k], np.float32, "gradient", seed)
    print(f"\nR1 float32 B={B}: exact {_rel_err(g, tg):.3e}, finite difference "
          f"{_rel_err(gfd, tg):.3e} (max rel error vs float64 torch)")


@pytest.mark.parametrize("r1", ("exact", "fd", None))
def test_d_step_matches_torch(queue, oracle, r1):
    """Discriminator.d_step = GRAF's discriminator step in torch (real loss
    backward with the real batch flipped per image, R1 on it through the
    flip by double backward, then the fake loss), in float64 so that torch's
    own LeakyReLUs are the reference: logits, losses, R1 and the summed
    gradients keyed by GRAF's names, and u, v after the two power iterations.
    The finite-difference R1 is held to its own measured error (float64,
    default step 1e-4: ~1e-7 of the gradient's scale; bound 1e-5)."""
    seed, rng = oracle.seed, oracle.rng
    m, d = make_pair(queue, seed, ndf=8, dtype=np.float64)
    B = 3
    xr_h, xf_h = rng.uniform(-1, 1, (2, B, 3, 32, 32))
    flip = rng.random(B) < 0.5
    out = d.d_step(cla.to_device(queue, xr_h), cla.to_device(queue, xf_h), gamma=10.0, r1=r1,
                   hflip_real=flip)

    m.train()
    txr = torch.from_numpy(xr_h).requires_grad_()
    lr = run_torch(m, torch.where(torch.from_numpy(flip)[:, None, None, None], txr.flip(-1), txr))
    loss_r = F.binary_cross_entropy_with_logits(lr, torch.ones_like(lr))
    loss_r.backward(retain_graph=True)
    R = torch.zeros((), dtype=torch.float64)
    if r1 is not None:  # GAN_stability's compute_grad2 on GRAF's flat pixels (graf.md §5)
        g = torch.autograd.grad(lr.sum(), txr, create_graph=True)[0]
        R = 10.0 * g.permute(0, 2, 3, 1).reshape(-1, 3).pow(2).sum(1).mean()
        R.backward()
    lf = run_torch(m, torch.from_numpy(xf_h))
    loss_f = F.binary_cross_entropy_with_logits(lf, torch.zeros_like(lf))
    loss_f.backward()

    f64 = np.float64
    assert_close("logits real", out["logits_real"], lr, f64, "model", seed)
    assert_close("logits fake", out["logits_fake"], lf, f64, "model", seed)
    assert_close("loss real", out["loss_real"], loss_r, f64, "model", seed)
    assert_close("loss fake", out["loss_fake"], loss_f, f64, "model", seed)
    if r1 is None:
        assert out["r1"] == 0.0
    else:
        assert_close("r1", out["r1"], R, f64, "gradient", seed)
    tgrads = {n: p.grad for n, p in m.named_parameters()}
    assert set(out["grads"]) == set(tgrads)
    for k, v in tgrads.items():
        if r1 == "fd":
            err = float(np.max(np.abs(out["grads"][k] - v.numpy())) / np.max(np.abs(v.numpy())))
            assert err <= 1e-5, f"{k}: finite-difference R1 step off by {err:.3g} [seed {seed}]"
        else:
            assert_close(k, out["grads"][k], v, f64, "gradient", seed)
    for k, v in m.state_dict().items():
        if not k.endswith("orig"):
            assert_close(k, d.state_dict()[k], v, f64, "forward", seed)


@pytest.mark.parametrize("imsize,weights", [(32, 2_635_776), (64, 2_763_776), (128, 2_795_008)])
def test_architecture_is_grafs_table(imsize, weights):
    """pygraf_cl's layer list equals the torch transcription of graf.md §4's table
    (tests/discriminator_torch.py, written from the table), and the table's
    weight counts hold at ndf 64."""
    m = torch_discriminator(imsize, 64)
    convs = [(i, mod.in_channels, mod.out_channels, mod.stride[0], mod.padding[0])
             for i, mod in enumerate(m.main) if isinstance(mod, nn.Conv2d)]
    ours = [layer[1:] for layer in dsc.architecture(imsize, 64, 3) if layer[0] == "conv"]
    assert ours == convs
    kinds = ["conv" if isinstance(mod, nn.Conv2d) else "in" if isinstance(mod, nn.InstanceNorm2d) else "lrelu"
             for mod in m.main]
    assert [layer[0] for layer in dsc.architecture(imsize, 64, 3)] == kinds
    assert sum(p.numel() for name, p in m.named_parameters() if name.endswith("weight_orig")) == weights
