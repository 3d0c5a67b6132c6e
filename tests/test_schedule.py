"""pygraf_cl.schedule against torch.optim.lr_scheduler (MultiStepLR,
ReduceLROnPlateau) on fresh random configurations and metric sequences, and
the C implementation (host/src/schedule.c, through the tests/c/test_schedule
executable's print mode) against pygraf_cl.schedule.

Learning rates are compared with ==: both sides do the same double
arithmetic in the same order (lr·gamma**k, max(lr·factor, min_lr)), so any
difference at all is a semantic difference, not rounding.
"""
import math
import os
import subprocess

import numpy as np
import pytest
import torch

from oracle import fresh_seed, build_path
from pygraf_cl.schedule import MultiStepLR, ReduceLROnPlateau, multistep_lr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROUNDS = 12


@pytest.fixture
def rng(request):
    seed = fresh_seed()
    request.node.graf_seed = seed  # conftest prints it on failure
    return np.random.default_rng(seed)


def _optimizer(lr):
    return torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=lr)


# ------------------------------------------------------------- MultiStepLR

def _random_multistep(rng):
    k = int(rng.integers(0, 6))
    milestones = sorted(int(m) for m in rng.integers(0, 40, size=k))  # repeats and 0 happen
    gamma = float(rng.choice([0.1, 0.5, 0.3, 0.9, 1.7, rng.uniform(0.05, 2.0)]))
    base_lr = float(rng.choice([5e-4, 1e-4, 1.0, rng.uniform(1e-6, 1.0)]))
    return base_lr, milestones, gamma


def _torch_multistep(base_lr, milestones, gamma, steps):
    o = _optimizer(base_lr)
    s = torch.optim.lr_scheduler.MultiStepLR(o, milestones, gamma)
    lrs, closed = [s.get_last_lr()[0]], [s._get_closed_form_lr()[0]]
    for _ in range(steps):
        o.step()  # torch warns when the scheduler steps first
        s.step()
        lrs.append(s.get_last_lr()[0])
        assert o.param_groups[0]["lr"] == lrs[-1]
        closed.append(s._get_closed_form_lr()[0])  # torch's own closed form at last_epoch
    return lrs, closed


def test_multistep_matches_torch(rng):
    for _ in range(ROUNDS):
        base_lr, milestones, gamma = _random_multistep(rng)
        steps = 50
        want, want_closed = _torch_multistep(base_lr, milestones, gamma, steps)
        s = MultiStepLR(base_lr, milestones, gamma)
        got = [s.lr] + [s.step() for _ in range(steps)]
        assert got == want, (base_lr, milestones, gamma)
        closed = [s.lr_at(e) for e in range(steps + 1)]
        assert closed == want_closed, (base_lr, milestones, gamma)
        assert closed == [multistep_lr(base_lr, milestones, gamma, e) for e in range(steps + 1)]


def test_multistep_graf_schedule():
    """GRAF's G and D schedules (graf.md §5), stateless, at the milestones."""
    for base, want in ((5e-4, [5e-4, 2.5e-4, 1.25e-4, 6.25e-5]), (1e-4, [1e-4, 5e-5, 2.5e-5, 1.25e-5])):
        ms = [50000, 100000, 200000]
        at = [multistep_lr(base, ms, 0.5, e) for e in (0, 49999, 50000, 100000, 199999, 200000, 10**7)]
        assert at == [want[0], want[0], want[1], want[2], want[2], want[3], want[3]]


def test_multistep_state_round_trip(rng):
    base_lr, milestones, gamma = _random_multistep(rng)
    a = MultiStepLR(base_lr, milestones, gamma)
    for _ in range(int(rng.integers(0, 30))):
        a.step()
    b = MultiStepLR(1.0, [], 0.5)
    b.load_state_dict(a.state_dict())
    for _ in range(30):
        assert a.step() == b.step()
    assert a.state_dict() == b.state_dict()


