"""What an effect of kernels/scene.cl costs when it is compiled out, compiled
in but neutralised, and enabled; plus the default dataset and a big mesh.

    python bench/bench_scene.py [--size 64] [--views 62] [--repeats 7]
                                [--dataset] [--mesh-triangles 50000]

Workload: one procedural chair (seat, 4 cylinder legs, slatted back, arms)
seen from the 62 Aubry views (31 azimuths × 20°/30°) at --size², the work
of one model of `graf-cl dataset chairs`. Base: Lambert shading. For each
effect E the three variants are base−E (compiled out), base+E with E's
neutral parameters (ambient 0, specular 0, shadow strength 0, 1 sample,
background 0) and base+E enabled (the default scene's values). Lambert has
no neutral value on a general scene (the tests use a special one), so its
row compares flat with Lambert. Each figure is the median of --repeats
timed launches after a warm-up; the variants alternate so that all see the
same machine load (the CPU is shared). cpu = process CPU time (all
threads), steadier than wall time on a busy machine. A torch float32
brute-force primary-ray caster (flat mask, same rays) runs in the same
process as a reference point.

--dataset also times `graf-cl dataset chairs` at its defaults (64 models,
64², Aubry layout) and `graf-cl dataset meshes` on one OBJ of
--mesh-triangles triangles (62 views at 128²).
"""
import argparse
import datetime
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np
import pyopencl.array as cla
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
import pygraf_cl.scene as sc  # noqa: E402
from pygraf_cl.program import default_queue  # noqa: E402

ENABLED = dict(intensity=0.75, ambient=0.3, specular=0.3, shininess=32.0, shadow_strength=0.5,
               shadow_bias=1e-4, samples=4, background=(1.0, 1.0, 1.0))
NEUTRAL = {"ambient": dict(ambient=0.0), "shading_specular": dict(specular=0.0),
           "shadows": dict(shadow_strength=0.0), "antialias": dict(samples=1),
           "background_colour": dict(background=(0.0, 0.0, 0.0))}


def chair():
    """A chair in the shape the C generator makes, normalised to radius 1."""
    items, wood, seat = [], (0.55, 0.35, 0.2), (0.7, 0.2, 0.25)
    items.append(sc.box((0, 0, 0.47), np.eye(3), (0.24, 0.25, 0.03), seat))
    for sx in (-1, 1):
        for sy in (-1, 1):
            items.append(sc.cylinder((sx * 0.2, sy * 0.21, 0.22), np.eye(3), 0.022, 0.22, wood))
    for k, y in enumerate(np.linspace(-0.22, 0.22, 5)):
        half = (0.015, 0.025 if k in (0, 4) else 0.012, 0.25)
        items.append(sc.box((-0.22, y, 0.75), np.eye(3), half, wood))
    items.append(sc.box((-0.22, 0, 0.97), np.eye(3), (0.015, 0.22, 0.04), wood))
    for sy in (-1, 1):
        items.append(sc.box((0.0, sy * 0.23, 0.7), np.eye(3), (0.2, 0.025, 0.015), wood))
        items.append(sc.cylinder((0.17, sy * 0.23, 0.6), np.eye(3), 0.018, 0.1, wood))
    items = sc.number(items)
    b = sc.item_bounds(items)
    lo, hi = b[:, 0].min(0), b[:, 1].max(0)
    c, r = (lo + hi) / 2, np.linalg.norm(hi - lo) / 2
    items[:, 1:4] = (items[:, 1:4] - c) / r
    items[:, 13:16] /= r
    return items


def aubry_cameras(size, views, light_camera=(-0.4, 0.6, 0.7), distance=2.5):
    l = np.array(light_camera) / np.linalg.norm(light_camera)
    cams = []
    for k in range(views):
        el = np.radians(20.0 if k % 62 < 31 else 30.0)
        az = np.radians((k % 31) * 360.0 / 31)
        eye = distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        c2w = sc.look_at(eye)
        f = size / 0.9   # the object spans ~0.9 of the z = −1 plane here
        cams.append(sc.camera(c2w, f, size / 2 - 0.5, size / 2 - 0.5, c2w[:, :3] @ l))
    return np.array(cams)


