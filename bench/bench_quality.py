"""What rendering accuracy costs in time, for whole images of a trained GRAF
generator: coarse samples per ray, hierarchical (importance) samples and early
ray termination (ε), each point against a 1024-sample float64 reference.

    python bench/bench_quality.py [--checkpoint models/chairs_small/model.safetensors]
        [--config configs/chairs_small.yaml] [--size 32] [--images 2] [--repeats 3]
        [--full] [--out bench/quality] [--markdown quality.md]

The network must make real surfaces (random weights make fog, where no choice
matters): the default is the generator this project's GRAF trainer fitted to
the built-in chairs (models/chairs_small/, `graf-cl train configs/chairs_small.yaml`).

Each point renders the same latent codes and poses (drawn from the config's
pose distribution, --seed) with `graf-cl render --repeats N` (float32, the
library's only generator dtype) and reports PSNR and max |error| of the rgb
image, mean |error| of the depth map on the reference's surface pixels
(acc > 0.5), the fraction of MLP points evaluated, and the time per megapixel
(median over the repeats, with min–max; the repeats of one point run back to
back in one process, after an untimed warm-up render). A torch float64 render at the
same coarse sample counts (no importance, no early stop) separates the
discretisation error from float32's rounding. The reference: torch float64,
1024 coarse samples, no importance, no early stop.

Grid: coarse {8, 16, 24, 32, 64, 128, 256} × ε {0, 1e−4, 1e−3, 1e−2} without
importance, and coarse {8, 16, 32, 64} × importance {16, 32, 64, 128} ×
ε {0, 1e−3}; --full takes the whole product. Writes quality.json, the plots
psnr_vs_time.png (Pareto front marked, the defaults marked) and
error_vs_samples.png to --out (docs/images/quality, where
docs/accuracy-vs-time.md shows them), and the tables as markdown to
--markdown. docs/accuracy-vs-time.md's run: --size 16 --images 2 --repeats 2.
"""
import argparse
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))
import graf_torch as gt  # noqa: E402

COARSE = (8, 16, 24, 32, 64, 128, 256)
EPS = (0.0, 1e-4, 1e-3, 1e-2)
IMPORTANCE = (16, 32, 64, 128)
REFERENCE_SAMPLES = 1024


def load_config(path):
    """The few keys the renderer needs, from a GRAF-style YAML config (its
    inherit_from chain is not followed: chairs_small names them all)."""
    import yaml
    with open(path) as f:
        c = yaml.safe_load(f)
    d, n = c.get("data", {}), c.get("nerf", {})
    return dict(size=int(d.get("imsize", 64)), fov=float(d.get("fov", 30)), near=float(d.get("near", 7.5)),
                far=float(d.get("far", 12.5)), radius=float(d.get("radius", 10)), vmin=float(d.get("vmin", 0)),
                vmax=float(d.get("vmax", 1)), umin=float(d.get("umin", 0)), umax=float(d.get("umax", 1)),
                white=bool(d.get("white_bkgd", True)), multires=int(n.get("multires", 10)),
                multires_views=int(n.get("multires_views", 4)), samples=int(n.get("N_samples", 64)),
                importance=int(n.get("N_importance", 0)))


def torch_net(ckpt, prefix, cfg):
    from safetensors.torch import load_file
    t = {k[len(prefix) + 1:]: v.double() for k, v in load_file(ckpt).items() if k.startswith(prefix + ".")}
    depth = len([k for k in t if k.startswith("pts_linears.") and k.endswith(".weight")])
    width = t["pts_linears.0.weight"].shape[0]
    in_pts = t["pts_linears.0.weight"].shape[1]
    skips = tuple(i - 1 for i in range(1, depth) if t[f"pts_linears.{i}.weight"].shape[1] != width)
    in_views = t["views_linears.0.weight"].shape[1] - width
    net = gt.NeRF(depth=depth, width=width, input_ch=in_pts, input_ch_views=in_views, skips=skips,
                  width_views=t["views_linears.0.weight"].shape[0])
    net.load_state_dict(t)
    pe_x, pe_d = 3 + 6 * cfg["multires"], 3 + 6 * cfg["multires_views"]
    return net.double().eval(), dict(z_dim=in_pts - pe_x + in_views - pe_d, z_app=in_views - pe_d, depth=depth,
                                     width=width)


