"""kernels/scene.cl: ray–item intersections against a float64 numpy
reference, silhouettes against analytic shapes, effect specialisation
(compiled out == compiled in and neutralised, exactly), and the dataset
layouts written by `graf-cl dataset` read back by pygraf_cl.scene."""
import filecmp
import os
import subprocess

import numpy as np
import pyopencl.array as cla
import pytest
import torch

import pygraf_cl.scene as sc
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DTYPES = (np.float32, np.float64)
EPS = {np.dtype(np.float32): float(np.finfo(np.float32).eps),
       np.dtype(np.float64): float(np.finfo(np.float64).eps)}


# ============================================================ numpy reference
# Mirrors the kernel's closed forms in float64 and says, per ray and item,
# when the answer is ill-posed at the kernel's precision:
#  * hit/miss is ambiguous when the item grown by δ·L and shrunk by δ·L
#    disagree (grazing rays, edges, tangents) or when κ > KAPPA_MAX;
#  * the entry face is ambiguous when the three versions pick different
#    faces (only the normal depends on it; t is continuous there);
#  * κ is the condition number of t: 1 for slabs and caps, 1 + |b|/√disc
#    on a cylinder's side, |e1||e2||d|/|det| for a triangle.
# Tolerance on t (absolute, per ray): C·eps·L·κ/|d|, L = |o| + the scene's
# coordinate size. The kernel computes t from o − c (one rounding of size
# eps·L), a 3×3 rotation (≤ 3 more) and one quotient: ≤ 5·eps·L/|d| per
# operand, amplified by κ; C = 64 leaves a factor of ~10 over that count
# (measured worst ratios are below 8 on random rays).
KAPPA_MAX = 1e3
C_TOL = 64.0
DELTA = {np.dtype(np.float32): 1e-4, np.dtype(np.float64): 1e-10}


def _slab(oa, da, ha, ax, tn, tf, fn, ff, ok):
    par = da == 0
    ok &= ~par | ((oa >= -ha) & (oa <= ha))
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-ha - oa) / da, (ha - oa) / da
    f1, f2 = np.full(len(oa), -(ax + 1)), np.full(len(oa), ax + 1)
    sw = t1 > t2
    t1, t2 = np.where(sw, t2, t1), np.where(sw, t1, t2)
    f1, f2 = np.where(sw, f2, f1), np.where(sw, f1, f2)
    up = ~par & (t1 > tn)
    tn, fn = np.where(up, t1, tn), np.where(up, f1, fn)
    up = ~par & (t2 < tf)
    tf, ff = np.where(up, t2, tf), np.where(up, f2, ff)
    return tn, tf, fn, ff, ok


def ref_solid(it, o, d, tmin=0.0, grow=0.0):
    c, R, h = it[1:4], it[4:13].reshape(3, 3), it[13:16] + grow
    ol, dl = (o - c) @ R.T, d @ R.T
    n = len(o)
    tn, tf = np.full(n, -np.inf), np.full(n, np.inf)
    fn, ff = np.zeros(n, int), np.zeros(n, int)
    ok = np.ones(n, bool)
    side_kappa = np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if int(it[0]) == sc.CYLINDER:
            r = h[0]
            a = dl[:, 0] ** 2 + dl[:, 1] ** 2
            cc = ol[:, 0] ** 2 + ol[:, 1] ** 2 - r * r
            b = ol[:, 0] * dl[:, 0] + ol[:, 1] * dl[:, 1]
            disc = b * b - a * cc
            par = a == 0
            ok &= np.where(par, cc <= 0, disc >= 0)
            s = np.sqrt(np.maximum(disc, 0))
            q = -(b + np.copysign(s, b))
            t1, t2 = np.where(q == 0, 0.0, q / a), np.where(q == 0, 0.0, cc / q)
            t1, t2 = np.minimum(t1, t2), np.maximum(t1, t2)
            use = ~par & ok
            up = use & (t1 > tn)
            tn, fn = np.where(up, t1, tn), np.where(up, 4, fn)
            up = use & (t2 < tf)
            tf, ff = np.where(up, t2, tf), np.where(up, 4, ff)
            side_kappa = 1 + np.abs(b) / np.maximum(s, 1e-300)
            tn, tf, fn, ff, ok = _slab(ol[:, 2], dl[:, 2], h[2], 2, tn, tf, fn, ff, ok)
        else:
            for ax in range(3):
                tn, tf, fn, ff, ok = _slab(ol[:, ax], dl[:, ax], h[ax], ax, tn, tf, fn, ff, ok)
        ok &= tn <= tf
        front = tn > tmin
        t = np.where(front, tn, tf)
        face = np.where(front, fn, ff)
        ok &= (front | (tf > tmin)) & (face != 0) & np.isfinite(t)
        p = ol + t[:, None] * dl
        nl = np.zeros((n, 3))
        for ax in range(3):
            nl[:, ax] = np.where(np.abs(face) == ax + 1, np.sign(face), 0.0)
        side = face == 4
        rad = np.hypot(p[:, 0], p[:, 1])
        nl[side, 0] = p[side, 0] / rad[side]
        nl[side, 1] = p[side, 1] / rad[side]
    kappa = np.where(side, side_kappa, 1.0)
    return ok, np.where(ok, t, np.inf), nl @ R, face, kappa


def ref_triangle(it, o, d, tmin=0.0, grow=0.0):
    v = it[1:10].reshape(3, 3)
    if grow:
        cen = v.mean(axis=0)
        v = cen + (v - cen) * (1 + grow / max(np.linalg.norm(v - cen, axis=1).max(), 1e-300))
    v0, e1, e2 = v[0], v[1] - v[0], v[2] - v[0]
    pv = np.cross(d, e2)
    det = pv @ e1
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = 1 / det
        tv = o - v0
        u = np.sum(tv * pv, axis=1) * inv
        qv = np.cross(tv, e1)
        w = np.sum(d * qv, axis=1) * inv
        t = (qv @ e2) * inv
        ok = (det != 0) & (u >= 0) & (u <= 1) & (w >= 0) & (u + w <= 1) & (t > tmin) & np.isfinite(t)
        nrm = np.cross(e1, e2)
        nrm = nrm / np.linalg.norm(nrm)
        kappa = (np.linalg.norm(e1) * np.linalg.norm(e2) * np.linalg.norm(d, axis=1)
                 / np.maximum(np.abs(det), 1e-300))
    return ok, np.where(ok, t, np.inf), np.tile(nrm, (len(o), 1)), np.zeros(len(o), int), kappa


