"""GRAF's patch discriminator (graf.md §4) assembled from the layer kernels.

Every conv is torch.nn.utils.spectral_norm(Conv2d(..., 4, stride, pad,
bias=False)); InstanceNorm2d has torch's defaults (affine off, eps 1e-5);
LeakyReLU slope 0.2. The layer list mirrors GRAF's ``self.main``
nn.Sequential, so parameter names are GRAF's state-dict keys:
``main.<i>.weight_orig`` [Cout, Cin, 4, 4], ``main.<i>.weight_u`` [Cout],
``main.<i>.weight_v`` [Cin*16] for the conv at Sequential index i
(imsize 32: i = 0, 3, 6, 9). Checkpoints prefix them with ``discriminator.``.

Input patches are [B, 3, K, K] (NCHW, K = imsize), logits come back as [B].
``forward(train=True)`` runs one power iteration per conv and updates u, v
in place, as torch does in training mode; ``train=False`` only reads them.
``backward`` returns dL/d weight_orig (through W/sigma with u, v, sigma held
constant, as autograd) and dL/d input for the last forward.

R1 (graf.md §5, §8.1; GAN_stability's compute_grad2, no 1/2 factor):
    R = gamma * sum(g**2) / N,   g = d(sum_b D(x_b)) / dx,
    N = B*K*K for ``normalisation="graf"`` (GRAF: per pixel, channels summed),
    N = B     for ``normalisation="image"`` (per image ||g||^2).
Pass gamma/2 for the paper's (gamma/2)*||g||^2 convention.

``d_step`` runs GRAF's whole discriminator step (real loss, R1, fake loss)
and returns logits, losses, R1 and the gradients as numpy arrays keyed by
GRAF's names, for comparing module by module with torch.
"""
import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from . import activations, conv, loss, norm, spectral_norm

SLOPE = 0.2
R1_NORMALISATIONS = ("graf", "image")


