"""The C chairs generator (graf_cl/chairs.h) against the torch transcription
(tests/chairs_torch.py), through tests/c/chairs_probe.c: names and shapes of
the checkpoint, the initialisation's statistics, and training steps —
forward outputs, the loss, every gradient and the Adam state after the step.

float64 (two steps on one batch, so the second uses Adam's state and the
updated weights): every value within rtol 1e-9 plus 1e-9 of the tensor's
largest magnitude. float64 GEMMs of ≤ 1536·25 terms through ~9 layers keep
errors near 1e-13 relative to a tensor's scale; 1e-9 leaves orders of
magnitude for the Adam step's m/√v, which amplifies the gradients' relative
error by ≤ 2 where |g| ≫ ε.

float32 (one step) against float64 torch run with the probe's own ReLU masks
(chairs_torch's masks argument), so both follow the same branch; each mask
that differs from float64's own sign must belong to a pre-activation within
the float32 rounding of 0 (bounded below and counted). Forward outputs, loss
and gradients: rtol 1e-4 plus 1e-4 of the tensor's largest magnitude (the
oracle's float32 gradient tolerance, relative to the tensor's scale: a
float32 GEMM over K terms is off by ~√K·u of Σ|a||b| per layer, ≲ 40·6e-8
per layer, ≲ 3e-5 of the scale over the network's depth). Adam state: m and
v inherit the gradient bound (m linearly, v through g² — twice the relative
bound); the updated parameters are bounded per element by the first-order
sensitivity of Adam's update to the gradient, |∂p/∂g|·δg =
lr·ε/(|g| + ε)²·δg, plus the update's own rounding (≤ 8u of it) and 2u|p| — near g = 0 the
first step p − lr·g/(|g| + ε) is that ill-conditioned in any precision.
"""
import os
import subprocess

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file

import chairs_torch as ct
from oracle import build_path

F64 = torch.float64
LR, BETAS, EPS = 5e-4, (0.9, 0.999), 1e-6


def _probe():
    return build_path("tests", "chairs_probe")


