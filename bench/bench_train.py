"""One full GRAF training iteration (real patches, D step with R1, G step,
EMA, both MultiStepLR schedules): libgraf_cl's `graf-cl train` against a
torch float32 GRAF iteration, in the same run (issue 10's benchmark).

    ninja -C build && python bench/bench_train.py [--shapes graf,small]
        [--iterations 4] [--warmup 2] [--blocks 2] [--threads N (torch)]
        [--pocl-threads N (ours: POCL_MAX_PTHREAD_COUNT)]

Shapes: "graf" = GRAF's defaults (8×256 generator, B 8, 32² patches, 64
samples, multires 10, ndf 64, z 128+128; images 64²), "small" =
configs/chairs_small.yaml as the README's main job trains it.

Ours: `graf-cl train CONFIG --iterations W+N --set training.print_every=1`
in its own process on a chairs dataset (`graf-cl dataset chairs --layout
graf`); the time of an iteration is log.jsonl's step_seconds (the trainer's
wall time of graf_trainer_step with --profile on, kernel builds of the first
iterations excluded by the W warm-up iterations). Peak memory: the process's maximum
resident set (os.wait4), which includes the PoCL runtime and its compiled
kernels.

torch: GRAF's iteration as a user runs it, transcribed in float32 (the same
equations as tests/graf_train_torch.py, written the way GRAF's train.py and
GAN_stability run them): persistent models, torch.optim.RMSprop, MultiStepLR,
the whole batch's rays in one graph (GRAF's chunk = 1024·B rays), latents
concatenated to every point, autograd (R1 by create_graph), no
preallocation; its own process (so its peak resident set is its own), the
same config (read back from our checkpoint's resolved config) and dataset.
Per phase (the trainer's phases, graf_cl/trainer.h; ours from `--profile`,
which drains the queue between phases): real, d_real, r1, d_render, d_fake,
d_update, g_render, g_d, g_backward, g_update (torch's g_backward is one
autograd call through D and G).

Blocks alternate ours / torch; a row is the median over blocks of each
block's median iteration. ratio = ours / torch (below 1: we are faster).
"""
import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

GRAF_SHAPES = ["training.batch_size=8", "ray_sampler.N_samples=1024", "nerf.N_samples=64", "nerf.netdepth=8",
               "nerf.netwidth=256", "nerf.multires=10", "nerf.multires_views=4", "z_dist.dim=256",
               "z_dist.dim_appearance=128", "discriminator.ndf=64", "data.imsize=64", "ray_sampler.min_scale=0.25",
               "ray_sampler.max_scale=1", "ray_sampler.scale_anneal=0.0025", "data.near=7.5", "data.far=12.5",
               "data.radius=10", "training.model_average_beta=0.999"]
SHAPES = {"graf": ("configs/chairs_small.yaml", GRAF_SHAPES, 64), "small": ("configs/chairs_small.yaml", [], 32)}
PHASES = ("real", "d_real", "r1", "d_render", "d_fake", "d_update", "g_render", "g_d", "g_backward", "g_update")


