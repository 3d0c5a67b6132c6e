"""GRAF's 8×256 conditional radiance field MLP: pygraf_cl's kernels vs torch
on the CPU, in the same run.

    python bench/bench_mlp.py                      # 8192 and 32768 points
    python bench/bench_mlp.py --points 65536 --repeats 9
    python bench/bench_mlp.py --sweep-only         # tile/work-group sweep on one layer
    python bench/bench_mlp.py --threads 1          # both sides single-threaded

Sweep rows also give "per CPU-second": FLOP per second of process CPU time
times the compute units, i.e. throughput while actually running; on a shared
machine it compares our tunings more stably than wall time (torch's OpenMP
threads spin while waiting, so it is not given for torch).

Network: GRAF's default (graf.md §1.4): trunk 8×256 with the skip at 4, input
[PE(x) 63 | z_s 128], colour branch [feature 256 | PE(d) 27 | z_a 128] → 128 → 3;
4 images, points split evenly between them. torch runs GRAF's module on the
concatenated per-point input (what GRAF does); pygraf_cl runs
ConditionalRadianceField (latent codes as per-image biases), float32.

FLOP counts. "nominal" is GRAF's network as torch runs it: forward 2·675,328
FLOP per point; backward (all dW, db and every input gradient autograd
computes, i.e. all but layer 0's) 2·1,301,760. Both sides are rated by that
same count, so the GFLOP/s ratio is the speed ratio. "executed" is what the
kernels actually do (latent columns folded into per-image biases, no input
gradient of the encodings): 2·593,408 forward, 2·1,151,104 backward.

Timing: torch and ours alternate within each repeat (the CPU is shared and
noisy; alternating exposes both to the same load), medians of --repeats after
one warm-up, queue.finish() included in ours. torch uses as many threads as
PoCL has compute units.
"""
import argparse
import datetime
import os
import platform
import statistics
import sys
import time


def _early_threads():
    """--threads must reach PoCL before it starts: POCL_MAX_PTHREAD_COUNT is
    PoCL 3.1's name (4.0+ also reads POCL_CPU_MAX_CU_COUNT)."""
    if "--threads" in sys.argv:
        n = sys.argv[sys.argv.index("--threads") + 1]
        os.environ["POCL_MAX_PTHREAD_COUNT"] = os.environ["POCL_CPU_MAX_CU_COUNT"] = n


_early_threads()

import numpy as np  # noqa: E402
import pyopencl as cl  # noqa: E402
import pyopencl.array as cla  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

import pygraf_cl.mlp as mlp  # noqa: E402
from oracle import pocl_queue  # noqa: E402

CFG = dict(depth=8, width=256, skips=(4,), input_ch=63, z_shape_dim=128, input_ch_views=27,
           z_app_dim=128)
NOMINAL_FWD, NOMINAL_BWD = 2 * 675_328, 2 * 1_301_760
EXEC_FWD, EXEC_BWD = 2 * 593_408, 2 * 1_151_104
IMAGES = 4


# GRAF's NeRF module, transcribed once for all tests (tests/graf_torch.py).
from graf_torch import NeRF as GrafNeRF  # noqa: E402


def timed(fn, sync=None):
    t0 = time.perf_counter()
    fn()
    if sync:
        sync()
    return time.perf_counter() - t0


def race(ours, theirs, queue, repeats):
    """Medians (ours, torch) in seconds, the two alternating."""
    ours()
    queue.finish()
    theirs()
    a, b = [], []
    for _ in range(repeats):
        a.append(timed(ours, queue.finish))
        b.append(timed(theirs))
    return statistics.median(a), statistics.median(b), min(a), min(b)