def run_probe(*args):
    r = subprocess.run([_probe(), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


# ------------------------------------------------------------ checkpoint
@pytest.mark.parametrize("size", [64, 128])
def test_init_names_shapes_and_kaiming_statistics(tmp_path, size):
    classes, seed = 7, 1234
    out = tmp_path / "init.safetensors"
    run_probe("f32", "init", classes, size, seed, out)
    got = load_file(str(out))
    want = ct.ChairsGenerator(classes, size).state()
    assert set(got) == set(want), sorted(set(got) ^ set(want))
    for name, w in want.items():
        g = got[name]
        assert g.shape == tuple(w.shape), name
        std = ct.kaiming_std(name, tuple(w.shape))
        if std == 0:
            assert not np.any(g), f"{name}: biases start at 0"
            continue
        # Sample std and mean of n normals: relative std error 1/√(2n), mean std/√n; 6σ bounds.
        n = g.size
        assert abs(g.std() / std - 1) < 6 / np.sqrt(2 * n), f"{name}: std {g.std()} vs {std}"
        assert abs(g.mean()) < 6 * std / np.sqrt(n), f"{name}: mean {g.mean()}"
    again = tmp_path / "again.safetensors"
    run_probe("f32", "init", classes, size, seed, again)
    other = tmp_path / "other.safetensors"
    run_probe("f32", "init", classes, size, seed + 1, other)
    a, o = load_file(str(again)), load_file(str(other))
    assert all(np.array_equal(a[k], got[k]) for k in got), "same seed, same weights"
    assert not np.array_equal(o["chairs.fc3.weight"], got["chairs.fc3.weight"])


# ----------------------------------------------------------------- steps
def make_case(rng, classes=5, size=64, B=2, bce=False, lam=0.1):
    """Weights (torch's default init plus random biases, so no term is
    structurally zero), a batch with one-hot and blended classes, θ draws,
    and targets in [0, 1]."""
    torch.manual_seed(int(rng.integers(2 ** 31)))
    net = ct.ChairsGenerator(classes, size)
    with torch.no_grad():
        for name, p in net.named_parameters():
            if name.endswith("bias"):
                p.copy_(torch.from_numpy(rng.uniform(-0.05, 0.05, p.shape)))
    c = np.zeros((B, classes))
    for b in range(B):
        c[b, rng.integers(classes)] = 1.0
    c[-1] = 0.0
    c[-1, 0], c[-1, classes - 1] = 0.3, 0.7  # a morph
    el, az = rng.uniform(0, 40, B), rng.uniform(0, 360, B)
    r = np.radians
    v = np.stack([np.sin(r(el)), np.cos(r(el)), np.sin(r(az)), np.cos(r(az))], 1)
    th = rng.uniform(-1, 1, (B, 8)) * np.array([0.1, 0.1, 0.2, 0.4, 0.4, 0.7, 0.7, 1.5])
    t_mask = np.clip(rng.uniform(-0.3, 1.3, (B, 1, size, size)), 0, 1).repeat(3, 1)
    t_rgb = rng.uniform(0, 1, (B, 3, size, size)) * t_mask
    batch = {"class": c, "view": v, "theta": th, "target_rgb": t_rgb, "target_mask": t_mask}
    meta = {"mask_loss": "bce" if bce else "squared", "lambda": repr(lam), "lr": repr(LR)}
    return net, batch, meta


def write_case(path, net, batch, meta, dtype):
    tensors = {k: v.detach().numpy().astype(dtype) for k, v in net.state().items()}
    tensors.update({k: np.ascontiguousarray(v, dtype=dtype) for k, v in batch.items()})
    save_file(tensors, str(path), metadata=meta)


def torch_steps(net, batch, meta, steps, masks=None):
    """float64 torch: per step (outputs, losses, activations, grads); then the
    Adam state. masks: per step name → 0/1 tensors, or None."""
    opt = torch.optim.Adam(net.parameters(), lr=LR, betas=BETAS, eps=EPS)
    t = {k: torch.from_numpy(np.asarray(v, np.float64)) for k, v in batch.items()}
    bce, lam = meta["mask_loss"] == "bce", float(meta["lambda"])
    record = []
    for k in range(steps):
        opt.zero_grad()
        rgb, mask = net(t["class"], t["view"], t["theta"], masks[k] if masks else None)
        total, l_rgb, l_mask = ct.loss(rgb, mask, t["target_rgb"], t["target_mask"], lam, bce)
        total.backward()
        record.append({"rgb": rgb.detach(), "mask": mask.detach(),
                       "loss": torch.stack([l_rgb, l_mask, total]).detach(),
                       "act": {n: a.detach() for n, a in net.activations.items()},
                       "grad": {"chairs." + n: p.grad.detach().clone() for n, p in net.named_parameters()}})
        opt.step()
    state = {}
    for n, p in net.named_parameters():
        s = opt.state[p]
        state["chairs." + n] = {"param": p.detach().clone(), "exp_avg": s["exp_avg"].clone(),
                                "exp_avg_sq": s["exp_avg_sq"].clone()}
    return record, state


def close(name, got, want, rtol, scale_tol):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    assert got.shape == want.shape, f"{name}: shape {got.shape} vs {want.shape}"
    bound = rtol * np.abs(want) + scale_tol * float(np.abs(want).max(initial=0))
    err = np.abs(got - want)
    if not np.all(err <= bound):
        i = int(np.argmax(err - bound))
        raise AssertionError(f"{name}: {int(np.sum(err > bound))} of {err.size} off; worst flat {i}: "
                             f"got {got.ravel()[i]!r}, want {want.ravel()[i]!r}, bound {bound.ravel()[i]:.3e}")


@pytest.mark.parametrize("bce", [False, True], ids=["squared", "bce"])
def test_two_steps_float64_equal_torch(tmp_path, bce):
    rng = np.random.default_rng(int.from_bytes(os.urandom(4), "little"))
    net, batch, meta = make_case(rng, bce=bce)
    write_case(tmp_path / "in.safetensors", net, batch, meta, np.float64)
    run_probe("f64", "step", tmp_path / "in.safetensors", tmp_path / "out.safetensors", 2)
    got = load_file(str(tmp_path / "out.safetensors"))
    record, state = torch_steps(net, batch, meta, 2)
    for k, rec in enumerate(record):
        for what in ("rgb", "mask", "loss"):
            close(f"step {k} {what}", got[f"{k}.{what}"], rec[what].numpy(), 1e-9, 1e-9)
        for n, a in rec["act"].items():
            close(f"step {k} act {n}", got[f"{k}.act.{n}"].reshape(a.shape), a.numpy(), 1e-9, 1e-9)
        for n, g in rec["grad"].items():
            close(f"step {k} grad {n}", got[f"{k}.grad.{n}"], g.numpy(), 1e-9, 1e-9)
    for n, s in state.items():
        for what, v in s.items():
            close(f"{what} {n}", got[f"{what}.{n}"], v.numpy(), 1e-9, 1e-9)


def adam_update_bound(g, dg):
    """|∂p1/∂g|·δg for Adam's first step from zero state, where m̂ = g and
    v̂ = g² exactly: p1 = p0 − lr·g/(|g| + ε), ∂p1/∂g = −lr·ε/(|g| + ε)²."""
    return LR * EPS / (g.abs() + EPS) ** 2 * dg


def test_one_step_float32_equals_float64_torch(tmp_path):
    rng = np.random.default_rng(int.from_bytes(os.urandom(4), "little"))
    net, batch, meta = make_case(rng, B=3)
    p0 = {n: p.detach().to(torch.float32).to(F64) for n, p in net.state().items()}
    write_case(tmp_path / "in.safetensors", net, batch, meta, np.float32)
    run_probe("f32", "step", tmp_path / "in.safetensors", tmp_path / "out.safetensors", 1)
    got = load_file(str(tmp_path / "out.safetensors"))
    # The reference on the float32-rounded weights and inputs, with the probe's masks.
    net.load(p0)
    batch32 = {k: np.asarray(v, np.float32).astype(np.float64) for k, v in batch.items()}
    t = {k: torch.from_numpy(v) for k, v in batch32.items()}
    with torch.no_grad():
        net(t["class"], t["view"], t["theta"])  # float64's own signs
    own = dict(net.activations)
    masks = {n: torch.from_numpy((got[f"0.act.{n}"] > 0).astype(np.float64)).reshape(a.shape)
             for n, a in own.items()}
    # Where the signs differ, the pre-activation is ~0: both runs' post-ReLU values there must be
    # within the forward bound below (1e-4 of the layer's scale).
    flips = 0
    for n, a in own.items():
        differ = (a > 0).to(F64) != masks[n]
        flips += int(differ.sum())
        if differ.any():
            a32 = torch.from_numpy(got[f"0.act.{n}"].astype(np.float64)).reshape(a.shape)
            worst = float(torch.maximum(a[differ].abs(), a32[differ].abs()).max())
            assert worst <= 1e-4 * float(a.abs().max()), f"{n}: a ReLU mask flip far from 0 ({worst})"
    masks = [masks]
    record, state = torch_steps(net, batch32, meta, 1, masks)
    rec = record[0]
    for what in ("rgb", "mask", "loss"):
        close(f"{what}", got[f"0.{what}"], rec[what].numpy(), 1e-4, 1e-4)
    for n, a in rec["act"].items():
        close(f"act {n}", got[f"0.act.{n}"].reshape(a.shape), a.numpy(), 1e-4, 1e-4)
    for n, g in rec["grad"].items():
        close(f"grad {n} (mask flips: {flips})", got[f"0.grad.{n}"], g.numpy(), 1e-4, 1e-4)
    u = float(np.finfo(np.float32).eps) / 2
    for n, s in state.items():
        g = rec["grad"][n]
        dg = 1e-4 * g.abs() + 1e-4 * float(g.abs().max())
        close(f"exp_avg {n}", got[f"exp_avg.{n}"], s["exp_avg"].numpy(), 1e-4, 1e-4)
        close(f"exp_avg_sq {n}", got[f"exp_avg_sq.{n}"], s["exp_avg_sq"].numpy(), 2e-4, 2e-4)
        # plus the update's own float32 rounding (√, + ε, ÷, · lr, bias corrections: ≤ 8u of it)
        update = LR * g.abs() / (g.abs() + EPS)
        bound = adam_update_bound(g, dg) + 8 * u * update + 2 * u * s["param"].abs()
        err = np.abs(got[f"param.{n}"].astype(np.float64) - s["param"].numpy())
        assert np.all(err <= bound.numpy() + 1e-12), f"param {n}: worst excess {float((err - bound.numpy()).max()):.3e}"
