"""One GRAF training iteration in plain torch: the replay of a libgraf_cl trace.

Written from GRAF's equations (../shared/reference/graf.md §2–§5, and
GAN_stability's discriminator/generator train steps as graf.md §5 describes
them), not from libgraf_cl's code. The generator network is tests/graf_torch.py's
NeRF, the discriminator tests/discriminator_torch.py's SN-DCGAN; both are
tests/ transcriptions of GRAF. Everything runs in the dtype asked for (float64
for the reference, float32 to measure how float32 rounding moves a result).

    state = load_checkpoint("trace/state_000000.safetensors")
    draws = load_draws("trace/draws_000001.safetensors")
    out = replay_iteration(state, draws, config_from(state))
    out.state["generator.pts_linears.0.weight"], out.losses["loss.g"]

One iteration (GRAF's train.py order, trainer.h):
  D step — D.train(); d_real = D(hflip(real.pixels)); BCE(d_real, 1), backward;
    R1 = reg_param · mean over the B·P·P pixels of Σ_c (∂ΣD(x_real)/∂x)²
    (GRAF's compute_grad2 on the flat [B·P², 3] pixels), double backward;
    fakes rendered under no_grad with the d draws (stratified jitter t_rand,
    density noise d.noise_std·d.noise before the ReLU); BCE(D(hflip(fake)), 0),
    backward; RMSprop on weight_orig. Each D forward in training mode runs one
    power iteration (torch.nn.utils.spectral_norm: v ← normalize(Wᵀu),
    u ← normalize(Wv), σ = uᵀWv), so u, v move twice in the D step.
  G step — render with the g draws, rgb·2 − 1 into NCHW
    [B, 3, P, P] (ray p = j·P + i → row j, column i); D(hflip(x)) in training
    mode (u, v move a third time); BCE(·, 1) (non-saturating); backward into G
    only (through the images, ray chunk by ray chunk, to bound memory); RMSprop on G; EMA generator_test ← β·ema + (1 − β)·G.
  RMSprop is torch's: sq ← α·sq + (1 − α)·g²; p ← p − lr·g/(√sq + ε), α 0.99,
    ε 1e-8, no momentum; step ← step + 1. lr are the draws' lr.g, lr.d.

`d_for_g` (optional): D's weight_orig to use in the G step instead of the
replay's own D-step result. A replay that checks a traced iteration passes
the trace's state_i there, so the G step is compared on the D the traced run
actually used: the D step is still checked (state_i's weight_orig against
this replay's D step), but its float32 rounding does not leak into the G
step's comparison as well.
"""
import json
import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from safetensors import safe_open

import graf_torch as gt
from discriminator_torch import torch_discriminator

RMSPROP_ALPHA, RMSPROP_EPS = 0.99, 1e-8  # torch's RMSprop defaults, as GRAF


