"""GRAF's generator in plain torch: the reference the tests render against.

A transcription of the behaviour documented in ../shared/reference/graf.md
(§1 network, §2 cameras and rays, §3 volume rendering), written for float64
and for clarity, not copied from GRAF's code. State-dict names are GRAF's
(pts_linears.<i>, views_linears.0, feature_linear, alpha_linear,
rgb_linear), so a state dict written here loads into libgraf_cl and back.
"""
import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def embed(x, n_freqs):
    """[x, sin(2^0 x), cos(2^0 x), …, sin(2^(L-1) x), cos(2^(L-1) x)], no π."""
    parts = [x]
    for k in range(n_freqs):
        parts += [torch.sin(x * 2.0 ** k), torch.cos(x * 2.0 ** k)]
    return torch.cat(parts, -1)


class NeRF(nn.Module):
    """GRAF's conditional radiance field (graf.md §1.3–1.4): input per point is
    [PE(x), z_shape] for the trunk and [PE(d), z_app] for the colour branch."""

    def __init__(self, depth=8, width=256, input_ch=191, input_ch_views=155, skips=(4,), width_views=None):
        super().__init__()
        self.input_ch, self.input_ch_views, self.skips = input_ch, input_ch_views, tuple(skips)
        width_views = width_views or width // 2
        self.pts_linears = nn.ModuleList(
            [nn.Linear(input_ch, width)] +
            [nn.Linear(width + (input_ch if i in self.skips else 0), width) for i in range(depth - 1)])
        self.views_linears = nn.ModuleList([nn.Linear(input_ch_views + width, width_views)])
        self.feature_linear = nn.Linear(width, width)
        self.alpha_linear = nn.Linear(width, 1)
        self.rgb_linear = nn.Linear(width_views, 3)

    def forward(self, x):
        pts, views = torch.split(x, [self.input_ch, self.input_ch_views], dim=-1)
        h = pts
        for i, layer in enumerate(self.pts_linears):
            h = F.relu(layer(h))
            if i in self.skips:
                h = torch.cat([pts, h], -1)
        alpha = self.alpha_linear(h)
        h = torch.cat([self.feature_linear(h), views], -1)
        h = F.relu(self.views_linears[0](h))
        return torch.cat([self.rgb_linear(h), alpha], -1)  # [rgb logits, sigma_raw]


def look_at(eye, up=(0.0, 0.0, 1.0), eps=1e-5):
    """Camera-to-world rotation looking from eye at the origin (graf.md §2.2)."""
    up = torch.as_tensor(up, dtype=eye.dtype).expand_as(eye)
    z = eye / torch.clamp(eye.norm(dim=-1, keepdim=True), min=eps)
    x = torch.cross(up, z, dim=-1)
    x = x / torch.clamp(x.norm(dim=-1, keepdim=True), min=eps)
    y = torch.cross(z, x, dim=-1)
    y = y / torch.clamp(y.norm(dim=-1, keepdim=True), min=eps)
    return torch.stack([x, y, z], dim=-1)


def pose_from_angles(azimuth_deg, polar_deg, radius, dtype=torch.float64):
    """c2w [3, 4] for a camera on the sphere, polar angle from +z."""
    th, ph = math.radians(azimuth_deg), math.radians(polar_deg)
    eye = torch.tensor([math.sin(ph) * math.cos(th), math.sin(ph) * math.sin(th), math.cos(ph)], dtype=dtype) * radius
    return torch.cat([look_at(eye[None])[0], eye[:, None]], dim=1)


def get_rays(H, W, focal, c2w):
    """Rays for every pixel, no half-pixel offset, directions not normalised."""
    j, i = torch.meshgrid(torch.arange(H, dtype=c2w.dtype), torch.arange(W, dtype=c2w.dtype), indexing="ij")
    dirs = torch.stack([(i - W * 0.5) / focal, -(j - H * 0.5) / focal, -torch.ones_like(i)], -1)
    rays_d = (dirs[..., None, :] * c2w[:3, :3]).sum(-1)
    return c2w[:3, 3].expand(rays_d.shape), rays_d


def raw2outputs(raw, z_vals, rays_d, white_bkgd):
    """GRAF-compatible compositing (graf.md §3)."""
    dists = z_vals[..., 1:] - z_vals[..., :-1]
    dists = torch.cat([dists, torch.full_like(dists[..., :1], 1e10)], -1) * rays_d.norm(dim=-1, keepdim=True)
    rgb = torch.sigmoid(raw[..., :3])
    alpha = 1.0 - torch.exp(-F.relu(raw[..., 3]) * dists)
    trans = torch.cumprod(torch.cat([torch.ones_like(alpha[..., :1]), 1.0 - alpha + 1e-10], -1), -1)[..., :-1]
    weights = alpha * trans
    rgb_map = (weights[..., None] * rgb).sum(-2)
    depth_map = (weights * z_vals).sum(-1)
    acc_map = weights.sum(-1)
    disp_map = 1.0 / torch.clamp(depth_map / (acc_map + 1e-10), min=1e-10)
    if white_bkgd:
        rgb_map = rgb_map + (1.0 - acc_map[..., None])
    return rgb_map, depth_map, acc_map, disp_map, weights


