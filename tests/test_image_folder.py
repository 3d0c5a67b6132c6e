"""Image folders for training (host/include/graf_cl/image_folder.h) through
tests/c/image_folder_probe.c, against two references of GRAF's torchvision
pipeline (graf.md §5: optional CenterCrop, Resize(imsize), ToTensor), written
here from their definitions, not from the C code:

- `pipeline_f64`: float64 numpy — decode (PIL, or the probe itself for
  formats whose decoders may differ: JPEG), alpha over white, CenterCrop with
  Python's round, Resize's output size int(imsize·long/short), PIL's
  antialiased bilinear weights (a triangle of radius max(1, in/out) input
  pixels, renormalised over the pixels inside the image), a centre crop to a
  square. Tolerance: |ours − 255·ref| ≤ 0.5 + 1e-3 — ours is rounded once to
  8 bits from float32 arithmetic, so only the rounding itself may differ.
- `pipeline_pil`: what torchvision runs on a PIL image (PIL's own resize,
  which rounds to 8 bits after its horizontal pass and uses fixed-point
  weights). Tolerance: 1 level (the two roundings).

Plus: dataset order and hidden entries, resident vs streaming datasets (tiny
max_device_bytes, a cache smaller than a batch, no cache) giving bit-identical
gather + graf_patch_extract_u8 results that also equal torch's grid_sample of
the reference images, `graf-cl dataset chairs --layout graf` output opening
as a dataset, and the one-line errors (missing/empty folder, corrupt file,
image smaller than the crop, index out of range).
"""
import os
import struct
import subprocess

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from oracle import build_path, fresh_seed

PIL = pytest.importorskip("PIL", reason="Pillow (requirements-test.txt) is the reference of torchvision's resize")
from PIL import Image  # noqa: E402

BIG = str(1 << 30)
F64_TOL = 0.5 + 1e-3


def _exe(name):
    return build_path(*name.split("/"))


def probe(path, imsize, *cmds, crop=0, max_device=BIG, max_host=BIG, out=None, fail=False):
    """Runs the probe; returns (file list, resident, stdout lines, out dir) or, with fail, stderr."""
    out = out or os.path.join(os.path.dirname(str(path)), "probe_out")
    os.makedirs(out, exist_ok=True)
    r = subprocess.run([_exe("tests/image_folder_probe"), str(path), str(imsize), str(crop), str(max_device),
                        str(max_host), out, *cmds], capture_output=True, text=True)
    if fail:
        assert r.returncode == 1, f"the probe accepted bad input: {r.stdout}"
        # libpng itself prints "libpng error: …" to stderr before OpenImageIO
        # (2.4) gets the failure; the library's own message is the last line.
        lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("libpng ")]
        assert len(lines) == 1, f"error is not one line: {r.stderr!r}"
        return lines[0]
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    count, resident = int(lines[0].split()[1]), int(lines[0].split()[3])
    files = [ln.split(" ", 2)[2] for ln in lines[1:1 + count]]
    return files, resident, lines[1 + count:], out


# ---------------------------------------------------------------- references

def center_crop_offset(size, crop):
    return int(round((size - crop) / 2.0))  # torchvision.transforms.functional.center_crop


def resize_size(w, h, imsize):
    """torchvision's _compute_resized_output_size for an int size: (new_w, new_h)."""
    short, long = (w, h) if w <= h else (h, w)
    new_long = int(imsize * long / short)
    return (imsize, new_long) if w <= h else (new_long, imsize)


def pil_bilinear_weights(n_in, n_out):
    """[n_out, n_in] float64: PIL's antialiased bilinear filter (Resample.c precompute_coeffs)."""
    scale = n_in / n_out
    support = max(scale, 1.0)
    W = np.zeros((n_out, n_in))
    for j in range(n_out):
        centre = (j + 0.5) * scale
        lo, hi = max(int(centre - support + 0.5), 0), min(int(centre + support + 0.5), n_in)
        x = np.arange(lo, hi)
        t = np.clip(1.0 - np.abs((x + 0.5 - centre) / support), 0.0, None)
        W[j, lo:hi] = t / t.sum()
    return W