def ref_trace(items, o, d, dtype, tmin=0.0):
    """Nearest hits of all rays against all items (brute force) with the
    ambiguity bookkeeping described above."""
    eps, delta = EPS[np.dtype(dtype)], DELTA[np.dtype(dtype)]
    n, m = len(o), len(items)
    size = np.abs(items[:, 1:16]).max() * 2
    L = np.linalg.norm(o, axis=1) + size
    dn = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    T, TG = np.full((n, m), np.inf), np.full((n, m), np.inf)
    amb, face_amb = np.zeros((n, m), bool), np.zeros((n, m), bool)
    kap, normals = np.ones((n, m)), np.zeros((n, m, 3))
    for k, it in enumerate(items):
        f = ref_triangle if int(it[0]) == sc.TRIANGLE else ref_solid
        h0, t0, n0, f0, k0 = f(it, o, d, tmin)
        hg, tg, _, fg, _ = f(it, o, d, tmin, delta * L.max())
        hs, _, _, fs, _ = f(it, o, d, tmin, -delta * L.max())
        T[:, k], TG[:, k], normals[:, k], kap[:, k] = t0, tg, n0, k0
        # an ill-conditioned triangle (ray nearly in its plane) is ambiguous
        # hit or not; a cylinder's κ only means something where it is hit
        tri = int(it[0]) == sc.TRIANGLE
        amb[:, k] = (hg != hs) | ((tri | h0) & (k0 > KAPPA_MAX))
        face_amb[:, k] = h0 & ((f0 != fg) | (f0 != fs))
    tol_item = C_TOL * eps * L[:, None] * np.minimum(kap, KAPPA_MAX) / dn[:, None]
    rows = np.arange(n)
    best = np.argmin(T, axis=1)
    t = T[rows, best]
    hit = np.isfinite(t)
    ident = np.where(hit, items[best, 19], -1.0)
    normal = np.where(hit[:, None], normals[rows, best], 0.0)
    normal = np.where((np.sum(normal * d, axis=1) > 0)[:, None], -normal, normal)
    tol = np.where(hit, tol_item[rows, best], 0.0)
    reach = np.where(amb, np.minimum(TG, T) - tol_item, np.inf).min(axis=1)
    others = T.copy()
    others[rows, best] = np.inf
    second = others.min(axis=1)
    clean = (np.isinf(reach) | (reach > t + tol)) & ~(hit & (second <= t + 2 * tol))
    normal_ok = clean & ~(hit & face_amb[rows, best])
    return dict(t=t, id=ident, normal=normal, tol=tol, clean=clean, normal_ok=normal_ok, T=T,
                TG=TG, amb=amb, tol_item=tol_item)


# ================================================================ scene making
def rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def random_items(rng, boxes=6, cylinders=6, tris=12, aligned=2):
    items = []
    for k in range(boxes + cylinders):
        R = np.eye(3) if k % 6 < aligned else rotation(rng)
        c = rng.uniform(-3, 3, 3)
        if k < boxes:
            items.append(sc.box(c, R, rng.uniform(0.1, 1.0, 3), rng.uniform(0, 1, 3)))
        else:
            items.append(sc.cylinder(c, R, rng.uniform(0.1, 0.8), rng.uniform(0.1, 1.0),
                                     rng.uniform(0, 1, 3)))
    for _ in range(tris):
        c = rng.uniform(-3, 3, 3)
        items.extend(sc.triangles([c + rng.uniform(-1, 1, (3, 3))], rng.uniform(0, 1, 3)))
    return sc.number(items)


def rounded(items, dtype):
    """What the kernel sees: item rows rounded to dtype (ids stay exact)."""
    return items.astype(dtype).astype(np.float64)


def random_rays(rng, items, n):
    """Origins around the scene; a mix of random directions, rays aimed at
    items, axis-parallel rays (two exact zeros) and rays with one zero."""
    o = rng.uniform(-7, 7, (n, 3))
    d = rng.standard_normal((n, 3))
    kind = rng.integers(0, 4, n)
    targets = items[rng.integers(0, len(items), n), 1:4] + rng.uniform(-0.5, 0.5, (n, 3))
    aimed = kind == 1
    d[aimed] = targets[aimed] - o[aimed]
    axis = kind == 2
    ax = rng.integers(0, 3, n)
    d[axis] = 0
    d[axis, ax[axis]] = rng.choice([-1.0, 1.0], axis.sum())
    # axis-parallel rays from points near the items so that many hit
    o[axis] = targets[axis]
    o[axis, ax[axis]] = -8 * d[axis, ax[axis]]
    one = kind == 3
    d[one, ax[one]] = 0
    return o, d


def grazing_rays(rng, items):
    """Rays tangent to cylinders, skimming box faces and along their edges,
    through triangle edges and vertices, and in triangle planes."""
    o, d = [], []
    for it in items:
        kind = int(it[0])
        if kind == sc.TRIANGLE:
            v = it[1:10].reshape(3, 3)
            nrm = np.cross(v[1] - v[0], v[2] - v[0])
            for a, b in ((0, 1), (1, 2), (2, 0)):
                p = v[a] + rng.uniform(0, 1) * (v[b] - v[a])
                dd = rng.standard_normal(3)
                o.append(p - 6 * dd); d.append(dd)                  # through an edge
                dd = np.cross(nrm, rng.standard_normal(3))
                o.append(p - 6 * dd); d.append(dd)                  # in the plane
            o.append(v[0] - 5 * nrm); d.append(nrm)                 # through a vertex
            continue
        c, R, h = it[1:4], it[4:13].reshape(3, 3), it[13:16]
        if kind == sc.CYLINDER:
            for _ in range(4):
                phi = rng.uniform(0, 2 * np.pi)
                radial = np.array([np.cos(phi), np.sin(phi), 0.0])
                tangent = np.array([-np.sin(phi), np.cos(phi), rng.uniform(-1, 1)])
                p = c + (h[0] * radial + np.array([0, 0, rng.uniform(-h[2], h[2])])) @ R
                dd = tangent @ R
                o.append(p - 5 * dd); d.append(dd)                  # tangent to the side
            p = c + (np.array([h[0], 0, h[2]])) @ R
            dd = np.array([0.0, 1.0, 0.0]) @ R
            o.append(p - 5 * dd); d.append(dd)                      # along the cap's rim
        else:
            for ax in range(3):
                e = np.zeros(3)
                e[ax] = h[ax]
                other = [a for a in range(3) if a != ax]
                dl = np.zeros(3)
                dl[other[0]] = 1.0
                p = c + (e + np.array([0, 0, 0])) @ R
                o.append(p - 5 * (dl @ R)); d.append(dl @ R)        # in a face plane
                corner = e.copy()
                corner[other[1]] = h[other[1]]
                o.append(c + (corner - 5 * dl) @ R); d.append(dl @ R)  # along an edge
    return np.array(o), np.array(d)


