"""Files between Python and C: safetensors and .npy written by the standard
Python libraries are read by libgraf_cl (through `graf-cl inspect`), and the
GRAF checkpoint converter keeps names, layouts and values."""
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file

from pygraf_cl.convert_graf import convert
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _graf_cl():
    return build_path("graf-cl")


def _inspect(*paths):
    r = subprocess.run([_graf_cl(), "inspect", *paths], capture_output=True, text=True)
    rows = {}
    for line in r.stdout.splitlines():
        name, dtype, rest = line.split(" ", 2)
        shape, total = rest.rsplit(" sum=", 1)
        rows[name] = (dtype, shape, float(total))
    return r.returncode, rows, r.stderr


def test_c_reads_python_safetensors(tmp_path, oracle):
    arrays = {"generator.pts_linears.0.weight": oracle.randn(256, 63).astype(np.float32),
              "generator.alpha_linear.bias": oracle.randn(1),  # float64
              "images": oracle.rng.integers(0, 256, (2, 5, 7, 3), dtype=np.uint8),
              "it": np.array(1234, dtype=np.int64)}
    path = str(tmp_path / "x.safetensors")
    save_file(arrays, path, metadata={"it": "1234"})
    rc, rows, err = _inspect(path)
    assert rc == 0, err
    assert set(rows) == set(arrays)
    for name, a in arrays.items():
        dtype, shape, total = rows[name]
        assert shape == "[" + ", ".join(map(str, a.shape)) + "]"
        assert total == pytest.approx(float(a.astype(np.float64).sum()), rel=1e-12, abs=1e-9), name


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8])
@pytest.mark.parametrize("shape", [(), (1,), (7,), (2, 3, 4), (1, 33, 1)])
def test_c_reads_numpy_npy(tmp_path, oracle, dtype, shape):
    a = (oracle.randn(*shape) * 50).astype(dtype) if dtype != np.uint8 else \
        oracle.rng.integers(0, 256, shape, dtype=np.uint8)
    path = str(tmp_path / "a.npy")
    np.save(path, a)
    rc, rows, err = _inspect(path)
    assert rc == 0, err
    (_, shape_txt, total), = rows.values()
    assert shape_txt == "[" + ", ".join(map(str, a.shape)) + "]"
    assert total == pytest.approx(float(a.astype(np.float64).sum()), rel=1e-12, abs=1e-9)


def test_c_reads_npy_version_2(tmp_path):
    path = str(tmp_path / "v2.npy")
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    with open(path, "wb") as f:
        np.lib.format.write_array(f, a, version=(2, 0))
    rc, rows, err = _inspect(path)
    assert rc == 0 and list(rows.values())[0][2] == 15.0, err


@pytest.mark.parametrize("content,message", [
    (b"", "too short"),
    (b"\x10\x00\x00\x00\x00\x00\x00\x00{}", "header length"),
    (b"\x02\x00\x00\x00\x00\x00\x00\x00[]", "not a JSON object"),
])
def test_c_names_bad_safetensors(tmp_path, content, message):
    path = str(tmp_path / "bad.safetensors")
    open(path, "wb").write(content)
    rc, _, err = _inspect(path)
    assert rc == 1 and message in err and "bad.safetensors" in err


def _graf_like_checkpoint(seed):
    g = torch.Generator().manual_seed(seed)
    gen = {f"pts_linears.{i}.weight": torch.randn(16, 8 if i == 0 else 16, generator=g) for i in range(3)}
    gen["alpha_linear.bias"] = torch.randn(1, generator=g)
    disc = {"main.0.weight_orig": torch.randn(4, 3, 4, 4, generator=g),
            "main.0.weight_u": torch.randn(4, generator=g), "main.0.weight_v": torch.randn(48, generator=g)}
    param = torch.nn.Parameter(torch.randn(3, generator=g))
    opt = torch.optim.RMSprop([param], lr=1e-4, alpha=0.99, eps=1e-8)
    param.grad = torch.randn(3, generator=g)
    opt.step()
    return {"generator": gen, "generator_test": {k: v * 0.5 for k, v in gen.items()}, "discriminator": disc,
            "g_optimizer": opt.state_dict(), "it": 4321, "epoch_idx": 7, "fid_best": float("inf")}