def timed(fn):
    c, t = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def bench_effects(queue, size, views, repeats):
    scene = sc.upload(queue, chair(), np.float32)
    cams = cla.to_device(queue, aubry_cameras(size, views).astype(np.float32))
    out = [cla.empty(queue, s, np.float32) for s in
           ((views, size, size, 3), (views, size, size), (views, size, size))]
    base = {"shading_lambert"}
    variants = {}
    for e in sc.EFFECTS:
        if e == "shading_lambert":
            variants[e] = [("out", set(), ENABLED), ("neutral", None, None), ("on", base, ENABLED)]
        else:
            neutral = dict(ENABLED, **NEUTRAL[e])
            variants[e] = [("out", base, ENABLED), ("neutral", base | {e}, neutral),
                           ("on", base | {e}, ENABLED)]
    runs = []
    for e, vs in variants.items():
        for name, feats, par in vs:
            if feats is None:
                continue
            p = cla.to_device(queue, sc.params(**par).astype(np.float32))

            def go(feats=feats, p=p):
                sc.scene_render(scene, cams, p, size, size, feats, *out)
                queue.finish()
            go()  # build and warm
            runs.append(((e, name), go))
    results = {k: [] for k, _ in runs}
    for _ in range(repeats):
        for k, go in runs:
            results[k].append(timed(go))
    return {k: (float(np.median([w for w, _ in v])) * 1e3, float(np.median([c for _, c in v])) * 1e3)
            for k, v in results.items()}


def torch_mask(items, cams, size):
    """Brute-force float32 primary rays against boxes/cylinders in torch:
    the coverage mask only, as a reference point for the kernel's speed."""
    cams = torch.tensor(cams, dtype=torch.float32)
    j, i = torch.meshgrid(torch.arange(size, dtype=torch.float32),
                          torch.arange(size, dtype=torch.float32), indexing="ij")
    x = (i[None] - cams[:, 13, None, None]) / cams[:, 12, None, None]
    y = -(j[None] - cams[:, 14, None, None]) / cams[:, 12, None, None]
    R = cams[:, :12].reshape(-1, 3, 4)
    d = torch.stack([x, y, -torch.ones_like(x)], -1) @ R[:, None, :, :3].transpose(-1, -2)
    o = R[:, None, None, :, 3].expand_as(d)
    best = torch.full(d.shape[:-1], float("inf"))
    for it in torch.tensor(items, dtype=torch.float32):
        Ri, c, h = it[4:13].reshape(3, 3), it[1:4], it[13:16]
        ol, dl = (o - c) @ Ri.T, d @ Ri.T
        axes = range(3) if it[0] == sc.BOX else (2,)
        tn = torch.full(best.shape, -float("inf"))
        tf = torch.full(best.shape, float("inf"))
        for a in axes:
            t1, t2 = (-h[a] - ol[..., a]) / dl[..., a], (h[a] - ol[..., a]) / dl[..., a]
            tn, tf = torch.maximum(tn, torch.minimum(t1, t2)), torch.minimum(tf, torch.maximum(t1, t2))
        if it[0] == sc.CYLINDER:
            A = dl[..., 0] ** 2 + dl[..., 1] ** 2
            B = ol[..., 0] * dl[..., 0] + ol[..., 1] * dl[..., 1]
            C = ol[..., 0] ** 2 + ol[..., 1] ** 2 - h[0] ** 2
            s = torch.sqrt(torch.clamp(B * B - A * C, min=0))
            ok = B * B - A * C >= 0
            tn = torch.where(ok, torch.maximum(tn, (-B - s) / A), torch.full_like(tn, float("inf")))
            tf = torch.minimum(tf, (-B + s) / A)
        hit = (tn <= tf) & (tn > 0)
        best = torch.where(hit & (tn < best), tn, best)
    return torch.isfinite(best)


