"""`mpirun -np 2 graf-cl train` (docs/mpi.md, host/src/training/trainer_parallel.c,
host/graf-cl/train_mpi.c): synchronous data parallelism equals one process
at the same global batch.

What must hold, and why:
- the same draws: every draw is keyed by its global image index, so the
  two ranks together draw the one-process batch (docs/trace.md);
- the gradients differ only by float32 summation order (each rank sums its
  half of the batch, MPI adds the halves; local/global = 1/2 is exact), so
  losses and parameters agree within the bound stated at BOUND below;
- both ranks hold the same bits (MPI_Allreduce gives every rank the same
  sum; u, v of spectral norm come from W alone), and two 2-rank runs are
  bit-identical, as are a 1-rank mpirun and a plain run (the exchange is
  then exact: weight 1, a sum over one process);
- resume: a 2-rank run resumed on 2 ranks equals the straight 2-rank run
  bit for bit; a checkpoint written by 2 ranks resumes on 1 process.

Shapes: configs/chairs_tiny.yaml (batch 2: one image per rank), 3 iterations.
"""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from test_train import _assert_identical, _tensors  # the checkpoint comparisons of the 1-process tests

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = os.path.join(ROOT, "configs", "chairs_tiny.yaml")
IN_CI = bool(os.environ.get("CI") or os.environ.get("GRAF_CL_BUILD_DIR"))
ITERATIONS = 3

# BOUND. RMSprop moves an element by lr·g/(√v + eps) with v ≥ (1 − α)·g² at
# that step, so by at most lr/√(1 − α) = 10·lr per step: S = Σ_k 10·lr_k is
# the largest distance a parameter can travel in the run. Summation order
# changes a gradient by a few float32 ulps of Σ|terms|, which shows in the
# update only as that relative error times the step (elements whose gradient
# nearly cancels are the worst case). The bound: every parameter, EMA and
# u/v element within 2^-7·S of the one-process run (the runs' total updates
# agree to 1 %; measured: under 1/100 of the bound, docs/mpi.md), every
# RMSprop square_avg within 2^-7 of its tensor's largest value, and every
# logged loss within 1e-5·max(1, |loss|) (measured ~2e-7).
UPDATE_FRACTION = 2.0 ** -7
LOSS_RTOL = 1e-5


def _graf_cl():
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    if not os.path.exists(exe):
        if IN_CI:
            pytest.fail(f"graf-cl not built at {exe}")
        pytest.skip(f"graf-cl not built at {exe} (set GRAF_CL_BUILD_DIR)")
    return exe


def _mpirun(n):
    exe = shutil.which("mpirun")
    if not exe:
        if IN_CI:
            pytest.fail("mpirun not found (CI installs openmpi-bin: scripts/install-deps.sh)")
        pytest.skip("mpirun not found (apt-get install openmpi-bin libopenmpi-dev, then reconfigure)")
    cmd = [exe, "-np", str(n), "--oversubscribe"]
    if os.geteuid() == 0:
        cmd.append("--allow-run-as-root")  # containers and CI run as root
    return cmd


