"""GRAF's MLP GEMMs and the whole 8×256 conditional radiance field:
pygraf_cl's kernels vs torch on the CPU, in the same run.

    python bench/bench_mlp.py                       # GEMMs at 8192 and 32768 rows, network
    python bench/bench_mlp.py --points 65536 --repeats 9 --json out.json
    python bench/bench_mlp.py --threads 1 --cpu-time  # both single-threaded, CPU-time rates
    python bench/bench_mlp.py --sweep-only          # tile/work-group sweep on one layer

GEMMs (one layer at each of GRAF's shapes, K→N as torch runs them: 191→256
layer 0, 256→256 trunk, 447→256 skip, 411→128 view): ours = forward + bias +
ReLU, input gradient + ReLU mask, weight gradient + bias gradient; torch =
its best path, the bare GEMM into preallocated outputs (torch.addmm(b, X, Wᵀ,
out=), torch.mm(G, W, out=), torch.mm(Gᵀ, X, out=)), so ours carries the
extra elementwise work. GFLOP/s = 2·M·N·K / time for both.

Peak: the bench's own register-only FMA loop (12 independent chains of the
device's native float vector width), so "% peak" is of what this machine
delivered in this run.

Network: GRAF's default (graf.md §1.4): trunk 8×256 with the skip at 4, input
[PE(x) 63 | z_s 128], colour branch [feature 256 | PE(d) 27 | z_a 128] → 128 → 3;
4 images, points split evenly between them. torch runs GRAF's module on the
concatenated per-point input (what GRAF does, autograd, a fresh graph per
step); pygraf_cl runs ConditionalRadianceField (latent codes as per-image
biases), float32. "fwd+bwd" = one forward with the graph kept + backward,
torch as GRAF runs it. FLOP counts are "nominal", GRAF's network as torch runs
it: forward 2·675,328 FLOP per point, backward 2·1,301,760 (all dW, db and
every input gradient autograd computes, i.e. all but layer 0's); "executed" is
what our kernels do (latent columns folded into per-image biases, no input
gradient of the encodings): 2·593,408 forward, 2·1,151,104 backward.

Timing: torch and ours alternate within each repeat (the CPU is shared and
noisy; alternating exposes both to the same load), medians of --repeats after
one warm-up, queue.finish() included in ours. torch uses as many threads as
PoCL has compute units. --cpu-time rates both by process CPU time instead of
wall time (meaningful with --threads 1, where nobody spins: it excludes the
time other tenants hold the CPU).
"""
import argparse
import datetime
import json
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

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

import pygraf_cl.mlp as mlp  # noqa: E402
from oracle import pocl_queue  # noqa: E402

CFG = dict(depth=8, width=256, skips=(4,), input_ch=63, z_shape_dim=128, input_ch_views=27,
           z_app_dim=128)
NOMINAL_FWD, NOMINAL_BWD = 2 * 675_328, 2 * 1_301_760
EXEC_FWD, EXEC_BWD = 2 * 593_408, 2 * 1_151_104
IMAGES = 4
# GRAF's GEMM shapes (K, N) as torch runs them: layer 0, trunk, skip, view layer.
SHAPES = ((191, 256), (256, 256), (447, 256), (411, 128))
OPS = ("fwd", "dX", "dW")

# GRAF's NeRF module, transcribed once for all tests (tests/graf_torch.py).
from graf_torch import NeRF as GrafNeRF  # noqa: E402

CLOCK = time.perf_counter  # --cpu-time: time.process_time


def timed(fn, sync=None):
    t0 = CLOCK()
    fn()
    if sync:
        sync()
    return CLOCK() - t0


def race(ours, theirs, queue, repeats):
    """Medians (ours, torch) in seconds, the two alternating after a warm-up."""
    ours()
    queue.finish()
    theirs()
    a, b = [], []
    for _ in range(repeats):
        a.append(timed(ours, queue.finish))
        b.append(timed(theirs))
    return statistics.median(a), statistics.median(b)


def bench_network(queue, points, repeats, tuning=None):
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

    def ours_bwd():
        field.backward(dev["d_raw"], grads=grads)

    def ours_step():
        ours_fwd()
        ours_bwd()

    def torch_fwd():
        with torch.no_grad():
            net(x)

    out = {}

    def torch_bwd():
        net.zero_grad(set_to_none=False)
        out["raw"].backward(d_raw_t, retain_graph=True)

    def torch_step():  # as GRAF's generator step runs it: a fresh graph, then backward
        net.zero_grad(set_to_none=False)
        net(x).backward(d_raw_t)

    res = {"forward": race(ours_fwd, torch_fwd, queue, repeats)}
    ours_fwd()  # backward reads the last forward's activations
    queue.finish()
    out["raw"] = net(x)
    res["backward"] = race(ours_bwd, torch_bwd, queue, repeats)
    out.clear()
    res["fwd+bwd"] = race(ours_step, torch_step, queue, repeats)
    return res