@pytest.mark.parametrize("kwargs,word", [
    (dict(gamma=0.0), "gamma"), (dict(gamma=-0.5), "gamma"), (dict(gamma=math.nan), "gamma"),
    (dict(milestones=[5, 1]), "sorted"), (dict(milestones=[-1, 3]), "milestones"),
    (dict(milestones=[1.5]), "milestones"), (dict(milestones=list(range(33))), "milestones"),
    (dict(base_lr=-1.0), "base_lr"), (dict(base_lr=math.inf), "base_lr"),
])
def test_multistep_rejects(kwargs, word):
    args = dict(base_lr=0.1, milestones=[1, 5], gamma=0.5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        MultiStepLR(**args)


# ------------------------------------------------------- ReduceLROnPlateau

def _random_plateau(rng):
    mode = str(rng.choice(["min", "max"]))
    threshold_mode = str(rng.choice(["rel", "abs"]))
    lr = float(rng.choice([1e-3, 0.1, rng.uniform(1e-5, 1.0)]))
    return lr, dict(
        mode=mode,
        factor=float(rng.choice([0.1, 0.5, rng.uniform(0.0, 0.99)])),
        patience=int(rng.integers(0, 4)),
        threshold=float(rng.choice([0.0, 1e-4, 0.01, 0.1, rng.uniform(0, 0.5)])),
        threshold_mode=threshold_mode,
        cooldown=int(rng.integers(0, 3)),
        min_lr=float(rng.choice([0.0, lr * 0.01, lr * 0.3])),
        eps=float(rng.choice([1e-8, 0.0, lr * 0.05])),
    )


def _random_metrics(rng, n):
    """Random walks with plateaus, exact repeats, sign changes and the odd NaN/inf."""
    steps = rng.normal(0, 1, n) * rng.choice([0.001, 0.1, 1.0], n)
    steps[rng.random(n) < 0.3] = 0.0  # exact plateaus
    m = float(rng.normal(0, 3)) + np.cumsum(steps)
    odd = rng.random(n)
    m[odd < 0.02] = np.nan
    m[(odd >= 0.02) & (odd < 0.03)] = np.inf
    m[(odd >= 0.03) & (odd < 0.04)] = -np.inf
    return [float(v) for v in m]


def _torch_plateau(lr, params, metrics):
    o = _optimizer(lr)
    s = torch.optim.lr_scheduler.ReduceLROnPlateau(o, **params)
    out = []
    for m in metrics:
        o.step()
        s.step(m)
        out.append((o.param_groups[0]["lr"], s.num_bad_epochs, s.cooldown_counter, s.best))
    return out


def _ours(lr, params, metrics):
    s = ReduceLROnPlateau(lr, **params)
    out = []
    for m in metrics:
        before = s.lr
        reduced = s.step(m)
        assert reduced == (s.lr != before)
        out.append((s.lr, s.num_bad_epochs, s.cooldown_counter, s.best))
    return out


def _same(a, b):
    """Tuples equal, NaN equal to NaN (best can be a NaN-free ±inf only, but be safe)."""
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for x, y in zip(a, b)) and len(a) == len(b)


def test_plateau_matches_torch(rng):
    for _ in range(ROUNDS * 3):
        lr, params = _random_plateau(rng)
        metrics = _random_metrics(rng, int(rng.integers(1, 60)))
        want = _torch_plateau(lr, params, metrics)
        got = _ours(lr, params, metrics)
        for e, (g, w) in enumerate(zip(got, want)):
            assert _same(g, w), f"epoch {e + 1}: got {g}, torch {w}; lr {lr}, {params}, metrics {metrics}"


def test_plateau_reduces_at_all(rng):
    """The random sequences above must exercise reductions, cooldown and
    the eps rule, or matching torch proves little."""
    reduced = cooled = 0
    for _ in range(ROUNDS * 3):
        lr, params = _random_plateau(rng)
        for g in _ours(lr, params, _random_metrics(rng, 60)):
            cooled += g[2] > 0
        s = ReduceLROnPlateau(lr, **params)
        reduced += sum(s.step(m) for m in _random_metrics(rng, 60))
    assert reduced > 10 and cooled > 5


def test_plateau_state_round_trip(rng):
    lr, params = _random_plateau(rng)
    metrics = _random_metrics(rng, 80)
    a = ReduceLROnPlateau(lr, **params)
    cut = int(rng.integers(0, 40))
    for m in metrics[:cut]:
        a.step(m)
    b = ReduceLROnPlateau(1.0)
    b.load_state_dict(a.state_dict())
    for m in metrics[cut:]:
        assert a.step(m) == b.step(m)
        assert a.state_dict() == b.state_dict()


@pytest.mark.parametrize("kwargs,word", [
    (dict(factor=1.0), "factor"), (dict(factor=1.5), "factor"), (dict(factor=-0.1), "factor"),
    (dict(patience=-1), "patience"), (dict(cooldown=-1), "cooldown"), (dict(patience=1.5), "patience"),
    (dict(threshold=math.nan), "threshold"), (dict(threshold=-1e-4), "threshold"),
    (dict(min_lr=-1.0), "min_lr"), (dict(eps=math.inf), "eps"),
    (dict(mode="lowest"), "mode"), (dict(threshold_mode="pct"), "threshold_mode"),
    (dict(lr=-0.1), "lr"),
])
def test_plateau_rejects(kwargs, word):
    args = dict(lr=0.1)
    args.update(kwargs)
    with pytest.raises(ValueError, match=word):
        ReduceLROnPlateau(**args)