def bench_torch(size, views, repeats):
    items, cams = chair(), aubry_cameras(size, views)
    torch_mask(items, cams, size)
    v = [timed(lambda: torch_mask(items, cams, size)) for _ in range(max(3, repeats // 2))]
    return float(np.median([w for w, _ in v])) * 1e3, float(np.median([c for _, c in v])) * 1e3


def run_cli(args):
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    t = time.perf_counter()
    r = subprocess.run(["bash", "-c", 'TIMEFORMAT="%U %S"; time "$0" "$@" 2>/dev/null', exe, *args],
                       capture_output=True, text=True)
    wall = time.perf_counter() - t
    user, system = (float(x) for x in r.stderr.split()[-2:])
    if r.returncode:
        raise RuntimeError(f"graf-cl {' '.join(args)} failed")
    return wall, user + system


def sphere_obj(path, triangles):
    n_lon = int(np.sqrt(triangles / 2)) * 2
    n_lat = max(2, triangles // (2 * n_lon) + 1)
    th, ph = np.linspace(0, np.pi, n_lat + 1), np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    v = [(0, 0, 1)] + [(np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a))
                       for a in th[1:-1] for b in ph] + [(0, 0, -1)]
    f = []
    ring = lambda r, k: 2 + (r * n_lon) + (k % n_lon)  # noqa: E731
    for k in range(n_lon):
        f.append((1, ring(0, k), ring(0, k + 1)))
        f.append((len(v), ring(n_lat - 2, k + 1), ring(n_lat - 2, k)))
    for r in range(n_lat - 2):
        for k in range(n_lon):
            a, b, c, d = ring(r, k), ring(r + 1, k), ring(r + 1, k + 1), ring(r, k + 1)
            f += [(a, b, c), (a, c, d)]
    with open(path, "w") as out:
        out.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v)
        out.writelines(f"f {a} {b} {c}\n" for a, b, c in f)
    return len(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--views", type=int, default=62)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--dataset", action="store_true")
    ap.add_argument("--mesh-triangles", type=int, default=50000)
    a = ap.parse_args()
    queue = default_queue()
    dev = queue.device
    print(f"# bench_scene {datetime.date.today()} · {platform.node()} · {dev.name.strip()} "
          f"({dev.max_compute_units} CUs) · load {os.getloadavg()[0]:.1f} · "
          f"{a.views} views at {a.size}², median of {a.repeats}\n")
    res = bench_effects(queue, a.size, a.views, a.repeats)
    print("| effect | compiled out ms (cpu) | compiled in, neutral ms (cpu) | enabled ms (cpu) |")
    print("|---|---|---|---|")
    fmt = lambda k: f"{res[k][0]:.1f} ({res[k][1]:.1f})" if k in res else "—"  # noqa: E731
    for e in sc.EFFECTS:
        print(f"| {e} | {fmt((e, 'out'))} | {fmt((e, 'neutral'))} | {fmt((e, 'on'))} |")
    tw, tc = bench_torch(a.size, a.views, a.repeats)
    print(f"\ntorch float32 brute force, mask only (flat): {tw:.1f} ms (cpu {tc:.1f}); "
          f"kernel flat (mask, colour, depth): {fmt(('shading_lambert', 'out'))} ms")
    if a.dataset:
        with tempfile.TemporaryDirectory() as tmp:
            w, c = run_cli(["dataset", "chairs", "--out", os.path.join(tmp, "chairs")])
            print(f"\n`graf-cl dataset chairs` (64 models, 64², aubry, 7936 PNGs): wall {w:.1f} s, cpu {c:.1f} s")
            w, c = run_cli(["dataset", "chairs", "--out", os.path.join(tmp, "g"), "--layout", "graf"])
            print(f"`graf-cl dataset chairs --layout graf` (64 models × 62 views, 64²): wall {w:.1f} s, cpu {c:.1f} s")
            meshes = os.path.join(tmp, "meshes")
            os.mkdir(meshes)
            n = sphere_obj(os.path.join(meshes, "sphere.obj"), a.mesh_triangles)
            w, c = run_cli(["dataset", "meshes", "--in", meshes, "--out", os.path.join(tmp, "m"), "--size", "128"])
            print(f"`graf-cl dataset meshes` (one OBJ, {n} triangles, 62 views at 128²): wall {w:.1f} s, cpu {c:.1f} s")


if __name__ == "__main__":
    main()
