"""The chairs generator's up-convolutions (chairs.md: Caffe DECONVOLUTION,
kernel 5, stride 2, pad 2, output 2H = ConvTranspose2d(k5, s2, p2,
output_padding 1), with bias), forward and both backward passes:
pygraf_cl.conv.conv_transpose2d_* against torch CPU in the same run.

    python bench/bench_conv_transpose.py [--batch 16] [--repeats 9] [--threads N]

Method as bench/bench_conv.py (alternating calls, a sleep before each timed
call, medians; ratio = ours / torch, below 1: we are faster). torch's
backward passes are aten.convolution_backward (transposed=True) with one
output mask each, what autograd runs.
"""
import argparse
import datetime
import os
import sys

import numpy as np
import pyopencl.array as cla
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pygraf_cl.conv as conv  # noqa: E402
from bench_conv import cpu_model, measure  # noqa: E402
from pygraf_cl.program import default_queue  # noqa: E402

# (C1, C2, input size): the 64-px network's RGB stream, then its mask stream.
LAYERS = [(256, 256, 8), (256, 92, 16), (92, 3, 32), (128, 92, 8), (92, 32, 16), (32, 3, 32)]
K, S, P, OP = 5, 2, 2, 1


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--gap", type=float, default=0.02, help="seconds of sleep before each timed call")
    ap.add_argument("--threads", type=int, default=0, help="threads for both sides; 0: their defaults")
    args = ap.parse_args()
    if args.threads > 0:  # before the first platform query (default_queue)
        os.environ["POCL_MAX_PTHREAD_COUNT"] = str(args.threads)
        torch.set_num_threads(args.threads)
    if args.repeats < 5:
        ap.error("--repeats must be >= 5")
    queue = default_queue()
    print(f"# {datetime.date.today()}  {cpu_model()}  torch {torch.__version__} "
          f"({torch.get_num_threads()} threads)  device {queue.device.name.strip()}  batch {args.batch} "
          f"float32  median of {args.repeats}, gap {args.gap} s  load average {os.getloadavg()[0]:.2f}")
    print(f"{'layer':<20}{'op':<17}{'ours ms':>9}{'torch ms':>10}{'ratio':>7}{'ours cpu':>10}{'torch cpu':>10}")
    rng = np.random.default_rng(0)
    totals = np.zeros(4)
    for c1, c2, hw in LAYERS:
        n = args.batch
        x = rng.standard_normal((n, c1, hw, hw)).astype(np.float32)
        w = (rng.standard_normal((c1, c2, K, K)) * 0.05).astype(np.float32)
        b = rng.standard_normal(c2).astype(np.float32)
        tx, tw, tb = (torch.from_numpy(a) for a in (x, w, b))
        ty = F.conv_transpose2d(tx, tw, tb, stride=S, padding=P, output_padding=OP)
        dy = rng.standard_normal(tuple(ty.shape)).astype(np.float32)
        tdy = torch.from_numpy(dy)
        X, W, B, DY = (cla.to_device(queue, a) for a in (x, w, b, dy))
        Y, GX, GW, GB = (cla.empty(queue, s, np.float32) for s in (ty.shape, x.shape, w.shape, b.shape))
        ws = {op: cla.empty(queue, (conv.conv_transpose2d_workspace_elements(op, x.shape, w.shape, S, P, OP),),
                            np.float32) for op in ("forward", "backward_input", "backward_weight")}

        def ours_fwd():
            conv.conv_transpose2d_forward(X, W, B, S, P, OP, out=Y, workspace=ws["forward"])
            queue.finish()

        def ours_dx():
            conv.conv_transpose2d_backward_input(DY, W, x.shape, S, P, OP, out=GX, workspace=ws["backward_input"])
            queue.finish()

        def ours_dw():
            conv.conv_transpose2d_backward_weight(X, DY, w.shape, S, P, OP, out=GW, bias_out=GB,
                                                  workspace=ws["backward_weight"])
            queue.finish()

        def bwd(mask):
            return lambda: torch.ops.aten.convolution_backward(
                tdy, tx, tw, [c2], [S, S], [P, P], [1, 1], True, [OP, OP], 1, mask)

        cases = [("forward+bias", ours_fwd, lambda: F.conv_transpose2d(tx, tw, tb, stride=S, padding=P,
                                                                      output_padding=OP)),
                 ("backward_input", ours_dx, bwd([True, False, False])),
                 ("backward_w+b", ours_dw, bwd([False, True, True]))]
        with torch.no_grad():
            for op, ours, theirs in cases:
                a, bt, ca, cb = measure(ours, theirs, args.repeats, args.gap)
                totals += (a, bt, ca, cb)
                print(f"{f'{c1}->{c2} {hw}->{2 * hw}':<20}{op:<17}{a:9.3f}{bt:10.3f}{a / bt:7.2f}{ca:10.3f}{cb:10.3f}")
    print(f"{'all':<20}{'sum':<17}{totals[0]:9.3f}{totals[1]:10.3f}{totals[0] / totals[1]:7.2f}"
          f"{totals[2]:10.3f}{totals[3]:10.3f}")
    print(f"# load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
