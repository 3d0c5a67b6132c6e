"""The four GRAF discriminator convolutions (32x32 patches), forward and both
backward passes: pygraf_cl.conv against torch CPU in the same run.

    python bench/bench_conv.py [--batch 16] [--repeats 9] [--tile 32,12,4 ...]

Each measurement is the median of --repeats timed calls after two warm-up
calls; our calls and torch's alternate, so that both see the same machine
load (the CPU is shared), with a --gap sleep before every timed call: PoCL's
worker threads and torch's OpenMP threads both spin for a few milliseconds
after their work, and each side would otherwise be timed against the other's
spinning (measured: torch's 512->1 forward 22 ms right after one of our
calls, 0.7 ms 5 ms later). Times include packing and waiting for the queue.
Ratio = ours / torch (below 1: we are faster). cpu = process CPU time per
call (all threads), a steadier figure when other jobs share the cores.
torch's backward passes are aten.convolution_backward with one output
mask each, the kernel autograd runs.
"""
import argparse
import datetime
import os
import platform
import subprocess
import sys
import time

import numpy as np
import pyopencl.array as cla
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import pygraf_cl.conv as conv  # noqa: E402
import pygraf_cl.norm as norm  # noqa: E402
import pygraf_cl.spectral_norm as sn  # noqa: E402
from pygraf_cl.program import default_queue  # noqa: E402

# (Cin, Cout, input size, stride, padding): graf/models/discriminator.py at 32x32.
LAYERS = [(3, 128, 32, 2, 1), (128, 256, 16, 2, 1), (256, 512, 8, 2, 1), (512, 1, 4, 1, 0)]


def timed(fn):
    c, t = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def measure(ours, theirs, repeats, gap):
    for _ in range(2):
        ours()
        theirs()
    a, b = [], []
    for _ in range(repeats):
        time.sleep(gap)
        a.append(timed(ours))
        time.sleep(gap)
        b.append(timed(theirs))
    med = lambda v, i: float(np.median([x[i] for x in v])) * 1e3  # noqa: E731
    return med(a, 0), med(b, 0), med(a, 1), med(b, 1)


def cpu_model():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--tile", action="append", default=None,
                    help="tile_m,tile_n,wg_x (repeatable; default: the library default)")
    ap.add_argument("--layers", default="0,1,2,3", help="which of the 4 layers")
    ap.add_argument("--gap", type=float, default=0.02, help="seconds of sleep before each timed call")
    ap.add_argument("--no-extra", action="store_true", help="skip instance norm / spectral norm")
    ap.add_argument("--threads", type=int, default=0,
                    help="threads for both sides (torch.set_num_threads and PoCL's "
                         "POCL_MAX_PTHREAD_COUNT); 0: their defaults")
    args = ap.parse_args()
    if args.threads > 0:  # before the first platform query (default_queue)
        os.environ["POCL_MAX_PTHREAD_COUNT"] = str(args.threads)
        torch.set_num_threads(args.threads)
    if args.repeats < 5:
        ap.error("--repeats must be >= 5")
    dtype = np.dtype(args.dtype)
    tdtype = torch.float32 if dtype == np.float32 else torch.float64
    tiles = [tuple(int(v) for v in t.split(",")) for t in args.tile] if args.tile else [None]
    queue = default_queue()
    print(f"# {datetime.date.today()}  {cpu_model()}  torch {torch.__version__} "
          f"({torch.get_num_threads()} threads)  device {queue.device.name.strip()}  "
          f"({queue.device.max_compute_units} compute units)  batch {args.batch} {dtype.name}  "
          f"median of {args.repeats}, gap {args.gap} s  load average {os.getloadavg()[0]:.2f}")
    rng = np.random.default_rng(0)
    for tile in tiles:
        label = "library default (per op: see pygraf_cl.conv.default_tile)" if tile is None else str(tile)
        print(f"\n## tile (tile_m, tile_n, wg_x) = {label}")
        print(f"{'layer':<16}{'op':<17}{'ours ms':>9}{'torch ms':>10}{'ratio':>7}"
              f"{'ours cpu':>10}{'torch cpu':>10}{'GFLOP/s':>9}")
        totals = np.zeros(4)
        for li in (int(v) for v in args.layers.split(",")):
            cin, cout, hw, s, p = LAYERS[li]
            n = args.batch
            x = rng.standard_normal((n, cin, hw, hw)).astype(dtype)
            w = (rng.standard_normal((cout, cin, 4, 4)) * 0.05).astype(dtype)
            tx, tw = torch.from_numpy(x), torch.from_numpy(w)
            ty = F.conv2d(tx, tw, stride=s, padding=p)
            dy = rng.standard_normal(tuple(ty.shape)).astype(dtype)
            tdy = torch.from_numpy(dy)
            dx_, dw_, dy_ = (cla.to_device(queue, a) for a in (x, w, dy))
            y_ = cla.empty(queue, tuple(ty.shape), dtype)
            gx_ = cla.empty(queue, x.shape, dtype)
            gw_ = cla.empty(queue, w.shape, dtype)
            ws = {op: cla.empty(queue, (conv.workspace_elements(op, x.shape, w.shape, s, p, dtype,
                                                                 tile),), dtype)
                  for op in ("forward", "backward_input", "backward_weight")}
            flops = 2.0 * n * cout * cin * 16 * ty.shape[2] * ty.shape[3]

            def ours_fwd():
                conv.conv2d_forward(dx_, dw_, None, s, p, out=y_, workspace=ws["forward"], tile=tile)
                queue.finish()

            def ours_dx():
                conv.conv2d_backward_input(dy_, dw_, x.shape, s, p, out=gx_,
                                           workspace=ws["backward_input"], tile=tile)
                queue.finish()

            def ours_dw():
                conv.conv2d_backward_weight(dx_, dy_, w.shape, s, p, out=gw_,
                                            workspace=ws["backward_weight"], tile=tile)
                queue.finish()

            def bwd(mask):
                return lambda: torch.ops.aten.convolution_backward(
                    tdy, tx, tw, None, [s, s], [p, p], [1, 1], False, [0, 0], 1, mask)

            cases = [("forward", ours_fwd, lambda: F.conv2d(tx, tw, stride=s, padding=p)),
                     ("backward_input", ours_dx, bwd([True, False, False])),
                     ("backward_weight", ours_dw, bwd([False, True, False]))]
            with torch.no_grad():
                for op, ours, theirs in cases:
                    a, b, ca, cb = measure(ours, theirs, args.repeats, args.gap)
                    totals += (a, b, ca, cb)
                    print(f"{f'{cin}->{cout} {hw}x{hw}':<16}{op:<17}{a:9.3f}{b:10.3f}{a / b:7.2f}"
                          f"{ca:10.3f}{cb:10.3f}{flops / a / 1e6:9.1f}")
        print(f"{'all':<16}{'sum':<17}{totals[0]:9.3f}{totals[1]:10.3f}{totals[0] / totals[1]:7.2f}"
              f"{totals[2]:10.3f}{totals[3]:10.3f}")
        print(f"# load average at the end {os.getloadavg()[0]:.2f}")
    if not args.no_extra:
        extra(queue, args, dtype, tdtype, rng)