# ------------------------------------------------------------------- files
def load_checkpoint(path):
    """(tensors as float64/int torch tensors keyed by name, metadata dict)."""
    with safe_open(path, "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
        meta = f.metadata() or {}
    return {k: (v.double() if v.is_floating_point() else v) for k, v in tensors.items()}, meta


def load_draws(path):
    with safe_open(path, "pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}


def config_from(meta):
    """The resolved config (metadata 'config': JSON of dotted keys → strings)."""
    cfg = meta.get("config")
    if cfg is None:
        raise KeyError("checkpoint metadata has no 'config'")
    return json.loads(cfg)


def _num(cfg, key, default=None):
    if key not in cfg:
        if default is None:
            raise KeyError(f"config has no '{key}'")
        return default
    return float(cfg[key])


def _flag(cfg, key, default=False):
    v = str(cfg.get(key, default)).strip().lower()
    return v in ("1", "true", "yes", "on")


@dataclass
class Setup:
    """What an iteration needs from the config, in GRAF's terms."""
    imsize: int
    focal: float
    near: float
    far: float
    radius_max: float        # > 0 only for a radius range (GRAF shifts near/far per ray then)
    n_samples: int
    white_bkgd: bool
    multires: int
    multires_views: int
    use_viewdirs: bool
    dim_appearance: int
    patch: int
    ndf: int
    reg_param: float
    r1_per_image: bool
    ema: bool
    beta: float
    stable: bool = False     # libgraf_cl's log-space compositing (not GRAF's); GRAF: False
    perturb: bool = True     # nerf.perturb: stratified jitter in training (GRAF: 1)

    @staticmethod
    def from_config(cfg, stable=None):
        imsize = int(_num(cfg, "data.imsize"))
        fov = _num(cfg, "data.fov")
        radius = str(cfg.get("data.radius", "10")).split(",")
        radius_max = float(radius[-1]) if len(radius) == 2 else 0.0
        if stable is None:
            stable = _flag(cfg, "nerf.stable_compositing")
        return Setup(
            imsize=imsize, focal=imsize / 2 / math.tan(math.radians(fov) / 2),
            near=_num(cfg, "data.near"), far=_num(cfg, "data.far"), radius_max=radius_max,
            n_samples=int(_num(cfg, "nerf.N_samples")), white_bkgd=_flag(cfg, "data.white_bkgd", True),
            multires=int(_num(cfg, "nerf.multires", 10)), multires_views=int(_num(cfg, "nerf.multires_views", 4)),
            use_viewdirs=_flag(cfg, "nerf.use_viewdirs", True),
            dim_appearance=int(_num(cfg, "z_dist.dim_appearance", 128)),
            patch=int(round(math.sqrt(_num(cfg, "ray_sampler.N_samples")))),
            ndf=int(_num(cfg, "discriminator.ndf", 64)), reg_param=_num(cfg, "training.reg_param", 10),
            r1_per_image=str(cfg.get("training.r1_normalisation", "per_pixel")) == "per_image",
            ema=_flag(cfg, "training.take_model_average", True),
            beta=_num(cfg, "training.model_average_beta", 0.999), stable=bool(stable),
            perturb=_num(cfg, "nerf.perturb", 1) > 0)


# ------------------------------------------------------------- the models
def generator_from(state, setup, prefix="generator", dtype=torch.float64):
    """GRAF's NeRF with the shapes (and values) of state's `prefix`.* tensors."""
    w = lambda name: state[f"{prefix}.{name}"]
    depth = sum(1 for k in state if k.startswith(prefix + ".pts_linears.") and k.endswith(".weight"))
    width = w("pts_linears.0.weight").shape[0]
    input_ch = w("pts_linears.0.weight").shape[1]
    skips = tuple(i for i in range(depth - 1) if w(f"pts_linears.{i + 1}.weight").shape[1] != width)
    width_views = w("views_linears.0.weight").shape[0]
    input_ch_views = w("views_linears.0.weight").shape[1] - width
    net = gt.NeRF(depth, width, input_ch, input_ch_views, skips, width_views).to(dtype)
    with torch.no_grad():
        for name, p in net.named_parameters():
            p.copy_(w(name))
    return net


def discriminator_from(state, setup, dtype=torch.float64):
    """GRAF's spectrally-normalised discriminator with state's weight_orig, u, v."""
    d = torch_discriminator(setup.patch, setup.ndf).to(dtype)
    sd = {k[len("discriminator."):]: v.to(dtype) for k, v in state.items() if k.startswith("discriminator.")}
    d.load_state_dict(sd)
    d.train()
    return d


def hflip(x, flip):
    """GRAF's D-side flip: image b mirrored (width axis) where flip[b] is 1."""
    return torch.where(flip.bool().view(-1, 1, 1, 1), x.flip(-1), x)


def bce(logits, target):
    return F.binary_cross_entropy_with_logits(logits, torch.full_like(logits, target))


# ------------------------------------------------------------- rendering
def composite(raw, z_vals, rays_d, noise, white_bkgd, stable=False):
    """raw2outputs (graf.md §3) with density noise added before the ReLU.
    stable: libgraf_cl's log-space mode (graf_cl/compositing.h): T_k =
    exp(−Σ_{j<k} σ_j δ_j) and an infinite last interval, α_last = [σ_last > 0].
    Returns rgb [R, 3] in [0, 1] and the last sample's σ_raw + noise [R]."""
    dists = z_vals[..., 1:] - z_vals[..., :-1]
    dists = torch.cat([dists, torch.full_like(dists[..., :1], 1e10)], -1) * rays_d.norm(dim=-1, keepdim=True)
    rgb = torch.sigmoid(raw[..., :3])
    a = raw[..., 3] + noise if noise is not None else raw[..., 3]
    sigma = F.relu(a)
    if stable:
        x = sigma * dists
        alpha = torch.cat([-torch.expm1(-x[..., :-1]), (sigma[..., -1:] > 0).to(x.dtype)], -1)
        trans = torch.exp(-torch.cat([torch.zeros_like(x[..., :1]), torch.cumsum(x[..., :-1], -1)], -1))
    else:
        alpha = 1.0 - torch.exp(-sigma * dists)
        trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha + 1e-10], -1), -1)[..., :-1]
    weights = alpha * trans
    rgb_map = (weights[..., None] * rgb).sum(-2)
    if white_bkgd:
        rgb_map = rgb_map + (1.0 - weights.sum(-1)[..., None])
    return rgb_map, a[..., -1]


