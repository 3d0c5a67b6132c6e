"""GRAF's discriminator step on 8 real and 8 fake 32x32 patches (ndf 64),
pygraf_cl.discriminator against torch CPU (float32) in the same run.

    python bench/bench_discriminator.py [--batch 8] [--repeats 7]

Measured, each the median of --repeats calls after two warm-up calls, ours
and torch's alternating so both see the same machine load (shared CPU):
  * "D fwd+bwd": real forward (training: power iteration) + BCE(., 1)
    backward, fake forward + BCE(., 0) backward, parameter gradients read
    back to the host (ours) / accumulated in .grad (torch);
  * "D+R1 exact" / "D+R1 FD": the same plus R1 on the real patches (GRAF's
    normalisation, gamma 10): ours exact (forward-over-reverse) or by finite
    differences (3 extra forward+backward passes), both against torch's
    exact double backward (autograd.grad(create_graph=True) then backward)
    as GRAF runs it; the R1 gradients' max error relative to torch float64
    is printed after the table.
Ratio = ours / torch (below 1: we are faster). cpu = process CPU time.
A 20 ms sleep precedes every timed call, as in bench_conv.py's methodology.
"""
import argparse
import os
import sys
import time

import numpy as np
import pyopencl.array as cla
import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import pygraf_cl.discriminator as dsc  # noqa: E402
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests"))
from discriminator_torch import torch_discriminator  # noqa: E402  GRAF's D in torch (float64)
from pygraf_cl.program import default_queue  # noqa: E402


def set_threads(n):
    """Both sides on n threads (0: leave the defaults). PoCL reads
    POCL_MAX_PTHREAD_COUNT when the platform is first queried, so this must
    run before default_queue()."""
    if n > 0:
        os.environ["POCL_MAX_PTHREAD_COUNT"] = str(n)
        torch.set_num_threads(n)


def timed(fn):
    time.sleep(0.02)  # let PoCL's and torch's spinning worker threads settle (docs/performance-discriminator.md)
    c, t = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def measure(ours, theirs, repeats):
    for _ in range(2):
        ours()
        theirs()
    a, b = [], []
    for _ in range(repeats):
        a.append(timed(ours))
        b.append(timed(theirs))
    med = lambda v, i: float(np.median([x[i] for x in v])) * 1e3  # noqa: E731
    return med(a, 0), med(b, 0), med(a, 1), med(b, 1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--ndf", type=int, default=64)
    ap.add_argument("--threads", type=int, default=0,
                    help="threads for both sides (torch.set_num_threads and PoCL's "
                         "POCL_MAX_PTHREAD_COUNT); 0: their defaults. One thread each is far "
                         "less sensitive to other jobs on shared cores than two")
    args = ap.parse_args()
    set_threads(args.threads)
    B, q = args.batch, default_queue()
    torch.manual_seed(0)
    m = torch_discriminator(32, args.ndf).float().train()
    d = dsc.Discriminator(q, 32, args.ndf)
    d.load_state_dict(m.state_dict())
    rng = np.random.default_rng(0)
    xr_h, xf_h = rng.uniform(-1, 1, (2, B, 3, 32, 32)).astype(np.float32)
    xr, xf = cla.to_device(q, xr_h), cla.to_device(q, xf_h)
    txr, txf = torch.from_numpy(xr_h), torch.from_numpy(xf_h)

    def ours(r1):
        def run():  # r1: None, "exact" or "fd"
            lr = d.forward(xr, train=True)
            _, g = dsc._bce_mean(lr, 1.0)
            grads, _ = d.backward(g, need_input=False)
            out = {k: v.get() for k, v in grads.items()}
            if r1:
                fn = d.r1_exact if r1 == "exact" else d.r1_finite_difference
                _, rg = fn(xr, 10.0, "graf")
                for k in out:
                    out[k] = out[k] + rg[k]
            lf = d.forward(xf, train=True)
            _, g = dsc._bce_mean(lf, 0.0)
            grads, _ = d.backward(g, need_input=False)
            for k in out:
                out[k] = out[k] + grads[k].get()
        return run

    def theirs(r1):
        def run():
            m.zero_grad(set_to_none=True)
            reg = bool(r1)
            x = txr.clone().requires_grad_(reg)
            lr = m.main(x).view(-1)
            F.binary_cross_entropy_with_logits(lr, torch.ones_like(lr)).backward(retain_graph=reg)
            if reg:
                g = torch.autograd.grad(lr.sum(), x, create_graph=True)[0]
                reg = 10.0 * g.permute(0, 2, 3, 1).reshape(-1, 3).pow(2).sum(1).mean()
                reg.backward()
            lf = m.main(txf).view(-1)
            F.binary_cross_entropy_with_logits(lf, torch.zeros_like(lf)).backward()
        return run

    print(f"GRAF discriminator step, B={B} real + {B} fake 32x32 patches, ndf {args.ndf}, "
          f"float32; torch {torch.__version__} threads {torch.get_num_threads()}; "
          f"device {q.device.name.strip()} ({q.device.max_compute_units} compute units); "
          f"median of {args.repeats}; load average {os.getloadavg()[0]:.2f}")
    print(f"{'step':<16}{'ours ms':>10}{'torch ms':>10}{'ratio':>8}{'cpu ours':>10}{'cpu torch':>10}{'cpu ratio':>10}")
    for name, r1 in (("D fwd+bwd", None), ("D+R1 exact", "exact"), ("D+R1 FD", "fd")):
        a, b, ca, cb = measure(ours(r1), theirs(r1), args.repeats)
        print(f"{name:<16}{a:>10.1f}{b:>10.1f}{a / b:>8.2f}{ca:>10.1f}{cb:>10.1f}{ca / cb:>10.2f}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    r1_errors(d, m, xr, xr_h)


def r1_errors(d, m, xr, xr_h):
    """Max error of each R1 gradient relative to the largest |torch float64| value."""
    md = torch_discriminator(32, d.params["main.0.weight_orig"].shape[0] // 2)
    md.load_state_dict({k: torch.from_numpy(v.astype(np.float64)) for k, v in d.state_dict().items()})
    md.eval()  # u, v as the last training forward left them (ours and torch's alike)
    x = torch.from_numpy(xr_h.astype(np.float64)).requires_grad_()
    g = torch.autograd.grad(md.main(x).sum(), x, create_graph=True)[0]
    (10.0 * g.permute(0, 2, 3, 1).reshape(-1, 3).pow(2).sum(1).mean()).backward()
    want = {n: p.grad.numpy() for n, p in md.named_parameters()}
    d.forward(xr, train=False)
    for name, fn in (("exact", d.r1_exact), ("finite difference", d.r1_finite_difference)):
        _, got = fn(xr, 10.0, "graf")
        err = max(float(np.max(np.abs(got[k] - want[k])) / np.max(np.abs(want[k]))) for k in want)
        print(f"R1 gradient ({name}), max error / max |torch float64|: {err:.2e}")


if __name__ == "__main__":
    main()