def sample_pdf(bins, weights, n):
    """NeRF's sample_pdf with det=True (graf.md §3), the cdf ending at 1."""
    weights = weights + 1e-5
    pdf = weights / weights.sum(-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[..., :1]), torch.cumsum(pdf, -1)], -1)
    # libgraf_cl's cdf ends at exactly 1 (sampling.h); torch's cumsum may end
    # 1 ulp off, which moves the u = 1 sample by a whole bin in det mode.
    cdf[..., -1] = 1.0
    u = torch.linspace(0.0, 1.0, n, dtype=bins.dtype).expand(cdf.shape[0], n).contiguous()
    inds = torch.searchsorted(cdf, u, right=True)
    below = torch.clamp(inds - 1, min=0)
    above = torch.clamp(inds, max=cdf.shape[-1] - 1)
    cdf_b, cdf_a = torch.gather(cdf, 1, below), torch.gather(cdf, 1, above)
    bins_b, bins_a = torch.gather(bins, 1, below), torch.gather(bins, 1, above)
    denom = cdf_a - cdf_b
    denom = torch.where(denom < 1e-5, torch.ones_like(denom), denom)
    return bins_b + (u - cdf_b) / denom * (bins_a - bins_b)


def _query(net, z, rays_o, rays_d, z_vals, dim_appearance, multires, multires_views, use_viewdirs):
    pts = rays_o[:, None, :] + rays_d[:, None, :] * z_vals[..., None]
    n_samples = z_vals.shape[1]
    viewdirs = rays_d / rays_d.norm(dim=-1, keepdim=True)
    z_shape, z_app = z[: z.shape[0] - dim_appearance], z[z.shape[0] - dim_appearance:]
    n = pts.shape[0] * n_samples
    pts_in = torch.cat([embed(pts.reshape(-1, 3), multires), z_shape.expand(n, -1)], -1)
    if use_viewdirs:
        views = embed(viewdirs[:, None, :].expand(pts.shape).reshape(-1, 3), multires_views)
        views_in = torch.cat([views, z_app.expand(n, -1)], -1)
    else:
        views_in = z_app.expand(n, -1)
    return net(torch.cat([pts_in, views_in], -1)).reshape(pts.shape[0], n_samples, 4)


def render_rays(net, z, rays_o, rays_d, near, far, n_samples, dim_appearance, multires=10, multires_views=4,
                white_bkgd=True, use_viewdirs=True, n_importance=0, jitter=None, fine_net=None):
    """Volume-renders rays [R, 3] of one latent code, deterministically;
    with n_importance > 0, NeRF's hierarchical pass on fine_net (GRAF's
    generator_fine), or on the same network when fine_net is None.
    jitter: (generator, sigma_std) perturbs the coarse pass at float32-error
    level before the pdf, to measure how float32 error there moves the output
    (the fine depths invert a cdf of the coarse weights): every coarse σ_raw
    by N(0, sigma_std²) absolute (see float32_sigma_error) and the weights by
    4e-6 relative (compositing's rounding).
    Returns rgb [R, 3], depth [R], acc [R] and the last sample's σ_raw [R]."""
    t = torch.linspace(0.0, 1.0, n_samples, dtype=rays_o.dtype)
    z_vals = (near * (1.0 - t) + far * t).expand(rays_o.shape[0], n_samples)
    args = (dim_appearance, multires, multires_views, use_viewdirs)
    raw = _query(net, z, rays_o, rays_d, z_vals, *args)
    if n_importance and jitter is not None:
        # A float32 MLP's error in σ_raw is absolute (it does not shrink with σ),
        # so a small weight α·T ≈ σ·δ·T carries a relative error that grows as σ
        # falls; on a nearly empty ray every weight is small, Σw is comparable to
        # NeRF's 1e-5 pad, and the whole pdf moves. Perturbing the weights
        # relative to the ray's largest one instead misses exactly those rays.
        noise = torch.randn((2,) + tuple(z_vals.shape), generator=jitter[0], dtype=raw.dtype)
        raw = torch.cat([raw[..., :3], raw[..., 3:] + jitter[1] * noise[0][..., None]], -1)
    rgb, depth, acc, _, weights = raw2outputs(raw, z_vals, rays_d, white_bkgd)
    if n_importance:
        mids = 0.5 * (z_vals[:, 1:] + z_vals[:, :-1])
        inner = weights[:, 1:-1].detach()
        if jitter is not None:
            inner = inner * (1 + 4e-6 * noise[1][:, 1:-1])
        fine = sample_pdf(mids, inner, n_importance).detach()
        z_vals, _ = torch.sort(torch.cat([z_vals, fine], -1), -1)
        raw = _query(net if fine_net is None else fine_net, z, rays_o, rays_d, z_vals, *args)
        rgb, depth, acc, _, _ = raw2outputs(raw, z_vals, rays_d, white_bkgd)
    return rgb, depth, acc, raw[:, -1, 3]