def stratified(rays_o, rays_d, near, far, n, radius_max, t_rand):
    """render_rays' depths: linspace(near, far, n) (shifted by −(r_max − |o|)
    per ray for a radius range), jittered within the midpoints by t_rand."""
    t = torch.linspace(0.0, 1.0, n, dtype=rays_o.dtype)
    near_t = torch.full((rays_o.shape[0], 1), float(near), dtype=rays_o.dtype)
    far_t = torch.full_like(near_t, float(far))
    if radius_max > 0:
        shift = (radius_max - rays_o.norm(dim=-1, keepdim=True))
        near_t, far_t = near_t - shift, far_t - shift
    z = near_t * (1.0 - t) + far_t * t
    if t_rand is not None:
        mids = 0.5 * (z[..., 1:] + z[..., :-1])
        upper = torch.cat([mids, z[..., -1:]], -1)
        lower = torch.cat([z[..., :1], mids], -1)
        z = lower + (upper - lower) * t_rand
    return z


def grid_rays(setup, c2w, grid):
    """GRAF's FlexGridRaySampler: the full image's rays (graf_torch.get_rays)
    sampled by grid_sample(bilinear, align_corners=True) at grid [P, P, 2]."""
    ro, rd = gt.get_rays(setup.imsize, setup.imsize, setup.focal, c2w)
    def sample(img):
        return F.grid_sample(img.permute(2, 0, 1)[None], grid[None], mode="bilinear", align_corners=True)[0] \
            .permute(1, 2, 0).reshape(-1, 3)
    return sample(ro), sample(rd)


def _render_rays(net, setup, z, ro, rd, t_rand, noise, noise_std):
    z_vals = stratified(ro, rd, setup.near, setup.far, setup.n_samples, setup.radius_max, t_rand)
    raw = gt._query(net, z, ro, rd, z_vals, setup.dim_appearance, setup.multires, setup.multires_views,
                    setup.use_viewdirs)
    nz = None if noise is None or noise_std == 0 else noise_std * noise
    return composite(raw, z_vals, rd, nz, setup.white_bkgd, setup.stable)


def render_patches(net, setup, z, c2w, grid, t_rand, noise, noise_std, d_rgb=None, chunk=256):
    """GRAF's training render of B patches: rgb [B, P·P, 3] in [0, 1] (before
    ×2−1) and the last sample's σ_raw + noise [B, P·P]. t_rand / noise
    [B, P·P, N] (None: no jitter / no noise).

    d_rgb [B, P·P, 3] (optional): instead of keeping one graph of the whole
    batch (GRAF's shapes: gigabytes in float64), render `chunk` rays at a
    time and backpropagate d_rgb's rows into the network's .grad right away:
    rays are independent given z, so this is the same gradient. The returned
    rgb is then detached."""
    rgbs, last = [], []
    for b in range(z.shape[0]):
        ro, rd = grid_rays(setup, c2w[b], grid[b])
        parts = []
        for r0 in range(0, ro.shape[0], ro.shape[0] if d_rgb is None else chunk):
            sl = slice(r0, r0 + (ro.shape[0] if d_rgb is None else chunk))
            rgb, sig = _render_rays(net, setup, z[b], ro[sl], rd[sl], None if t_rand is None else t_rand[b, sl],
                                    None if noise is None else noise[b, sl], noise_std)
            if d_rgb is not None:
                (rgb * d_rgb[b, sl]).sum().backward()
                rgb, sig = rgb.detach(), sig.detach()
            parts.append((rgb, sig))
        rgbs.append(torch.cat([p[0] for p in parts]))
        last.append(torch.cat([p[1] for p in parts]))
    return torch.stack(rgbs), torch.stack(last)


