"""Data-parallel training over MPI (docs/mpi.md): iterations per second of
`graf-cl train` at 1 process and at N ranks (mpirun) at the same global
batch, one PoCL thread per process, and the all-reduce's share of a step;
then the step-time model for GRAF's sizes over a network.

    ninja -C build && python bench/bench_mpi.py [--ranks 2] [--batch 4]
        [--iterations 8] [--warmup 2] [--blocks 3] [--config configs/chairs_tiny.yaml]
        [--threads 1 (POCL_MAX_PTHREAD_COUNT per process)]

Method. Blocks alternate a 1-process run and an N-rank run (each a fresh
`graf-cl train`, so kernel builds are in the untimed --warmup iterations);
a run's figure is the median over its timed iterations of log.jsonl's
step_seconds (rank 0's graf_trainer_step wall time, which includes waiting
for the other ranks in the all-reduce) and allreduce_seconds (the two
gradient exchanges: copy out, MPI_Allreduce, copy back; mpi_seconds is the
MPI call alone); a row is the median of the block figures, "range" the
lowest and highest block. PoCL 3.1's pthread device reads
POCL_MAX_PTHREAD_COUNT (newer PoCL: POCL_CPU_MAX_CU_NUM; both are set).

The model (printed last, no measurement): step(N) = compute/N + allreduce,
allreduce = 2·(N−1)/N · bytes / bandwidth + 2·(N−1)·latency (a ring
all-reduce, what Open MPI uses for large buffers), bytes = 4·(G + D
parameters with gradients) of GRAF's default networks, and the batch
limit N ≤ batch_size (each rank needs an image).
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def graf_parameter_counts():
    """G and D of GRAF's default config (graf.md §3-4): NeRF 8x256 with the
    skip at 4, positional encodings 10/4, z 128+128; DCDiscriminator imsize
    32, ndf 64 (spectral-norm u, v are not exchanged)."""
    pts_in = 3 + 3 * 2 * 10 + 128      # x, sin/cos of 10 octaves, z_shape
    views_in = 3 + 3 * 2 * 4 + 128     # d, 4 octaves, z_appearance
    W = 256
    g = pts_in * W + W                                        # pts_linears.0
    for i in range(1, 8):
        fan_in = W + pts_in if i == 5 else W                  # the skip feeds layer 5
        g += fan_in * W + W
    g += W * W + W                                            # feature_linear
    g += W + 1                                                # alpha_linear
    g += (W + views_in) * (W // 2) + W // 2                   # views_linears.0
    g += (W // 2) * 3 + 3                                     # rgb_linear
    ndf = 64
    chans = [3, 2 * ndf, 4 * ndf, 8 * ndf]                    # imsize 32: three stride-2 convs
    d = sum(a * b * 16 for a, b in zip(chans, chans[1:])) + chans[-1] * 16
    return g, d


def run(exe, config, data, out, ranks, iterations, batch, threads):
    env = dict(os.environ, POCL_MAX_PTHREAD_COUNT=str(threads), POCL_CPU_MAX_CU_NUM=str(threads),
               GRAF_CL_MPI_SPLIT_WAIT="1")
    cmd = [exe, "train", config, "--data", data, "--out", out, "--iterations", str(iterations),
           "--set", "training.print_every=1", "--set", f"training.batch_size={batch}"]
    if ranks:
        mpirun = shutil.which("mpirun")
        if not mpirun:
            sys.exit("bench_mpi: mpirun not found (apt-get install openmpi-bin libopenmpi-dev)")
        cmd = [mpirun, "-np", str(ranks), "--oversubscribe"] + (["--allow-run-as-root"] if os.geteuid() == 0 else []) + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode:
        sys.exit(f"bench_mpi: {' '.join(cmd)} failed:\n{r.stderr}")
    return [json.loads(line) for line in open(os.path.join(out, "log.jsonl"))]


def exchanged_floats(checkpoint):
    """Floats with gradients: generator.* and discriminator.*.weight_orig."""
    from safetensors import safe_open
    with safe_open(checkpoint, "np") as f:
        return sum(int(np.prod(f.get_slice(k).get_shape())) for k in f.keys()
                   if k.startswith("generator.") or (k.startswith("discriminator.") and k.endswith("weight_orig")))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--batch", type=int, default=4, help="the global batch (training.batch_size)")
    ap.add_argument("--iterations", type=int, default=8, help="timed iterations per run")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1, help="PoCL threads per process")
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "chairs_tiny.yaml"))
    ap.add_argument("--build", default=os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")))
    a = ap.parse_args()
    exe = os.path.join(a.build, "graf-cl")
    tmp = tempfile.mkdtemp(prefix="bench_mpi_")
    data = os.path.join(tmp, "data")
    subprocess.run([exe, "dataset", "chairs", "--out", data, "--models", "3", "--size", "32", "--layout", "graf",
                    "--seed", "3"], check=True, capture_output=True)
    total = a.warmup + a.iterations
    rows = {1: [], a.ranks: []}
    for block in range(a.blocks):
        for ranks in (0, a.ranks):
            out = os.path.join(tmp, f"b{block}_r{ranks}")
            log = run(exe, a.config, data, out, ranks, total, a.batch, a.threads)[a.warmup:]
            step = np.median([e["step_seconds"] for e in log])
            share = np.median([e.get("allreduce_seconds", 0.0) / e["step_seconds"] for e in log])
            mpi = np.median([e.get("mpi_seconds", 0.0) for e in log])
            wait = np.median([e.get("mpi_wait_seconds", 0.0) for e in log])
            rows[ranks or 1].append((step, share, mpi, wait))
    floats = exchanged_floats(os.path.join(tmp, "b0_r0", "model.safetensors"))
    shutil.rmtree(tmp, ignore_errors=True)

    print(f"graf-cl train {os.path.relpath(a.config, ROOT)}, global batch {a.batch}, {a.threads} PoCL thread(s) "
          f"per process, {a.iterations} timed iterations x {a.blocks} blocks (machine shared with other jobs: "
          f"noisy)")
    print(f"networks: {floats:,} floats with gradients ({4 * floats / 1e3:.0f} kB exchanged per step)")
    print("allreduce: share of the step in the two exchanges (barrier wait + copies + MPI); wait: the barrier "
          "before them (the other rank still computing); mpi: the MPI_Allreduce calls alone")
    print(f"{'processes':>9} {'step s':>9} {'it/s':>7} {'range it/s':>15} {'allreduce':>10} {'wait ms':>9} "
          f"{'mpi ms':>9}")
    base = None
    for ranks in (1, a.ranks):
        steps = np.array([r[0] for r in rows[ranks]])
        step = float(np.median(steps))
        base = base or step
        share = float(np.median([r[1] for r in rows[ranks]]))
        mpi = float(np.median([r[2] for r in rows[ranks]]))
        wait = float(np.median([r[3] for r in rows[ranks]]))
        print(f"{ranks:>9} {step:>9.4f} {1 / step:>7.3f} {1 / steps.max():>7.3f}-{1 / steps.min():<7.3f} "
              f"{100 * share:>9.2f}% {1e3 * wait:>9.3f} {1e3 * mpi:>9.3f}")
    print(f"speed-up at {a.ranks} ranks: {base / float(np.median([r[0] for r in rows[a.ranks]])):.2f}x")

    g, d = graf_parameter_counts()
    nbytes = 4 * (g + d)
    print(f"\nModel for GRAF's default networks: G {g:,} + D {d:,} = {g + d:,} parameters, "
          f"{nbytes / 1e6:.1f} MB of float32 gradients per step")
    micro = os.path.join(a.build, "bench", "mpi_allreduce")
    if os.path.exists(micro):
        mpirun = [shutil.which("mpirun"), "-np", str(a.ranks), "--oversubscribe"] + \
                 (["--allow-run-as-root"] if os.geteuid() == 0 else [])
        for floats in (floats, g + d):
            r = subprocess.run(mpirun + [micro, str(floats)], capture_output=True, text=True)
            print("MPI_Allreduce alone on this machine (shared memory):",
                  r.stdout.strip() if r.returncode == 0 else r.stderr.strip())
    latency = 5e-6
    print("step(N) = compute/N + 2(N-1)/N * bytes/bandwidth + 2(N-1)*latency (5 us); GRAF's batch 8 caps N at 8")
    for compute in (0.1, 0.5):
        print(f"compute {compute} s/step on one device:")
        print(f"  {'Gbit/s':>7} {'allreduce(N=8) ms':>18} " + " ".join(f"{'S(' + str(n) + ')':>6}" for n in (2, 4, 8)))
        for gbit in (1, 10, 25, 100):
            bw = gbit * 1e9 / 8
            t_ar = lambda n: 2 * (n - 1) / n * nbytes / bw + 2 * (n - 1) * latency  # noqa: E731
            speed = [compute / (compute / n + t_ar(n)) for n in (2, 4, 8)]
            print(f"  {gbit:>7} {1e3 * t_ar(8):>18.1f} " + " ".join(f"{s:>6.2f}" for s in speed))


if __name__ == "__main__":
    main()