PEAK_SRC = """
__kernel void peak(__global float *out, const int iters) {
    VT a[12];
    for (int j = 0; j < 12; ++j) a[j] = (VT)(get_global_id(0) + j);
    const VT m = (VT)(0.999f), c = (VT)(0.001f);
    for (int i = 0; i < iters; ++i) {
        a[0] = fma(a[0], m, c); a[1] = fma(a[1], m, c); a[2] = fma(a[2], m, c);
        a[3] = fma(a[3], m, c); a[4] = fma(a[4], m, c); a[5] = fma(a[5], m, c);
        a[6] = fma(a[6], m, c); a[7] = fma(a[7], m, c); a[8] = fma(a[8], m, c);
        a[9] = fma(a[9], m, c); a[10] = fma(a[10], m, c); a[11] = fma(a[11], m, c);
    }
    VT s = a[0];
    for (int j = 1; j < 12; ++j) s += a[j];
    out[get_global_id(0)] = s.s0 + s.s1;
}"""


def measure_peak(queue, repeats):
    """float32 FMA peak of the OpenCL device: 12 independent fma chains of the
    native vector width per work-item (12 of 16 ymm on AVX2, so nothing
    spills), one work-group per compute unit × 32. Returns GFLOP/s by CLOCK."""
    vw = max(2, queue.device.native_vector_width_float)
    prg = cl.Program(queue.context, PEAK_SRC).build(options=f"-DVT=float{vw}")
    k = cl.Kernel(prg, "peak")
    groups = 32 * queue.device.max_compute_units
    out = cla.empty(queue, (groups,), np.float32)
    iters = 200_000
    run = lambda: k(queue, (groups,), (1,), out.data, np.int32(iters))  # noqa: E731
    run()
    queue.finish()
    times = [timed(run, queue.finish) for _ in range(repeats)]
    return groups * iters * 12 * vw * 2 / statistics.median(times) / 1e9


def gemm_case(queue, M, K, N, seed=1):
    """Inputs, outputs and the (ours, torch) callables per op for one layer."""
    rng = np.random.default_rng(seed)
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
    WtT = Wt.t()
    Yt, dXt, dWt = torch.empty(M, N), torch.empty(M, K), torch.empty(N, K)
    ours = {"fwd": lambda t: mlp.linear_forward(x, wt, b=bd, relu=True, out=y, tuning=t),
            "dX": lambda t: mlp.linear_backward_input(g, w, x_mask=x, out=dx, tuning=t),
            "dW": lambda t: mlp.linear_backward_weight(g, x=x, dw=dw, db=db, scratch=scratch,
                                                       tuning=t)}
    theirs = {"fwd": lambda: torch.addmm(bt, Xt, WtT, out=Yt),
              "dX": lambda: torch.mm(Gt, Wt, out=dXt),
              "dW": lambda: torch.mm(Gt.t(), Xt, out=dWt)}
    return ours, theirs


def bench_gemms(queue, points, repeats, peak):
    rows = []
    for M in points:
        for K, N in SHAPES:
            ours, theirs = gemm_case(queue, M, K, N)
            flop = 2 * M * N * K
            for op in OPS:
                mine, other = race(lambda: ours[op](None), theirs[op], queue, repeats)
                r = dict(op=op, M=M, K=K, N=N, ours_gflops=flop / mine / 1e9,
                         torch_gflops=flop / other / 1e9, ratio=other / mine,
                         ours_ms=mine * 1e3, torch_ms=other * 1e3)
                r["ours_peak"], r["torch_peak"] = r["ours_gflops"] / peak, r["torch_gflops"] / peak
                rows.append(r)
                print(f"| {op:3s} | {M:6d} | {K:3d}→{N:3d} | {r['ours_gflops']:6.1f} | "
                      f"{100 * r['ours_peak']:4.0f} % | {r['torch_gflops']:6.1f} | "
                      f"{100 * r['torch_peak']:4.0f} % | {r['ratio']:4.2f} |", flush=True)
    return rows


T = mlp.LinearTuning
# Candidate tilings of one 256→256 layer (the device's row first).
SWEEP = {
    "fwd": [T(6, 16, 8, 4), T(6, 16, 4, 8), T(5, 16, 8, 4), T(4, 24, 8, 4), T(8, 32, 8, 4)],
    "dX": [T(6, 16, 8, 4), T(5, 16, 8, 4), T(4, 24, 8, 4), T(8, 32, 8, 4)],
    "dW": [T(6, 16, 16, 43), T(6, 16, 16, 16), T(5, 16, 16, 52), T(8, 32, 8, 32)],
}


def sweep(queue, M, repeats, row):
    ours, theirs = gemm_case(queue, M, 256, 256)
    flop = 2 * M * 256 * 256
    op_names = dict(zip(OPS, mlp.OPS))
    for op, tunings in SWEEP.items():
        tunings = [mlp.device_tuning(queue.device, op_names[op], np.float32, 256)] + tunings
        for t in dict.fromkeys(tunings):
            mine, other = race(lambda: ours[op](t), theirs[op], queue, repeats)
            print(f"  {op:3s} tile {t.tile_m:2d}x{t.tile_n:<2d} wg {t.wg_x:2d}x{t.wg_y:<2d}  "
                  f"ours {flop / mine / 1e9:6.1f} GF/s  torch {flop / other / 1e9:6.1f}  "
                  f"ratio {other / mine:4.2f}", flush=True)


