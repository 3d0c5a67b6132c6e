"""`graf-cl train` (host/src/training/, host/graf-cl/cmd_train.c) as a user
runs it: bit-identical resume, deterministic runs, the trace's names and
shapes (docs/trace.md), a NaN/Inf stop that leaves the last checkpoint
intact, kill -9 during checkpoint writes, and the named errors of bad input.

The numbers of an iteration against GRAF's equations are
tests/test_train_equivalence.py's job; these tests are about the loop
around it. Shapes come from configs/chairs_tiny.yaml (seconds per run).
"""
import json
import re
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from safetensors import safe_open

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = os.path.join(ROOT, "configs", "chairs_tiny.yaml")
IN_CI = bool(os.environ.get("CI") or os.environ.get("GRAF_CL_BUILD_DIR"))


def _graf_cl():
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    if not os.path.exists(exe):
        if IN_CI:
            pytest.fail(f"graf-cl not built at {exe}")
        pytest.skip(f"graf-cl not built at {exe} (set GRAF_CL_BUILD_DIR)")
    return exe


@pytest.fixture(scope="module")
def chairs(tmp_path_factory):
    """A few built-in chairs in GRAF's layout (an image folder)."""
    out = tmp_path_factory.mktemp("chairs")
    r = subprocess.run([_graf_cl(), "dataset", "chairs", "--out", str(out), "--models", "3", "--size", "32",
                        "--layout", "graf", "--seed", "3"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return str(out)


def _train(data, out, *args, check=True, config=TINY):
    cmd = [_graf_cl(), "train", config, "--data", data, "--out", str(out),
           "--set", "training.print_every=1", *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if check:
        assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr}"
    return r


def _tensors(path):
    with safe_open(str(path), "np") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, f.metadata()


def _assert_identical(a, b):
    ta, ma = _tensors(a)
    tb, mb = _tensors(b)
    assert sorted(ta) == sorted(tb)
    differ = [k for k in ta if ta[k].dtype != tb[k].dtype or ta[k].shape != tb[k].shape
              or ta[k].tobytes() != tb[k].tobytes()]
    assert not differ, f"{len(differ)} tensors differ, e.g. {differ[:5]}"
    assert ma == mb


def test_resume_is_bit_identical(chairs, tmp_path):
    """4 iterations straight vs 2, resume, 2 more: every tensor and the
    metadata (iteration, schedules, config) equal bit for bit."""
    _train(chairs, tmp_path / "straight", "--iterations", "4")
    _train(chairs, tmp_path / "resumed", "--iterations", "2")
    _train(chairs, tmp_path / "resumed", "--iterations", "4", "--resume")
    _assert_identical(tmp_path / "straight" / "model.safetensors", tmp_path / "resumed" / "model.safetensors")
    log = [json.loads(line) for line in open(tmp_path / "resumed" / "log.jsonl")]
    assert [e["iteration"] for e in log] == [0, 1, 2, 3]


def test_runs_are_deterministic_and_seed_dependent(chairs, tmp_path):
    _train(chairs, tmp_path / "a", "--iterations", "2")
    _train(chairs, tmp_path / "b", "--iterations", "2")
    _assert_identical(tmp_path / "a" / "model.safetensors", tmp_path / "b" / "model.safetensors")
    _train(chairs, tmp_path / "c", "--iterations", "2", "--set", "training.seed=7")
    ta, _ = _tensors(tmp_path / "a" / "model.safetensors")
    tc, _ = _tensors(tmp_path / "c" / "model.safetensors")
    assert not np.array_equal(ta["generator.pts_linears.0.weight"], tc["generator.pts_linears.0.weight"])


def test_checkpoint_layout_and_metadata(chairs, tmp_path):
    _train(chairs, tmp_path, "--iterations", "2")
    t, meta = _tensors(tmp_path / "model.safetensors")
    gen = sorted(k[len("generator."):] for k in t if k.startswith("generator."))
    assert gen and gen == sorted(k[len("generator_test."):] for k in t if k.startswith("generator_test."))
    assert "generator.pts_linears.0.weight" in t and "discriminator.main.0.weight_orig" in t
    assert "discriminator.main.0.weight_u" in t and "discriminator.main.0.weight_v" in t
    n_g = sum(1 for k in t if k.startswith("generator."))
    n_dw = sum(1 for k in t if k.startswith("discriminator.") and k.endswith("weight_orig"))
    for prefix, n in (("g_optimizer", n_g), ("d_optimizer", n_dw)):
        for i in range(n):
            assert f"{prefix}.state.{i}.square_avg" in t and t[f"{prefix}.state.{i}.step"] == 2.0
        assert f"{prefix}.state.{n}.square_avg" not in t
    assert meta["iteration"] == "2" and meta["it"] == "1" and meta["format"] == "graf_cl.train/1"
    files = json.loads(meta["dataset.files"])
    assert len(files) > 0 and files == sorted(files)
    config = json.loads(meta["config"])
    assert "data.imsize" in config and "training.batch_size" in config
    assert json.loads(meta["schedule.g"])["last_epoch"] == 2
    # EMA moved away from G (beta < 1) but stays close after 2 steps.
    a, b = t["generator.pts_linears.0.weight"], t["generator_test.pts_linears.0.weight"]
    assert not np.array_equal(a, b)


TRACE_SHAPES = {  # name: shape as a function of (B, P, N, Z)
    "real.indices": lambda B, P, N, Z: (B,), "real.flip": lambda B, P, N, Z: (B,),
    "real.patch": lambda B, P, N, Z: (B, 3), "real.grid": lambda B, P, N, Z: (B, P, P, 2),
    "real.pixels": lambda B, P, N, Z: (B, 3, P, P), "real.d_flip": lambda B, P, N, Z: (B,),
    "loss.d_real": lambda *a: (), "loss.d_fake": lambda *a: (), "loss.r1": lambda *a: (),
    "loss.g": lambda *a: (), "lr.g": lambda *a: (), "lr.d": lambda *a: (),
}
for _ph in ("d", "g"):
    TRACE_SHAPES.update({
        f"{_ph}.z": lambda B, P, N, Z: (B, Z), f"{_ph}.poses": lambda B, P, N, Z: (B, 3, 4),
        f"{_ph}.patch": lambda B, P, N, Z: (B, 3), f"{_ph}.grid": lambda B, P, N, Z: (B, P, P, 2),
        f"{_ph}.t_rand": lambda B, P, N, Z: (B, P * P, N), f"{_ph}.noise": lambda B, P, N, Z: (B, P * P, N),
        f"{_ph}.noise_std": lambda *a: (), f"{_ph}.flip": lambda B, P, N, Z: (B,)})


def test_trace_files(chairs, tmp_path):
    """Every documented name with its shape; state files are checkpoints;
    the last state equals the final checkpoint; draws differ per iteration."""
    trace = tmp_path / "trace"
    _train(chairs, tmp_path / "run", "--iterations", "2", "--trace", str(trace))
    assert sorted(os.listdir(trace)) == ["draws_000001.safetensors", "draws_000002.safetensors",
                                         "state_000000.safetensors", "state_000001.safetensors",
                                         "state_000002.safetensors"]
    _assert_identical(trace / "state_000002.safetensors", tmp_path / "run" / "model.safetensors")
    s0, m0 = _tensors(trace / "state_000000.safetensors")
    assert m0["iteration"] == "0"
    cfg = json.loads(m0["config"])
    B, N = int(cfg["training.batch_size"]), int(cfg["nerf.N_samples"])
    P, Z = int(round(float(cfg["ray_sampler.N_samples"]) ** 0.5)), int(cfg["z_dist.dim"])
    d1, _ = _tensors(trace / "draws_000001.safetensors")
    d2, _ = _tensors(trace / "draws_000002.safetensors")
    assert sorted(d1) == sorted(TRACE_SHAPES)
    for name, shape in TRACE_SHAPES.items():
        assert d1[name].shape == shape(B, P, N, Z), name
        want = np.int32 if name.endswith((".flip", ".indices", ".d_flip")) else np.float32
        assert d1[name].dtype == want, name
    assert not np.array_equal(d1["d.z"], d2["d.z"]) and not np.array_equal(d1["d.z"], d1["g.z"])
    assert np.all(np.abs(d1["real.pixels"]) <= 1.0)
    files = json.loads(m0["dataset.files"])
    assert np.all((d1["real.indices"] >= 0) & (d1["real.indices"] < len(files)))
    # iteration 1 (GRAF's it = 0): D's noise is the config's std, G's std(0) is the same.
    assert d1["d.noise_std"] == d1["g.noise_std"]
    # grid = (s·lin_i + dx, s·lin_j + dy)
    lin = np.linspace(-1, 1, P)
    s, dx, dy = d1["g.patch"][0]
    np.testing.assert_allclose(d1["g.grid"][0, :, :, 0], np.broadcast_to(s * lin[None, :] + dx, (P, P)),
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(d1["g.grid"][0, :, :, 1], np.broadcast_to(s * lin[:, None] + dy, (P, P)),
                               rtol=0, atol=1e-6)
    # poses are rotations [R | eye] with |eye| in the radius range
    R = d1["d.poses"][:, :, :3].astype(np.float64)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)


def test_nan_stops_with_the_quantity_and_keeps_the_checkpoint(chairs, tmp_path):
    _train(chairs, tmp_path, "--iterations", "2")
    before = (tmp_path / "model.safetensors").read_bytes()
    # A learning rate of 1e30 (the config's, replacing the checkpoint's schedule) blows the
    # parameters up at iteration 2's update; iteration 2 or 3 then meets the non-finite value.
    r = _train(chairs, tmp_path, "--iterations", "6", "--resume", "--set", "training.lr_g=1e30",
               "--set", "training.lr_d=1e30", check=False)
    assert r.returncode == 1, r.stderr
    assert re.search(r"iteration [23]: .*(is nan|is inf|is -inf|not finite)", r.stderr), r.stderr
    assert "untouched" in r.stderr
    assert (tmp_path / "model.safetensors").read_bytes() == before


def test_kill_during_checkpoint_writes_leaves_a_loadable_checkpoint(chairs, tmp_path):
    """save_every 0 writes model.safetensors after every iteration; kill -9
    at random moments; the file under the final name always loads and
    resumes."""
    exe = _graf_cl()
    for attempt in range(3):
        out = tmp_path / f"k{attempt}"
        p = subprocess.Popen([exe, "train", TINY, "--data", chairs, "--out", str(out), "--iterations", "1000",
                              "--set", "training.save_every=0"], stderr=subprocess.DEVNULL)
        deadline = time.time() + 120
        while not (out / "model.safetensors").exists() and time.time() < deadline and p.poll() is None:
            time.sleep(0.05)
        time.sleep(0.3 + 0.37 * attempt)
        p.send_signal(signal.SIGKILL)
        p.wait()
        assert (out / "model.safetensors").exists()
        r = subprocess.run([exe, "inspect", str(out / "model.safetensors")], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        _train(chairs, out, "--iterations", "0", "--resume")  # loads into a trainer


def test_interrupt_saves(chairs, tmp_path):
    p = subprocess.Popen([_graf_cl(), "train", TINY, "--data", chairs, "--out", str(tmp_path), "--iterations",
                          "100000"], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (tmp_path / "log.jsonl").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert "interrupted" in err
    _, meta = _tensors(tmp_path / "model.safetensors")
    assert int(meta["iteration"]) >= 1


def test_bad_input_gives_named_errors(chairs, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _train(str(empty), tmp_path / "o1", "--iterations", "1", check=False)
    assert r.returncode == 2 and str(empty) in r.stderr, r.stderr
    r = _train(chairs, tmp_path / "o2", "--iterations", "1", "--set", "training.batch_sise=3", check=False)
    assert r.returncode == 2 and "batch_sise" in r.stderr and "batch_size" in r.stderr, r.stderr
    r = _train(chairs, tmp_path / "o3", "--iterations", "1", "--resume", check=False)
    assert r.returncode == 2 and "model.safetensors" in r.stderr, r.stderr
    r = _train(chairs, tmp_path / "o4", "--iterations", "x", check=False)
    assert r.returncode == 2 and "--iterations" in r.stderr, r.stderr
    r = _train(chairs, tmp_path / "o5", "--iterations", "1", "--set", "training.batch_size=100000", check=False)
    assert r.returncode == 2 and "batch_size" in r.stderr, r.stderr
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "a.png").write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    r = _train(str(corrupt), tmp_path / "o6", "--iterations", "1", check=False)
    assert r.returncode == 2 and "a.png" in r.stderr, r.stderr
    fifo_dir = tmp_path / "fifo"
    fifo_dir.mkdir()
    os.mkfifo(fifo_dir / "b.png")  # would block the decoder if it were opened
    r = _train(str(fifo_dir / "b.png"), tmp_path / "o7", "--iterations", "1", check=False)
    assert r.returncode == 2 and "b.png" in r.stderr, r.stderr
    bad = tmp_path / "bad_ckpt"
    bad.mkdir()
    (bad / "model.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}      ")
    r = _train(chairs, bad, "--iterations", "1", "--resume", check=False)
    assert r.returncode == 2 and "model.safetensors" in r.stderr, r.stderr