# ======================================================== intersection tests
def run_intersect(oracle, items, o, d, dtype, subset="clean"):
    """Runs scene_intersect under the oracle (offsets, guard bands, poison)
    on the rays the reference can judge, then checks per-ray tolerances."""
    dtype = np.dtype(dtype)
    scene = sc.upload(oracle.queue, items, dtype)
    o = o.astype(dtype).astype(np.float64)
    d = d.astype(dtype).astype(np.float64)
    ref = ref_trace(rounded(items, dtype), o, d, dtype)
    keep = ref["clean"] if subset == "clean" else np.ones(len(o), bool)
    o, d = o[keep], d[keep]
    ref = {k: v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape else v
           for k, v in ref.items()}
    n = len(o)
    if n == 0:
        return ref, None
    got = {}

    def run(origins, dirs, t, normal, id):
        sc.scene_intersect(scene, origins, dirs, 0.0, t, normal, id)
        got.update(t=t, normal=normal, id=id)

    def reference(origins, dirs):
        nt = np.where(ref["normal_ok"][:, None], ref["normal"], 0.0)
        return {"t": torch.from_numpy(ref["t"]), "id": torch.from_numpy(ref["id"]),
                "normal": torch.from_numpy(nt)}

    tol_t = float(ref["tol"].max())
    if subset == "clean":
        # Normals are compared per ray in check_clean (face-ambiguous rays
        # excluded); here the harness checks their guards, poison and finiteness.
        oracle.check(run, reference, {"origins": o, "dirs": d},
                     {"t": (n,), "normal": (n, 3), "id": (n,)}, dtype=dtype,
                     tol={"t": (0.0, tol_t), "id": (0.0, 0.0), "normal": (0.0, np.inf)})
    else:
        q = oracle.queue
        run(cla.to_device(q, o.astype(dtype)), cla.to_device(q, d.astype(dtype)),
            cla.empty(q, (n,), dtype), cla.empty(q, (n, 3), dtype), cla.empty(q, (n,), dtype))
    out = {k: v.get().astype(np.float64) for k, v in got.items()}
    return ref, out


def check_clean(ref, out, dtype):
    assert np.array_equal(out["id"], ref["id"])
    hit = ref["id"] >= 0
    err = np.abs(out["t"][hit] - ref["t"][hit])
    assert np.all(err <= ref["tol"][hit]), f"t off by {err.max():.3e}"
    # Normal error: a box face or cap normal is a rotation row (≈ eps); a
    # side normal comes from the hit point, off by the t error over r; a
    # triangle's from a cross product (eps·κ). Bound: C·eps·(1 + κ·L/r).
    ok = ref["normal_ok"] & hit
    nerr = np.abs(out["normal"][ok] - ref["normal"][ok]).max(axis=1)
    bound = 10 * ref["tol"][ok] + C_TOL * EPS[np.dtype(dtype)] * 10
    assert np.all(nerr <= bound), f"normal off by {nerr.max():.3e}"


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("n", (1, 7, 33, 1001))
def test_intersect_random_rays(oracle, n, dtype):
    items = random_items(oracle.rng)
    o, d = random_rays(oracle.rng, items, max(n * 2, 16))
    ref, out = run_intersect(oracle, items, o, d, dtype)
    # Not vacuous: most random rays are judged, and many of them hit.
    assert ref["clean"].size >= min(n, 8)
    if out is not None:
        check_clean(ref, out, dtype)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_intersect_judged_rays_are_most(oracle, dtype):
    """The ambiguity filter leaves almost every random ray judged, and the
    judged ones include hits of every kind and axis-parallel rays."""
    items = random_items(oracle.rng)
    o, d = random_rays(oracle.rng, items, 4000)
    o = o.astype(dtype).astype(np.float64)
    d = d.astype(dtype).astype(np.float64)
    ref = ref_trace(rounded(items, dtype), o, d, dtype)
    assert ref["clean"].mean() > 0.97
    hit_kinds = set(items[ref["id"][ref["clean"] & (ref["id"] >= 0)].astype(int), 0].astype(int))
    assert hit_kinds == {sc.BOX, sc.CYLINDER, sc.TRIANGLE}
    axis_parallel = (d == 0).sum(axis=1) == 2
    assert (ref["clean"] & axis_parallel & (ref["id"] >= 0)).sum() > 50


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_intersect_grazing_rays_stay_finite(oracle, dtype):
    """Grazing rays may go either way, but must never give NaN, must give a
    consistent miss (t = +inf, id −1, normal 0) or hit, and a hit must be
    one the reference allows (that item hit within tolerance, or
    ambiguous), with a unit normal facing the ray."""
    dtype = np.dtype(dtype)
    items = random_items(oracle.rng, boxes=4, cylinders=4, tris=6)
    o, d = grazing_rays(oracle.rng, rounded(items, dtype))
    ref, out = run_intersect(oracle, items, o, d, dtype, subset="all")
    o = o.astype(dtype).astype(np.float64)
    d = d.astype(dtype).astype(np.float64)
    assert not np.isnan(out["t"]).any() and not np.isnan(out["normal"]).any()
    miss = out["id"] < 0
    assert np.all(np.isposinf(out["t"][miss])) and np.all(out["normal"][miss] == 0)
    assert np.all(out["id"][miss] == -1)
    hit = ~miss
    assert np.all(np.isfinite(out["t"][hit]) & (out["t"][hit] > 0))
    assert np.allclose(np.linalg.norm(out["normal"][hit], axis=1), 1, atol=1e-5)
    assert np.all(np.sum(out["normal"][hit] * d[hit], axis=1) <= 1e-6 * np.linalg.norm(d[hit], axis=1))
    rows = np.flatnonzero(hit)
    k = out["id"][hit].astype(int)
    allowed = (ref["amb"][rows, k] |
               (np.abs(out["t"][hit] - ref["T"][rows, k]) <= ref["tol_item"][rows, k]))
    assert allowed.all(), f"{(~allowed).sum()} grazing hits the reference rules out"
    # a miss is only allowed where every item the reference hits is ambiguous
    hits_ref = np.isfinite(ref["T"][miss]) & ~ref["amb"][miss]
    assert not hits_ref.any(), f"{hits_ref.any(axis=1).sum()} clear hits missed"
    # and the set is really grazing: a good share is ambiguous
    assert ref["amb"].any(axis=1).mean() > 0.3


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_intersect_many_triangles_bvh(oracle, dtype):
    """A deep BVH over a triangle soup and a tessellated sphere: the
    traversal finds the same nearest hits as brute force."""
    rng = oracle.rng
    soup = rng.uniform(-3, 3, (600, 1, 3)) + rng.uniform(-0.3, 0.3, (600, 3, 3))
    items = sc.number(np.concatenate([sc.triangles(soup), sc.triangles(sphere_mesh(8, 12, 1.5))]))
    o = rng.uniform(-6, 6, (300, 3))
    d = rng.uniform(-2, 2, (300, 3)) - o
    ref, out = run_intersect(oracle, items, o, d, dtype)
    assert ref["clean"].mean() > 0.9 and (ref["id"] >= 0).mean() > 0.5
    check_clean(ref, out, dtype)