def architecture(imsize=32, ndf=64, nc=3):
    """GRAF's Sequential for imsize 32/64/128 as a list of layers:
    ("conv", index, cin, cout, stride, pad), ("in",) or ("lrelu",).
    imsize 16 is libgraf_cl's CPU-sized variant: the 32 one without its
    first stage (nc -> 4ndf -> 8ndf -> 1)."""
    if imsize == 16:
        chans, norms = [nc, ndf * 4, ndf * 8], [True, True]
    elif imsize == 32:
        chans, norms = [nc, ndf * 2, ndf * 4, ndf * 8], [True, True, True]
    elif imsize == 64:
        chans, norms = [nc, ndf, ndf * 2, ndf * 4, ndf * 8], [False, True, True, True]
    elif imsize == 128:
        chans, norms = [nc, ndf // 2, ndf, ndf * 2, ndf * 4, ndf * 8], [False, True, True, True, True]
    else:
        raise ValueError(f"discriminator: 'imsize' must be 16, 32, 64 or 128, got {imsize}")
    layers = []
    for cin, cout, has_norm in zip(chans[:-1], chans[1:], norms):
        layers.append(("conv", len(layers), cin, cout, 2, 1))
        if has_norm:
            layers.append(("in",))
        layers.append(("lrelu",))
    layers.append(("conv", len(layers), chans[-1], 1, 1, 0))
    return layers


def _to_numpy(a):
    if hasattr(a, "detach"):  # torch tensor
        a = a.detach().cpu().numpy()
    return np.asarray(a)


def hflip_indices(B, C, K, mask):
    """Flat gather indices that mirror the width axis of the images where
    mask[b] is true (a permutation and its own inverse)."""
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    if mask.size != B:
        raise ValueError(f"discriminator: 'hflip' mask has {mask.size} entries, batch is {B}")
    idx = np.arange(B * C * K * K, dtype=np.int32).reshape(B, C, K, K)
    idx[mask] = idx[mask][..., ::-1]
    return idx.ravel()


class Discriminator:
    def __init__(self, queue, imsize=32, ndf=64, nc=3, dtype=np.float32, seed=None):
        self.queue, self.imsize, self.nc = queue, imsize, nc
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise TypeError(f"discriminator: 'dtype' must be float32 or float64, is {self.dtype}")
        self.layers = architecture(imsize, ndf, nc)
        rng = np.random.default_rng(seed)
        self.params = {}
        for layer in self.layers:
            if layer[0] != "conv":
                continue
            _, i, cin, cout, _, _ = layer
            bound = 1.0 / np.sqrt(cin * 16)  # torch's default Conv2d init (kaiming_uniform a=sqrt 5)
            w = rng.uniform(-bound, bound, (cout, cin, 4, 4))
            u, v = rng.standard_normal(cout), rng.standard_normal(cin * 16)
            self.params[f"main.{i}.weight_orig"] = cla.to_device(queue, w.astype(self.dtype))
            self.params[f"main.{i}.weight_u"] = cla.to_device(queue, (u / np.linalg.norm(u)).astype(self.dtype))
            self.params[f"main.{i}.weight_v"] = cla.to_device(queue, (v / np.linalg.norm(v)).astype(self.dtype))
        self._saved = None

    # ------------------------------------------------------------ state
    def keys(self):
        return list(self.params)

    def state_dict(self):
        return {k: a.get() for k, a in self.params.items()}

    def load_state_dict(self, sd, prefix=""):
        """sd: name -> numpy array or torch tensor (GRAF's keys; with
        prefix="discriminator." for a checkpoint). Every key must be present."""
        for k, a in self.params.items():
            if prefix + k not in sd:
                raise KeyError(f"discriminator: state dict has no '{prefix + k}'")
            host = _to_numpy(sd[prefix + k])
            if host.size != a.size:
                raise ValueError(f"discriminator: '{prefix + k}' has shape {host.shape}, "
                                 f"expected {a.shape}")
            a.set(np.ascontiguousarray(host.reshape(a.shape), dtype=self.dtype))

    # ---------------------------------------------------------- forward
    def _check_input(self, x):
        K = self.imsize
        if not isinstance(x, cla.Array):
            raise TypeError("discriminator: 'x' must be a pyopencl array [B, 3, K, K]")
        if x.dtype != self.dtype:
            raise TypeError(f"discriminator: 'x' is {x.dtype}, the model is {self.dtype}")
        if x.ndim != 4 or tuple(x.shape[1:]) != (self.nc, K, K) or x.shape[0] < 1:
            raise ValueError(f"discriminator: 'x' has shape {tuple(x.shape)}, expected "
                             f"[B, {self.nc}, {K}, {K}]")

    def forward(self, x, train=True, hflip=None, reuse_sn=False, _frozen=None):
        """Logits [B] (device array). train: one power iteration per conv,
        u, v updated. hflip: optional [B] bool mask of images mirrored along
        the width before the network. reuse_sn: use W/sigma of the previous
        forward (the R1 passes: same weights as the graph torch differentiates).
        _frozen: the saved activations of an earlier pass whose LeakyReLU
        masks are reused (x -> x*(a > 0 ? 1 : 0.2) with a from that pass)."""
        self._check_input(x)
        q, B = self.queue, int(x.shape[0])
        flip = None
        if hflip is not None:
            flip = cla.to_device(q, hflip_indices(B, self.nc, self.imsize, hflip))
            x = cla.take(x, flip).reshape(x.shape)
        if reuse_sn:
            if self._saved is None:
                raise RuntimeError("discriminator: reuse_sn needs an earlier forward")
            sn_saved = self._saved["sn"]
        else:
            sn_saved = {}
        acts, h = [], x
        for layer in self.layers:
            acts.append(h)
            if layer[0] == "conv":
                _, i, _, _, s, p = layer
                w, u, v = (self.params[f"main.{i}.weight_{n}"] for n in ("orig", "u", "v"))
                if not reuse_sn:
                    fn = spectral_norm.spectral_norm_forward_train if train else spectral_norm.spectral_norm_forward_eval
                    sn_saved[i] = fn(w, u, v)
                h = conv.conv2d_forward(h, sn_saved[i][0], stride=s, padding=p)
            elif layer[0] == "in":
                h, mean, rstd = norm.instance_norm_forward(h)
                acts[-1] = (acts[-1], mean, rstd)
            elif _frozen is None:
                h = activations.leaky_relu_forward(h, SLOPE)
            else:  # the backward kernel is the frozen-mask forward: dy*slope(a)
                acts[-1] = _frozen[len(acts) - 1]
                h = activations.leaky_relu_backward(acts[-1], h, SLOPE)
        self._saved = {"acts": acts, "sn": sn_saved, "flip": flip, "B": B}
        return h.reshape(B)

    def backward(self, d_logits, need_input=True):
        """Gradients of the last forward given dL/dlogits ([B], device or
        numpy): returns (grads {main.<i>.weight_orig: device array}, d_input
        [B, 3, K, K] or None)."""
        if self._saved is None:
            raise RuntimeError("discriminator: backward needs a forward first")
        S, q = self._saved, self.queue
        B = S["B"]
        if not isinstance(d_logits, cla.Array):
            d_logits = cla.to_device(q, np.ascontiguousarray(_to_numpy(d_logits), dtype=self.dtype))
        if d_logits.size != B or d_logits.dtype != self.dtype:
            raise ValueError(f"discriminator: 'd_logits' must be {B} values of {self.dtype}")
        dy = d_logits.reshape(B, 1, 1, 1)
        grads = {}
        for li in range(len(self.layers) - 1, -1, -1):
            layer, a = self.layers[li], S["acts"][li]
            if layer[0] == "conv":
                _, i, _, _, s, p = layer
                w, u, v = (self.params[f"main.{i}.weight_{n}"] for n in ("orig", "u", "v"))
                w_sn, sigma = S["sn"][i]
                dw_sn = conv.conv2d_backward_weight(a, dy, w.shape, stride=s, padding=p)
                grads[f"main.{i}.weight_orig"] = spectral_norm.spectral_norm_backward(w, u, v, sigma, dw_sn)
                if li == 0 and not need_input:
                    dy = None
                    break
                dy = conv.conv2d_backward_input(dy, w_sn, a.shape, stride=s, padding=p)
            elif layer[0] == "in":
                xin, mean, rstd = a
                dy = norm.instance_norm_backward(xin, mean, rstd, dy)
            else:
                dy = activations.leaky_relu_backward(a, dy, SLOPE)
        if dy is not None and S["flip"] is not None:
            dy = cla.take(dy, S["flip"]).reshape(dy.shape)  # the flip is its own transpose
        return grads, dy

    # -------------------------------------------------------------- R1
    def r1_finite_difference(self, x, gamma=10.0, normalisation="graf", step=None, hflip=None):
        """R1 value and its parameter gradient by central differences, after a
        forward(x) (train or eval) whose W/sigma it reuses. With S = sum_b D(x_b),
        g = dS/dx and R = c*||g||^2 (c = gamma/N, see the module docstring):
            dR/dθ = 2c * H_θx g,
            H_θx g = [∇θS(x + εg) − ∇θS(x − εg)] / (2ε) + O(ε²)
        so dR/dθ ≈ (c/ε) [∇θS(x+εg) − ∇θS(x−εg)], error (c/ε)·O(ε³) = O(ε²)
        relative (ε²/6 of the third derivative along g).
        The two shifted passes keep the LeakyReLU masks of the pass at x:
        otherwise each activation that changes sign within ±εg adds a jump of
        ∇θS that autograd's exact result (LeakyReLU'' = 0) does not contain,
        an O(1) error that does not shrink with ε. With the masks frozen the
        function along the segment is smooth and the O(ε²) bound holds.
        ε = step / max|g| so the largest pixel moves by `step`; rounding adds
        about u·|∇θS|/ε, so the default step is 5e-3 for float32 (measured
        error ~1e-3 of the gradient's scale against torch's double backward)
        and 1e-4 for float64 (~1e-7). Returns (R, {weight_orig: numpy})."""
        if normalisation not in R1_NORMALISATIONS:
            raise ValueError(f"discriminator: 'normalisation' must be one of {R1_NORMALISATIONS}")
        self._check_input(x)
        if step is None:
            step = 5e-3 if self.dtype == np.float32 else 1e-4
        B, K = int(x.shape[0]), self.imsize
        c = gamma / (B * K * K if normalisation == "graf" else B)
        ones = np.ones(B, self.dtype)
        self.forward(x, hflip=hflip, reuse_sn=True)
        base = self._saved["acts"]
        _, g = self.backward(ones)
        gh = g.get().astype(np.float64)
        R = c * float(np.sum(gh * gh))
        gmax = float(np.max(np.abs(gh)))
        if gmax == 0.0:
            return R, {k: np.zeros(self.params[k].shape) for k in self._weight_keys()}
        eps = step / gmax
        out = {}
        for sign in (1.0, -1.0):
            xs = x + g * self.dtype.type(sign * eps)
            self.forward(xs, hflip=hflip, reuse_sn=True, _frozen=base)
            grads, _ = self.backward(ones, need_input=False)
            for k, a in grads.items():
                out[k] = out.get(k, 0.0) + sign * a.get().astype(np.float64)
        return R, {k: (c / eps) * v for k, v in out.items()}

    def r1_exact(self, x, gamma=10.0, normalisation="graf", hflip=None):
        """R1 value and its exact parameter gradient (what torch gives for
        autograd.grad(D(x).sum(), x, create_graph=True) then backward of R),
        after a forward(x) whose W/sigma it reuses. With g = dS/dx,
        dR/dθ = 2c ∇θ Ṡ where Ṡ = <∇x S, g> is the tangent of S along ẋ = g:
        a tangent forward (conv and LeakyReLU are linear in the tangent: the
        same kernels; instance norm's Jacobian is symmetric, so its JVP is
        its backward kernel) then one reverse pass of Ṡ carrying a primal and
        a tangent adjoint. Only instance norm has a second-order term (W/σ
        does not depend on x; LeakyReLU'' = 0): norm.instance_norm_second_order,
        added onto the primal adjoint in place (accumulate).
        Returns (R, {weight_orig: numpy})."""
        if normalisation not in R1_NORMALISATIONS:
            raise ValueError(f"discriminator: 'normalisation' must be one of {R1_NORMALISATIONS}")
        self._check_input(x)
        B, K, q = int(x.shape[0]), self.imsize, self.queue
        c = gamma / (B * K * K if normalisation == "graf" else B)
        self.forward(x, hflip=hflip, reuse_sn=True)
        S = self._saved
        _, g = self.backward(np.ones(B, self.dtype))
        gh = g.get().astype(np.float64)
        R = c * float(np.sum(gh * gh))
        hd = cla.take(g, S["flip"]).reshape(g.shape) if S["flip"] is not None else g
        tangents = []  # ḣ at the input of each layer
        for li, layer in enumerate(self.layers):
            tangents.append(hd)
            a = S["acts"][li]
            if layer[0] == "conv":
                _, i, _, _, st, pd = layer
                hd = conv.conv2d_forward(hd, S["sn"][i][0], stride=st, padding=pd)
            elif layer[0] == "in":
                hd = norm.instance_norm_backward(a[0], a[1], a[2], hd)  # J symmetric: JVP = VJP
            else:
                hd = activations.leaky_relu_backward(a, hd, SLOPE)
        at = cla.to_device(q, np.ones((B, 1, 1, 1), self.dtype))  # adjoint of the tangent
        ap = None  # adjoint of the primal (0 above the last instance norm)
        wbar = {}
        for li in range(len(self.layers) - 1, -1, -1):
            layer, a, hdot = self.layers[li], S["acts"][li], tangents[li]
            if layer[0] == "conv":
                _, i, _, _, st, pd = layer
                w_sn = S["sn"][i][0]
                gw = conv.conv2d_backward_weight(hdot, at, w_sn.shape, stride=st, padding=pd)
                if ap is not None:
                    gw = gw + conv.conv2d_backward_weight(a, ap, w_sn.shape, stride=st, padding=pd)
                wbar[i] = gw
                if li == 0:
                    break
                if ap is not None:
                    ap = conv.conv2d_backward_input(ap, w_sn, a.shape, stride=st, padding=pd)
                at = conv.conv2d_backward_input(at, w_sn, a.shape, stride=st, padding=pd)
            elif layer[0] == "in":
                xin, mean, rstd = a
                at_new = norm.instance_norm_backward(xin, mean, rstd, at)
                so = (S["acts"][li + 1], rstd, hdot, tangents[li + 1], at, at_new)  # y = IN's output
                if ap is None:
                    ap = norm.instance_norm_second_order(*so)
                else:
                    ap = norm.instance_norm_backward(xin, mean, rstd, ap)
                    norm.instance_norm_second_order(*so, out=ap, accumulate=True)
                at = at_new
            else:
                if ap is not None:
                    ap = activations.leaky_relu_backward(a, ap, SLOPE)
                at = activations.leaky_relu_backward(a, at, SLOPE)
        out = {}
        for i, gw in wbar.items():
            w, u, v = (self.params[f"main.{i}.weight_{n}"] for n in ("orig", "u", "v"))
            dw = spectral_norm.spectral_norm_backward(w, u, v, S["sn"][i][1], gw)
            out[f"main.{i}.weight_orig"] = (2.0 * c) * dw.get().astype(np.float64)
        return R, out

    # ------------------------------------------------------- the D step
    def d_step(self, x_real, x_fake, gamma=10.0, normalisation="graf", r1="exact",
               hflip_real=None, hflip_fake=None):
        """GRAF's discriminator step (graf.md §5) in torch's order: D(real) in
        training mode, BCE(·, 1) backward, R1 on the real batch with that
        forward's W/σ (r1 "exact", "fd" or None), D(fake) in training mode,
        BCE(·, 0) backward. u, v take two power iterations, as GRAF's two
        D calls do. Returns numpy values keyed like torch's, for comparing
        module by module: {"logits_real", "logits_fake": [B], "loss_real",
        "loss_fake", "r1": floats, "grads": {main.<i>.weight_orig: dL/dW, the
        sum of the real, R1 and fake terms, as after torch's three backward
        calls}}. The optimiser step is the caller's (pygraf_cl.optim)."""
        if r1 not in ("exact", "fd", None):
            raise ValueError(f"discriminator: 'r1' must be 'exact', 'fd' or None, got {r1!r}")
        out = {"grads": {}}

        def add(grads):
            for k, a in grads.items():
                a = a.get() if isinstance(a, cla.Array) else a
                out["grads"][k] = out["grads"].get(k, 0.0) + a.astype(np.float64)

        lr = self.forward(x_real, train=True, hflip=hflip_real)
        out["loss_real"], g = _bce_mean(lr, 1.0)
        out["logits_real"] = lr.get()
        add(self.backward(g, need_input=False)[0])
        out["r1"] = 0.0
        if r1 is not None:
            fn = self.r1_exact if r1 == "exact" else self.r1_finite_difference
            out["r1"], grads = fn(x_real, gamma=gamma, normalisation=normalisation, hflip=hflip_real)
            add(grads)
        lf = self.forward(x_fake, train=True, hflip=hflip_fake)
        out["loss_fake"], g = _bce_mean(lf, 0.0)
        out["logits_fake"] = lf.get()
        add(self.backward(g, need_input=False)[0])
        return out

    def _weight_keys(self):
        return [k for k in self.params if k.endswith("weight_orig")]


# ------------------------------------------------------------- losses
def _bce_mean(logits, target):
    """(mean BCE-with-logits as float, gradient w.r.t. logits as numpy)."""
    B = logits.size
    val = loss.bce_with_logits(logits, target, "mean").get()[0]
    grad = loss.bce_with_logits_backward(logits, target, dy=1.0 / B).get()
    return float(val), grad


def d_loss(real_logits, fake_logits):
    """GRAF's D loss BCE(D(real), 1) + BCE(D(fake), 0) (each a batch mean).
    Returns (loss, dL/d real_logits, dL/d fake_logits) as numpy."""
    lr, gr = _bce_mean(real_logits, 1.0)
    lf, gf = _bce_mean(fake_logits, 0.0)
    return np.float64(lr + lf), gr, gf


def g_loss(fake_logits):
    """The non-saturating G loss BCE(D(G(z)), 1). Returns (loss, dL/dlogits)."""
    val, grad = _bce_mean(fake_logits, 1.0)
    return np.float64(val), grad
