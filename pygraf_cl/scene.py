"""Wrappers of kernels/scene.cl (C: host/src/scene/render.c), scene packing,
a BVH builder, GRAF cameras, and readers of the two dataset layouts that
``graf-cl dataset`` writes.

Scenes are packed exactly as host/include/graf_cl/scene.h documents: items
[n, 20] (boxes, cylinders, triangles), BVH nodes [m, 6] and links [m, 2]
(int32), cameras [v, 20], effect parameters [10]. The C library builds its
own BVH (host/src/scene/bvh.c); this one exists so that Python tests and
tools can build scenes without the C library. Both give valid trees; the
kernel does not depend on which built it.

Readers::

    d = load_aubry("out/chairs64")     # images [N,S,S,3] u8, masks [N,S,S] u8,
                                       # model, model_name, view, elevation, azimuth, distance
    g = load_graf("out/graf64")        # images [N,S,S,3] u8, poses [N,3,4] f32, camera dict
"""
import os
import re
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import pyopencl.array as cla

from .options import BuildOptions
from .program import buffer_and_offset, get_kernel, real, round_up

ITEM_STRIDE = 20
CAM_STRIDE = 20
PARAM_COUNT = 10
BOX, CYLINDER, TRIANGLE = 0, 1, 2
MAX_DEPTH = 48          # as GRAF_SCENE_MAX_DEPTH; the kernel's stack holds 64
WG = 64

# Scene effects (graf_feature names); anything else is not a scene effect.
EFFECTS = ("shading_lambert", "shading_specular", "shadows", "ambient", "antialias",
           "background_colour")
P_INTENSITY, P_AMBIENT, P_SPECULAR, P_SHININESS, P_SHADOW_STRENGTH, P_SHADOW_BIAS, \
    P_SAMPLES, P_BACKGROUND = 0, 1, 2, 3, 4, 5, 6, 7


# --------------------------------------------------------------------- items
def _item(kind, colour, ident):
    r = np.zeros(ITEM_STRIDE)
    r[0] = kind
    r[16:19] = colour
    r[19] = ident
    return r


def box(centre, axes, half, colour=(0.8, 0.8, 0.8)):
    """An oriented box: axes [3,3] rows are its local x, y, z axes in world
    coordinates (orthonormal), half the half sizes along them."""
    r = _item(BOX, colour, 0)
    r[1:4] = centre
    r[4:13] = np.asarray(axes, float).reshape(9)
    r[13:16] = half
    return r


def cylinder(centre, axes, radius, half_height, colour=(0.8, 0.8, 0.8)):
    """A closed cylinder around the local z axis (axes row 2)."""
    r = _item(CYLINDER, colour, 0)
    r[1:4] = centre
    r[4:13] = np.asarray(axes, float).reshape(9)
    r[13:16] = (radius, radius, half_height)
    return r


def triangles(vertices, colour=(0.8, 0.8, 0.8)):
    """vertices [t, 3, 3] → item rows [t, 20]."""
    v = np.asarray(vertices, float).reshape(-1, 9)
    r = np.zeros((len(v), ITEM_STRIDE))
    r[:, 0] = TRIANGLE
    r[:, 1:10] = v
    r[:, 16:19] = colour
    return r


def number(items):
    """Sets each item's id (column 19) to its row index."""
    items = np.array(items, float).reshape(-1, ITEM_STRIDE)
    items[:, 19] = np.arange(len(items))
    return items