def test_bvh_equals_one_leaf(queue):
    """Leaf size 1 (deepest tree) and a single leaf (brute force) give the
    same bits for t everywhere (each item's t is computed identically)."""
    rng = np.random.default_rng(1)
    items = random_items(rng, boxes=30, cylinders=30, tris=200)
    o, d = random_rays(rng, items, 2000)
    o32, d32 = (cla.to_device(queue, a.astype(np.float32)) for a in (o, d))
    deep = sc.upload(queue, items, np.float32, leaf_size=1)
    flat = sc.upload(queue, items, np.float32, leaf_size=len(items))
    assert deep.depth > 6 and flat.n_nodes == 1
    t1, n1, i1 = (a.get() for a in sc.scene_intersect(deep, o32, d32))
    t2, n2, i2 = (a.get() for a in sc.scene_intersect(flat, o32, d32))
    assert np.array_equal(t1, t2)
    assert np.array_equal(i1, i2)
    assert np.array_equal(n1, n2)


def test_intersect_empty_scene_and_zero_direction(queue):
    o = cla.to_device(queue, np.array([[0, 0, 5.0], [0, 0, 5.0]], np.float32))
    d = cla.to_device(queue, np.array([[0, 0, -1.0], [0, 0, 0.0]], np.float32))
    empty = sc.upload(queue, np.zeros((0, sc.ITEM_STRIDE)))
    t, n, i = (a.get() for a in sc.scene_intersect(empty, o, d))
    assert np.all(np.isposinf(t)) and np.all(i == -1) and np.all(n == 0)
    one = sc.upload(queue, sc.number([sc.box((0, 0, 0), np.eye(3), (1, 1, 1))]))
    t, n, i = (a.get() for a in sc.scene_intersect(one, o, d))
    assert t[0] == 4.0 and i[0] == 0 and np.array_equal(n[0], [0, 0, 1])
    assert np.isposinf(t[1]) and i[1] == -1   # a zero direction hits nothing


def test_intersect_bad_arguments(queue):
    s = sc.upload(queue, sc.number([sc.box((0, 0, 0), np.eye(3), (1, 1, 1))]))
    o = cla.zeros(queue, (4, 3), np.float32)
    with pytest.raises(ValueError, match="'dirs'"):
        sc.scene_intersect(s, o, cla.zeros(queue, (5, 3), np.float32))
    with pytest.raises(TypeError, match="'origins'"):
        sc.scene_intersect(s, cla.zeros(queue, (4, 3), np.float64), o)
    with pytest.raises(ValueError, match="not scene effects"):
        sc.scene_render(s, cla.zeros(queue, (1, 20), np.float32),
                        cla.zeros(queue, (10,), np.float32), 4, 4, features={"density_noise"})
    with pytest.raises(ValueError, match="at least 1x1"):
        sc.scene_render(s, cla.zeros(queue, (1, 20), np.float32),
                        cla.zeros(queue, (10,), np.float32), 0, 4)


def sphere_mesh(n_lat, n_lon, r):
    """A UV sphere's triangles [t, 3, 3]."""
    tris = []
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)
    P = lambda a, b: r * np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)])  # noqa: E731
    for i in range(n_lat):
        for j in range(n_lon):
            a, b, c, e = P(th[i], ph[j]), P(th[i + 1], ph[j]), P(th[i + 1], ph[j + 1]), P(th[i], ph[j + 1])
            if i > 0:
                tris.append([a, b, e])
            if i < n_lat - 1:
                tris.append([b, c, e])
    return np.array(tris)


# ============================================================ render helpers
DOWN = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])  # camera axes = world axes: looks down −z


def down_camera(eye, focal, cx, cy, light=(0.0, 0.0, 1.0), orthographic=True):
    c2w = np.concatenate([DOWN, np.asarray(eye, float)[:, None]], axis=1)
    return sc.camera(c2w, focal, cx, cy, light, orthographic)


def render(queue, items, cams, par, w, h, features=(), dtype=np.float32, leaf_size=4):
    scene = sc.upload(queue, items, dtype, leaf_size)
    c = cla.to_device(queue, np.atleast_2d(cams).astype(dtype))
    p = cla.to_device(queue, np.asarray(par).astype(dtype))
    colour, mask, depth = sc.scene_render(scene, c, p, w, h, features)
    return colour.get().astype(np.float64), mask.get().astype(np.float64), depth.get().astype(np.float64)


def pixel_grid(w, h, offsets=((0.0, 0.0),)):
    """Sample positions (px, py) [s, h, w] for each lattice offset."""
    j, i = np.mgrid[0:h, 0:w].astype(float)
    off = np.asarray(offsets)
    return i[None] + off[:, 0, None, None], j[None] + off[:, 1, None, None]


def star_discrepancy_1d(x):
    """Exact star discrepancy of points in [0, 1)."""
    x = np.sort(np.asarray(x))
    n = len(x)
    k = np.arange(1, n + 1)
    return float(max(np.max(k / n - x), np.max(x - (k - 1) / n)))


