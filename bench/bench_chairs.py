"""The chairs generator's training step, libgraf_cl (through the C library:
bench/chairs_step.c) against torch on the CPU, in the same run (issue 12).

    ninja -C build && python bench/bench_chairs.py [--classes 64] [--size 64]
        [--batch 64] [--warmup 1] [--repeats 3] [--threads N (torch)]

The step: forward (the authors' two-stream network, tests/chairs_torch.py /
graf_cl/chairs.h), the loss (per-image SSE + 0.1 · squared mask error),
backward, Adam (lr 5e-4, β 0.9/0.999, ε 1e-6), float32, random inputs and
targets. Each phase is finished before the next is timed (clFinish on our
side), so the phases add up to the step; a row is the median over
--repeats timed steps after --warmup untimed ones (ours: kernel builds fall
in the warm-up). ratio = ours / torch (below 1: we are faster). Timings
on a shared machine are noisy: say so where they are recorded.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))
import chairs_torch as ct  # noqa: E402

PHASES = ("forward", "loss", "backward", "adam", "total")


def ours(args):
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "bench", "chairs_step")
    if not os.path.exists(exe):
        sys.exit(f"bench_chairs: {exe} is not built (ninja -C build)")
    r = subprocess.run([exe, str(args.classes), str(args.size), str(args.batch), str(args.warmup),
                        str(args.repeats)], capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"bench_chairs: chairs_step failed: {r.stderr.strip()}")
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    return {p: float(np.median([row[p] for row in rows])) for p in PHASES}


def torch_step(args):
    torch.manual_seed(0)
    net = ct.ChairsGenerator(args.classes, args.size, dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=5e-4, betas=(0.9, 0.999), eps=1e-6)
    B, S = args.batch, args.size
    c, v, t = torch.rand(B, args.classes), torch.rand(B, 4), torch.rand(B, 8)
    t_rgb, t_mask = torch.rand(B, 3, S, S), torch.rand(B, 3, S, S)
    rows = []
    for k in range(args.warmup + args.repeats):
        opt.zero_grad(set_to_none=False)
        t0 = time.perf_counter()
        rgb, mask = net(c, v, t)
        t1 = time.perf_counter()
        total, _, _ = ct.loss(rgb, mask, t_rgb, t_mask)
        t2 = time.perf_counter()
        total.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        if k >= args.warmup:
            rows.append({"forward": t1 - t0, "loss": t2 - t1, "backward": t3 - t2, "adam": t4 - t3, "total": t4 - t0})
    return {p: float(np.median([row[p] for row in rows])) for p in PHASES}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--classes", type=int, default=64)
    ap.add_argument("--size", type=int, default=64, choices=(64, 128))
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json", help="also write the table here")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    load = os.getloadavg()[0]
    a, b = ours(args), torch_step(args)
    print(f"chairs training step, {args.size}² output, batch {args.batch}, {args.classes} chairs, float32; "
          f"load average {load:.1f} at the start, torch threads {torch.get_num_threads()}")
    print(f"{'phase':<10}{'libgraf_cl s':>14}{'torch s':>10}{'ratio':>8}")
    for p in PHASES:
        print(f"{p:<10}{a[p]:>14.3f}{b[p]:>10.3f}{a[p] / b[p]:>8.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "load": load, "ours": a, "torch": b}, f, indent=1)


if __name__ == "__main__":
    main()