def decode_f64(path):
    """The file's pixels in [0, 1], RGB over white (straight alpha: c·a + 1 − a)."""
    im = Image.open(path)
    if im.mode == "P":
        im = im.convert("RGBA" if "transparency" in im.info else "RGB")
    if im.mode in ("I;16", "I;16B", "I"):
        a = np.asarray(im).astype(np.float64) / 65535.0
        return np.repeat(a[..., None], 3, axis=2)
    a = np.asarray(im).astype(np.float64) / 255.0
    if a.ndim == 2:
        a = a[..., None]
    colour = a[..., :3] if a.shape[2] >= 3 else np.repeat(a[..., :1], 3, axis=2)
    if a.shape[2] in (2, 4):
        alpha = a[..., -1:]
        colour = colour * alpha + (1.0 - alpha)
    return colour


def pipeline_f64(rgb, imsize, crop=0):
    """GRAF's transforms on float64 HWC RGB in [0, 1]: [imsize, imsize, 3] in [0, 1]."""
    if crop:
        h, w = rgb.shape[:2]
        t, l = center_crop_offset(h, crop), center_crop_offset(w, crop)
        rgb = rgb[t:t + crop, l:l + crop]
    h, w = rgb.shape[:2]
    nw, nh = resize_size(w, h, imsize)
    if (nw, nh) != (w, h):
        rgb = np.einsum("yh,hwc,xw->yxc", pil_bilinear_weights(h, nh), rgb, pil_bilinear_weights(w, nw))
    t, l = center_crop_offset(nh, imsize), center_crop_offset(nw, imsize)
    return rgb[t:t + imsize, l:l + imsize]


def pipeline_pil(path, imsize, crop=0):
    """torchvision's CenterCrop + Resize on the PIL image (uint8 RGB), then the square crop."""
    im = Image.open(path)
    if im.mode in ("RGBA", "LA") or (im.mode == "P" and "transparency" in im.info):
        rgba = im.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        im = Image.alpha_composite(white, rgba)
    im = im.convert("RGB")
    if crop:
        w, h = im.size
        t, l = center_crop_offset(h, crop), center_crop_offset(w, crop)
        im = im.crop((l, t, l + crop, t + crop))
    w, h = im.size
    nw, nh = resize_size(w, h, imsize)
    if (nw, nh) != (w, h):
        im = im.resize((nw, nh), Image.BILINEAR)
    a = np.asarray(im)
    t, l = center_crop_offset(nh, imsize), center_crop_offset(nw, imsize)
    return a[t:t + imsize, l:l + imsize]


# ---------------------------------------------------------------- test data