def bench_network(queue, points, repeats, tuning):
    torch.manual_seed(0)
    net = GrafNeRF().float()
    field = mlp.ConditionalRadianceField.from_state_dict(queue, net.state_dict(), dtype=np.float32,
                                                         tuning=tuning, **CFG)
    rng = np.random.default_rng(0)
    R = points // IMAGES
    pe_x = rng.standard_normal((points, 63)).astype(np.float32)
    pe_d = rng.standard_normal((points, 27)).astype(np.float32)
    z = rng.standard_normal((IMAGES, 256)).astype(np.float32)
    d_raw = rng.standard_normal((points, 4)).astype(np.float32)
    dev = {n: cla.to_device(queue, v) for n, v in
           (("pe_x", pe_x), ("pe_d", pe_d), ("z_s", z[:, :128].copy()), ("z_a", z[:, 128:].copy()),
            ("d_raw", d_raw))}
    rows = np.arange(points) // R
    x = torch.from_numpy(np.concatenate([pe_x, z[rows, :128], pe_d, z[rows, 128:]], 1))
    d_raw_t = torch.from_numpy(d_raw)
    grads = {n: cla.empty(queue, s, np.float32) for n, s in field.parameter_shapes().items()}

    def ours_fwd():
        field.forward(dev["pe_x"], dev["z_s"], dev["pe_d"], dev["z_a"], rows_per_image=R)

    def torch_fwd():
        with torch.no_grad():
            net(x)

    def ours_bwd():
        field.backward(dev["d_raw"], grads=grads)

    out = {}

    def torch_bwd():
        net.zero_grad(set_to_none=False)
        out["raw"].backward(d_raw_t, retain_graph=True)

    res = {"forward": race(ours_fwd, torch_fwd, queue, repeats)}
    ours_fwd()  # backward reads the last forward's activations
    queue.finish()
    out["raw"] = net(x)
    res["backward"] = race(ours_bwd, torch_bwd, queue, repeats)
    return res


PEAK_SRC = """
__kernel void peak(__global float *out, const int iters) {
    float16 a[12];
    for (int j = 0; j < 12; ++j) a[j] = (float16)(get_global_id(0) + j);
    const float16 m = (float16)(0.999f), c = (float16)(0.001f);
    for (int i = 0; i < iters; ++i) {
        a[0] = fma(a[0], m, c); a[1] = fma(a[1], m, c); a[2] = fma(a[2], m, c);
        a[3] = fma(a[3], m, c); a[4] = fma(a[4], m, c); a[5] = fma(a[5], m, c);
        a[6] = fma(a[6], m, c); a[7] = fma(a[7], m, c); a[8] = fma(a[8], m, c);
        a[9] = fma(a[9], m, c); a[10] = fma(a[10], m, c); a[11] = fma(a[11], m, c);
    }
    float16 s = a[0];
    for (int j = 1; j < 12; ++j) s += a[j];
    out[get_global_id(0)] = s.s0 + s.s7 + s.sf;
}"""


def measure_peak(queue, repeats):
    """float32 FMA peak of the OpenCL device: 12 independent float16 fma chains per
    work-item, registers only. Returns (wall GFLOP/s, GFLOP per CPU-second × CUs)."""
    k = cl.Kernel(cl.Program(queue.context, PEAK_SRC).build(), "peak")
    out = cla.empty(queue, (64,), np.float32)
    iters = 40_000
    run = lambda: k(queue, (64,), (1,), out.data, np.int32(iters))  # noqa: E731
    run()
    queue.finish()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run()
        queue.finish()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    flop = 64 * iters * 12 * 16 * 2
    cus = queue.device.max_compute_units
    return flop / statistics.median(wall) / 1e9, cus * flop / statistics.median(cpu) / 1e9


