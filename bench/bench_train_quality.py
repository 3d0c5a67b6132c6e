"""What training accuracy costs in time: a few traced GRAF iterations of
configs/chairs_tiny.yaml per setting — nerf.N_samples 16 / 32 / 64, R1 exact
vs finite difference (training.r1_method) — timed with `graf-cl train
--profile` and replayed in float64 torch (tests/graf_train_torch.py), the
deviation of libgraf_cl's D and G losses from the float64 replay beside the
deviation of a float32 torch replay (what float32 rounding alone gives: the
library's generator is float32 only, so its float32-vs-float64 MLP backward
is this comparison).

    python bench/bench_train_quality.py [--iterations 3] [--samples 16,32,64] [--size 32] [--markdown out.md]

Per setting: the step time (median over the iterations after the first, with
min–max; the profile's phases of the median step), and per loss the largest
|ours − float64| and |torch float32 − float64| over the iterations.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))
import graf_train_torch as gtt  # noqa: E402

LOSSES = ("loss.d_real", "loss.d_fake", "loss.r1", "loss.g")


def run(args, cwd=ROOT):
    r = subprocess.run(args, capture_output=True, text=True, cwd=cwd)
    if r.returncode:
        sys.exit(f"bench_train_quality: {' '.join(args[:3])} failed: {r.stderr.strip()[-500:]}")
    return r


def one_setting(exe, tmp, data, samples, r1, iterations, size, seed):
    out, trace = os.path.join(tmp, f"out_{samples}_{r1}"), os.path.join(tmp, f"trace_{samples}_{r1}")
    args = [exe, "train", os.path.join(ROOT, "configs", "chairs_tiny.yaml"), "--iterations", str(iterations),
            "--profile", "--trace", trace, "--out", out]
    for s in (f"data.datadir={data}", f"data.imsize={size}", f"nerf.N_samples={samples}",
              f"training.r1_method={r1}", f"training.seed={seed}", "training.print_every=1"):
        args += ["--set", s]
    run(args)
    log = [json.loads(l) for l in open(os.path.join(out, "log.jsonl"))]
    steps = [e["step_seconds"] for e in log if e["iteration"] > 0] or [log[-1]["step_seconds"]]
    med = statistics.median(steps)
    phases = min(log[1:] or log, key=lambda e: abs(e["step_seconds"] - med)).get("phases", {})
    dev = {k: [0.0, 0.0] for k in LOSSES}
    for i in range(1, iterations + 1):
        prev, _ = gtt.load_checkpoint(os.path.join(trace, f"state_{i - 1:06d}.safetensors"))
        cur, meta = gtt.load_checkpoint(os.path.join(trace, f"state_{i:06d}.safetensors"))
        draws = gtt.load_draws(os.path.join(trace, f"draws_{i:06d}.safetensors"))
        setup = gtt.Setup.from_config(gtt.config_from(meta))
        d_for_g = {k: v for k, v in cur.items() if k.startswith("discriminator.") and k.endswith("weight_orig")}
        r64 = gtt.replay_iteration(prev, draws, setup, torch.float64, d_for_g)
        r32 = gtt.replay_iteration(prev, draws, setup, torch.float32, d_for_g)
        for k in LOSSES:
            want = float(r64.losses[k])
            dev[k][0] = max(dev[k][0], abs(float(draws[k]) - want))
            dev[k][1] = max(dev[k][1], abs(float(r32.losses[k]) - want))
    return dict(samples=samples, r1=r1, step_median=med, step_min=min(steps), step_max=max(steps), phases=phases,
                deviation=dev)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--samples", default="16,32,64")
    ap.add_argument("--size", type=int, default=32)
    ap.add_argument("--seed", type=int, default=20261217)
    ap.add_argument("--markdown", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    if not os.path.exists(exe):
        sys.exit(f"bench_train_quality: {exe} is not built (ninja -C build, or set GRAF_CL_BUILD_DIR)")
    torch.set_num_threads(2)
    load_start = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "chairs")
        run([exe, "dataset", "chairs", "--out", data, "--models", "2", "--size", str(args.size), "--layout", "graf"])
        for n in (int(s) for s in args.samples.split(",")):
            for r1 in ("exact", "finite_difference"):
                row = one_setting(exe, tmp, os.path.join(data, "images"), n, r1, args.iterations, args.size, args.seed)
                rows.append(row)
                d = row["deviation"]
                print(f"N_samples {n:3d} R1 {r1:17s} step {row['step_median']:.3f} s "
                      f"({row['step_min']:.3f}–{row['step_max']:.3f}); |ours − f64| / |torch f32 − f64|: "
                      + ", ".join(f"{k[5:]} {d[k][0]:.1e}/{d[k][1]:.1e}" for k in LOSSES), flush=True)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), load_start=round(load_start, 2),
                load_end=round(os.getloadavg()[0], 2), iterations=args.iterations, size=args.size)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(meta=meta, rows=rows), f, indent=1)
    lines = [f"{meta['date']}, load average {meta['load_start']} → {meta['load_end']} (shared machine); "
             f"configs/chairs_tiny.yaml at {args.size}², {args.iterations} traced iterations per row.", "",
             "| N_samples | R1 | s / iteration (min–max) | g_render + g_backward s | r1 s | "
             + " | ".join(f"{k[5:]}: ours / f32 torch − f64" for k in LOSSES) + " |",
             "|---:|---|---|---:|---:|" + "---:|" * len(LOSSES)]
    for r in rows:
        p = r["phases"]
        lines.append(f"| {r['samples']} | {r['r1']} | {r['step_median']:.3f} ({r['step_min']:.3f}–{r['step_max']:.3f}) | "
                     f"{p.get('g_render', float('nan')) + p.get('g_backward', float('nan')):.3f} | "
                     f"{p.get('r1', float('nan')):.3f} | "
                     + " | ".join(f"{r['deviation'][k][0]:.1e} / {r['deviation'][k][1]:.1e}" for k in LOSSES) + " |")
    md = "\n".join(lines) + "\n"
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(md)
    print(md)


if __name__ == "__main__":
    main()