def item_bounds(items):
    """Axis-aligned bounds [n, 2, 3] of each item (exact for all three kinds)."""
    items = np.asarray(items, float).reshape(-1, ITEM_STRIDE)
    lo = np.empty((len(items), 3))
    hi = np.empty((len(items), 3))
    kind = items[:, 0]
    tri = kind == TRIANGLE
    v = items[tri, 1:10].reshape(-1, 3, 3)
    lo[tri], hi[tri] = v.min(axis=1), v.max(axis=1)
    solid = ~tri
    R = items[solid, 4:13].reshape(-1, 3, 3)  # rows: local axes in world
    c = items[solid, 1:4]
    h = items[solid, 13:16]
    box_ext = np.abs(R).transpose(0, 2, 1) @ h[:, :, None]  # Σ_k |axis_k| h_k
    a = R[:, 2, :]                                           # cylinder axis
    cyl_ext = np.abs(a) * h[:, 2:3] + h[:, 0:1] * np.sqrt(np.clip(1 - a * a, 0, None))
    ext = np.where((kind[solid] == BOX)[:, None], box_ext[:, :, 0], cyl_ext)
    lo[solid], hi[solid] = c - ext, c + ext
    return np.stack([lo, hi], axis=1)


def build_bvh(items, leaf_size=4):
    """Median-split BVH → (items reordered [n,20], nodes [m,6], links [m,2]
    int32, depth). Node boxes are padded outwards by 2⁻¹⁶ of the scene's
    size so that rounding in the kernel's node test never culls a hit."""
    items = np.asarray(items, float).reshape(-1, ITEM_STRIDE)
    if len(items) == 0:
        return items, np.zeros((0, 6)), np.zeros((0, 2), np.int32), 0
    b = item_bounds(items)
    cen = b.mean(axis=1)
    pad = 2.0 ** -16 * (np.abs(b).max() + (b[:, 1].max(0) - b[:, 0].min(0)).max())
    nodes, links, order = [], [], []
    depth_seen = [0]

    def build(idx, depth):
        me = len(nodes)
        nodes.append(None)
        links.append(None)
        depth_seen[0] = max(depth_seen[0], depth)
        lo, hi = b[idx, 0].min(0) - pad, b[idx, 1].max(0) + pad
        ext = cen[idx].max(0) - cen[idx].min(0)
        if len(idx) <= leaf_size or depth >= MAX_DEPTH - 1 or ext.max() == 0:
            nodes[me], links[me] = np.r_[lo, hi], (len(order), len(idx))
            order.extend(idx.tolist())
            return me
        axis = int(np.argmax(ext))
        idx = idx[np.argsort(cen[idx, axis], kind="stable")]
        mid = len(idx) // 2
        build(idx[:mid], depth + 1)
        right = build(idx[mid:], depth + 1)
        nodes[me], links[me] = np.r_[lo, hi], (right, -1 - axis)
        return me

    build(np.arange(len(items)), 0)
    return (items[order], np.array(nodes), np.array(links, np.int32), depth_seen[0] + 1)


@dataclass
class DeviceScene:
    """A packed scene on the device, in one float dtype."""
    items: cla.Array
    nodes: cla.Array
    links: cla.Array
    n_nodes: int
    depth: int

    @property
    def dtype(self):
        return self.items.dtype


def upload(queue, items, dtype=np.float32, leaf_size=4):
    """Builds the BVH of item rows and copies the scene to the device. Node
    boxes are rounded outwards when stored in float32."""
    it, nodes, links, depth = build_bvh(items, leaf_size)
    dtype = np.dtype(dtype)
    nd = nodes.astype(dtype)
    if dtype != nodes.dtype and len(nodes):
        nd[:, :3] = np.where(nd[:, :3] > nodes[:, :3], np.nextafter(nd[:, :3], -np.inf), nd[:, :3])
        nd[:, 3:] = np.where(nd[:, 3:] < nodes[:, 3:], np.nextafter(nd[:, 3:], np.inf), nd[:, 3:])
    # pyopencl gives empty arrays no buffer: keep one dummy row
    pad = lambda a, w, t: a if len(a) else np.zeros((1, w), t)  # noqa: E731
    return DeviceScene(cla.to_device(queue, pad(it.astype(dtype), ITEM_STRIDE, dtype)),
                       cla.to_device(queue, pad(nd, 6, dtype)),
                       cla.to_device(queue, pad(links, 2, np.int32)), len(nodes), depth)