def write_exr(path, channels):
    """A minimal uncompressed scanline OpenEXR file of float32 channels
    {name: [H, W] array} (the format is simple enough to write here)."""
    names = sorted(channels)
    h, w = channels[names[0]].shape

    def attr(name, kind, value):
        return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value

    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for n in names) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    header = (struct.pack("<ii", 20000630, 2) + attr("channels", "chlist", chlist)
              + attr("compression", "compression", b"\0") + attr("dataWindow", "box2i", box)
              + attr("displayWindow", "box2i", box) + attr("lineOrder", "lineOrder", b"\0")
              + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
              + attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    line_bytes = 4 * w * len(names)
    first = len(header) + 8 * h
    offsets = struct.pack(f"<{h}Q", *[first + y * (8 + line_bytes) for y in range(h)])
    lines = b"".join(struct.pack("<ii", y, line_bytes)
                     + b"".join(channels[n][y].astype("<f4").tobytes() for n in names) for y in range(h))
    with open(path, "wb") as f:
        f.write(header + offsets + lines)


def random_image(rng, h, w, c):
    """Smooth shapes plus pixel noise: both edges and flat areas."""
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([np.sin(xx * rng.uniform(0.05, 0.5) + rng.uniform(0, 6)) *
                     np.cos(yy * rng.uniform(0.05, 0.5) + rng.uniform(0, 6)) for _ in range(c)], -1)
    a = 127.5 + 90 * base + rng.normal(0, 30, (h, w, c))
    return np.clip(np.round(a), 0, 255).astype(np.uint8)


def make_folder(root, rng):
    """Odd sizes, every colour layout, nested folders, hidden and non-image
    entries. Returns {relative path: how the f64 reference decodes it}."""
    spec = {}

    def put(rel, image, how="pil"):
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        image.save(path)
        spec[rel] = how

    put("rgb_37x53.png", Image.fromarray(random_image(rng, 53, 37, 3)))
    put("a/rgba_71x100.png", Image.fromarray(random_image(rng, 100, 71, 4)))
    put("a/b/grey_29x23.png", Image.fromarray(random_image(rng, 23, 29, 1)[..., 0]))
    put("a/b/c/grey_alpha_40x61.png", Image.fromarray(random_image(rng, 61, 40, 2)))
    put("a-b/square_64.png", Image.fromarray(random_image(rng, 64, 64, 3)))
    put("a.png", Image.fromarray(random_image(rng, 13, 20, 3)))
    put("Z/upper_90x90.PNG", Image.fromarray(random_image(rng, 90, 90, 3)))
    g16 = (random_image(rng, 33, 47, 1)[..., 0].astype(np.uint16) * 257 + rng.integers(0, 257, (33, 47))).astype(np.uint16)
    put("grey16_47x33.png", Image.fromarray(g16))
    pal = Image.fromarray(random_image(rng, 45, 31, 3)).convert("P", palette=Image.Palette.ADAPTIVE, colors=64)
    put("palette_31x45.png", pal)
    put("bmp_26x35.bmp", Image.fromarray(random_image(rng, 35, 26, 3)))
    put("tiff_50x38.tif", Image.fromarray(random_image(rng, 38, 50, 3)))
    put("jpeg_44.jpg", Image.fromarray(random_image(rng, 44, 44, 3)), how="decoder")  # square: see reference_input
    # Float EXR: RGB with values outside [0, 1] (clamped), and premultiplied RGBA.
    (root / "exr").mkdir()
    exr = rng.uniform(-0.2, 1.3, (27, 34, 3)).astype(np.float32)
    write_exr(root / "exr/rgb_34x27.exr", {"R": exr[..., 0], "G": exr[..., 1], "B": exr[..., 2]})
    alpha = rng.uniform(0, 1, (30, 30)).astype(np.float32)
    straight = rng.uniform(0, 1, (30, 30, 3)).astype(np.float32)
    write_exr(root / "exr/rgba_30.exr", {"R": straight[..., 0] * alpha, "G": straight[..., 1] * alpha,
                                         "B": straight[..., 2] * alpha, "A": alpha})
    spec["exr/rgb_34x27.exr"] = np.clip(exr.astype(np.float64), 0, 1)
    pm = np.clip((straight * alpha[..., None]).astype(np.float32).astype(np.float64), 0, 1)
    spec["exr/rgba_30.exr"] = np.clip(pm + (1.0 - alpha[..., None].astype(np.float64)), 0, 1)
    # Skipped: hidden files and folders, files of other kinds.
    Image.fromarray(random_image(rng, 8, 8, 3)).save(root / ".hidden.png")
    (root / ".cache").mkdir()
    Image.fromarray(random_image(rng, 8, 8, 3)).save(root / ".cache" / "x.png")
    (root / "a" / "notes.txt").write_text("not an image\n")
    np.save(root / "poses.npy", np.zeros(3))
    return spec


@pytest.fixture
def rng(request):
    seed = fresh_seed()
    request.node.graf_seed = seed
    return np.random.default_rng(seed)


@pytest.fixture
def folder(tmp_path, rng):
    root = tmp_path / "data"
    root.mkdir()
    return root, make_folder(root, rng)


def reference_input(root, rel, how):
    if isinstance(how, np.ndarray):
        return how
    if how == "decoder":
        # JPEG decoders (PIL's bundled libjpeg-turbo, OpenImageIO's system one)
        # may differ by a level: the reference starts from OpenImageIO's decode,
        # which the probe gives at the image's own size (Resize is then the identity).
        w, h = Image.open(root / rel).size
        return decode_through_probe(root / rel, w, h)
    return decode_f64(root / rel)


def decode_through_probe(path, w, h):
    side = min(w, h)
    files, _, _, out = probe(path, side, "read,0", out=str(path.parent.parent / "decoded"))
    img = np.load(os.path.join(out, "0_image.npy")).astype(np.float64) / 255.0
    assert w == h, "decode_through_probe needs a square image"
    return img


# ---------------------------------------------------------------- tests

def test_order_hidden_entries_and_formats(folder):
    root, spec = folder
    files, resident, _, _ = probe(root, 16)
    assert files == sorted(spec, key=lambda s: s.encode()), "dataset order is byte-wise sorted relative paths"
    assert resident == 1
    assert not any(part.startswith(".") for f in files for part in f.split("/"))


@pytest.mark.parametrize("imsize,crop", [(16, 0), (24, 0), (47, 0), (96, 0), (11, 13), (30, 13)])
def test_pipeline_equals_references(folder, imsize, crop):
    root, spec = folder
    files, _, _, out = probe(root, imsize, "images", crop=crop)
    got = np.load(os.path.join(out, "0_images.npy"))
    assert got.shape == (len(files), imsize, imsize, 3) and got.dtype == np.uint8
    for i, rel in enumerate(files):
        ref = pipeline_f64(reference_input(root, rel, spec[rel]), imsize, crop)
        err = np.abs(got[i].astype(np.float64) - 255.0 * ref)
        assert err.max() <= F64_TOL, f"{rel}: max |ours − float64 reference| = {err.max():.4f} levels"
        if isinstance(spec[rel], str) and spec[rel] == "pil" and not rel.startswith("grey16"):
            pil = pipeline_pil(root / rel, imsize, crop).astype(int)
            d = np.abs(got[i].astype(int) - pil)
            assert d.max() <= 1, f"{rel}: max |ours − PIL| = {d.max()} levels"


def test_single_file_and_crop(tmp_path, rng):
    path = tmp_path / "one.png"
    Image.fromarray(random_image(rng, 130, 117, 3)).save(path)
    files, resident, _, out = probe(path, 32, "read,0", crop=108)
    assert files == ["one.png"] and resident == 1
    got = np.load(os.path.join(out, "0_image.npy")).astype(np.float64)
    ref = 255.0 * pipeline_f64(decode_f64(path), 32, 108)
    assert np.abs(got - ref).max() <= F64_TOL


def torch_patches(images, idx, params, K):
    """GRAF's ImgToPatch: grid_sample (bilinear, align_corners, zeros) of images[idx] in [−1, 1]."""
    x = torch.from_numpy(images[idx].astype(np.float64) / 255.0 * 2 - 1).permute(0, 3, 1, 2)
    lin = torch.linspace(-1, 1, K, dtype=torch.float64)
    gy, gx = torch.meshgrid(lin, lin, indexing="ij")
    p = torch.from_numpy(params.astype(np.float64))
    grid = torch.stack([p[:, None, None, 0] * gx + p[:, None, None, 1],
                        p[:, None, None, 0] * gy + p[:, None, None, 2]], -1)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True).numpy()