# ========================================================== silhouette tests
@pytest.mark.parametrize("shape", ("box", "rotated_box", "mesh_box"))
@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_box_silhouette_orthographic(queue, shape, dtype):
    """A box seen straight down by an orthographic camera covers exactly the
    pixels whose sample lies in its rectangle; depth is eye height − top."""
    w, h, f, cx, cy = 33, 27, 10.0, 16.0, 13.0
    centre, half, ang = np.array([0.13, -0.07, 0.0]), np.array([0.61, 0.37, 0.2]), 0.0
    if shape == "rotated_box":
        ang = 0.3
    Rz = np.array([[np.cos(ang), np.sin(ang), 0], [-np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    if shape == "mesh_box":
        items = sc.number(sc.triangles(box_mesh(centre, half), (0.3, 0.6, 0.9)))
    else:
        items = sc.number([sc.box(centre, Rz, half, (0.3, 0.6, 0.9))])
    eye = (0.0, 0.0, 10.0)
    cam = down_camera(eye, f, cx, cy)
    bg = (1.0, 0.5, 0.25)
    colour, mask, depth = render(queue, items, cam, sc.params(background=bg), w, h,
                                 {"background_colour"}, dtype)
    px, py = pixel_grid(w, h)
    x, y = (px[0] - cx) / f + eye[0] - centre[0], -(py[0] - cy) / f + eye[1] - centre[1]
    q = np.stack([x, y], -1) @ Rz[:2, :2].T   # rows of Rz are the local axes
    margin = np.minimum(half[0] - np.abs(q[..., 0]), half[1] - np.abs(q[..., 1]))
    inside, sure = margin >= 0, np.abs(margin) > 1e-4
    assert sure.mean() > 0.9 and inside.sum() > 50
    assert np.array_equal(mask[0][sure], inside[sure].astype(float))
    hit = mask[0] == 1
    assert np.allclose(depth[0][hit], 10.0 - half[2], rtol=4 * EPS[np.dtype(dtype)], atol=0)
    assert np.all(depth[0][~hit] == 0)
    assert np.allclose(colour[0][hit], np.array([0.3, 0.6, 0.9]).astype(dtype), rtol=0, atol=0)
    assert np.array_equal(colour[0][~hit], np.tile(np.array(bg).astype(dtype), ((~hit).sum(), 1)))


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
@pytest.mark.parametrize("views,w,h", [(1, 1, 1), (3, 7, 3), (2, 33, 5)])
def test_render_under_oracle(oracle, views, w, h, dtype):
    """scene_render through the harness: cams and params placed at offsets
    and left untouched, outputs poisoned and guarded, odd sizes. Scene: a
    box seen straight down orthographically, its edges halfway between
    pixel samples; reference: the analytic rectangle, flat colour, depth =
    eye height − top."""
    rng = oracle.rng
    half = np.array([1.5, 0.5, 0.25]) / 4.0           # edges at ±1.5, ±0.5 px from the centre
    albedo, bg = (0.25, 0.5, 0.75), (0.9, 0.8, 0.7)
    scene = sc.upload(oracle.queue, sc.number([sc.box((0, 0, 0), np.eye(3), half, albedo)]), dtype)
    eyes = [(rng.integers(-3, 4) / 4.0, rng.integers(-3, 4) / 4.0, rng.uniform(3, 9)) for _ in range(views)]
    cams = np.array([down_camera(e, 4.0, (w - 1) / 2, (h - 1) / 2) for e in eyes])
    par = sc.params(background=bg)

    def run(cams, params, colour, mask, depth):
        sc.scene_render(scene, cams, params, w, h, {"background_colour"}, colour, mask, depth)

    def reference(cams, params):
        j, i = np.mgrid[0:h, 0:w]
        x = (i - (w - 1) / 2) / 4.0
        y = -(j - (h - 1) / 2) / 4.0
        out = {"colour": [], "mask": [], "depth": []}
        bg_seen = params.numpy()[sc.P_BACKGROUND:]          # as rounded to dtype
        albedo_seen = np.array(albedo).astype(dtype).astype(np.float64)
        for c in cams.numpy():
            e = c[[3, 7, 11]]
            inside = (np.abs(x + e[0]) <= half[0]) & (np.abs(y + e[1]) <= half[1])
            out["mask"].append(inside.astype(float))
            out["depth"].append(np.where(inside, e[2] - half[2], 0.0))
            out["colour"].append(np.where(inside[..., None], albedo_seen, bg_seen))
        return {k: torch.from_numpy(np.array(v)) for k, v in out.items()}

    # depth = (top − eye)/(−1) in the item frame: one subtraction, one division
    oracle.check(run, reference, {"cams": cams, "params": par},
                 {"colour": (views, h, w, 3), "mask": (views, h, w), "depth": (views, h, w)},
                 dtype=dtype, tol={"colour": (0.0, 0.0), "mask": (0.0, 0.0),
                                   "depth": (4 * EPS[np.dtype(dtype)], 0.0)})


@pytest.mark.parametrize("samples", (4, 16, 64))
def test_box_coverage_antialiased(queue, samples):
    """With antialiasing, coverage is the fraction of the kernel's lattice
    samples inside the rectangle (exactly, away from the edges), and the
    covered area matches the analytic area within the bound the lattice's
    1-D discrepancy gives (an axis-parallel edge through a pixel errs by at
    most D*, a corner pixel by 2·D*)."""
    w, h, f, cx, cy = 41, 37, 12.0, 20.3, 18.1
    centre, half = np.array([0.21, -0.13, 0.0]), np.array([1.07, 0.83, 0.3])
    items = sc.number([sc.box(centre, np.eye(3), half)])
    off = sc.aa_offsets(samples)
    colour, mask, _ = render(queue, items, down_camera((0, 0, 5.0), f, cx, cy),
                             sc.params(samples=samples), w, h, {"antialias"})
    px, py = pixel_grid(w, h, off)
    x, y = (px - cx) / f - centre[0], -(py - cy) / f - centre[1]
    margin = np.minimum(half[0] - np.abs(x), half[1] - np.abs(y))
    want = (margin >= 0).mean(axis=0)
    sure = (np.abs(margin) > 1e-4).all(axis=0)
    assert sure.mean() > 0.9
    assert np.array_equal(mask[0][sure], want[sure])
    d = max(star_discrepancy_1d(off[:, 0] + 0.5), star_discrepancy_1d(off[:, 1] + 0.5))
    partial = (want > 0) & (want < 1)
    bound = (partial.sum() + 4) * 2 * d
    area = mask[0].sum() / f ** 2
    assert abs(mask[0].sum() - 4 * half[0] * half[1] * f ** 2) <= bound, (area, bound)


@pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: np.dtype(d).name)
def test_cylinder_end_on_perspective(queue, dtype):
    """A cylinder seen along its axis by a pinhole camera: the silhouette is
    its near cap, a disk of radius r·f/(D − hh) pixels, at depth D − hh;
    with antialiasing each pixel's coverage is the fraction of samples whose
    ray meets that disk."""
    w, h, f, cx, cy = 31, 29, 20.0, 15.4, 14.2
    r, hh, D = 0.9, 0.5, 4.0
    items = sc.number([sc.cylinder((0, 0, 0), np.eye(3), r, hh, (0.5, 0.5, 0.5))])
    for samples in (1, 16):
        feats = {"antialias"} if samples > 1 else set()
        off = sc.aa_offsets(samples)
        _, mask, depth = render(queue, items, down_camera((0, 0, D), f, cx, cy, orthographic=False),
                                sc.params(samples=samples), w, h, feats, dtype)
        px, py = pixel_grid(w, h, off)
        rho = np.hypot((px - cx) / f, (py - cy) / f) * (D - hh)
        want = (rho <= r).mean(axis=0)
        sure = (np.abs(rho - r) > 1e-4).all(axis=0)
        assert sure.mean() > 0.9 and want.sum() > 60
        assert np.array_equal(mask[0][sure], want[sure])
        hit = mask[0] > 0
        assert np.allclose(depth[0][hit], D - hh, rtol=8 * EPS[np.dtype(dtype)], atol=0)


def box_mesh(centre, half):
    """The 12 triangles of an axis-aligned box."""
    c = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    v = centre + c * half
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return np.array([[v[a], v[b], v[c_]] for a, b, c_, d in quads for (a, b, c_) in
                     ((a, b, c_), (a, c_, d))])


# ============================================================ effect formulas
def test_effect_formulas(queue):
    """Each enabled effect computes its documented formula on a surface with
    a known normal: the top face of a box, n = +z, light at angle a."""
    a, I, amb, ks, sh = 0.6, 0.9, 0.15, 0.4, 12.0
    l = np.array([np.sin(a), 0.0, np.cos(a)])
    albedo = np.array([0.5, 0.25, 0.75])
    items = sc.number([sc.box((0, 0, 0), np.eye(3), (2, 2, 0.1), albedo)])
    cam = down_camera((0, 0, 5.0), 4.0, 4.0, 4.0, light=l)
    par = sc.params(intensity=I, ambient=amb, specular=ks, shininess=sh)
    cases = {
        (): albedo,
        ("shading_lambert",): albedo * I * np.cos(a),
        ("shading_lambert", "ambient"): albedo * (I * np.cos(a) + amb),
        ("ambient",): np.minimum(albedo * (1 + amb), 1),
        ("shading_lambert", "shading_specular"): albedo * I * np.cos(a) + ks * np.cos(a / 2) ** sh,
    }
    for feats, want in cases.items():
        colour, mask, _ = render(queue, items, cam, par, 8, 8, set(feats), np.float64)
        assert np.all(mask == 1)
        assert np.allclose(colour[0].reshape(-1, 3), want, rtol=1e-12, atol=1e-13), feats


def test_shadow_region(queue):
    """A box floating over a floor, light tilted by 45° in x: floor points
    whose shadow ray meets the box are darkened by the strength, exactly in
    the analytic region [x0 − z1, x1 − z0] × [y0, y1]."""
    w = h = 48
    f, c = 6.0, 24.0
    floor = sc.box((0, 0, -0.5), np.eye(3), (5, 5, 0.5), (0.8, 0.8, 0.8))
    lo, hi = np.array([-0.7, -1.1, 1.0]), np.array([0.9, 0.6, 1.5])
    block = sc.box((lo + hi) / 2, np.eye(3), (hi - lo) / 2, (0.2, 0.4, 0.6))
    l = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    par = sc.params(intensity=1.0, shadow_strength=0.75, shadow_bias=1e-4)
    colour, mask, _ = render(queue, sc.number([floor, block]),
                             down_camera((0, 0, 10.0), f, c, c, light=l), par, w, h,
                             {"shading_lambert", "shadows"}, np.float64)
    px, py = pixel_grid(w, h)
    x, y = (px[0] - c) / f, -(py[0] - c) / f
    on_block = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1])
    shadow = (x >= lo[0] - hi[2]) & (x <= hi[0] - lo[2]) & (y >= lo[1]) & (y <= hi[1])
    edge = np.minimum.reduce([np.abs(x - lo[0]), np.abs(x - hi[0]), np.abs(y - lo[1]), np.abs(y - hi[1]),
                              np.abs(x - lo[0] + hi[2]), np.abs(x - hi[0] + lo[2])]) < 1e-6
    lit = 0.8 * np.cos(np.pi / 4)
    want = np.where(on_block, 0.2 * np.cos(np.pi / 4), np.where(shadow, lit * 0.25, lit))
    floor_shadowed = shadow & ~on_block & ~edge
    assert floor_shadowed.sum() > 20 and (~shadow & ~on_block).sum() > 100
    assert np.allclose(colour[0, ..., 0][~edge], want[~edge], rtol=1e-12, atol=1e-13)