# ------------------------------------------------------------------- cameras
def look_at(eye, at=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), eps=1e-5):
    """GRAF's look-at (graf/utils.py): c2w [3, 4], columns x, y, z, eye;
    z points from the target to the camera, world up +z, norms guarded."""
    eye, at, up = (np.asarray(v, float) for v in (eye, at, up))
    z = eye - at
    z = z / max(np.linalg.norm(z), eps)
    x = np.cross(up, z)
    x = x / max(np.linalg.norm(x), eps)
    y = np.cross(z, x)
    y = y / max(np.linalg.norm(y), eps)
    return np.stack([x, y, z, eye], axis=1)


def sphere_point(u, v, radius):
    """GRAF's to_sphere: θ = 2πu, φ = arccos(1 − 2v) from +z."""
    theta, phi = 2 * np.pi * u, np.arccos(1 - 2 * v)
    return radius * np.array([np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), np.cos(phi)])


def graf_focal(size, fov_degrees):
    """focal = (W/2) / tan(fov/2), GRAF's intrinsics in pixels."""
    return size / 2 / np.tan(np.radians(fov_degrees) / 2)


def camera(c2w, focal, cx, cy, light=(0.0, 0.0, 1.0), orthographic=False):
    """One camera record [20]. light: unit direction towards the light, world."""
    r = np.zeros(CAM_STRIDE)
    r[0:12] = np.asarray(c2w, float).reshape(12)
    r[12:16] = focal, cx, cy, 1.0 if orthographic else 0.0
    r[16:19] = light
    return r


def params(intensity=1.0, ambient=0.0, specular=0.0, shininess=32.0, shadow_strength=1.0,
           shadow_bias=1e-4, samples=1, background=(0.0, 0.0, 0.0)):
    """The effect parameters [10] (entries of compiled-out effects are unused)."""
    return np.array([intensity, ambient, specular, shininess, shadow_strength, shadow_bias,
                     samples, *background], float)


def aa_offsets(samples):
    """The kernel's sub-pixel pattern (pixels), for references: a rank-1
    lattice whose first sample is the pixel's own position."""
    k = np.arange(samples, dtype=float)
    w = 0.5 + k * 0.6180339887498949
    return np.stack([(k + 0.5) / samples - 0.5, (w - np.floor(w)) - 0.5], axis=1)


# ------------------------------------------------------------------ kernels
def _check(a, name, dtype, shape=None):
    if a.dtype != dtype:
        raise TypeError(f"'{name}' is {a.dtype}, the scene is {dtype}")
    if shape is not None and a.shape != tuple(shape):
        raise ValueError(f"'{name}' has shape {a.shape}, expected {tuple(shape)}")


def _scene_args(scene):
    return [*buffer_and_offset(scene.items, "items"), *buffer_and_offset(scene.nodes, "nodes"),
            *buffer_and_offset(scene.links, "links")]


def scene_intersect(scene, origins, dirs, tmin=0.0, t=None, normal=None, id=None):
    """Nearest hit per ray: origins, dirs [n, 3] → t [n] (+inf: miss),
    normal [n, 3] (facing the ray; 0: miss), id [n] (item id; −1: miss)."""
    dt = scene.dtype
    if origins.ndim != 2 or origins.shape[1] != 3:
        raise ValueError(f"'origins' must be [n, 3], is {origins.shape}")
    n = origins.shape[0]
    _check(origins, "origins", dt)
    _check(dirs, "dirs", dt, (n, 3))
    q = origins.queue
    t = cla.empty(q, (n,), dt) if t is None else t
    normal = cla.empty(q, (n, 3), dt) if normal is None else normal
    id = cla.empty(q, (n,), dt) if id is None else id
    _check(t, "t", dt, (n,))
    _check(normal, "normal", dt, (n, 3))
    _check(id, "id", dt, (n,))
    if n == 0:
        return t, normal, id
    k = get_kernel(q.context, "scene", "scene_intersect", BuildOptions(dtype=dt))
    k(q, (round_up(n, WG),), (WG,), np.uint64(n), np.uint32(scene.n_nodes), *_scene_args(scene),
      real(dt, tmin), *buffer_and_offset(origins, "origins"), *buffer_and_offset(dirs, "dirs"),
      *buffer_and_offset(t, "t"), *buffer_and_offset(normal, "normal"),
      *buffer_and_offset(id, "id"))
    return t, normal, id