def test_resident_and_streaming_give_identical_patches(folder, rng, tmp_path):
    root, _ = folder
    imsize, K = 20, 7
    n = len(folder[1])
    per_image = imsize * imsize * 3
    cmds, batches = [], []
    for k in range(4):
        B = int(rng.integers(1, 9))
        idx = rng.integers(0, n, B)
        idx[0] = idx[-1]  # a repeated image in the batch
        params = np.stack([rng.uniform(0.2, 1.0, B), rng.uniform(-0.6, 0.6, B), rng.uniform(-0.6, 0.6, B)],
                          -1).astype(np.float32)
        p = tmp_path / f"params{k}.npy"
        np.save(p, params)
        cmds.append(f"patch,{':'.join(map(str, idx))},{K},{p}")
        batches.append((idx, params))
    runs = {
        "resident": dict(),
        "streaming, cache of 3": dict(max_device=per_image * n - 1, max_host=3 * per_image),
        "streaming, no cache": dict(max_device=1, max_host=0),
        "streaming, all cached": dict(max_device=per_image, max_host=BIG),
    }
    results = {}
    for name, kw in runs.items():
        files, resident, lines, out = probe(root, imsize, "images", *cmds, out=str(tmp_path / name), **kw)
        assert resident == (name == "resident"), name
        views = [int(ln.split()[1]) for ln in lines if ln.startswith("view")]
        assert views == [n if resident else len(b[0]) for b in batches], name
        results[name] = [np.load(os.path.join(out, f"{k + 1}_patch.npy")) for k in range(len(cmds))]
        results[name].append(np.load(os.path.join(out, "0_images.npy")))
    base = results["resident"]
    images = base[-1]
    for k, (idx, params) in enumerate(batches):
        want = torch_patches(images, idx, params, K)
        assert np.abs(base[k] - want).max() <= 1e-5, f"batch {k}: patches differ from grid_sample"
    for name, got in results.items():
        for a, b in zip(got, base):
            assert np.array_equal(a, b), f"{name} differs from the resident dataset"