def to_images(rgb01, P):
    """rgb [B, P·P, 3] in [0, 1] → GRAF's D input [B, 3, P, P] in [−1, 1]."""
    return (rgb01 * 2.0 - 1.0).reshape(rgb01.shape[0], P, P, 3).permute(0, 3, 1, 2)


def fakes(net, setup, draws, phase, dtype):
    d = lambda k: draws[f"{phase}.{k}"].to(dtype)
    rgb, last = render_patches(net, setup, d("z"), d("poses"), d("grid"), d("t_rand") if setup.perturb else None,
                               d("noise"), float(draws[f"{phase}.noise_std"]))
    return to_images(rgb, setup.patch), last


# ------------------------------------------------------------- optimiser
def rmsprop(p, g, sq, lr, alpha=RMSPROP_ALPHA, eps=RMSPROP_EPS):
    """torch.optim.RMSprop's step (no momentum, centered off): new (p, sq)."""
    sq = alpha * sq + (1.0 - alpha) * g * g
    return p - lr * g / (sq.sqrt() + eps), sq


def optimiser_keys(prefix, k):
    return f"{prefix}.state.{k}.square_avg", f"{prefix}.state.{k}.step"


# ------------------------------------------------------------- one iteration
@dataclass
class Replay:
    state: dict                      # the predicted state_i (same names as a checkpoint)
    losses: dict                     # loss.d_real, loss.d_fake, loss.r1, loss.g
    grads: dict = field(default_factory=dict)   # "discriminator.<name>", "generator.<name>"
    fakes_d: torch.Tensor = None     # the D step's fake images [B, 3, P, P]
    fakes_g: torch.Tensor = None
    last_sigma: dict = field(default_factory=dict)  # phase → σ_raw + noise of each ray's last sample