# ------------------------------------------------------------------ processes
def run_measured(args, env=None, done=None):
    """(returncode, stdout, stderr, peak RSS MiB) of a child process. done():
    polled each second; once true the child is killed (what it would still
    do is not measured) and returncode is 0."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(args, stdout=out, stderr=err, cwd=ROOT, env=env)
        killed = False
        while done is not None:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if done():
                p.kill()
                killed = True
                break
            time.sleep(1)
        if done is None or killed:
            _, status, usage = os.wait4(p.pid, 0)
        if killed:
            status = 0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return p.returncode, out.read(), err.read(), usage.ru_maxrss / 1024


def ours(exe, config, sets, data, iterations, warmup, workdir, pocl_threads=None):
    out = os.path.join(workdir, f"out_{time.time_ns()}")
    args = [exe, "train", os.path.join(ROOT, config), "--iterations", str(warmup + iterations), "--out", out,
            "--profile"]
    for s in sets + [f"data.datadir={data}", "training.print_every=1", "training.sample_every=1000000",
                     "training.save_every=1000000", "training.backup_every=1000000"]:
        args += ["--set", s]
    env = dict(os.environ, **({"POCL_MAX_PTHREAD_COUNT": str(pocl_threads)} if pocl_threads else {}))
    log_path = os.path.join(out, "log.jsonl")

    def finished():  # the timed iterations are logged: the end-of-run checkpoint and test grid are not timed
        return os.path.exists(log_path) and sum(1 for _ in open(log_path)) >= warmup + iterations
    rc, _, err, rss = run_measured(args, env, finished)
    if rc:
        raise SystemExit(f"graf-cl train failed ({rc}): {err[-2000:]}")
    log = [json.loads(line) for line in open(log_path) if line.strip()]
    timed = [e for e in log if e["iteration"] >= warmup]
    phases = {p: statistics.median(e["phases"][p] for e in timed) for p in PHASES}
    return {"seconds": [e["step_seconds"] for e in timed], "phases": phases, "rss": rss, "out": out}


def torch_worker_run(cfg_json, data, iterations, warmup, threads):
    args = [sys.executable, os.path.abspath(__file__), "--torch-worker", cfg_json, "--data", data,
            "--iterations", str(iterations), "--warmup", str(warmup), "--threads", str(threads)]
    rc, out, err, rss = run_measured(args)
    if rc:
        raise SystemExit(f"torch worker failed ({rc}): {err[-2000:]}")
    res = json.loads(out.strip().splitlines()[-1])
    res["rss"] = rss
    return res


# ------------------------------------------------------------------ torch GRAF
def torch_graf(cfg, data, iterations, warmup, threads):
    """GRAF's training loop in float32 torch; prints one JSON line."""
    import numpy as np
    import torch
    import torch.nn.functional as F
    from PIL import Image

    import graf_torch as gt
    from discriminator_torch import torch_discriminator
    torch.set_num_threads(threads)
    num = lambda k: float(cfg[k])
    B, P = int(num("training.batch_size")), int(round(math.sqrt(num("ray_sampler.N_samples"))))
    N, S = int(num("nerf.N_samples")), int(num("data.imsize"))
    depth, width = int(num("nerf.netdepth")), int(num("nerf.netwidth"))
    L, Lv = int(num("nerf.multires")), int(num("nerf.multires_views"))
    zd, za = int(num("z_dist.dim")), int(num("z_dist.dim_appearance"))
    near, far = num("data.near"), num("data.far")
    radius = [float(r) for r in str(cfg["data.radius"]).split(",")]
    rmin, rmax = radius[0], radius[-1]
    umin, umax, vmin, vmax = (num(f"data.{k}") for k in ("umin", "umax", "vmin", "vmax"))
    focal = S / 2 / math.tan(math.radians(num("data.fov")) / 2)
    white = str(cfg["data.white_bkgd"]).lower() in ("1", "true")
    beta, reg = num("training.model_average_beta"), num("training.reg_param")
    raw_std = num("nerf.raw_noise_std")
    smin, smax, anneal = num("ray_sampler.min_scale"), num("ray_sampler.max_scale"), num("ray_sampler.scale_anneal")
    miles = [int(m) for m in str(cfg["training.lr_anneal_every"]).split(",") if m.strip()]

    files = sorted(os.listdir(data))
    images = torch.stack([torch.from_numpy(np.asarray(Image.open(os.path.join(data, f)).convert("RGB").resize((S, S)),
                                                      np.float32)).permute(2, 0, 1) / 255 * 2 - 1 for f in files])
    G = gt.NeRF(depth, width, 3 + 6 * L + zd - za, 3 + 6 * Lv + za, (4,), width // 2)
    G_test = gt.NeRF(depth, width, 3 + 6 * L + zd - za, 3 + 6 * Lv + za, (4,), width // 2)
    G_test.load_state_dict(G.state_dict())
    D = torch_discriminator(P, int(num("discriminator.ndf"))).float().train()
    g_opt = torch.optim.RMSprop(G.parameters(), lr=num("training.lr_g"), alpha=0.99, eps=1e-8)
    d_opt = torch.optim.RMSprop(D.parameters(), lr=num("training.lr_d"), alpha=0.99, eps=1e-8)
    g_sched = torch.optim.lr_scheduler.MultiStepLR(g_opt, miles, gamma=num("training.lr_anneal"))
    d_sched = torch.optim.lr_scheduler.MultiStepLR(d_opt, miles, gamma=num("training.lr_anneal"))
    lin = torch.linspace(-1, 1, P)
    gy, gx = torch.meshgrid(lin, lin, indexing="ij")

    def patch_grid(it):
        lo = smin if anneal <= 0 else min(0.9, max(smin, smax * math.exp(-3 * (it // 1000) * anneal)))
        s = torch.rand(B) * (smax - lo) + lo
        d = (torch.rand(B, 2) * (1 - s[:, None])) * (torch.randint(0, 2, (B, 2)) * 2 - 1)
        return torch.stack([gx[None] * s[:, None, None] + d[:, 0, None, None],
                            gy[None] * s[:, None, None] + d[:, 1, None, None]], -1)

    def poses():
        u, v = torch.rand(B) * (umax - umin) + umin, torch.rand(B) * (vmax - vmin) + vmin
        r = torch.rand(B) * (rmax - rmin) + rmin
        th, ph = 2 * math.pi * u, torch.acos(1 - 2 * v)
        eye = torch.stack([torch.sin(ph) * torch.cos(th), torch.sin(ph) * torch.sin(th), torch.cos(ph)], -1) * r[:, None]
        return torch.cat([gt.look_at(eye), eye[..., None]], -1)

    def generate(noise_std, it):
        """GRAF's Generator.__call__ in training mode: flat [B·P², 3] in [−1, 1]."""
        c2w, grid, z = poses(), patch_grid(it), torch.randn(B, zd)
        ro_all, rd_all = [], []
        for b in range(B):
            ro, rd = gt.get_rays(S, S, focal, c2w[b])
            samp = lambda img: F.grid_sample(img.permute(2, 0, 1)[None], grid[b:b + 1], mode="bilinear",
                                             align_corners=True)[0].permute(1, 2, 0).reshape(-1, 3)
            ro_all.append(samp(ro))
            rd_all.append(samp(rd))
        ro, rd = torch.cat(ro_all), torch.cat(rd_all)
        R = ro.shape[0]
        near_t, far_t = torch.full((R, 1), near), torch.full((R, 1), far)
        if rmax > rmin:
            shift = rmax - ro.norm(dim=-1, keepdim=True)
            near_t, far_t = near_t - shift, far_t - shift
        t = torch.linspace(0, 1, N)
        zv = near_t * (1 - t) + far_t * t
        mids = 0.5 * (zv[:, 1:] + zv[:, :-1])
        upper, lower = torch.cat([mids, zv[:, -1:]], -1), torch.cat([zv[:, :1], mids], -1)
        zv = lower + (upper - lower) * torch.rand(R, N)
        pts = ro[:, None] + rd[:, None] * zv[..., None]
        dirs = (rd / rd.norm(dim=-1, keepdim=True))[:, None].expand(R, N, 3)
        zr = z.repeat_interleave(P * P, 0)[:, None].expand(R, N, zd)
        x = torch.cat([gt.embed(pts, L), zr[..., :zd - za], gt.embed(dirs, Lv), zr[..., zd - za:]], -1)
        raw = G(x.reshape(R * N, -1)).reshape(R, N, 4)
        dists = torch.cat([zv[:, 1:] - zv[:, :-1], torch.full((R, 1), 1e10)], -1) * rd.norm(dim=-1, keepdim=True)
        alpha = 1 - torch.exp(-F.relu(raw[..., 3] + torch.randn(R, N) * noise_std) * dists)
        w = alpha * torch.cumprod(torch.cat([torch.ones(R, 1), 1 - alpha + 1e-10], -1), -1)[:, :-1]
        rgb = (w[..., None] * torch.sigmoid(raw[..., :3])).sum(1)
        if white:
            rgb = rgb + (1 - w.sum(-1, keepdim=True))
        return rgb * 2 - 1

    def d_forward(flat):
        return D.main(flat.view(B, P, P, 3).permute(0, 3, 1, 2)).view(-1)

    def bce(x, t):
        return F.binary_cross_entropy_with_logits(x, torch.full_like(x, t))

    times, phases = [], {p: [] for p in PHASES}
    perm, pos = torch.randperm(len(images)), 0
    for it in range(warmup + iterations):
        marks = [time.perf_counter()]
        mark = lambda: marks.append(time.perf_counter())
        if pos + B > len(images):
            perm, pos = torch.randperm(len(images)), 0
        x = images[perm[pos:pos + B]]
        pos += B
        x_real = torch.cat([F.grid_sample(x[b:b + 1], g[None], mode="bilinear", align_corners=True)
                            for b, g in enumerate(patch_grid(it))]).permute(0, 2, 3, 1).reshape(-1, 3)
        mark()  # real
        noise_d = raw_std * (1 - min(max(it - 1, 0), 4999) / 5000) if it else raw_std
        d_opt.zero_grad()
        x_real.requires_grad_()
        d_real = d_forward(x_real)
        bce(d_real, 1.0).backward(retain_graph=True)
        mark()  # d_real
        grad = torch.autograd.grad(d_real.sum(), x_real, create_graph=True)[0]
        (reg * grad.pow(2).view(grad.size(0), -1).sum(1).mean()).backward()
        mark()  # r1
        with torch.no_grad():
            x_fake = generate(noise_d, it)
        mark()  # d_render
        x_fake.requires_grad_()
        bce(d_forward(x_fake), 0.0).backward()
        mark()  # d_fake
        d_opt.step()
        mark()  # d_update
        for p in D.parameters():
            p.requires_grad_(False)
        g_opt.zero_grad()
        x_gen = generate(raw_std * (1 - min(it, 4999) / 5000), it)
        mark()  # g_render (forward, building the graph)
        g_loss = bce(d_forward(x_gen), 1.0)
        mark()  # g_d (D forward and the loss; its backward is inside g_backward)
        g_loss.backward()
        mark()  # g_backward (D's and G's backward: one autograd call)
        g_opt.step()
        for p in D.parameters():
            p.requires_grad_(True)
        with torch.no_grad():
            for pt, p in zip(G_test.parameters(), G.parameters()):
                pt.copy_(beta * pt + (1 - beta) * p)
        g_sched.step()
        d_sched.step()
        mark()  # g_update
        if it >= warmup:
            times.append(marks[-1] - marks[0])
            for p, a, b in zip(PHASES, marks[:-1], marks[1:]):
                phases[p].append(b - a)
    print(json.dumps({"seconds": times, "phases": {p: statistics.median(v) for p, v in phases.items()}}))


# ------------------------------------------------------------------ driver
def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shapes", default="graf,small")
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--blocks", type=int, default=2)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--pocl-threads", type=int, help="POCL_MAX_PTHREAD_COUNT for ours (default: PoCL's, all cores)")
    ap.add_argument("--models", type=int, default=4, help="chair models in the benchmark dataset")
    ap.add_argument("--torch-worker")
    ap.add_argument("--data")
    a = ap.parse_args()
    if a.torch_worker:
        return torch_graf(json.loads(a.torch_worker), a.data, a.iterations, a.warmup, a.threads)
    from safetensors import safe_open
    exe = os.path.join(os.environ.get("GRAF_CL_BUILD_DIR", os.path.join(ROOT, "build")), "graf-cl")
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load {os.getloadavg()[0]:.1f}, torch threads "
          f"{a.threads}, PoCL threads {a.pocl_threads or 'default'}")
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for name in a.shapes.split(","):
            config, sets, size = SHAPES[name]
            data = os.path.join(work, f"chairs_{size}")
            if not os.path.exists(data):
                subprocess.run([exe, "dataset", "chairs", "--out", data, "--models", str(a.models), "--size", str(size),
                                "--layout", "graf"], check=True, capture_output=True, cwd=ROOT)
            images = os.path.join(data, "images")
            ours_b, torch_b, cfg = [], [], None
            for blk in range(a.blocks):
                o = ours(exe, config, sets, images, a.iterations, a.warmup, work, a.pocl_threads)
                if cfg is None:  # the resolved config, from a 0-iteration run's checkpoint (killed before its grid)
                    probe = os.path.join(work, f"cfg_{name}")
                    model = os.path.join(probe, "model.safetensors")
                    args = [exe, "train", os.path.join(ROOT, config), "--iterations", "0", "--out", probe]
                    for s in sets + [f"data.datadir={images}"]:
                        args += ["--set", s]
                    run_measured(args, done=lambda: os.path.exists(model))
                    with safe_open(model, "np") as f:
                        cfg = json.loads(f.metadata()["config"])
                t = torch_worker_run(json.dumps(cfg), images, a.iterations, a.warmup, a.threads)
                ours_b.append(o)
                torch_b.append(t)
                print(f"  {name} block {blk}: ours {statistics.median(o['seconds']):.3f} s, "
                      f"torch {statistics.median(t['seconds']):.3f} s", flush=True)
            ours_s = statistics.median(statistics.median(o["seconds"]) for o in ours_b)
            torch_s = statistics.median(statistics.median(t["seconds"]) for t in torch_b)
            phases = {who: {p: statistics.median(r["phases"][p] for r in runs) for p in PHASES}
                      for who, runs in (("ours", ours_b), ("torch", torch_b))}
            rows.append((name, ours_s, torch_s, max(o["rss"] for o in ours_b), max(t["rss"] for t in torch_b), phases))
    print(f"\n| shapes | ours s/it | torch s/it | ratio | ours peak RSS MiB | torch peak RSS MiB |")
    print("|---|---|---|---|---|---|")
    for name, o, t, ro, rt, _ in rows:
        print(f"| {name} | {o:.3f} | {t:.3f} | {o / t:.2f}x | {ro:.0f} | {rt:.0f} |")
    print(f"# load at the end {os.getloadavg()[0]:.1f}")
    for name, *_, ph in rows:
        print(f"\n{name}, seconds per phase (ours drains its queue between phases; torch's g_backward is one "
              "autograd call through D and G, its g_d only D's forward and the loss):")
        print("| phase | ours | torch | ratio |\n|---|---|---|---|")
        for p in PHASES:
            o, t = ph["ours"][p], ph["torch"][p]
            print(f"| {p} | {o:.3f} | {t:.3f} | {o / t if t else float('nan'):.2f}x |")


if __name__ == "__main__":
    main()
