"""GRAF's D step through the C host library (bench/d_step.c) against torch on
the CPU, in the same run (issue 5's benchmark).

    ninja -C build && python bench/bench_d_step.py [--blocks 5] [--repeats 7]
        [--batch 8] [--ndf 64] [--update] [--no-phases] [--sleep-ms 20]
        [--threads N (torch)] [--pocl-threads N (POCL_MAX_PTHREAD_COUNT)]

The step (graf.md §5, GAN_stability's discriminator_trainstep): zero_grad;
D(real) -> BCE(., 1) -> backward; R1 (gamma 10, GRAF's per-pixel
normalisation); D(fake) -> BCE(., 0) -> backward; with --update the RMSprop
step (lr 1e-4, alpha 0.99, eps 1e-8). B real + B fake random 32x32 patches,
ndf 64, float32. torch: a plain Sequential of spectral_norm(Conv2d),
InstanceNorm2d and LeakyReLU in training mode, R1 by
autograd.grad(create_graph=True) as compute_grad2 (exact), torch.optim.RMSprop.
Rows: "D step" (no R1), "D + R1 exact", "D + R1 FD" (ours by finite
differences, against torch's exact R1: torch has no other).

Method. Blocks alternate ours / torch (ours: one d_step process per block,
so its start and kernel builds are not timed; torch: the same model object
throughout); each block runs --warmup untimed then --repeats timed steps with
a --sleep-ms pause before each (PoCL's and torch's worker threads spin for a
few ms after work: docs/performance-discriminator.md "Reproduce"), and gives
the median of its steps; a row is the median of the --blocks block medians.
ratio = ours / torch (below 1: we are faster); cpu = process CPU time, all
threads; "blocks" = the lowest and highest block median. The per-phase table (clFinish / a timestamp after every phase, so
its total exceeds the step's) always includes the RMSprop update. Last, the
finite-difference R1 gradient's error against the exact one on the same
batch and W/sigma, per parameter (from d_step --fd-error).
"""
import argparse
import os
import subprocess
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PHASES = ("forward", "loss", "backward", "r1", "update")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))
from discriminator_torch import torch_discriminator  # noqa: E402  GRAF's D in torch (float64)


class TorchStep:
    def __init__(self, batch, ndf, seed):
        torch.manual_seed(seed)
        self.m = torch_discriminator(32, ndf).float().train()
        self.opt = torch.optim.RMSprop(self.m.parameters(), lr=1e-4, alpha=0.99, eps=1e-8)
        g = torch.Generator().manual_seed(seed)
        self.xr, self.xf = (torch.rand(batch, 3, 32, 32, generator=g) * 2 - 1 for _ in range(2))
        self.ones, self.zeros = torch.ones(batch), torch.zeros(batch)

    def step(self, r1, update, phase=None):
        """One D step; phase (a dict) accumulates the seconds of each phase."""
        t = [time.perf_counter()]

        def mark(p):
            if phase is not None:
                now = time.perf_counter()
                phase[p] = phase.get(p, 0.0) + now - t[0]
                t[0] = now

        self.opt.zero_grad(set_to_none=True)
        mark("update")
        x = self.xr.clone().requires_grad_(r1)  # GRAF: x_real.requires_grad_() for R1
        d_real = self.m.main(x).view(-1)
        mark("forward")
        loss = F.binary_cross_entropy_with_logits(d_real, self.ones)
        mark("loss")
        loss.backward(retain_graph=r1)
        mark("backward")
        if r1:  # compute_grad2 on GRAF's flat [B*K*K, 3] pixels: sum over channels, mean over pixels
            g = torch.autograd.grad(d_real.sum(), x, create_graph=True)[0]
            (10.0 * g.pow(2).sum(1).mean()).backward()
            mark("r1")
        d_fake = self.m.main(self.xf).view(-1)  # no d_x wanted, as in ours
        mark("forward")
        loss = F.binary_cross_entropy_with_logits(d_fake, self.zeros)
        mark("loss")
        loss.backward()
        mark("backward")
        if update:
            self.opt.step()
        mark("update")


