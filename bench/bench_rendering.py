"""GRAF's rendering path outside the MLP — positional encoding, stratified
sampling, compositing forward and backward — pygraf_cl against torch CPU
(float32) in the same run.

    python bench/bench_rendering.py [--rays 8192] [--samples 64] [--repeats 7]

Each figure is the median of --repeats timed calls after one warm-up; our
calls and torch's alternate so that both see the same machine load (the CPU
is shared). Our times include waiting for the queue. Ratio = ours / torch.
torch's compositing backward is autograd through raw2outputs (GRAF mode).
"""
import argparse
import os
import statistics
import sys
import time

import numpy as np
import pyopencl.array as cla
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests"))
import pygraf_cl.compositing as comp  # noqa: E402
import pygraf_cl.encoding as enc  # noqa: E402
import pygraf_cl.sampling as smp  # noqa: E402
from oracle import pocl_queue  # noqa: E402
from pygraf_cl.options import BuildOptions  # noqa: E402
from test_compositing import composite_ref  # noqa: E402
from test_encoding import posenc_ref  # noqa: E402
from test_sampling import stratified_ref  # noqa: E402


def median_time(fn, queue, repeats):
    fn()
    if queue is not None:
        queue.finish()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        if queue is not None:
            queue.finish()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=8192)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    r, n = args.rays, args.samples
    q = pocl_queue()
    rng = np.random.default_rng(0)
    o = rng.standard_normal((r, 3)).astype(np.float32)
    o = o / np.linalg.norm(o, axis=1, keepdims=True) * 10
    d = (-o / 10 + rng.uniform(-0.3, 0.3, (r, 3))).astype(np.float32)
    u = rng.random((r, n), dtype=np.float32)
    raw = rng.standard_normal((r, n, 4)).astype(np.float32)
    noise = rng.standard_normal((r, n)).astype(np.float32)
    z = np.sort(rng.uniform(7.5, 12.5, (r, n)), axis=1).astype(np.float32)
    pts = (o[:, None] + d[:, None] * z[..., None]).reshape(-1, 3)
    g = {"d_rgb": rng.standard_normal((r, 3)).astype(np.float32),
         "fine": rng.uniform(7.5, 12.5, (r, 2 * n)).astype(np.float32)}

    dev = {k: cla.to_device(q, v) for k, v in dict(o=o, d=d, u=u, raw=raw, noise=noise, z=z, pts=pts,
                                                      **g).items()}
    tt = {k: torch.from_numpy(v) for k, v in dict(o=o, d=d, u=u, raw=raw, noise=noise, z=z, pts=pts,
                                                    **g).items()}
    feats = BuildOptions(features=frozenset({"density_noise", "white_background"}))
    out63 = cla.empty(q, (r * n, 63), np.float32)

    def torch_backward():
        raw_t = tt["raw"].clone().requires_grad_(True)
        rgb = composite_ref(raw_t, tt["z"], tt["d"], tt["noise"], False, True)["rgb"]
        rgb.backward(tt["d_rgb"])

    cases = [
        (f"posenc L=10, {r * n} points", lambda: enc.posenc_forward(dev["pts"], 10, out=out63),
         lambda: posenc_ref(tt["pts"], 10)),
        (f"sample_stratified {r}x{n}",
         lambda: smp.sample_stratified(dev["o"], dev["d"], n, 7.5, 12.5, r_max=10.5, u=dev["u"]),
         lambda: stratified_ref(tt["o"], tt["d"], n, 7.5, 12.5, False, 10.5, tt["u"])),
        (f"composite_forward {r}x{n}",
         lambda: comp.composite_forward(dev["raw"], dev["z"], dev["d"], dev["noise"], feats),
         lambda: composite_ref(tt["raw"], tt["z"], tt["d"], tt["noise"], False, True)),
        (f"composite_backward {r}x{n}",
         lambda: comp.composite_backward(dev["raw"], dev["z"], dev["d"], d_rgb=dev["d_rgb"],
                                         noise=dev["noise"], options=feats),
         torch_backward),
        (f"sample_merge {r}x({n}+{2 * n})", lambda: smp.sample_merge(dev["z"], dev["fine"]),
         lambda: torch.sort(torch.cat([tt["z"], tt["fine"]], -1), -1)),
    ]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; device {q.device.name}")
    print(f"{'op':40s} {'ours ms':>9s} {'torch ms':>9s} {'ratio':>6s}")
    for name, ours, theirs in cases:
        a, b = [], []
        for _ in range(args.repeats):  # alternate: both see the same load
            a.append(median_time(ours, q, 1))
            b.append(median_time(theirs, None, 1))
        ta, tb = statistics.median(a), statistics.median(b)
        print(f"{name:40s} {ta * 1e3:9.2f} {tb * 1e3:9.2f} {ta / tb:6.2f}")


if __name__ == "__main__":
    main()
