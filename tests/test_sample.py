"""`graf-cl sample`: GRAF's test grid and the rotation/elevation GIFs of a
generator checkpoint (fresh random weights each run, GRAF's NeRF from
tests/graf_torch.py at a chairs_tiny-like size). Every cell of the
grid is the render of its own latent code and pose (checked against
`graf-cl render`), the codes are the documented RNG draws, the sweep frames
are GRAF's get_render_poses views, and bad flags and files give one-line
errors naming them."""
import json
import os
import subprocess

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import save_file

import graf_torch as gt
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A chairs_tiny-like config of the test's own (so edits to configs/ leave it
# alone): 2 layers of 32, PE 4/2, z 8 + 8, fov 30, radius 9.5–10.5,
# v 0.25–0.45642, near/far 7.5/12.5, 8 samples, white background, batch 2.
TINY_NET = dict(depth=2, width=32, input_ch=3 + 6 * 4 + 8, input_ch_views=3 + 6 * 2 + 8)
# As a training run's metadata 'config' (graf_train_config_to_json), and as YAML below.
TINY_JSON = {"data.imsize": "32", "data.fov": "30", "data.radius": "9.5,10.5", "data.umin": "0", "data.umax": "1",
             "data.vmin": "0.25", "data.vmax": "0.45642", "data.near": "7.5", "data.far": "12.5",
             "data.white_bkgd": "true", "nerf.netdepth": "2", "nerf.netwidth": "32", "nerf.multires": "4",
             "nerf.multires_views": "2", "nerf.N_samples": "8", "z_dist.dim": "16", "z_dist.dim_appearance": "8",
             "training.batch_size": "2", "training.seed": "0"}