def test_convert_graf_keeps_names_layouts_values(tmp_path, oracle):
    ckpt = _graf_like_checkpoint(oracle.seed)
    src, dst = str(tmp_path / "model.pt"), str(tmp_path / "out.safetensors")
    torch.save(ckpt, src)
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", src, dst], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = load_file(dst)
    for module in ("generator", "generator_test", "discriminator"):
        for k, v in ckpt[module].items():
            np.testing.assert_array_equal(out[f"{module}.{k}"], v.numpy())
    assert "g_optimizer.state.0.square_avg" in out
    from safetensors import safe_open
    with safe_open(dst, "np") as f:
        meta = f.metadata()
    assert meta["it"] == "4321" and meta["fid_best"] == "inf"
    rc, rows, err = _inspect(dst)  # and the C library reads what the converter wrote
    assert rc == 0 and "generator.pts_linears.0.weight" in rows, err


@pytest.mark.parametrize("make,message", [
    (lambda p: None, "no such file"),
    (lambda p: open(p, "wb").write(b"not a checkpoint"), "not a readable torch checkpoint"),
    (lambda p: torch.save({"discriminator": {}}, p), "no 'generator'"),
    (lambda p: torch.save([1, 2], p), "expected GRAF's checkpoint dict"),
    (lambda p: torch.save({"generator": {"w": 3}}, p), "'generator.w' is a int"),
])
def test_convert_graf_rejects_bad_input(tmp_path, make, message):
    src, dst = str(tmp_path / "model.pt"), str(tmp_path / "out.safetensors")
    make(src)
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", src, dst], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr
    assert not os.path.exists(dst)


def test_convert_graf_truncated_file(tmp_path):
    src, dst = str(tmp_path / "model.pt"), str(tmp_path / "out.safetensors")
    torch.save(_graf_like_checkpoint(1), src)
    data = open(src, "rb").read()
    open(src, "wb").write(data[: len(data) // 2])
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", src, dst], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2 and "not a readable torch checkpoint" in r.stderr
    assert not os.path.exists(dst)


def _shared_storage(p):
    w = torch.randn(4, 3)
    torch.save({"generator": {"a.weight": w, "b.weight": w, "c.weight": w[1:]}}, p)


def _self_referencing_groups(p):
    groups = [{"lr": 1e-4, "params": [0]}]
    groups[0]["me"] = groups
    torch.save({"generator": {"w": torch.zeros(1)},
                "g_optimizer": {"state": {0: {"square_avg": torch.zeros(1)}}, "param_groups": groups}}, p)


@pytest.mark.parametrize("make,message", [
    (lambda p: torch.save({"generator": {"w": torch.zeros(1)}, "g_optimizer": {"state": [1], "param_groups": []}}, p),
     "'g_optimizer.state' is a list"),
    (lambda p: torch.save({"generator": {"w": torch.zeros(1)},
                           "g_optimizer": {"state": {0: 5}, "param_groups": []}}, p), "'g_optimizer.state.0' is a int"),
    (lambda p: torch.save({"generator": {"w": torch.zeros(1)}, 3: 4}, p), "key 3 of type int"),
    (lambda p: torch.save({"generator": {1: torch.zeros(1)}}, p), "'generator' has a key 1"),
    (lambda p: torch.save({"generator": {"w": torch.zeros(3, 3).to_sparse()}}, p), "sparse_coo tensor"),
    (_self_referencing_groups, "'g_optimizer.param_groups' cannot be written as JSON"),
])
def test_convert_graf_hostile_checkpoints(tmp_path, make, message):
    """Issue 11: each of these once gave a traceback."""
    src, dst = str(tmp_path / "model.pt"), str(tmp_path / "out.safetensors")
    make(src)
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", src, dst], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "model.pt" in lines[0], r.stderr
    assert not os.path.exists(dst) and os.listdir(tmp_path) == ["model.pt"]


def test_convert_graf_clones_shared_tensors(tmp_path):
    """Two names on one tensor (and a view into it) are written as copies."""
    src, dst = str(tmp_path / "model.pt"), str(tmp_path / "out.safetensors")
    _shared_storage(src)
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", src, dst], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out, w = load_file(dst), torch.load(src)["generator"]["a.weight"].numpy()
    np.testing.assert_array_equal(out["generator.a.weight"], w)
    np.testing.assert_array_equal(out["generator.b.weight"], w)
    np.testing.assert_array_equal(out["generator.c.weight"], w[1:])