def test_chairs_in_graf_layout_open(tmp_path):
    out = tmp_path / "chairs"
    r = subprocess.run([_exe("graf-cl"), "dataset", "chairs", "--out", str(out), "--models", "2", "--size", "24",
                        "--layout", "graf"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for path in (out, out / "images"):
        files, resident, _, probe_out = probe(path, 16, "read,5", out=str(tmp_path / "o"))
        assert len(files) == 2 * 62 and resident == 1
        assert files == sorted(files) and all(f.endswith(".png") for f in files)
        got = np.load(os.path.join(probe_out, "0_image.npy")).astype(np.float64)
        ref = 255.0 * pipeline_f64(decode_f64(path / files[5]), 16)
        assert np.abs(got - ref).max() <= F64_TOL


def test_errors_name_the_file_or_folder(tmp_path, rng):
    missing = tmp_path / "nowhere"
    msg = probe(missing, 16, fail=True)
    assert str(missing) in msg and "no such" in msg

    empty = tmp_path / "empty"
    (empty / "sub").mkdir(parents=True)
    (empty / "readme.txt").write_text("x")
    Image.fromarray(random_image(rng, 8, 8, 3)).save(empty / ".hidden.png")
    msg = probe(empty, 16, fail=True)
    assert str(empty) in msg and "no images" in msg

    for name, data in [("truncated.png", None), ("garbage.jpg", b"\xff\xd8\xff" + bytes(rng.integers(0, 256, 300,
                                                                                                     dtype=np.uint8))),
                       ("empty.png", b"")]:
        bad = tmp_path / f"bad_{name}"
        bad.mkdir()
        Image.fromarray(random_image(rng, 20, 20, 3)).save(bad / "good.png")
        if data is None:
            full = (bad / "good.png").read_bytes()
            data = full[:len(full) // 2]
        (bad / name).write_bytes(data)
        msg = probe(bad, 16, fail=True)
        assert str(bad / name) in msg, msg
        # Streaming decodes every file at open too: the same error.
        assert str(bad / name) in probe(bad, 16, max_device=1, max_host=0, fail=True)

    small = tmp_path / "small"
    small.mkdir()
    Image.fromarray(random_image(rng, 120, 200, 3)).save(small / "big.png")
    Image.fromarray(random_image(rng, 100, 150, 3)).save(small / "small.png")
    msg = probe(small, 16, crop=108, fail=True)
    assert str(small / "small.png") in msg and "center_crop 108" in msg

    ok = tmp_path / "ok"
    ok.mkdir()
    for i in range(3):
        Image.fromarray(random_image(rng, 10, 10, 3)).save(ok / f"{i}.png")
    np.save(tmp_path / "p.npy", np.zeros((2, 3), np.float32))
    for kw in (dict(), dict(max_device=1)):
        msg = probe(ok, 8, f"patch,1:3,4,{tmp_path / 'p.npy'}", fail=True, **kw)
        assert "image index 3" in msg and "3 images" in msg, msg
        msg = probe(ok, 8, "read,7", fail=True, **kw)
        assert "image index 7" in msg, msg

    msg = probe(ok, 0, fail=True)
    assert "imsize 0" in msg