def _yaml(keys):
    sections = {}
    for key, value in keys.items():
        section, name = key.split(".")
        sections.setdefault(section, []).append(f"  {name}: {value}")
    return "".join(f"{section}:\n" + "\n".join(rows) + "\n" for section, rows in sections.items())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The path of TINY_JSON as a YAML config file."""
    path = tmp_path_factory.mktemp("config") / "tiny.yaml"
    path.write_text(_yaml(TINY_JSON))
    return str(path)

PAD = 2  # sample_images.h: SAMPLE_GRID_PAD
SWEEP_CODES = 4  # SAMPLE_SWEEP_CODES


def _graf_cl():
    return build_path("graf-cl")


def _run(*args, check=True):
    r = subprocess.run([_graf_cl(), *args], capture_output=True, text=True)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def _checkpoint(path, seed, prefix="generator_test", net=None, metadata=None, extra_prefix=None):
    torch.manual_seed(seed)
    if net is None:
        net = gt.NeRF(skips=(4,), **TINY_NET)
        with torch.no_grad():  # torch's init ×3: dense, varied fields (not a flat white image that proves nothing)
            for p in net.parameters():
                p.mul_(3)
    tensors = {f"{prefix}.{k}": v.float().contiguous() for k, v in net.state_dict().items()}
    if extra_prefix:  # a second generator copy with other weights
        other = gt.NeRF(skips=(4,), **TINY_NET)
        tensors.update({f"{extra_prefix}.{k}": v.float().contiguous() for k, v in other.state_dict().items()})
    save_file(tensors, path, metadata=metadata)
    return path


def _seed():
    return int.from_bytes(os.urandom(4), "little")


def _png(path):
    return np.asarray(Image.open(path).convert("RGB"))


def _gif_frames(path):
    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    return np.stack(frames), im.info.get("duration")


def _render(tmp, config, ckpt, z, poses, size):
    zp, pp, out = str(tmp / "rz.npy"), str(tmp / "rp.npy"), str(tmp / "rgb.npy")
    np.save(zp, np.ascontiguousarray(z, np.float32))
    np.save(pp, np.ascontiguousarray(poses, np.float32))
    _run("render", "--checkpoint", ckpt, "--config", config, "--z", zp, "--poses", pp, "--size", str(size),
         "--out", out)
    return np.load(out)


def _bytes(rgb):
    return np.rint(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def test_writes_every_file_at_the_asked_size(tmp_path, tiny):
    ckpt = _checkpoint(str(tmp_path / "g.safetensors"), _seed())
    out, S, F = tmp_path / "out", 12, 3
    r = _run("sample", ckpt, "--config", tiny, "--size", str(S), "--frames", str(F), "--out", str(out / "deep"))
    out = out / "deep"  # folders are created
    shapes, apps = 8, 4  # SAMPLE_GRID_SHAPES × n_test_samples_with_same_shape_code
    for name in ("grid_rgb.png", "grid_depth.png"):
        assert _png(out / name).shape == (PAD + shapes * (S + PAD), PAD + apps * (S + PAD), 3), name
    for name in ("rotate_rgb.gif", "rotate_depth.gif", "elevate_rgb.gif", "elevate_depth.gif"):
        frames, duration = _gif_frames(out / name)
        assert frames.shape == (F, S, SWEEP_CODES * S, 3), name
        assert duration == 1000, name  # fps = max(1, floor(F / 2)) = 1
    assert np.load(out / "grid_z.npy").shape == (shapes * apps, 16)
    assert np.load(out / "grid_poses.npy").shape == (shapes * apps, 3, 4)
    assert "generator_test" in r.stdout
    assert not [n for n in os.listdir(out) if ".tmp-" in n]


def test_grid_cells_are_the_renders_of_their_codes(tmp_path, queue, tiny):
    from pygraf_cl.poses import poses_sample
    from pygraf_cl.rng import rng_normal
    seed, S = _seed() % 1000, 10
    # generator.* holds other weights: the EMA copy generator_test.* is the one drawn
    ckpt = _checkpoint(str(tmp_path / "g.safetensors"), _seed(), extra_prefix="generator")
    _run("sample", ckpt, "--config", tiny, "--size", str(S), "--grid", "--seed", str(seed), "--out", str(tmp_path))
    assert not os.path.exists(tmp_path / "rotate_rgb.gif")  # --grid alone
    z, poses = np.load(tmp_path / "grid_z.npy"), np.load(tmp_path / "grid_poses.npy")
    shapes, apps = 8, 4
    # The documented draws: shape rows from stream 40, appearance rows from 41, poses from 42.
    shape_rows = rng_normal(seed, 40, 0, queue=queue, shape=(shapes, 16)).get()
    app_rows = rng_normal(seed, 41, 0, queue=queue, shape=(apps, 16)).get()
    want_poses = poses_sample(queue, shapes, seed, 42, 0, range_u=(0, 1), range_v=(0.25, 0.45642),
                              radius=(9.5, 10.5)).get()
    for s in range(shapes):
        for a in range(apps):
            np.testing.assert_array_equal(z[s * apps + a, :8], shape_rows[s, :8])
            np.testing.assert_array_equal(z[s * apps + a, 8:], app_rows[a, 8:])
            np.testing.assert_array_equal(poses[s * apps + a], want_poses[s])
    grid = _png(tmp_path / "grid_rgb.png")
    want = _bytes(_render(tmp_path, tiny, ckpt, z, poses, S))  # [32, S, S, 3], one image at a time
    assert len(np.unique(want.reshape(-1, 3), axis=0)) > 100  # the cells show something
    for s in range(shapes):
        for a in range(apps):
            y0, x0 = PAD + s * (S + PAD), PAD + a * (S + PAD)
            np.testing.assert_array_equal(grid[y0:y0 + S, x0:x0 + S], want[s * apps + a], err_msg=f"cell {s},{a}")
    assert (grid[:PAD] == 0).all() and (grid[:, :PAD] == 0).all()  # black frame between cells
    depth = _png(tmp_path / "grid_depth.png")
    assert depth.shape == grid.shape and (depth[:PAD] == 0).all()


def test_sweeps_are_grafs_render_poses(tmp_path, tiny):
    """Frame f of rotate: azimuth 360·f/F (at least 0.1°) at the mean polar
    angle; of elevate: polar angles over [60°, 85°) at the mean azimuth 180°;
    radius the largest, codes = grid cells (c, 0). GIFs keep 256 colours per
    frame, so a frame must be nearest its own view's render (other views are
    18–60 levels off on average) and within a mean error of 8/255 of it (the
    palette's rounding: 1.3–4.9 measured over runs at these 400-pixel frames)."""
    ckpt = _checkpoint(str(tmp_path / "g.safetensors"), _seed())
    S, F = 10, 3
    _run("sample", ckpt, "--config", tiny, "--size", str(S), "--frames", str(F), "--rotate", "--elevate", "--grid",
         "--out", str(tmp_path))
    z = np.load(tmp_path / "grid_z.npy")[::4][:2]  # cells (0, 0), (1, 0) of the grid ...
    polar = lambda v: np.degrees(np.arccos(1 - 2 * v))
    p_lo, p_hi = polar(0.25), polar(0.45642)
    for name, angles in (("rotate", [(max(0.1, 360.0 * f / F), (p_lo + p_hi) / 2) for f in range(F)]),
                         ("elevate", [(180.0, max(0.1, p_lo + (p_hi - p_lo) * f / F)) for f in range(F)])):
        frames, _ = _gif_frames(tmp_path / f"{name}_rgb.gif")
        poses = np.stack([gt.pose_from_angles(az, po, 10.5).numpy() for az, po in angles]).astype(np.float32)
        for c in range(2):  # ... are the sweep's first two codes
            want = _render(tmp_path, tiny, ckpt, np.repeat(z[c:c + 1], F, 0), poses, S).astype(np.float64) * 255
            got = frames[:, :, c * S:(c + 1) * S].astype(np.float64)
            # err[f, g]: mean 8-bit error of frame f against the render of pose g
            err = np.abs(got[:, None] - want[None]).mean(axis=(2, 3, 4))
            assert (err.argmin(axis=1) == np.arange(F)).all(), (name, c, err)  # each frame is its own view
            assert np.diag(err).max() < 8, (name, c, err)  # within the per-frame palette's rounding


def test_config_from_checkpoint_metadata_equals_config_file(tmp_path, tiny):
    seed = _seed()
    a = _checkpoint(str(tmp_path / "a.safetensors"), seed)
    b = _checkpoint(str(tmp_path / "b.safetensors"), seed, metadata={"config": json.dumps(TINY_JSON)})
    _run("sample", a, "--config", tiny, "--size", "8", "--grid", "--out", str(tmp_path / "a"))
    _run("sample", b, "--size", "8", "--grid", "--out", str(tmp_path / "b"))
    for name in ("grid_rgb.png", "grid_depth.png"):
        np.testing.assert_array_equal(_png(tmp_path / "a" / name), _png(tmp_path / "b" / name), err_msg=name)


def test_graf_defaults_without_config_and_default_frame_counts(tmp_path):
    """No config anywhere: GRAF's default.yaml (8 × 4 codes, imsize 64 unless
    --size), the network from the tensors (PE 10/4 as GRAF's);
    sweeps take GRAF's min(range in degrees, 20) frames at min(F/2, 25) fps."""
    torch.manual_seed(_seed())
    net = gt.NeRF(depth=2, width=16, input_ch=63 + 8, input_ch_views=27 + 8, skips=(4,))
    ckpt = _checkpoint(str(tmp_path / "g.safetensors"), 0, prefix="generator", net=net)
    _run("sample", ckpt, "--size", "4", "--out", str(tmp_path))
    assert _png(tmp_path / "grid_rgb.png").shape == (PAD + 8 * 6, PAD + 4 * 6, 3)
    for name in ("rotate_rgb.gif", "elevate_depth.gif"):  # 360° and 85° of range: 20 frames each
        frames, duration = _gif_frames(tmp_path / name)
        assert frames.shape == (20, 4, 16, 3) and duration == 100, name


def _one_line(r, *needles):
    assert r.returncode != 0
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("graf-cl sample: "), err
    for n in needles:
        assert n in err, (n, err)


def test_bad_flags_and_files_are_named(tmp_path, tiny):
    ckpt = _checkpoint(str(tmp_path / "g.safetensors"), _seed())
    out = str(tmp_path / "out")
    _one_line(_run("sample", check=False), "no checkpoint")
    _one_line(_run("sample", str(tmp_path / "missing.safetensors"), "--out", out, check=False), "missing.safetensors")
    _one_line(_run("sample", ckpt, "--size", "0", check=False), "--size", "'0'")
    _one_line(_run("sample", ckpt, "--size", check=False), "--size needs a value")
    _one_line(_run("sample", ckpt, "--frames", "x", check=False), "--frames", "'x'")
    _one_line(_run("sample", ckpt, "--seed", "-3", check=False), "--seed", "'-3'")
    _one_line(_run("sample", ckpt, "--rotation", check=False), "unknown option '--rotation'")
    _one_line(_run("sample", ckpt, ckpt, check=False), "one checkpoint only")
    _one_line(_run("sample", ckpt, "--config", str(tmp_path / "nope.yaml"), check=False), "--config", "nope.yaml")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("data:\n  imsizee: 32\n")
    _one_line(_run("sample", ckpt, "--config", str(bad_yaml), check=False), "imsizee", "data.imsize")
    # the config must describe the checkpoint's network: its encodings ...
    _one_line(_run("sample", ckpt, "--config", os.path.join(ROOT, "configs", "graf", "carla.yaml"), "--out", out,
                   check=False), "g.safetensors", "multires 10", "carla.yaml")
    deeper = tmp_path / "deeper.yaml"  # ... and its shape
    deeper.write_text(f"inherit_from: {tiny}\nnerf:\n  netdepth: 3\n")
    _one_line(_run("sample", ckpt, "--config", str(deeper), "--out", out, check=False), "deeper.yaml",
              "nerf.netdepth 3", "g.safetensors", "2 layers of 32")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{oops!!}")
    _one_line(_run("sample", str(junk), check=False), "junk.safetensors")
    meta = _checkpoint(str(tmp_path / "m.safetensors"), 1, metadata={"config": "[1, 2]"})
    _one_line(_run("sample", meta, check=False), "m.safetensors", "metadata 'config'")
    meta = _checkpoint(str(tmp_path / "k.safetensors"), 1, metadata={"config": json.dumps({"data.imsizee": "8"})})
    _one_line(_run("sample", meta, check=False), "k.safetensors", "imsizee")
    no_gen = tmp_path / "d.safetensors"
    save_file({"discriminator.main.0.weight_orig": torch.zeros(2, 3, 4, 4)}, str(no_gen))
    _one_line(_run("sample", str(no_gen), check=False), "generator")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    _one_line(_run("sample", ckpt, "--config", tiny, "--out", str(a_file), check=False), "--out", "file")
    assert not os.path.exists(out)


def test_a_training_runs_checkpoint_log_and_grid(tmp_path):
    """The whole path on what `graf-cl train` writes (configs/chairs_tiny.yaml,
    2 iterations on 3 built-in chairs): sample reads the checkpoint's own
    config and redraws train's last test grid exactly; plot_log reads its
    log; --to-torch gives a model.pt whose generator and G optimiser GRAF's
    modules load (its 16² discriminator is libgraf_cl's variant, not GRAF's)."""
    import sys
    data, run = tmp_path / "chairs", tmp_path / "run"
    _run("dataset", "chairs", "--out", str(data), "--models", "3", "--size", "32", "--layout", "graf", "--seed", "5")
    _run("train", os.path.join(ROOT, "configs", "chairs_tiny.yaml"), "--data", str(data), "--out", str(run),
         "--iterations", "2", "--set", "training.print_every=1")
    grids = sorted(n for n in os.listdir(run / "samples") if n.endswith("_rgb.png"))
    assert grids, os.listdir(run / "samples")
    _run("sample", str(run / "model.safetensors"), "--grid", "--out", str(tmp_path / "s"))
    for kind in ("rgb", "depth"):
        last = run / "samples" / grids[-1].replace("_rgb.png", f"_{kind}.png")
        np.testing.assert_array_equal(_png(tmp_path / "s" / f"grid_{kind}.png"), _png(last), err_msg=kind)
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.plot_log", str(run / "log.jsonl"), str(tmp_path / "l.png")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and "2 logged iterations" in r.stdout, r.stderr
    r = subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", "--to-torch", str(run / "model.safetensors"),
                        str(tmp_path / "model.pt")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ckpt = torch.load(tmp_path / "model.pt", weights_only=True)
    assert ckpt["it"] == 1  # GRAF's index of the last finished iteration
    net = gt.NeRF(skips=(4,), width_views=16, **TINY_NET)
    net.load_state_dict(ckpt["generator_test"])
    opt = torch.optim.RMSprop(net.parameters(), lr=5e-4, alpha=0.99, eps=1e-8)
    opt.load_state_dict(ckpt["g_optimizer"])
    assert len(opt.state) == len(list(net.parameters()))
    torch.optim.lr_scheduler.MultiStepLR(opt, [2, 4], gamma=0.5, last_epoch=ckpt["it"])