def replay_iteration(state, draws, setup, dtype=torch.float64, d_for_g=None):
    """state: state_{i−1} (load_checkpoint's tensors); draws: draws_i. Returns
    a Replay with the predicted state_i (float tensors in dtype)."""
    out = {k: (v.to(dtype) if v.is_floating_point() else v.clone()) for k, v in state.items()}
    lr_g, lr_d = float(draws["lr.g"]), float(draws["lr.d"])
    G = generator_from(state, setup, "generator", dtype)
    D = discriminator_from(state, setup, dtype)
    d_params = list(D.named_parameters())
    g_params = list(G.named_parameters())
    losses, grads = {}, {}

    # ---- D step
    x_real = draws["real.pixels"].to(dtype).clone().requires_grad_()
    d_real = D.main(hflip(x_real, draws["real.d_flip"])).view(-1)
    loss_real = bce(d_real, 1.0)
    D.zero_grad()
    loss_real.backward(retain_graph=True)
    g_x = torch.autograd.grad(d_real.sum(), x_real, create_graph=True)[0]
    B = x_real.shape[0]
    per = g_x.pow(2).reshape(B, -1).sum(1) if setup.r1_per_image else g_x.pow(2).sum(1).reshape(-1)
    reg = setup.reg_param * per.mean()
    reg.backward()
    with torch.no_grad():
        x_fake, last_d = fakes(G, setup, draws, "d", dtype)
    d_fake = D.main(hflip(x_fake, draws["d.flip"])).view(-1)
    loss_fake = bce(d_fake, 0.0)
    loss_fake.backward()
    losses.update({"loss.d_real": loss_real.detach(), "loss.r1": reg.detach(), "loss.d_fake": loss_fake.detach()})
    with torch.no_grad():
        for k, (name, p) in enumerate(d_params):
            key = "discriminator." + name
            sq_key, step_key = optimiser_keys("d_optimizer", k)
            grads[key] = p.grad.detach().clone()
            out[key], out[sq_key] = rmsprop(p.detach(), p.grad, state[sq_key].to(dtype), lr_d)
            out[step_key] = state[step_key] + 1
            p.copy_(out[key] if d_for_g is None else d_for_g[key].to(dtype))

    # ---- G step
    # The loss's gradient w.r.t. the images first, then into G ray chunk by
    # ray chunk (render_patches' d_rgb): the chain rule, not a different step.
    with torch.no_grad():
        x_gen, last_g = fakes(G, setup, draws, "g", dtype)
    x_gen.requires_grad_()
    loss_g = bce(D.main(hflip(x_gen, draws["g.flip"])).view(-1), 1.0)
    d_x = torch.autograd.grad(loss_g, x_gen)[0]
    d_rgb01 = 2.0 * d_x.permute(0, 2, 3, 1).reshape(d_x.shape[0], -1, 3)  # through rgb·2 − 1 and the NCHW view
    G.zero_grad()
    g = lambda k: draws[f"g.{k}"].to(dtype)
    render_patches(G, setup, g("z"), g("poses"), g("grid"), g("t_rand") if setup.perturb else None, g("noise"),
                   float(draws["g.noise_std"]), d_rgb=d_rgb01)
    losses["loss.g"] = loss_g.detach()
    with torch.no_grad():
        for name in ("weight_u", "weight_v"):
            for i, mod in enumerate(D.main):
                if hasattr(mod, name):
                    out[f"discriminator.main.{i}.{name}"] = getattr(mod, name).detach().clone()
        for k, (name, p) in enumerate(g_params):
            key = "generator." + name
            sq_key, step_key = optimiser_keys("g_optimizer", k)
            grads[key] = p.grad.detach().clone()
            out[key], out[sq_key] = rmsprop(p.detach(), p.grad, state[sq_key].to(dtype), lr_g)
            out[step_key] = state[step_key] + 1
            if setup.ema:
                ema = "generator_test." + name
                out[ema] = setup.beta * state[ema].to(dtype) + (1.0 - setup.beta) * out[key]
    return Replay(out, losses, grads, x_fake.detach(), x_gen.detach(), {"d": last_d, "g": last_g})


# ------------------------------------------------------------- GRAF's samplers (checks)
def sample_pose(u, v, r):
    """GRAF's sample_pose for drawn u, v, r (graf.md §2.2): c2w [3, 4]."""
    th, ph = 2 * math.pi * u, math.acos(1 - 2 * v)
    eye = torch.tensor([math.sin(ph) * math.cos(th), math.sin(ph) * math.sin(th), math.cos(ph)],
                       dtype=torch.float64) * r
    return torch.cat([gt.look_at(eye[None])[0], eye[:, None]], 1)


def patch_grid(params, P, dtype=torch.float64):
    """grid [B, P, P, 2] of (s, dx, dy): grid[b, j, i] = (s·lin_i + dx, s·lin_j + dy)."""
    lin = torch.linspace(-1.0, 1.0, P, dtype=dtype)
    gy, gx = torch.meshgrid(lin, lin, indexing="ij")
    p = params.to(dtype)
    return torch.stack([gx[None] * p[:, 0, None, None] + p[:, 1, None, None],
                        gy[None] * p[:, 0, None, None] + p[:, 2, None, None]], -1)


def min_scale_at(it, min_scale, max_scale, anneal):
    """GRAF's annealed lower patch scale (graf.md §2.3)."""
    if anneal <= 0:
        return min_scale
    return min(0.9, max(min_scale, max_scale * math.exp(-3 * (it // 1000) * anneal)))


def noise_std_at(it, raw_noise_std, decrease):
    """GRAF's decrease_nerf_noise from the iteration number (resume bug fixed);
    std(−1) = raw_noise_std."""
    if not decrease or it < 0:
        return raw_noise_std
    return raw_noise_std * (1 - min(it, 4999) / 5000)


def multistep_lr(base, it, milestones, gamma):
    """MultiStepLR stepped once per iteration: the rate iteration it uses."""
    return base * gamma ** sum(1 for m in milestones if it >= m)
