"""`graf-cl chairs train|generate|evaluate` on a tiny built-in chair set:
bit-identical resume, the JSON-lines log, the checkpoint's contents, sweeps
and morphs, the evaluation's JSON, and one-line errors for bad input.

Shapes are the smallest the network allows (64 px, batch 2, 2 chairs) so
that a few iterations run in seconds on PoCL; the network itself is
compared with torch in test_chairs.py.
"""
import json
import subprocess

import numpy as np
import pytest
from safetensors.numpy import load_file
from safetensors import safe_open

from oracle import build_path

CONFIG = """\
size: 64
batch: 2
eval_every: 1000
loss: {mask: squared, lambda: 0.1}
augment: {c0: 1.0, c1: 1.0}   # full augmentation from the start: the θ path is exercised
seed: 3
"""


def graf_cl(*args, check=True):
    r = subprocess.run([build_path("graf-cl"), *map(str, args)], capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("chairs") / "data"
    graf_cl("dataset", "chairs", "--out", d, "--models", 2, "--size", 64)
    return d


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "tiny.yaml"
    p.write_text(CONFIG)
    return p


@pytest.fixture(scope="module")
def straight(tmp_path_factory, data, config):
    """Four iterations in one run."""
    out = tmp_path_factory.mktemp("straight")
    graf_cl("chairs", "train", config, "--data", data, "--out", out, "--iterations", 4, "--minutes", 0)
    return out


def test_resume_is_bit_identical(tmp_path, data, config, straight):
    out = tmp_path / "split"
    graf_cl("chairs", "train", config, "--data", data, "--out", out, "--iterations", 2, "--minutes", 0)
    graf_cl("chairs", "train", config, "--data", data, "--out", out, "--iterations", 2, "--minutes", 0, "--resume")
    a = load_file(str(straight / "checkpoint.safetensors"))
    b = load_file(str(out / "checkpoint.safetensors"))
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(a[k].view(np.uint32), b[k].view(np.uint32)), f"{k} differs after resume"
    with safe_open(str(straight / "checkpoint.safetensors"), "np") as fa, \
            safe_open(str(out / "checkpoint.safetensors"), "np") as fb:
        ma, mb = fa.metadata(), fb.metadata()
    assert ma["iteration"] == mb["iteration"] == "4"
    assert ma == mb
    # The log is JSON lines (a training line every 10 iterations and at each start); the
    # iterations both runs logged have the same loss.
    la = {r["iteration"]: r for r in map(json.loads, (straight / "log.jsonl").read_text().splitlines()) if "loss" in r}
    lb = {r["iteration"]: r for r in map(json.loads, (out / "log.jsonl").read_text().splitlines()) if "loss" in r}
    assert 1 in la and set(lb) == {1, 3}
    assert la[1]["loss"] == lb[1]["loss"]


def test_checkpoint_holds_the_whole_state(straight):
    t = load_file(str(straight / "checkpoint.safetensors"))
    names = [k for k in t if k.startswith("chairs.")]
    assert "chairs.fc1_class.weight" in names and t["chairs.fc1_class.weight"].shape == (512, 2)
    assert t["chairs.upconv1_rgb.weight"].shape == (256, 256, 5, 5)
    total = sum(t[k].size for k in names)
    assert t["adam.exp_avg"].shape == t["adam.exp_avg_sq"].shape == (total,)
    assert np.all(t["adam.exp_avg_sq"] >= 0) and np.any(t["adam.exp_avg"] != 0)
    with safe_open(str(straight / "checkpoint.safetensors"), "np") as f:
        m = f.metadata()
    assert m["format"] == "graf_cl.chairs/1" and m["adam.step"] == "4" and m["classes"] == "2"
    assert "batch: 2" in m["config"] and "seed: 3" in m["config"]


def test_generate_sweep_morph_and_single_view(tmp_path, straight):
    ckpt = straight / "checkpoint.safetensors"
    graf_cl("chairs", "generate", ckpt, "--chair", 0, "--sweep", "--frames", 6, "--elevation", 25, "--out", tmp_path)
    graf_cl("chairs", "generate", ckpt, "--chair", 0, "--morph", 1, "--steps", 4, "--azimuth", 47, "--out", tmp_path)
    graf_cl("chairs", "generate", ckpt, "--chair", 1, "--azimuth", 13.5, "--elevation", 41,
            "--theta", "angle=0.3", "--theta", "zoom_x=0.2", "--out", tmp_path)
    for name in ("sweep.gif", "sweep.png", "morph.png", "morph.gif", "chair_1.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    from PIL import Image
    assert Image.open(tmp_path / "sweep.png").size == (6 * 64, 64)
    assert Image.open(tmp_path / "morph.png").size == (4 * 64, 64)
    gif = Image.open(tmp_path / "sweep.gif")
    assert gif.n_frames == 6


def test_evaluate_writes_json(tmp_path, data, straight):
    js = tmp_path / "eval.json"
    r = graf_cl("chairs", "evaluate", straight / "checkpoint.safetensors", "--data", data, "--json", js)
    res = json.loads(js.read_text())
    assert res["heldout_views"] == 2 * 8  # 8 of 62 views per chair in the default split
    assert res["network_per_pixel"] > 0 and res["neighbour_per_pixel"] > 0
    assert "nearest training view" in r.stdout


@pytest.mark.parametrize("text,message", [
    ("batch: 0\n", "batch"),
    ("loss: {mask: cubic}\n", "loss.mask"),
    ("sizee: 64\n", "sizee"),
])
def test_bad_config_is_one_line_error(tmp_path, data, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    r = graf_cl("chairs", "train", p, "--data", data, "--out", tmp_path / "o", "--iterations", 1, check=False)
    assert r.returncode != 0 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_generate_rejects_unknown_chair(straight, tmp_path):
    r = graf_cl("chairs", "generate", straight / "checkpoint.safetensors", "--chair", 5, "--out", tmp_path, check=False)
    assert r.returncode == 1 and "chair 5 is not in 0 ... 1" in r.stderr
