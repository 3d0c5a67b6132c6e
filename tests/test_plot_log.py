"""`python -m pygraf_cl.plot_log`: loss curves from a training log (the
JSON-lines format of docs/training.md, "Log"), random values each run."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from pygraf_cl import plot_log

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KEYS = ("loss_d_real", "loss_d_fake", "loss_r1", "loss_g", "lr_g", "lr_d", "min_scale", "noise_std", "it_per_s",
        "seconds")


def _log(path, n, rng):
    rows = []
    for i in range(n):
        row = {"iteration": 10 * i}
        row.update({k: float(rng.uniform(0.01, 2.0)) for k in KEYS})
        rows.append(row)
    with open(path, "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
        f.write("\n")  # a trailing empty line is allowed
    return rows


def test_reads_every_key_and_draws_a_png(tmp_path):
    rng = np.random.default_rng(int.from_bytes(os.urandom(4), "little"))
    rows = _log(tmp_path / "log.jsonl", 120, rng)
    series = plot_log.read_log(str(tmp_path / "log.jsonl"))
    for k in KEYS:
        assert series[k] == [(r["iteration"], r[k]) for r in rows], k
    out = tmp_path / "curves.png"
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.plot_log", str(tmp_path / "log.jsonl"), str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "120 logged iterations" in r.stdout
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (1000, 800, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # curves, not an empty canvas
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]


def test_a_short_log_with_missing_keys_still_plots(tmp_path):
    (tmp_path / "log.jsonl").write_text('{"iteration": 0, "loss_g": 0.7}\n{"iteration": 1, "loss_g": NaN}\n')
    assert plot_log.main([str(tmp_path / "log.jsonl"), str(tmp_path / "out.png")]) == 0
    assert Image.open(tmp_path / "out.png").size == (800, 1000)


@pytest.mark.parametrize("text,message", [
    (None, "no such file"),
    ("", "no logged iterations"),
    ('{"iteration": 0, "loss_g": 1}\n{"iteration": 1, oops\n', "log.jsonl:2: not JSON"),
    ("[1, 2]\n", "log.jsonl:1: a list, expected a JSON object"),
    ('{"loss_g": 1}\n', "log.jsonl:1: no numeric 'iteration'"),
])
def test_bad_logs_give_one_line_and_exit_2(tmp_path, capsys, text, message):
    log = tmp_path / "log.jsonl"
    if text is not None:
        log.write_text(text)
    assert plot_log.main([str(log), str(tmp_path / "out.png")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not os.path.exists(tmp_path / "out.png")


def test_unwritable_output_and_usage(tmp_path, capsys):
    (tmp_path / "log.jsonl").write_text('{"iteration": 0, "loss_g": 0.7}\n')
    assert plot_log.main([str(tmp_path / "log.jsonl"), str(tmp_path / "no" / "such" / "out.png")]) == 2
    assert "out.png" in capsys.readouterr().err
    assert plot_log.main([str(tmp_path / "log.jsonl")]) == 2