@pytest.fixture(scope="module")
def chairs(tmp_path_factory):
    out = tmp_path_factory.mktemp("chairs")
    r = subprocess.run([_graf_cl(), "dataset", "chairs", "--out", str(out), "--models", "3", "--size", "32",
                        "--layout", "graf", "--seed", "3"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return str(out)


def _env():
    env = dict(os.environ)
    # Two ranks on a shared CPU: one PoCL thread each (PoCL 3.1's pthread
    # device) so they do not fight over cores; results do not depend on it.
    env.setdefault("POCL_MAX_PTHREAD_COUNT", "1")
    return env


def _train(data, out, *args, ranks=0, iterations=ITERATIONS, extra=()):
    """ranks 0: a plain process; n: mpirun -np n."""
    cmd = (_mpirun(ranks) if ranks else []) + [
        _graf_cl(), "train", TINY, "--data", data, "--out", str(out), "--iterations", str(iterations),
        "--set", "training.print_every=1", *extra, *args]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
    if ranks and "built without MPI" in r.stderr:
        if IN_CI:
            pytest.fail("graf-cl was built without MPI under CI: " + r.stderr.strip().splitlines()[-1])
        pytest.skip("graf-cl was built without MPI (install libopenmpi-dev; meson -Dmpi=auto finds it)")
    assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr}"
    return r


def _log(out):
    return [json.loads(line) for line in open(os.path.join(str(out), "log.jsonl"))]


def _assert_within_bound(one, many, iterations):
    """one, many: checkpoints (one process, several); the bound above."""
    ta, ma = _tensors(one)
    tb, mb = _tensors(many)
    assert sorted(ta) == sorted(tb)
    assert ma["iteration"] == mb["iteration"] == str(iterations)
    assert ma["schedule.g"] == mb["schedule.g"] and ma["schedule.d"] == mb["schedule.d"]
    cfg = json.loads(ma["config"])
    lr = max(float(cfg["training.lr_g"]), float(cfg["training.lr_d"]))
    alpha = 0.99  # torch's RMSprop default, GRAF's (training.rmsprop_alpha is not a GRAF key)
    travel = iterations * lr / np.sqrt(1 - alpha)
    worst = {}
    for k in ta:
        a, b = ta[k].astype(np.float64), tb[k].astype(np.float64)
        assert a.shape == b.shape, k
        diff = np.abs(a - b).max() if a.size else 0.0
        if k.endswith(".step"):
            assert diff == 0, k
            continue
        limit = UPDATE_FRACTION * (np.abs(a).max() if k.endswith(".square_avg") else travel)
        assert diff <= limit, f"{k}: |one - many| = {diff:.3g} > {limit:.3g}"
        worst[k] = diff / limit
    return max(worst.values())


def _assert_losses_close(log_one, log_many):
    assert [e["iteration"] for e in log_one] == [e["iteration"] for e in log_many]
    for x, y in zip(log_one, log_many):
        for key in ("loss_d_real", "loss_d_fake", "loss_r1", "loss_g"):
            tol = LOSS_RTOL * max(1.0, abs(x[key]))
            assert abs(x[key] - y[key]) <= tol, (x["iteration"], key, x[key], y[key])


@pytest.fixture(scope="module")
def runs(chairs, tmp_path_factory):
    """The runs the tests compare: one process, and 2 ranks twice."""
    base = tmp_path_factory.mktemp("runs")
    _train(chairs, base / "one")
    _train(chairs, base / "two_a", "--save-all-ranks", ranks=2)
    _train(chairs, base / "two_b", ranks=2)
    return base


def test_two_ranks_equal_one_process_within_summation_order(runs):
    ratio = _assert_within_bound(runs / "one" / "model.safetensors", runs / "two_a" / "model.safetensors",
                                 ITERATIONS)
    _assert_losses_close(_log(runs / "one"), _log(runs / "two_a"))
    log = _log(runs / "two_a")
    assert all(e["ranks"] == 2 for e in log)
    assert all(e["allreduce_seconds"] > 0 for e in log)
    print(f"largest difference: {ratio:.3g} of the bound")
    # Iteration 0 starts from the same parameters: its D losses differ only
    # by where the sum of the 2 images' terms is rounded (float32 on the
    # device vs float64 after the exchange): at most 1 float32 ulp.
    one0, two0 = _log(runs / "one")[0], log[0]
    for key in ("loss_d_real", "loss_d_fake", "loss_r1"):
        assert abs(one0[key] - two0[key]) <= 2.0 ** -23 * max(1, abs(one0[key])), key


def test_the_ranks_hold_the_same_model(runs):
    """EMA, spectral norm's u/v, RMSprop states: rank 1 = rank 0, bit for bit."""
    _assert_identical(runs / "two_a" / "model.safetensors", runs / "two_a" / "model.rank1.safetensors")


def test_two_rank_runs_are_bit_identical(runs):
    _assert_identical(runs / "two_a" / "model.safetensors", runs / "two_b" / "model.safetensors")
    la, lb = _log(runs / "two_a"), _log(runs / "two_b")
    for x, y in zip(la, lb):
        assert [x[k] for k in ("loss_d_real", "loss_d_fake", "loss_r1", "loss_g")] == \
               [y[k] for k in ("loss_d_real", "loss_d_fake", "loss_r1", "loss_g")]


def test_one_rank_mpirun_is_the_plain_run(chairs, runs, tmp_path):
    """The exchange over one rank (copy out, weight 1, MPI sum, copy back) is exact."""
    _train(chairs, tmp_path / "mpi1", ranks=1)
    _assert_identical(runs / "one" / "model.safetensors", tmp_path / "mpi1" / "model.safetensors")


def test_resume_of_a_distributed_run(chairs, runs, tmp_path):
    """2 ranks: 2 iterations, resume, 1 more = the straight 3 iterations on
    2 ranks, bit for bit; the same checkpoint resumed on 1 process stays
    within the bound of the 1-process run."""
    _train(chairs, tmp_path / "r2", ranks=2, iterations=ITERATIONS - 1)
    shutil.copytree(tmp_path / "r2", tmp_path / "r1")
    _train(chairs, tmp_path / "r2", "--resume", ranks=2)
    _assert_identical(runs / "two_a" / "model.safetensors", tmp_path / "r2" / "model.safetensors")
    assert [e["iteration"] for e in _log(tmp_path / "r2")] == list(range(ITERATIONS))
    _train(chairs, tmp_path / "r1", "--resume")  # written by 2 ranks, resumed by 1
    _assert_within_bound(runs / "one" / "model.safetensors", tmp_path / "r1" / "model.safetensors", ITERATIONS)
    _assert_losses_close(_log(runs / "one"), _log(tmp_path / "r1"))


def test_uneven_shards(chairs, tmp_path):
    """A batch of 3 on 2 ranks (2 + 1 images: weights 2/3 and 1/3, rounded)
    still equals one process within the bound."""
    batch = ("--set", "training.batch_size=3")
    _train(chairs, tmp_path / "one", *batch, iterations=2)
    _train(chairs, tmp_path / "two", *batch, ranks=2, iterations=2)
    _assert_within_bound(tmp_path / "one" / "model.safetensors", tmp_path / "two" / "model.safetensors", 2)
    _assert_losses_close(_log(tmp_path / "one"), _log(tmp_path / "two"))


def test_named_errors(chairs, tmp_path):
    """--trace is one process's; a batch smaller than the ranks is refused."""
    cmd = _mpirun(2) + [_graf_cl(), "train", TINY, "--data", chairs, "--out", str(tmp_path / "t"),
                        "--iterations", "1", "--trace", str(tmp_path / "trace")]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode != 0 and "--trace" in r.stderr, r.stderr
    cmd = _mpirun(2) + [_graf_cl(), "train", TINY, "--data", chairs, "--out", str(tmp_path / "b"),
                        "--iterations", "1", "--set", "training.batch_size=1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=300)
    assert r.returncode != 0 and "smaller than the 2 processes" in r.stderr, r.stderr