def poses_and_codes(cfg, shape, n, seed):
    """GRAF's pose distribution (u: azimuth fraction, v: cos-polar fraction) and z ~ N(0, 1)."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        u, v = rng.uniform(cfg["umin"], cfg["umax"]), rng.uniform(cfg["vmin"], cfg["vmax"])
        polar = math.degrees(math.acos(1 - 2 * v))
        poses.append(gt.pose_from_angles(360 * u, polar, cfg["radius"]).numpy())
    z = rng.standard_normal((n, shape["z_dim"])).astype(np.float32)
    return np.stack(poses).astype(np.float32), z


@torch.no_grad()
def torch_render(net, shape, cfg, z, poses, samples, chunk=256):
    """float64, deterministic, chunked over rays (memory ∝ chunk · samples · width)."""
    S = cfg["size"]
    focal = S / 2 / math.tan(math.radians(cfg["fov"]) / 2)
    rgbs, depths, accs = [], [], []
    for b in range(len(z)):
        c2w = torch.from_numpy(poses[b]).double()[:3]
        ro, rd = gt.get_rays(S, S, focal, c2w)
        ro, rd = ro.reshape(-1, 3), rd.reshape(-1, 3)
        parts = [gt.render_rays(net, torch.from_numpy(z[b]).double(), ro[i:i + chunk], rd[i:i + chunk], cfg["near"],
                                cfg["far"], samples, shape["z_app"], cfg["multires"], cfg["multires_views"],
                                cfg["white"]) for i in range(0, ro.shape[0], chunk)]
        rgbs.append(torch.cat([p[0] for p in parts]).reshape(S, S, 3))
        depths.append(torch.cat([p[1] for p in parts]).reshape(S, S))
        accs.append(torch.cat([p[2] for p in parts]).reshape(S, S))
    return torch.stack(rgbs).numpy(), torch.stack(depths).numpy(), torch.stack(accs).numpy()


def ours(graf_cl, args, tmp, samples, importance, eps):
    out = os.path.join(tmp, "rgb.npy")
    cmd = [graf_cl, "render", "--checkpoint", args.checkpoint, "--config", args.config, "--z", os.path.join(tmp, "z.npy"),
           "--poses", os.path.join(tmp, "poses.npy"), "--size", str(args.size), "--samples", str(samples),
           "--importance", str(importance), "--early-stop", repr(eps), "--repeats", str(args.repeats),
           "--out", out, "--depth", os.path.join(tmp, "depth.npy"), "--acc", os.path.join(tmp, "acc.npy")]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"bench_quality: graf-cl render failed: {r.stderr.strip()}")
    # --repeats N: an untimed warm-up render (kernel builds), then N timed back-to-back renders
    m = re.search(r"median ([\d.]+) s, min ([\d.]+) s, max ([\d.]+) s", r.stdout)
    frac = re.search(r"evaluated (\d+) of (\d+) points", r.stdout)
    return ([np.load(os.path.join(tmp, f)) for f in ("rgb.npy", "depth.npy", "acc.npy")],
            dict(median=float(m.group(1)), min=float(m.group(2)), max=float(m.group(3))),
            int(frac.group(1)) / int(frac.group(2)) if frac else 1.0)


def errors(got, ref):
    rgb, depth, _ = got
    r_rgb, r_depth, r_acc = ref
    mse = float(np.mean((rgb.astype(np.float64) - r_rgb) ** 2))
    surface = r_acc > 0.5
    return dict(psnr=10 * math.log10(1.0 / mse) if mse > 0 else float("inf"),
                max_abs=float(np.abs(rgb - r_rgb).max()),
                depth_mae=float(np.abs(depth - r_depth)[surface].mean()) if surface.any() else float("nan"))


def pareto(points):
    """Indices of points no other point beats in both time and PSNR."""
    idx = sorted(range(len(points)), key=lambda i: (points[i]["ms_per_mpix"], -points[i]["psnr"]))
    front, best = [], -float("inf")
    for i in idx:
        if points[i]["psnr"] > best:
            front.append(i)
            best = points[i]["psnr"]
    return front


def plot(points, torch64, defaults, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    colours = {0.0: "tab:blue", 1e-4: "tab:green", 1e-3: "tab:orange", 1e-2: "tab:red"}
    markers = {0: "o", 16: "s", 32: "^", 64: "D", 128: "v"}
    for p in points:
        ax.scatter(p["ms_per_mpix"], p["psnr"], c=colours[p["eps"]], marker=markers[p["importance"]], s=28, alpha=0.8)
    front = [points[i] for i in pareto(points)]
    ax.plot([p["ms_per_mpix"] for p in front], [p["psnr"] for p in front], "k--", lw=1, label="Pareto front")
    for name, (c, i, e) in defaults.items():
        p = next((p for p in points if (p["coarse"], p["importance"], p["eps"]) == (c, i, e)), None)
        if p:
            ax.scatter(p["ms_per_mpix"], p["psnr"], s=160, facecolors="none", edgecolors="k", lw=1.5)
            ax.annotate(name, (p["ms_per_mpix"], p["psnr"]), textcoords="offset points", xytext=(8, -12), fontsize=8)
    for e, c in colours.items():
        ax.scatter([], [], c=c, marker="o", label=f"ε = {e:g}")
    for i, m in markers.items():
        ax.scatter([], [], c="grey", marker=m, label=f"importance {i}")
    ax.set_xscale("log")
    ax.set_xlabel("time per megapixel (s, median)")
    ax.set_ylabel(f"PSNR vs {REFERENCE_SAMPLES}-sample float64 (dB)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("libgraf_cl render, float32: accuracy vs time")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "psnr_vs_time.png"), dpi=110)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    base = sorted([p for p in points if p["importance"] == 0 and p["eps"] == 0], key=lambda p: p["coarse"])
    ax.plot([p["coarse"] for p in base], [p["psnr"] for p in base], "o-", label="libgraf_cl float32")
    ax.plot([p["coarse"] for p in torch64], [p["psnr"] for p in torch64], "x--", label="torch float64")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("coarse samples per ray (no importance, no early stop)")
    ax.set_ylabel("PSNR (dB)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_vs_samples.png"), dpi=110)


def markdown(points, torch64, defaults, meta):
    lines = [f"Machine: {meta['machine']}; {meta['date']}; load average {meta['load_start']} at the start, "
             f"{meta['load_end']} at the end (shared with other sessions). {meta['images']} images of "
             f"{meta['size']}², checkpoint {meta['checkpoint']}; reference {REFERENCE_SAMPLES} samples float64 "
             f"({meta['reference_s']:.1f} s in torch).", "",
             "| coarse | importance | ε | PSNR dB | max abs | depth MAE | MLP points | s / Mpix (min–max) |",
             "|---:|---:|---:|---:|---:|---:|---:|---|"]
    front = set(pareto(points))
    marks = {v: k for k, v in defaults.items()}
    for i, p in enumerate(points):
        tag = (" **front**" if i in front else "") + (f" ({marks[(p['coarse'], p['importance'], p['eps'])]})"
                                                       if (p["coarse"], p["importance"], p["eps"]) in marks else "")
        lines.append(f"| {p['coarse']} | {p['importance']} | {p['eps']:g} | {p['psnr']:.2f} | {p['max_abs']:.2e} | "
                     f"{p['depth_mae']:.2e} | {p['evaluated']:.2f} | {p['ms_per_mpix']:.2f} "
                     f"({p['min_per_mpix']:.2f}–{p['max_per_mpix']:.2f}){tag} |")
    lines += ["", "torch float64 at the same coarse samples (the discretisation error alone):", "",
              "| coarse | PSNR dB | max abs | depth MAE | ours float32 − torch float64, max abs |", "|---:|---:|---:|---:|---:|"]
    for t in torch64:
        lines.append(f"| {t['coarse']} | {t['psnr']:.2f} | {t['max_abs']:.2e} | {t['depth_mae']:.2e} | "
                     f"{t['float32_vs_float64']:.2e} |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=os.path.join(ROOT, "models", "chairs_small", "model.safetensors"))
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "chairs_small.yaml"))
    ap.add_argument("--size", type=int, default=None, help="image side (default: the config's data.imsize)")
    ap.add_argument("--images", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=20261217)
    ap.add_argument("--full", action="store_true", help="the whole coarse × importance × ε product")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "images", "quality"))
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args()
    if not os.path.exists(args.checkpoint):
        sys.exit(f"bench_quality: no checkpoint at {args.checkpoint}: train one (graf-cl train configs/chairs_small.yaml) "
                 f"or pass --checkpoint (random weights make fog, not surfaces)")
    graf_cl = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    if not os.path.exists(graf_cl):
        sys.exit(f"bench_quality: {graf_cl} is not built (ninja -C build, or set GRAF_CL_BUILD_DIR)")
    cfg = load_config(args.config)
    if args.size:
        cfg["size"] = args.size
    args.size = cfg["size"]
    torch.set_num_threads(2)
    from safetensors import safe_open
    with safe_open(args.checkpoint, "pt") as f:
        prefix = "generator_test" if any(k.startswith("generator_test.") for k in f.keys()) else "generator"
    net, shape = torch_net(args.checkpoint, prefix, cfg)
    poses, z = poses_and_codes(cfg, shape, args.images, args.seed)
    os.makedirs(args.out, exist_ok=True)
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    ref = torch_render(net, shape, cfg, z, poses, REFERENCE_SAMPLES)
    reference_s = time.perf_counter() - t0
    print(f"reference: {REFERENCE_SAMPLES} samples, float64, {reference_s:.1f} s; "
          f"{int((ref[2] > 0.5).sum())} of {ref[2].size} pixels are surface (acc > 0.5)", flush=True)

    grid = [(c, 0, e) for c in COARSE for e in EPS]
    grid += [(c, i, e) for c in COARSE if c <= 64 or args.full for i in IMPORTANCE
             for e in (EPS if args.full else (0.0, 1e-3))]
    mpix = args.images * args.size ** 2 / 1e6
    points, torch64 = [], []
    with tempfile.TemporaryDirectory() as tmp:
        np.save(os.path.join(tmp, "z.npy"), z)
        np.save(os.path.join(tmp, "poses.npy"), poses)
        ours_by_coarse = {}
        for c, i, e in grid:
            got, t, frac = ours(graf_cl, args, tmp, c, i, e)
            if i == 0 and e == 0:
                ours_by_coarse[c] = got[0]
            p = dict(coarse=c, importance=i, eps=e, evaluated=frac, ms_per_mpix=t["median"] / mpix,
                     min_per_mpix=t["min"] / mpix, max_per_mpix=t["max"] / mpix, **errors(got, ref))
            points.append(p)
            print(f"coarse {c:4d} importance {i:4d} ε {e:<7g} PSNR {p['psnr']:6.2f} max {p['max_abs']:.2e} "
                  f"depth {p['depth_mae']:.2e} points {frac:.2f} {p['ms_per_mpix']:.3f} s/Mpix", flush=True)
        for c in COARSE:
            t64 = torch_render(net, shape, cfg, z, poses, c)
            e = errors(t64, ref)
            e.update(coarse=c, float32_vs_float64=float(np.abs(ours_by_coarse[c] - t64[0]).max()))
            torch64.append(e)
            print(f"torch float64 coarse {c:4d}: PSNR {e['psnr']:6.2f}, float32 vs float64 {e['float32_vs_float64']:.2e}",
                  flush=True)
    defaults = {"chairs_small (24)": (cfg["samples"], cfg["importance"], 0.0), "GRAF (64)": (64, 0, 0.0)}
    meta = dict(machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, PoCL",
                date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), load_start=f"{load_start:.2f}",
                load_end=f"{os.getloadavg()[0]:.2f}", images=args.images, size=args.size,
                checkpoint=os.path.relpath(args.checkpoint, ROOT) if args.checkpoint.startswith(ROOT) else args.checkpoint,
                reference_s=reference_s, repeats=args.repeats)
    with open(os.path.join(args.out, "quality.json"), "w") as f:
        json.dump(dict(meta=meta, points=points, torch_float64=torch64), f, indent=1)
    plot(points, torch64, defaults, args.out)
    md = markdown(points, torch64, defaults, meta)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(md)
    print(md)


if __name__ == "__main__":
    main()