def main():
    global CLOCK
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, nargs="+", default=[8192, 32768])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sweep-points", type=int, default=32768)
    ap.add_argument("--sweep-only", action="store_true")
    ap.add_argument("--sweep", action="store_true", help="also run the tile sweep")
    ap.add_argument("--no-network", action="store_true")
    ap.add_argument("--no-gemm", action="store_true")
    ap.add_argument("--cpu-time", action="store_true", help="rate by process CPU time")
    ap.add_argument("--json", help="also write the JSON summary to this file")
    ap.add_argument("--threads", type=int, default=0,
                    help="threads for both PoCL and torch (default: PoCL's compute units)")
    args = ap.parse_args()
    if args.cpu_time:
        CLOCK = time.process_time

    queue = pocl_queue()
    if queue is None:
        sys.exit("no OpenCL CPU device")
    dev = queue.device
    torch.set_num_threads(dev.max_compute_units)
    row = mlp.row_for(dev)
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                if line.startswith("model name")), platform.processor())
    load = os.getloadavg()
    info = dict(date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="minutes"),
                cpu=cpu, logical_cpus=os.cpu_count(), load=load,
                opencl=f"{dev.platform.version} / {dev.name}", compute_units=dev.max_compute_units,
                native_float_width=dev.native_vector_width_float, tuning_row=row.name,
                torch=torch.__version__, torch_threads=torch.get_num_threads(),
                clock="process CPU time" if args.cpu_time else "wall", repeats=args.repeats)
    print(f"# {info['date']}  CPU: {cpu} ({os.cpu_count()} logical), load {load[0]:.1f}")
    print(f"# OpenCL: {info['opencl']}, {dev.max_compute_units} CUs, native float width "
          f"{dev.native_vector_width_float}; tuning row: {row.name}")
    print(f"# torch {torch.__version__}, {torch.get_num_threads()} threads; float32; medians of "
          f"{args.repeats} (alternating), after warm-up; clock: {info['clock']}")
    peak = measure_peak(queue, args.repeats)
    info["peak_gflops"] = peak
    print(f"# float32 FMA peak (this run): {peak:.0f} GFLOP/s")
    summary = dict(machine=info, gemm=[], network=[])
    if args.sweep_only:
        sweep(queue, args.sweep_points, args.repeats, row)
        return
    if not args.no_gemm:
        print("\n## GEMMs, one layer; ratio = torch time / ours (torch: bare GEMM into "
              "preallocated outputs)\n")
        print("| op | rows | K→N | ours GFLOP/s | ours % peak | torch GFLOP/s | torch % peak | ratio |")
        print("|---|---:|---|---:|---:|---:|---:|---:|")
        summary["gemm"] = bench_gemms(queue, args.points, args.repeats, peak)
    if not args.no_network:
        print("\n## GRAF MLP (8x256, skip 4, colour branch), nominal GFLOP/s; ratio = torch "
              "time / ours\n")
        print("| points | phase | ours (executed) | torch | ratio | ours ms | torch ms |")
        print("|---:|---|---:|---:|---:|---:|---:|")
        for points in args.points:
            res = bench_network(queue, points, args.repeats)
            for phase, nominal, executed in (("forward", NOMINAL_FWD, EXEC_FWD),
                                             ("backward", NOMINAL_BWD, EXEC_BWD),
                                             ("fwd+bwd", NOMINAL_FWD + NOMINAL_BWD,
                                              EXEC_FWD + EXEC_BWD)):
                ours, theirs = res[phase]
                r = dict(points=points, phase=phase, ours_gflops=nominal * points / ours / 1e9,
                         ours_executed_gflops=executed * points / ours / 1e9,
                         torch_gflops=nominal * points / theirs / 1e9, ratio=theirs / ours,
                         ours_ms=ours * 1e3, torch_ms=theirs * 1e3)
                summary["network"].append(r)
                print(f"| {points} | {phase} | {r['ours_gflops']:.1f} ({r['ours_executed_gflops']:.1f})"
                      f" | {r['torch_gflops']:.1f} | {r['ratio']:.2f} | {r['ours_ms']:.0f} | "
                      f"{r['torch_ms']:.0f} |", flush=True)
    if args.sweep:
        print(f"\n## tile/work-group sweep: one 256->256 layer, {args.sweep_points} rows; "
              "first row = the device's")
        sweep(queue, args.sweep_points, args.repeats, row)
    summary["machine"]["load_after"] = os.getloadavg()
    text = json.dumps(summary)
    print("\n# JSON summary\n" + text)
    if args.json:
        with open(args.json + ".tmp", "w") as f:
            f.write(text + "\n")
        os.replace(args.json + ".tmp", args.json)


if __name__ == "__main__":
    main()