def patch_rays(size, focal, c2w, params, K):
    """GRAF's FlexGridRaySampler for one image: the full-image rays sampled
    with grid_sample(align_corners=True) on the K×K grid s·lin + (dx, dy)."""
    rays_o, rays_d = get_rays(size, size, focal, c2w)
    lin = torch.linspace(-1.0, 1.0, K, dtype=c2w.dtype)
    gy, gx = torch.meshgrid(lin, lin, indexing="ij")
    s, dx, dy = params
    grid = torch.stack([gx * s + dx, gy * s + dy], -1)[None]
    def sample(img):
        return F.grid_sample(img.permute(2, 0, 1)[None], grid, mode="bilinear", align_corners=True)[0] \
            .permute(1, 2, 0).reshape(-1, 3)
    return sample(rays_o), sample(rays_d)


@torch.no_grad()
def render(net, z, c2w, size, focal, near, far, n_samples, dim_appearance, multires=10, multires_views=4,
           white_bkgd=True, use_viewdirs=True, n_importance=0, jitter=None, fine_net=None):
    """Deterministic full-image render of one latent code (no perturbation, no noise).
    Returns rgb [S, S, 3] in [0, 1] (before GRAF's ×2−1), depth [S, S], acc [S, S]
    and the last sample's σ_raw [S, S] (see last_sample_unstable)."""
    rays_o, rays_d = get_rays(size, size, focal, c2w)
    out = render_rays(net, z, rays_o.reshape(-1, 3), rays_d.reshape(-1, 3), near, far, n_samples, dim_appearance,
                      multires, multires_views, white_bkgd, use_viewdirs, n_importance, jitter, fine_net)
    return (out[0].reshape(size, size, 3), out[1].reshape(size, size), out[2].reshape(size, size),
            out[3].reshape(size, size))


@torch.no_grad()
def float32_sigma_error(net, z, c2w, size, focal, near, far, n_samples, dim_appearance, multires=10,
                        multires_views=4, use_viewdirs=True):
    """The largest |σ_raw in float32 − σ_raw in float64| over render's coarse
    samples: the size of a float32 MLP's error in σ_raw on these points,
    measured with a float32 copy of the network on float32 rays (torch float32
    is not a reference, but its rounding error has the size of any float32
    implementation's: libgraf_cl's rms error measured 0.8–1.0× torch's)."""
    def coarse(model, dtype):
        rays_o, rays_d = get_rays(size, size, focal, c2w.to(dtype))
        rays_o, rays_d = rays_o.reshape(-1, 3), rays_d.reshape(-1, 3)
        t = torch.linspace(0.0, 1.0, n_samples, dtype=dtype)
        z_vals = (near * (1.0 - t) + far * t).expand(rays_o.shape[0], n_samples)
        return _query(model, z.to(dtype), rays_o, rays_d, z_vals, dim_appearance, multires, multires_views,
                      use_viewdirs)[..., 3].double()
    return float((coarse(copy.deepcopy(net).float(), torch.float32) - coarse(net, torch.float64)).abs().max())


def last_sample_unstable(sigma_last, margin=2e-5):
    """Rays whose render is discontinuous at float32 precision: with GRAF's
    1e10 last interval, α_last jumps from 0 to 1 as σ_raw of the last sample
    crosses 0, so a σ_raw within float32 rounding of 0 may flip the pixel
    between the background and the last sample's colour. margin is well above
    the MLP's float32 error in σ_raw (~1e-6 for O(0.1) outputs) and selects a
    thin band of rays along the contour σ_last = 0."""
    return sigma_last.abs() < margin


class GradientMass:
    """Records, for every nn.Linear of a module, Σ_m |G_m|ᵀ|X_m| (and Σ|G| for
    biases) over all its calls: the absolute mass a weight gradient Gᵀ·X sums.
    A float32 pipeline computes each term with a relative error bounded by that
    of G (which reaches a layer through float32 products and compositing), so
    |dW_float32 − dW| ≤ rel(G)·mass — the bound where the sum cancels.

        with GradientMass(net) as mass: loss(net(...)).backward()
        mass["pts_linears.0.weight"]
    """

    def __init__(self, net):
        self.net, self.handles, self.mass = net, [], {}

    def __enter__(self):
        for name, mod in self.net.named_modules():
            if isinstance(mod, nn.Linear):
                self.handles.append(mod.register_forward_hook(self._hook(name)))
        return self.mass

    def _hook(self, name):
        def forward_hook(mod, inputs, output):
            x = inputs[0].detach().abs()

            def grad_hook(g):
                g = g.abs().reshape(-1, g.shape[-1])
                xw = x.reshape(-1, x.shape[-1])
                self.mass[name + ".weight"] = self.mass.get(name + ".weight", 0) + g.t() @ xw
                self.mass[name + ".bias"] = self.mass.get(name + ".bias", 0) + g.sum(0)
            if output.requires_grad:
                output.register_hook(grad_hook)
        return forward_hook

    def __exit__(self, *exc):
        for h in self.handles:
            h.remove()