def race_cpu(ours, theirs, queue, repeats):
    """As race, plus the median process CPU time of ours (all PoCL threads)."""
    ours()
    queue.finish()
    theirs()
    a, b, c = [], [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        ours()
        queue.finish()
        a.append(time.perf_counter() - t0)
        c.append(time.process_time() - c0)
        b.append(timed(theirs))
    return statistics.median(a), statistics.median(b), statistics.median(c)


def bench_layer(queue, points, repeats, op, tunings):
    """One 256→256 trunk layer, one op per tuning, against torch:
    fwd: linear + bias + ReLU; dX: input gradient masked by the input's ReLU;
    dW: weight and bias gradients."""
    rng = np.random.default_rng(1)
    M, K, N = points, 256, 256
    X = np.maximum(rng.standard_normal((M, K)), 0).astype(np.float32)
    W = (rng.standard_normal((N, K)) / 16).astype(np.float32)
    b = rng.standard_normal(N).astype(np.float32)
    G = rng.standard_normal((M, N)).astype(np.float32)
    x, w, bd, g = (cla.to_device(queue, a) for a in (X, W, b, G))
    wt = mlp.linear_transpose(w)
    y = cla.empty(queue, (M, N), np.float32)
    dx = cla.empty(queue, (M, K), np.float32)
    dw = cla.empty(queue, (N, K), np.float32)
    db = cla.empty(queue, (N,), np.float32)
    scratch = cla.empty(queue, (mlp.linear_backward_weight_scratch_elements(M, N, K),), np.float32)
    Xt, Wt, bt, Gt = (torch.from_numpy(a) for a in (X, W, b, G))
    flop = 2 * M * N * K
    cus = queue.device.max_compute_units
    ours = {"fwd": lambda t: mlp.linear_forward(x, wt, b=bd, relu=True, out=y, tuning=t),
            "dX": lambda t: mlp.linear_backward_input(g, w, x_mask=x, out=dx, tuning=t),
            "dW": lambda t: mlp.linear_backward_weight(g, x=x, dw=dw, db=db, scratch=scratch,
                                                       tuning=t)}[op]
    theirs = {"fwd": lambda: F.relu(F.linear(Xt, Wt, bt)), "dX": lambda: (Gt @ Wt) * (Xt > 0),
              "dW": lambda: (Gt.T @ Xt, Gt.sum(0))}[op]
    for t in tunings:
        mine, other, cpu = race_cpu(lambda: ours(t), theirs, queue, repeats)
        print(f"  {op:3s} tile {t.tile_m:2d}x{t.tile_n:<2d} wg {t.wg_x:2d}x{t.wg_y:<2d}  "
              f"ours {flop / mine / 1e9:6.1f} GF/s  torch {flop / other / 1e9:6.1f}  "
              f"ratio {other / mine:4.2f}   ours per CPU-second x{cus}: {cus * flop / cpu / 1e9:6.1f}",
              flush=True)


T = mlp.LinearTuning
# First of each list = the default (graf_linear_default_tuning).
SWEEP = {
    "fwd": [T(8, 32, 8, 4), T(8, 32, 8, 16), T(12, 32, 8, 4), T(14, 32, 8, 2), T(6, 64, 4, 8),
            T(4, 64, 4, 8), T(8, 16, 16, 2)],
    "dX": [T(8, 32, 8, 4), T(12, 32, 8, 4), T(14, 32, 8, 2), T(6, 64, 4, 8)],
    "dW": [T(8, 32, 8, 32), T(8, 32, 8, 4), T(8, 32, 8, 16), T(4, 64, 4, 64), T(6, 64, 4, 43),
           T(12, 32, 8, 22)],
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, nargs="+", default=[8192, 32768])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--sweep-points", type=int, default=32768)
    ap.add_argument("--sweep-only", action="store_true")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--threads", type=int, default=0,
                    help="threads for both PoCL and torch (default: PoCL's compute units)")
    args = ap.parse_args()

    queue = pocl_queue()
    if queue is None:
        sys.exit("no OpenCL CPU device")
    dev = queue.device
    torch.set_num_threads(dev.max_compute_units)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                if line.startswith("model name")), platform.processor())
    print(f"# {datetime.date.today()}  CPU: {cpu}  ({os.cpu_count()} logical CPUs)")
    print(f"# OpenCL: {dev.platform.version} / {dev.name}, {dev.max_compute_units} compute units")
    print(f"# torch {torch.__version__}, {torch.get_num_threads()} threads; float32; "
          f"medians of {args.repeats} (alternating), after warm-up")
    peak_wall, peak_cpu = measure_peak(queue, args.repeats)
    print(f"# OpenCL float32 FMA peak: {peak_wall:.0f} GFLOP/s wall, {peak_cpu:.0f} per CPU-second "
          f"x{dev.max_compute_units} (the CPU is shared: CPU-second rates exclude time others "
          "hold it)")

    if not args.sweep_only:
        print("\n## GRAF MLP (8x256, skip 4, colour branch), nominal GFLOP/s; ratio = torch time / ours")
        for points in args.points:
            res = bench_network(queue, points, args.repeats, None)
            for phase, nominal, executed in (("forward", NOMINAL_FWD, EXEC_FWD),
                                             ("backward", NOMINAL_BWD, EXEC_BWD)):
                ours, theirs, ours_min, theirs_min = res[phase]
                print(f"{points:6d} points {phase:8s}  ours {nominal * points / ours / 1e9:6.1f} "
                      f"(executed {executed * points / ours / 1e9:6.1f})  torch "
                      f"{nominal * points / theirs / 1e9:6.1f}  ratio {theirs / ours:4.2f}  "
                      f"[ms: ours {ours * 1e3:.1f} (min {ours_min * 1e3:.1f}), torch "
                      f"{theirs * 1e3:.1f} (min {theirs_min * 1e3:.1f})]", flush=True)
    if not args.no_sweep:
        print(f"\n## tile/work-group sweep: one 256->256 layer, {args.sweep_points} rows; "
              "ratio = torch time / ours; first row = default")
        for op, tunings in SWEEP.items():
            bench_layer(queue, args.sweep_points, args.repeats, op, tunings)


if __name__ == "__main__":
    main()