# ===================================================== specialisation tests
FULL = dict(intensity=0.9, ambient=0.2, specular=0.4, shininess=20.0, shadow_strength=0.7,
            shadow_bias=1e-3, samples=4, background=(0.2, 0.5, 0.9))
NEUTRAL = {"ambient": dict(ambient=0.0), "shading_specular": dict(specular=0.0),
           "shadows": dict(shadow_strength=0.0), "antialias": dict(samples=1),
           "background_colour": dict(background=(0.0, 0.0, 0.0)),
           "shading_lambert": dict(intensity=1.0)}
# parameter entries each effect owns (poisoned with NaN when compiled out:
# the specialised kernel must not even read them)
OWNED = {"ambient": [sc.P_AMBIENT], "shading_specular": [sc.P_SPECULAR, sc.P_SHININESS],
         "shadows": [sc.P_SHADOW_STRENGTH, sc.P_SHADOW_BIAS], "antialias": [sc.P_SAMPLES],
         "background_colour": [sc.P_BACKGROUND, sc.P_BACKGROUND + 1, sc.P_BACKGROUND + 2],
         "shading_lambert": [sc.P_INTENSITY]}


def general_scene(rng):
    """Boxes, cylinders and triangles over a floor, seen by two pinhole
    cameras, light from the upper right: every effect has something to do."""
    items = list(random_items(rng, boxes=4, cylinders=4, tris=8))
    items.append(sc.box((0, 0, -4.5), np.eye(3), (6, 6, 0.5), (0.7, 0.7, 0.6)))
    items = sc.number(items)
    l = np.array([0.4, -0.3, 1.0])
    l /= np.linalg.norm(l)
    cams = [sc.camera(sc.look_at(sc.sphere_point(u, 0.3, 14.0)), 18.0, 9.5, 6.5, l)
            for u in (0.1, 0.55)]
    return items, np.array(cams)