def extra(queue, args, dtype, tdtype, rng):
    """Instance norm on the three normalised activations and spectral norm
    (training forward, then backward) on the four weights, against torch."""
    print(f"\n## instance norm and spectral norm\n{'tensor':<22}{'op':<17}{'ours ms':>9}"
          f"{'torch ms':>10}{'ratio':>7}")
    n = args.batch
    for c, hw in ((128, 16), (256, 8), (512, 4)):
        x = rng.standard_normal((n, c, hw, hw)).astype(dtype)
        dy = rng.standard_normal(x.shape).astype(dtype)
        X, DY = cla.to_device(queue, x), cla.to_device(queue, dy)
        Y, M, R, DX = (cla.empty_like(X), cla.empty(queue, (n, c), dtype),
                       cla.empty(queue, (n, c), dtype), cla.empty_like(X))
        tx = torch.from_numpy(x).requires_grad_(True)
        tdy = torch.from_numpy(dy)

        def ours_f():
            norm.instance_norm_forward(X, out=Y, mean=M, rstd=R)
            queue.finish()

        def ours_b():
            norm.instance_norm_backward(X, M, R, DY, out=DX)
            queue.finish()

        def torch_f():
            with torch.no_grad():
                F.instance_norm(tx, eps=1e-5)

        ty = F.instance_norm(tx, eps=1e-5)

        def torch_b():
            torch.autograd.grad(ty, tx, tdy, retain_graph=True)

        for op, a_fn, b_fn in (("forward", ours_f, torch_f), ("backward", ours_b, torch_b)):
            a, b, _, _ = measure(a_fn, b_fn, args.repeats, args.gap)
            print(f"{f'IN {n}x{c}x{hw}x{hw}':<22}{op:<17}{a:9.3f}{b:10.3f}{a / b:7.2f}")
    for cin, cout in ((3, 128), (128, 256), (256, 512), (512, 1)):
        w = (rng.standard_normal((cout, cin, 4, 4)) * 0.05).astype(dtype)
        g = rng.standard_normal(w.shape).astype(dtype)
        m = torch.nn.utils.spectral_norm(torch.nn.Conv2d(cin, cout, 4, bias=False).to(tdtype))
        with torch.no_grad():
            m.weight_orig.copy_(torch.from_numpy(w))
        u = m.weight_u.numpy().astype(dtype)
        v = m.weight_v.numpy().astype(dtype)
        W, U, V, G = (cla.to_device(queue, a) for a in (w, u, v, g))
        WSN, DW = cla.empty_like(W), cla.empty_like(W)
        SIG, WS = cla.empty(queue, (1,), dtype), cla.empty(queue, (cout + 1,), dtype)
        tg = torch.from_numpy(g)
        xin = torch.zeros(1, cin, 4, 4, dtype=tdtype)

        def ours_sn():
            sn.spectral_norm_forward_train(W, U, V, out=WSN, sigma=SIG, workspace=WS)
            sn.spectral_norm_backward(W, U, V, SIG, G, out=DW, workspace=WS)
            queue.finish()

        def torch_sn():
            m(xin)  # the pre-forward hook: one power iteration and W / sigma
            torch.autograd.grad(m.weight, m.weight_orig, tg)

        a, b, _, _ = measure(ours_sn, torch_sn, args.repeats, args.gap)
        print(f"{f'SN {cout}x{cin}x4x4':<22}{'train fwd + bwd':<17}{a:9.3f}{b:10.3f}{a / b:7.2f}")


if __name__ == "__main__":
    main()
