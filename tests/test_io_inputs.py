"""Hostile input to the `graf-cl` commands (issue 11): each case gives a
one-line error naming the file, key or value and a non-zero exit, and a
failed write leaves no file under its final name. The library-level cases
are in tests/c/test_io.c, test_config.c and test_scene.c (a full disk: a file-size
limit there, since PoCL writes files while building kernels)."""
import os
import subprocess

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

import graf_torch as gt

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The smallest generator with every structural feature (skip, latent split, view branch).
SPEC = dict(depth=3, width=16, skip=0, multires=10, multires_views=4, z_shape=4, z_app=4, width_views=8)  # GRAF's encodings (render's defaults)


def _graf_cl():
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    if not os.path.exists(exe):
        if os.environ.get("CI") or os.environ.get("GRAF_CL_BUILD_DIR"):
            pytest.fail(f"graf-cl not built at {exe}")
        pytest.skip(f"graf-cl not built at {exe}")
    return exe


@pytest.fixture
def ckpt(tmp_path, oracle):
    torch.manual_seed(oracle.seed)
    s = SPEC
    net = gt.NeRF(depth=s["depth"], width=s["width"], input_ch=3 + 6 * s["multires"] + s["z_shape"],
                  input_ch_views=3 + 6 * s["multires_views"] + s["z_app"], skips=(s["skip"],),
                  width_views=s["width_views"])
    path = str(tmp_path / "g.safetensors")
    save_file({f"generator.{k}": v.float().contiguous() for k, v in net.state_dict().items()}, path)
    return path


def _render(tmp_path, ckpt, z=None, poses=None, extra=(), expect_ok=False):
    zp, pp, out = str(tmp_path / "z.npy"), str(tmp_path / "p.npy"), str(tmp_path / "o.npy")
    np.save(zp, np.zeros((2, 8), np.float32) if z is None else z)
    if poses is not None:
        np.save(pp, poses)
    else:
        p = np.tile(np.eye(4, dtype=np.float32)[:3], (2, 1, 1))
        p[:, 2, 3] = 10.0  # 10 units out along +z, looking at the origin
        np.save(pp, p)
    argv = [_graf_cl(), "render", "--checkpoint", ckpt, "--z", zp, "--poses", pp, "--size", "4", "--fov", "30",
            "--near", "7.5", "--far", "12.5", "--samples", "4", "--out", out, *extra]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    if expect_ok:
        assert r.returncode == 0, r.stderr
        return r
    assert r.returncode != 0, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("graf-cl render: "), r.stderr
    return lines[0]


def test_render_refuses_non_finite_z(tmp_path, ckpt):
    for bad in (np.nan, np.inf, -np.inf):
        z = np.zeros((2, 8), np.float32)
        z[1, 5] = bad
        msg = _render(tmp_path, ckpt, z=z)
        assert "z.npy" in msg and "z[1][5]" in msg and "non-finite" in msg, msg
    assert not (tmp_path / "o.npy").exists()


@pytest.mark.parametrize("case", ["zero", "scaled", "sheared", "nan_translation"])
def test_render_refuses_bad_poses(tmp_path, ckpt, case):
    p = np.tile(np.eye(4, dtype=np.float32)[:3], (2, 1, 1))
    p[:, 2, 3] = 10.0
    if case == "zero":
        p[1] = 0
    elif case == "scaled":
        p[1] *= np.float32(1e30)
    elif case == "sheared":
        p[1, 0, 1] = 0.1
    else:
        p[1, 1, 3] = np.nan
    msg = _render(tmp_path, ckpt, poses=p)
    assert "p.npy" in msg and "pose 1" in msg, msg
    assert ("non-finite" if case == "nan_translation" else "not orthonormal") in msg, msg


def test_render_accepts_float32_rounded_rotations(tmp_path, ckpt):
    """Poses from GRAF's sampler, rounded to float32, are well inside the tolerance."""
    rng = np.random.default_rng(0)
    p = np.stack([gt.pose_from_angles(rng.uniform(0, 360), rng.uniform(20, 85), 10.0).numpy()
                  for _ in range(2)]).astype(np.float32)
    _render(tmp_path, ckpt, poses=p, expect_ok=True)


@pytest.mark.parametrize("yaml, fragments", [
    ("nerf:\n  N_samples: 4294967300\n", ["c.yaml:2", "'nerf.N_samples'", "4294967300"]),
    ("nerf:\n  multires: 4294967298\n", ["'nerf.multires'", "4294967298"]),
    ("nerf:\n  netdepth: -4294967293\n", ["'nerf.netdepth'"]),
    ("z_dist:\n  dim: 4294967304\n", ["'z_dist.dim'", "4294967304"]),
    ("data:\n  imsize: -1\n", ["'data.imsize'", "-1"]),
    ("data:\n  imsize: 0\n", ["'data.imsize'", "got '0'"]),
    ("data:\n  imsize: 1e8\n", ["'data.imsize'", "1e8"]),
    ("nerf:\n  N_samples: 8\ndata:\n  fov: 30\nnerf:\n  N_importance: 4\n", ["c.yaml:5", "'nerf' repeats line 1"]),
])
def test_render_config_values_are_checked(tmp_path, ckpt, yaml, fragments):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml)
    msg = _render(tmp_path, ckpt, extra=("--config", str(cfg)))
    for f in fragments:
        assert f in msg, msg


def test_render_fifo_config_is_refused_without_blocking(tmp_path, ckpt):
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)
    msg = _render(tmp_path, ckpt, extra=("--config", str(fifo)))  # used to wait for a writer forever
    assert "c.yaml: not a regular file" in msg, msg


def _dataset(*args):
    return subprocess.run([_graf_cl(), "dataset", *map(str, args)], capture_output=True, text=True, timeout=300)


def test_dataset_yaml_quotes_mesh_names(tmp_path, queue):
    """Mesh file names with quotes, colons and backslashes come back intact
    from dataset.yaml (written by libyaml's emitter)."""
    yaml = pytest.importorskip("yaml")
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    tri = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    names = ['a"b', "c: d", "e\\f", "#g", "- h"]
    for n in names:
        (meshes / f"{n}.obj").write_text(tri)
    scene = tmp_path / "s.yaml"
    scene.write_text("graf: {views: 1}\n")
    out = tmp_path / "ds"
    r = _dataset("meshes", "--in", meshes, "--out", out, "--size", 8, "--layout", "graf", "--scene", scene)
    assert r.returncode == 0, r.stderr
    index = yaml.safe_load((out / "dataset.yaml").read_text())
    assert index["models"] == sorted(names) and index["generator"] == "meshes" and index["size"] == 8


def test_obj_errors_name_the_file(tmp_path, queue):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (meshes / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 9\n")
    r = _dataset("meshes", "--in", meshes, "--out", tmp_path / "ds", "--size", 8, "--layout", "graf")
    assert r.returncode != 0
    assert "bad.obj:3" in r.stderr and "out of range" in r.stderr, r.stderr