def scene_render(scene, cams, par, width, height, features=(), colour=None, mask=None,
                 depth=None):
    """cams [v, 20], par [10] device arrays → colour [v,h,w,3], mask [v,h,w],
    depth [v,h,w], with the given scene effects compiled in."""
    features = frozenset(features)
    unknown = features - set(EFFECTS)
    if unknown:
        raise ValueError(f"features: {sorted(unknown)} are not scene effects {EFFECTS}")
    if width < 1 or height < 1:
        raise ValueError(f"image size {width}x{height} must be at least 1x1")
    dt = scene.dtype
    if cams.ndim != 2 or cams.shape[1] != CAM_STRIDE:
        raise ValueError(f"'cams' must be [v, {CAM_STRIDE}], is {cams.shape}")
    v = cams.shape[0]
    _check(cams, "cams", dt)
    _check(par, "params", dt, (PARAM_COUNT,))
    q = cams.queue
    colour = cla.empty(q, (v, height, width, 3), dt) if colour is None else colour
    mask = cla.empty(q, (v, height, width), dt) if mask is None else mask
    depth = cla.empty(q, (v, height, width), dt) if depth is None else depth
    _check(colour, "colour", dt, (v, height, width, 3))
    _check(mask, "mask", dt, (v, height, width))
    _check(depth, "depth", dt, (v, height, width))
    n = v * width * height
    if n == 0:
        return colour, mask, depth
    k = get_kernel(q.context, "scene", "scene_render", BuildOptions(dtype=dt, features=features))
    k(q, (round_up(n, WG),), (WG,), np.uint32(v), np.uint32(width), np.uint32(height),
      np.uint32(scene.n_nodes), *_scene_args(scene), *buffer_and_offset(cams, "cams"),
      *buffer_and_offset(par, "params"), *buffer_and_offset(colour, "colour"),
      *buffer_and_offset(mask, "mask"), *buffer_and_offset(depth, "depth"))
    return colour, mask, depth