def torch_block(ts, r1, update, args, phases=False):
    """Median wall ms, cpu ms (and per-phase ms) of one block of torch steps."""
    for _ in range(args.warmup):
        ts.step(r1, update)
    wall, cpu, ph = [], [], []
    for _ in range(args.repeats):
        time.sleep(args.sleep_ms / 1e3)
        p = {} if phases else None
        c, t = time.process_time(), time.perf_counter()
        ts.step(r1, update, p)
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
        if phases:
            ph.append([p.get(k, 0.0) * 1e3 for k in PHASES])
    out = {"wall": float(np.median(wall)), "cpu": float(np.median(cpu))}
    if phases:
        out["phases"] = dict(zip(PHASES, np.median(np.array(ph), axis=0).tolist()))
    return out


def run_c(exe, args, extra):
    cmd = [exe, "--batch", str(args.batch), "--ndf", str(args.ndf), "--repeats", str(args.repeats),
           "--warmup", str(args.warmup), "--sleep-ms", str(args.sleep_ms), "--seed", str(args.seed)] + extra
    env = dict(os.environ)
    if args.pocl_threads:
        env["POCL_MAX_PTHREAD_COUNT"] = str(args.pocl_threads)  # PoCL 3's CPU device: its compute units
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        sys.exit(f"bench_d_step: {' '.join(cmd)} failed: {r.stderr.strip()}")
    return r.stdout.splitlines()


def c_block(exe, method, update, args, phases=False):
    extra = ["--method", method] + (["--update"] if update else []) + (["--phases"] if phases else [])
    out = {}
    for line in run_c(exe, args, extra):
        w = line.split()
        if w[0] == "device":
            out["device"] = line[len("device "):]
        elif w[0] == "compute_units":
            out["units"] = int(w[1])
        elif w[0] == "median":
            out["wall"], out["cpu"] = float(w[2]), float(w[4])
        elif w[:2] == ["phases", "median"]:
            out["phases"] = {w[i]: float(w[i + 1]) for i in range(2, len(w), 2)}
    return out


def med(blocks, key):
    return float(np.median([b[key] for b in blocks]))


def spread(blocks):
    """Lowest-highest block median (wall ms): how much the load moved them."""
    v = [b["wall"] for b in blocks]
    return f"{min(v):.0f}-{max(v):.0f}"


def med_phase(blocks, p):
    return float(np.median([b["phases"][p] for b in blocks]))