def lambert_neutral_scene():
    """The one geometric neutralisation: an orthographic view of a box's top
    face only, lit along its normal, so n·l = 1 exactly and Lambert's factor
    intensity·max(n·l, 0) is exactly 1 — the flat factor."""
    items = sc.number([sc.box((0.05, -0.03, 0), np.eye(3), (0.83, 0.61, 0.2), (0.6, 0.3, 0.9))])
    return items, down_camera((0, 0, 5.0), 9.0, 9.5, 6.5)[None]


@pytest.mark.parametrize("effect", sc.EFFECTS)
def test_specialised_equals_neutralised(queue, effect):
    """For each effect E: the kernel compiled without E equals the kernel
    with every effect compiled in and E neutralised, bit for bit (tolerance
    0: FP_CONTRACT is off and each neutral value makes E's arithmetic an
    identity: +0, ·1, one sample at the pixel's own position). The same
    holds between {E} neutralised and no effects at all. E's parameters are
    NaN for the specialised kernel, so it provably never reads them."""
    if effect == "shading_lambert":
        items, cams = lambert_neutral_scene()
    else:
        items, cams = general_scene(np.random.default_rng(7))
    w, h = 19, 13
    full = sc.params(**FULL)
    neutral = sc.params(**dict(FULL, **NEUTRAL[effect]))
    poisoned = full.copy()
    poisoned[OWNED[effect]] = np.nan
    every = set(sc.EFFECTS)
    pairs = [(every, neutral, every - {effect}, poisoned), ({effect}, neutral, set(), poisoned)]
    for general, gpar, special, spar in pairs:
        a = render(queue, items, cams, gpar, w, h, general)
        b = render(queue, items, cams, spar, w, h, special)
        for name, x, y in zip(("colour", "mask", "depth"), a, b):
            assert not np.isnan(y).any(), f"{name}: the specialised kernel read a compiled-out parameter"
            assert np.array_equal(x, y), f"{name} differs for {effect} ({sorted(general)} vs {sorted(special)})"
    # and the effect is not a no-op when enabled (else the test proves nothing)
    on = render(queue, items, cams, full, w, h, every)
    off = render(queue, items, cams, poisoned, w, h, every - {effect})
    assert not all(np.array_equal(x, y) for x, y in zip(on, off)), f"{effect} changes nothing"


# ============================================================ datasets (CLI)
def graf_cl():
    return build_path("graf-cl")


def dataset(*args, check=True):
    r = subprocess.run([graf_cl(), "dataset", *map(str, args)], capture_output=True, text=True,
                       timeout=600)
    if check and r.returncode != 0:
        raise AssertionError(f"graf-cl dataset {' '.join(map(str, args))} failed: {r.stderr}")
    return r


def write(path, text):
    with open(path, "w") as f:
        f.write(text)
    return str(path)