# ------------------------------------------------------------ dataset files
def read_png(path):
    """A non-interlaced 8-bit PNG (grey, grey+alpha, RGB, RGBA) → uint8
    [h, w] or [h, w, c]. Enough for what graf-cl writes; no other library."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos, idat, head = 8, [], None
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            head = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    if head is None:
        raise ValueError(f"{path}: no IHDR chunk")
    w, h, bits, ctype, _, _, interlace = head
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(ctype)
    if bits != 8 or channels is None or interlace:
        raise ValueError(f"{path}: only 8-bit non-interlaced grey/RGB(A) PNGs are supported")
    raw = zlib.decompress(b"".join(idat))
    stride = w * channels
    if len(raw) != h * (stride + 1):
        raise ValueError(f"{path}: image data has {len(raw)} bytes, expected {h * (stride + 1)}")
    out = np.zeros((h, stride), np.uint8)
    prev = np.zeros(stride, np.int32)
    for y in range(h):
        ftype = raw[y * (stride + 1)]
        line = np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1).astype(np.int32)
        if ftype == 0:
            cur = line
        elif ftype == 1:  # Sub: a running sum per channel
            cur = np.cumsum(line.reshape(w, channels), axis=0).reshape(-1) & 255
        elif ftype == 2:
            cur = (line + prev) & 255
        elif ftype in (3, 4):
            cur = _unfilter_slow(line.tolist(), prev.tolist(), channels, ftype)
        else:
            raise ValueError(f"{path}: row {y} has unknown filter {ftype}")
        out[y] = cur
        prev = np.asarray(cur, np.int32)
    return out.reshape(h, w) if channels == 1 else out.reshape(h, w, channels)


def _unfilter_slow(line, prev, bpp, ftype):
    cur = [0] * len(line)
    for i, x in enumerate(line):
        a = cur[i - bpp] if i >= bpp else 0
        b = prev[i]
        if ftype == 3:
            cur[i] = (x + (a + b) // 2) & 255
        else:
            c = prev[i - bpp] if i >= bpp else 0
            p = a + b - c
            pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            cur[i] = (x + pred) & 255
    return np.array(cur, np.int32)


AUBRY_NAME = re.compile(r"^image_(\d{3})_p(\d{3})_t(\d{3})_r(\d{3})\.png$")


def parse_aubry_name(name):
    """'image_001_p020_t011_r250.png' → dict(view=1, elevation=20, azimuth=11,
    distance=250), or None for other names."""
    m = AUBRY_NAME.match(os.path.basename(name))
    if not m:
        return None
    view, p, t, r = (int(g) for g in m.groups())
    return {"view": view, "elevation": p, "azimuth": t, "distance": r}


def aubry_azimuths():
    """The 31 azimuth labels floor(k·360/31)."""
    return [k * 360 // 31 for k in range(31)]


def list_aubry(folder):
    """Every view of an Aubry-layout folder (FOLDER/<model>/renders/...), in
    model-then-view order, as dicts with paths, model index and labels. Model
    indices follow the sorted folder names (the filename→index dictionary)."""
    models = sorted(d for d in os.listdir(folder)
                    if os.path.isdir(os.path.join(folder, d, "renders")))
    rows = []
    for mi, m in enumerate(models):
        renders = os.path.join(folder, m, "renders")
        for name in sorted(os.listdir(renders)):
            meta = parse_aubry_name(name)
            if meta is None:
                continue
            mask = os.path.join(renders, "mask" + name[len("image"):])
            rows.append(dict(meta, model=mi, model_name=m, image=os.path.join(renders, name),
                             mask=mask if os.path.exists(mask) else None))
    return rows


def load_aubry(folder, with_masks=True):
    """Loads an Aubry-layout dataset into arrays (see the module docstring)."""
    rows = list_aubry(folder)
    if not rows:
        raise ValueError(f"{folder}: no image_###_pEEE_tAAA_rDDD.png files found")
    out = {k: np.array([r[k] for r in rows]) for k in
           ("model", "view", "elevation", "azimuth", "distance")}
    out["model_name"] = [r["model_name"] for r in rows]
    out["images"] = np.stack([read_png(r["image"]) for r in rows])
    if with_masks:
        missing = [r["image"] for r in rows if r["mask"] is None]
        if missing:
            raise ValueError(f"{missing[0]}: no mask beside it")
        out["masks"] = np.stack([read_png(r["mask"]) for r in rows])
    return out


def load_graf(folder):
    """Loads a GRAF-layout dataset: images/*.png in sorted order, poses.npy
    [N, 3, 4] float32 c2w in the same order, camera.yaml (fov, size, focal,
    radius, u, v)."""
    names = sorted(n for n in os.listdir(os.path.join(folder, "images")) if n.endswith(".png"))
    poses = np.load(os.path.join(folder, "poses.npy"))
    if len(poses) != len(names):
        raise ValueError(f"{folder}: {len(names)} images but {len(poses)} poses")
    cam = {}
    with open(os.path.join(folder, "camera.yaml")) as f:
        for line in f:
            if ":" in line and not line.lstrip().startswith("#"):
                key, value = line.split(":", 1)
                value = value.split("#")[0].strip()
                try:
                    cam[key.strip()] = [float(x) for x in value.split(",")] if "," in value \
                        else float(value)
                except ValueError:
                    cam[key.strip()] = value
    return {"images": np.stack([read_png(os.path.join(folder, "images", n)) for n in names]),
            "poses": poses, "names": names, "camera": cam}