def test_torch_rejects_factor_one_too():
    """The one check torch itself makes; ours agrees."""
    with pytest.raises(ValueError):
        torch.optim.lr_scheduler.ReduceLROnPlateau(_optimizer(0.1), factor=1.0)


# ------------------------------------------------------- C vs pygraf_cl

def _c_exe():
    return build_path("tests", "test_schedule")


def _c_batch(commands):
    """Runs many commands in one process (loading libgraf_cl costs ~1 s on a
    busy machine). Each answer: rows of fields, or the status name."""
    text = "\n".join(" ".join(str(a) for a in c) for c in commands) + "\n"
    r = subprocess.run([_c_exe(), "batch"], input=text, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    answers, rows = [], []
    for line in r.stdout.splitlines():
        if line == "end":
            answers.append(rows[0][1] if rows and rows[0][0] == "error" else rows)
            rows = []
        else:
            rows.append(line.split())
    assert len(answers) == len(commands), r.stdout[-2000:]
    return answers


def test_c_multistep_matches_python(rng):
    cases = [_random_multistep(rng) for _ in range(ROUNDS)]
    steps = 45
    answers = _c_batch([["multistep", repr(b), repr(g), ",".join(map(str, m)) or "-", steps]
                        for b, m, g in cases])
    for (base_lr, milestones, gamma), rows in zip(cases, answers):
        s = MultiStepLR(base_lr, milestones, gamma)
        want = [s.lr] + [s.step() for _ in range(steps)]
        assert [float(r[0]) for r in rows] == want, (base_lr, milestones, gamma)
        assert [float(r[1]) for r in rows] == [s.lr_at(e) for e in range(steps + 1)]


def test_c_plateau_matches_python(rng):
    commands, cases = [], []
    for _ in range(ROUNDS * 3):
        lr, p = _random_plateau(rng)
        metrics = _random_metrics(rng, int(rng.integers(1, 50)))
        cases.append((lr, p, metrics))
        commands.append(["plateau", repr(lr), p["mode"], repr(p["factor"]), p["patience"],
                         repr(p["threshold"]), p["threshold_mode"], p["cooldown"], repr(p["min_lr"]),
                         repr(p["eps"])] + [repr(m) for m in metrics])
    for (lr, p, metrics), rows in zip(cases, _c_batch(commands)):
        s = ReduceLROnPlateau(lr, **p)
        assert len(rows) == len(metrics)
        for e, (row, m) in enumerate(zip(rows, metrics)):
            reduced = s.step(m)
            got = (float(row[0]), bool(int(row[1])), int(row[2]), int(row[3]), float(row[4]))
            want = (s.lr, reduced, s.num_bad_epochs, s.cooldown_counter, s.best)
            assert got == want, f"epoch {e + 1}: C {got}, Python {want}; lr {lr}, {p}, {metrics}"


REJECTED = [
    ["multistep", 0.1, 0.0, "1,5", 3], ["multistep", 0.1, -1, "1,5", 3],
    ["multistep", 0.1, 0.5, "5,1", 3], ["multistep", -0.1, 0.5, "1", 3],
    ["multistep", 0.1, 0.5, "-2,1", 3],
    ["plateau", 0.1, "min", 1.0, 2, 1e-4, "rel", 0, 0, 1e-8, 1.0],
    ["plateau", 0.1, "min", 0.5, -1, 1e-4, "rel", 0, 0, 1e-8, 1.0],
    ["plateau", 0.1, "max", 0.5, 2, 1e-4, "pct", 0, 0, 1e-8, 1.0],
    ["plateau", 0.1, "low", 0.5, 2, 1e-4, "abs", 0, 0, 1e-8, 1.0],
    ["plateau", 0.1, "min", 0.5, 2, 1e-4, "abs", 0, -1, 1e-8, 1.0],
    ["plateau", 0.1, "min", 0.5, 2, -1e-4, "abs", 0, 0, 1e-8, 1.0],
    ["plateau", -0.1, "min", 0.5, 2, 1e-4, "abs", 0, 0, 1e-8, 1.0],
]


def _python(args):
    if args[0] == "multistep":
        return MultiStepLR(float(args[1]), [int(m) for m in args[3].split(",")], float(args[2]))
    return ReduceLROnPlateau(float(args[1]), mode=args[2], factor=float(args[3]), patience=int(args[4]),
                             threshold=float(args[5]), threshold_mode=args[6], cooldown=int(args[7]),
                             min_lr=float(args[8]), eps=float(args[9]))


def test_c_and_python_reject_the_same():
    for args, answer in zip(REJECTED, _c_batch(REJECTED)):
        assert answer == "GRAF_ERROR_INVALID_ARGUMENT", args
        with pytest.raises(ValueError):
            _python(args)