def lscpu_model():
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "?"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=7, help="timed steps per block")
    ap.add_argument("--warmup", type=int, default=2, help="untimed steps per block")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--ndf", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sleep-ms", type=float, default=20.0)
    ap.add_argument("--update", action="store_true", help="include the RMSprop step in the main rows")
    ap.add_argument("--no-phases", action="store_true", help="skip the per-phase table")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--pocl-threads", type=int, default=0,
                    help="PoCL worker threads for d_step (POCL_MAX_PTHREAD_COUNT; 0: PoCL's default)")
    ap.add_argument("--exe", default=os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")),
                                                  "bench", "d_step"))
    args = ap.parse_args()
    if args.blocks < 1 or args.repeats < 1 or args.warmup < 0:
        sys.exit("bench_d_step: --blocks and --repeats must be >= 1, --warmup >= 0")
    if not os.access(args.exe, os.X_OK):
        sys.exit(f"bench_d_step: {args.exe} not found: build it first (ninja -C build)")
    if args.threads:
        torch.set_num_threads(args.threads)

    load0 = os.getloadavg()
    ts = TorchStep(args.batch, args.ndf, args.seed)
    for r1 in (False, True):  # thread pools, oneDNN primitives and the optimiser state exist before block 1
        for _ in range(2):
            ts.step(r1, True)
    rows = (("D step (no R1)", "none", False), ("D + R1 exact", "exact", True), ("D + R1 FD", "fd", True))
    ours = {m: [] for _, m, _ in rows}
    theirs = {r1: [] for r1 in (False, True)}
    ours_ph = {"exact": [], "fd": []}
    theirs_ph = []
    device, units = "?", 0
    for _ in range(args.blocks):
        for _, method, r1 in rows:
            b = c_block(args.exe, method, args.update, args)
            device, units = b.get("device", device), b.get("units", units)
            ours[method].append(b)
            if method != "fd":  # FD is compared with torch's exact R1 blocks
                theirs[r1].append(torch_block(ts, r1, args.update, args))
        if not args.no_phases:
            for method in ("exact", "fd"):
                ours_ph[method].append(c_block(args.exe, method, True, args, phases=True))
                if method == "exact":
                    theirs_ph.append(torch_block(ts, True, True, args, phases=True))
    load1 = os.getloadavg()

    print(f"GRAF D step, B = {args.batch} real + {args.batch} fake 32x32 patches, ndf {args.ndf}, float32, "
          f"{'with' if args.update else 'without'} the RMSprop update; medians of {args.blocks} blocks "
          f"x {args.repeats} steps ({args.warmup} warm-up), {args.sleep_ms:g} ms sleep before each step")
    print(f"date {time.strftime('%Y-%m-%d %H:%M')}; CPU {lscpu_model()} ({os.cpu_count()} logical CPUs); "
          f"OpenCL device {device} ({units} compute units); torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"load average at start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
          f"at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print()
    print("| step | ours ms | torch ms | ratio | ours cpu ms | torch cpu ms | ours blocks | torch blocks |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, method, r1 in rows:
        a, b = med(ours[method], "wall"), med(theirs[r1], "wall")
        ca, cb = med(ours[method], "cpu"), med(theirs[r1], "cpu")
        note = " (torch exact)" if method == "fd" else ""
        print(f"| {label}{note} | {a:.1f} | {b:.1f} | {a / b:.2f} | {ca:.1f} | {cb:.1f} "
              f"| {spread(ours[method])} | {spread(theirs[r1])} |")
    if not args.no_phases:
        print()
        print("Per phase (D + R1 + RMSprop, a sync after every phase), ms:")
        print("| phase | ours exact | ours FD | torch exact | ratio exact | ratio FD |")
        print("|---|---:|---:|---:|---:|---:|")
        tot = [0.0, 0.0, 0.0]
        for p in PHASES:
            e, f, t = med_phase(ours_ph["exact"], p), med_phase(ours_ph["fd"], p), med_phase(theirs_ph, p)
            tot = [tot[0] + e, tot[1] + f, tot[2] + t]
            print(f"| {p} | {e:.2f} | {f:.2f} | {t:.2f} | {e / t:.2f} | {f / t:.2f} |")
        print(f"| sum of phases | {tot[0]:.1f} | {tot[1]:.1f} | {tot[2]:.1f} | {tot[0] / tot[2]:.2f} "
              f"| {tot[1] / tot[2]:.2f} |")

    print()
    print("R1 gradient, finite difference against exact (ours, same batch and W/sigma): max|diff| / max|exact|")
    rel = {}
    for line in run_c(args.exe, args, ["--fd-error"]):
        w = line.split()
        if w[0] == "fd_error":
            rel[w[1]] = (int(w[3]), float(w[9]))
        elif w[0] == "fd_error_max":
            worst = float(w[2])
        elif w[0] == "r1_value":
            values = (float(w[2]), float(w[4]))
    for name, (n, r) in rel.items():
        print(f"  {name:<22} ({n:>7} values) {r:.2e}")
    print(f"  worst {worst:.2e}; R1 value exact {values[0]:.6g}, FD {values[1]:.6g}")


if __name__ == "__main__":
    main()