def test_aubry_layout_roundtrip(tmp_path):
    """62 views per model with Aubry's names and masks beside them, read
    back by pygraf_cl.scene.load_aubry; each view is cropped to the object
    (its mask touches the border margin on the longer side) on white."""
    out = tmp_path / "aubry"
    r = dataset("chairs", "--out", out, "--models", 2, "--size", 24, "--seed", 3)
    assert "dataset: model 2/2" in r.stderr          # the progress line
    d = sc.load_aubry(str(out))
    assert d["images"].shape == (124, 24, 24, 3) and d["masks"].shape == (124, 24, 24)
    assert d["model_name"][0] == "chair_0000" and d["model_name"][-1] == "chair_0001"
    assert list(d["model"]) == [0] * 62 + [1] * 62
    assert list(d["view"][:62]) == list(range(62))
    assert set(d["elevation"]) == {20, 30} and list(d["elevation"][:62]) == [20] * 31 + [30] * 31
    assert list(d["azimuth"][:31]) == sc.aubry_azimuths() == [k * 360 // 31 for k in range(31)]
    assert set(d["distance"]) == {250}
    name = os.path.basename(sc.list_aubry(str(out))[12]["image"])
    assert name == "image_012_p020_t139_r250.png"
    assert sc.parse_aubry_name(name) == {"view": 12, "elevation": 20, "azimuth": 139, "distance": 250}
    assert sc.parse_aubry_name("mask_012_p020_t139_r250.png") is None
    img, mask = d["images"].astype(int), d["masks"].astype(int)
    assert np.all(img[mask == 0] == 255)              # background: white
    for k in range(len(mask)):
        ys, xs = np.nonzero(mask[k])
        extent = max(xs.max() - xs.min(), ys.max() - ys.min()) + 1
        # object + 4 % margin per side on the longer side: ≥ 24/1.08 − 1 pixels
        assert extent >= 24 / 1.08 - 1.5, (k, extent)
        assert 0 < xs.min() + 1 and xs.max() < 23 + 1
    assert (mask == 255).mean() > 0.1 and ((mask > 0) & (mask < 255)).any()  # soft (antialiased) edges


def test_graf_layout_roundtrip(tmp_path):
    """Images + poses.npy + camera.yaml; every pose is GRAF's look-at at the
    configured radius, azimuth and polar ranges."""
    scene = write(tmp_path / "s.yaml", "shading: lambert\nbackground: [1, 1, 1]\n"
                  "graf: {views: 5, radius: \"9.5,10.5\", u: \"0.1,0.4\", v: \"0.3,0.45\"}\n")
    out = tmp_path / "graf"
    dataset("chairs", "--out", out, "--models", 3, "--size", 16, "--layout", "graf", "--scene", scene)
    g = sc.load_graf(str(out))
    assert g["images"].shape == (15, 16, 16, 3) and g["poses"].shape == (15, 3, 4)
    assert g["poses"].dtype == np.float32 and g["names"][0] == "0000_000.png"
    cam = g["camera"]
    assert cam["size"] == 16 and cam["fov"] == 30 and cam["radius"] == [9.5, 10.5]
    assert np.isclose(cam["focal"], sc.graf_focal(16, 30))
    for p in g["poses"].astype(np.float64):
        eye = p[:, 3]
        r = np.linalg.norm(eye)
        assert 9.5 - 1e-5 <= r <= 10.5 + 1e-5
        assert np.allclose(p, sc.look_at(eye), atol=1e-6)   # GRAF's look-at, world up +z
        v = (1 - eye[2] / r) / 2
        u = (np.arctan2(eye[1], eye[0]) / (2 * np.pi)) % 1
        assert 0.3 - 1e-6 <= v <= 0.45 + 1e-6 and 0.1 - 1e-6 <= u <= 0.4 + 1e-6
    assert (g["images"] < 250).any(axis=-1).mean() > 0.05   # something was rendered


def cube_obj(path, half=(0.5, 0.3, 0.2)):
    v = np.array(list(np.ndindex(2, 2, 2)), float) * 2 - 1
    v *= half
    faces = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    return write(path, "".join(f"v {a} {b} {c}\n" for a, b, c in v) +
                 "".join("f " + " ".join(map(str, f)) + "\n" for f in faces))


def test_graf_layout_matches_python_render(queue, tmp_path):
    """The GRAF layout's images are exactly what pygraf_cl renders from the
    written poses with GRAF's intrinsics (focal (S/2)/tan(fov/2), principal
    point S/2) and the documented normalisation: the files, the poses and
    the camera convention agree. Flat shading, so pixels are the mesh's
    colour or the background."""
    meshes = tmp_path / "m"
    meshes.mkdir()
    cube_obj(meshes / "box.obj")
    scene = write(tmp_path / "s.yaml", "shading: flat\nbackground: [1, 1, 1]\n"
                  "meshes: {colour: [0.2, 0.6, 0.4]}\ngraf: {views: 6}\n")
    out = tmp_path / "g"
    S = 32
    dataset("meshes", "--in", meshes, "--out", out, "--size", S, "--layout", "graf", "--scene", scene)
    g = sc.load_graf(str(out))
    # the C side's normalisation: bounds centred, half-diagonal = object_radius (2)
    half = np.array([0.5, 0.3, 0.2])
    scale = 2.0 / np.sqrt(np.sum(0.25 * (2 * half) ** 2))
    items = sc.number(sc.triangles(box_mesh(np.zeros(3), half * scale), (0.2, 0.6, 0.4)))
    f = sc.graf_focal(S, 30)
    cams = np.array([sc.camera(p, f, S / 2, S / 2) for p in g["poses"]])
    colour, _, _ = render(queue, items, cams, sc.params(background=(1, 1, 1)), S, S,
                          {"background_colour"})
    want = (np.clip(colour, 0, 1) * 255 + 0.5).astype(np.uint8)
    same = np.all(want == g["images"], axis=-1)
    assert same.mean() > 0.995, same.mean()   # edge pixels may flip on 1-ulp differences
    assert (np.all(g["images"] == [51, 153, 102], axis=-1)).mean() > 0.05


def test_meshes_aubry_and_big_mesh(tmp_path):
    """meshes: one model per .obj (sorted), named after the file; a mesh of
    ~10k triangles goes through the BVH."""
    meshes = tmp_path / "m"
    meshes.mkdir()
    cube_obj(meshes / "b_box.obj")
    tris = sphere_mesh(50, 100, 1.0)
    nv = 0
    lines = []
    for t in tris:
        lines += [f"v {x} {y} {z}" for x, y, z in t] + [f"f {nv + 1} {nv + 2} {nv + 3}"]
        nv += 3
    write(meshes / "a_sphere.obj", "\n".join(lines) + "\n")
    out = tmp_path / "out"
    dataset("meshes", "--in", meshes, "--out", out, "--size", 16)
    d = sc.load_aubry(str(out))
    assert sorted(set(d["model_name"])) == ["a_sphere", "b_box"] and len(d["images"]) == 124
    sphere = d["masks"][np.array(d["model_name"]) == "a_sphere"].astype(float) / 255
    # a sphere framed with a 4 % margin: coverage ≈ π/4 / 1.08² of the frame
    assert np.allclose(sphere.mean(axis=(1, 2)), np.pi / 4 / 1.08 ** 2, atol=0.03)


def test_dataset_deterministic(tmp_path):
    """Two runs with one seed give identical files; the default scene is
    configs/scenes/chairs.yaml; another seed gives other chairs."""
    args = ("--models", 2, "--size", 16, "--seed", 11)
    a, b, c, e = (tmp_path / n for n in "abce")
    dataset("chairs", "--out", a, *args)
    dataset("chairs", "--out", b, *args)
    dataset("chairs", "--out", c, *args, "--scene", os.path.join(ROOT, "configs/scenes/chairs.yaml"))
    dataset("chairs", "--out", e, "--models", 2, "--size", 16, "--seed", 12)
    files = sorted(os.path.relpath(os.path.join(r, f), a) for r, _, fs in os.walk(a) for f in fs)
    assert len(files) == 2 * 124 + 1
    for other in (b, c):
        match, mismatch, errors = filecmp.cmpfiles(a, other, files, shallow=False)
        assert not mismatch and not errors, (mismatch[:3], errors[:3])
    renders = [f for f in files if f.endswith(".png")]
    _, mismatch, _ = filecmp.cmpfiles(a, e, renders, shallow=False)
    assert len(mismatch) == len(renders)


def test_dataset_bad_input(tmp_path):
    """Bad input: a named error on stderr and a non-zero exit."""
    out = tmp_path / "out"
    bad = tmp_path / "bad"
    bad.mkdir()
    write(bad / "broken.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0 oops\nf 1 2 3\n")
    r = dataset("meshes", "--in", bad, "--out", out, check=False)
    assert r.returncode != 0 and f"{bad}/broken.obj:3: vertex coordinate 'oops'" in r.stderr
    scene = write(tmp_path / "s.yaml", "shading: lambert\nshadowz: {strength: 1}\n")
    r = dataset("chairs", "--out", out, "--scene", scene, check=False)
    assert r.returncode != 0 and f"{scene}:2: unknown key 'shadowz.strength'" in r.stderr
    scene = write(tmp_path / "t.yaml", "antialias: {samples: 1000}\n")
    r = dataset("chairs", "--out", out, "--scene", scene, check=False)
    assert r.returncode != 0 and f"{scene}:1: key 'antialias.samples'" in r.stderr
    for size in (0, 100000):
        r = dataset("chairs", "--out", out, "--size", size, check=False)
        assert r.returncode != 0 and f"size {size} is impossible" in r.stderr
    r = dataset("chairs", "--out", out, "--models", 0, check=False)
    assert r.returncode != 0 and "0 models is impossible" in r.stderr
    for args in (("--size", "abc"), ("--size", "-3"), ("--layout", "nerf"), ("--bogus", "1"), ()):
        r = dataset("chairs", *(("--out", out) if args != () else ()), *args, check=False)
        assert r.returncode == 2 and "graf-cl dataset:" in r.stderr, args
    r = dataset("meshes", "--in", tmp_path / "nowhere", "--out", out, check=False)
    assert r.returncode != 0 and "nowhere: cannot open folder" in r.stderr
    assert not out.exists() or not any(out.rglob("*.png"))
