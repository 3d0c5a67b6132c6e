"""GRAF's discriminator (graf.md §4) in float64 torch, the reference for
tests/test_discriminator.py (pygraf_cl) and tests/test_discriminator_host.py
(the C model through tests/c/discriminator_probe.c).

Frozen LeakyReLU masks. A LeakyReLU input within float32 rounding of 0 can
take the other slope in our float32 model than in float64 torch, and a flip
moves d_input, the parameter gradients and R1 by whole terms (~1 seed in 10
at GRAF's size). So the reference can run with OUR slopes: ``masks`` maps the
Sequential index of each LeakyReLU to a bool array (True: slope 1) taken from
our float32 pre-activations, and the layer becomes a * where(mask, 1, 0.2).
The multiplier is a constant, so torch's double backward still has
LeakyReLU'' = 0, exactly as with nn.LeakyReLU. ``check_masks`` proves the
freezing hides nothing: a frozen mask may differ from float64 torch's own
sign only where |a64| is within the float32 rounding bound of that
pre-activation.
"""
import numpy as np
import pyopencl.array as cla
import torch
import torch.nn as nn

from oracle import TOLERANCES

SN = nn.utils.spectral_norm
SLOPE = 0.2


def graf_conv_stages(imsize=32, ndf=64, nc=3):
    """(cin, cout, instance norm after it) of each k4 s2 p1 stage, as graf.md §4's
    table lists them, before the common 512 → 1 k4 s1 p0 logit conv. Written from
    the table, not from pygraf_cl.discriminator.architecture (the code under test).
    imsize 16 is libgraf_cl's CPU-sized variant, not GRAF's: the 32² net without
    its first stage."""
    tail = [(ndf * 2, ndf * 4, True), (ndf * 4, ndf * 8, True)]
    heads = {
        32: [(nc, ndf * 2, True)],                                         # 3→128 + IN
        64: [(nc, ndf, False), (ndf, ndf * 2, True)],                      # 3→64 (no IN), 64→128 + IN
        128: [(nc, ndf // 2, False), (ndf // 2, ndf, True), (ndf, ndf * 2, True)],
    }
    if imsize == 16:
        return [(nc, ndf * 4, True), (ndf * 4, ndf * 8, True)]
    if imsize not in heads:
        raise ValueError(f"torch_discriminator: imsize {imsize} is not 16, 32, 64 or 128")
    return heads[imsize] + tail


def torch_discriminator(imsize=32, ndf=64, nc=3):
    """GRAF's DCDiscriminator.main from graf.md §4's table (float64): each stage
    SN-Conv(k4 s2 p1, no bias) [+ InstanceNorm2d] + LeakyReLU(0.2), then
    SN-Conv(8ndf → 1, k4 s1 p0); Sequential indices as GRAF's (its state_dict
    keys main.<i>.weight_orig)."""
    mods = []
    for cin, cout, norm in graf_conv_stages(imsize, ndf, nc):
        mods.append(SN(nn.Conv2d(cin, cout, 4, 2, 1, bias=False)))
        if norm:
            mods.append(nn.InstanceNorm2d(cout))
        mods.append(nn.LeakyReLU(SLOPE))
    mods.append(SN(nn.Conv2d(ndf * 8, 1, 4, 1, 0, bias=False)))
    m = nn.Module()
    m.main = nn.Sequential(*mods)
    return m.double()


def lrelu_indices(m):
    return [i for i, mod in enumerate(m.main) if isinstance(mod, nn.LeakyReLU)]


def run_torch(m, x, masks=None, acts=None, terms=None):
    """Logits [B]. masks: None (torch's own LeakyReLU) or {Sequential index:
    bool array of the layer's input shape}, True where the slope is 1.
    acts: a dict that receives each LeakyReLU's input (detached).
    terms: a dict that receives "logits", the magnitude of each logit's sum,
    Σ|W/σ|·|h| over the last conv's products (see assert_close's floor)."""
    h = x
    last = len(m.main) - 1
    for i, mod in enumerate(m.main):
        if i == last and terms is not None:
            out = mod(h)  # its pre-hook sets mod.weight = W/σ for this call
            terms["logits"] = nn.functional.conv2d(h.detach().abs(), mod.weight.detach().abs(),
                                                   stride=mod.stride, padding=mod.padding).view(-1)
            return out.view(-1)
        if isinstance(mod, nn.LeakyReLU):
            if acts is not None:
                acts[i] = h.detach().clone()
            if masks is not None:
                mk = torch.as_tensor(np.asarray(masks[i], bool).reshape(h.shape))
                one, slope = (torch.tensor(v, dtype=h.dtype) for v in (1.0, SLOPE))
                h = h * torch.where(mk, one, slope)
                continue
        h = mod(h)
    return h.view(-1)


def masks_of(d):
    """The masks of the last forward of a pygraf_cl Discriminator (its saved
    LeakyReLU inputs; a frozen R1 pass keeps the base pass's, which is what it
    uses)."""
    S = d._saved
    return {li: S["acts"][li].get() > 0 for li, layer in enumerate(d.layers) if layer[0] == "lrelu"}


def mask_bound(dtype, a64):
    """The float32 (float64) rounding bound of a LeakyReLU input: the 'model'
    tolerance (per-layer 1e-5 relative errors adding over <= 4 layers, see
    test_discriminator.py) of the tensor's largest |value|, norm-wise as in
    assert_close."""
    return _tol(dtype, "model") * float(np.max(np.abs(a64)))


def check_masks(name, m, x, masks, dtype, seed):
    """Asserts that masks differ from float64 torch's own signs (torch's own
    forward of x in m's current state, u, v not updated) only where |a64| is
    within mask_bound. Returns (flipped, total) and prints them."""
    was_training = m.training
    m.eval()  # same W/sigma as the training forward just run, u, v untouched
    acts = {}
    with torch.no_grad():
        run_torch(m, x, acts=acts)
    m.train(was_training)
    flipped = total = 0
    for li, a in acts.items():
        a64 = a.numpy()
        mk = np.asarray(masks[li], bool).reshape(a64.shape)
        diff = mk != (a64 > 0)
        bound = mask_bound(dtype, a64)
        worst = float(np.max(np.abs(a64[diff]))) if diff.any() else 0.0
        assert worst <= bound, (f"{name}: LeakyReLU {li} mask differs from float64 torch at |a| = "
                                f"{worst:.3g} > rounding bound {bound:.3g} [seed {seed}]")
        flipped += int(diff.sum())
        total += diff.size
    print(f"\n{name}: {flipped} of {total} frozen LeakyReLU masks differ from float64 torch "
          f"(all within the rounding bound)")
    return flipped, total


def torch_r1(m, x, gamma, normalisation, masks=None):
    """GRAF's compute_grad2 path (graf.md §5): R = gamma * sum(g^2) / N, and
    its parameter gradient by torch's double backward."""
    x = x.clone().requires_grad_()
    out = run_torch(m, x, masks)
    g = torch.autograd.grad(out.sum(), x, create_graph=True)[0]
    B, K = x.shape[0], x.shape[-1]
    if normalisation == "graf":  # GRAF's flat [B*K*K, 3] pixels: per-pixel sums, mean over pixels
        R = gamma * g.permute(0, 2, 3, 1).reshape(B * K * K, 3).pow(2).sum(1).mean()
    else:
        R = gamma * g.pow(2).reshape(B, -1).sum(1).mean()
    for p in m.parameters():
        p.grad = None
    R.backward()
    return R, {n: p.grad.clone() for n, p in m.named_parameters()}


def _tol(dtype, kind):
    if kind == "model":  # four layers in series, see test_discriminator.py's docstring
        return 4 * TOLERANCES[(np.dtype(dtype).name, "forward")][0]
    return TOLERANCES[(np.dtype(dtype).name, kind)][0]


def assert_close(name, got, want, dtype, kind, seed, floor=0.0):
    """|got − want| ≤ rtol·(|want| + max(max|want|, floor)) element-wise (see
    test_discriminator.py). floor: the scale of the terms a value is summed
    from, for values that can cancel to near 0 with nothing else beside them
    to set the scale (logits of a batch of one): the last conv's output
    carries the upstream layers' relative errors times Σ|W/σ|·|h|, not times
    its own result (run_torch's terms["logits"])."""
    got = np.asarray(got, np.float64)
    want = want.detach().numpy() if hasattr(want, "detach") else np.asarray(want, np.float64)
    assert got.shape == want.shape or got.size == want.size, (name, got.shape, want.shape)
    got = got.reshape(want.shape)
    rtol = _tol(dtype, kind)
    bound = rtol * (np.abs(want) + max(float(np.max(np.abs(want))), floor))
    err = np.abs(got - want)
    assert np.all(np.isfinite(got)), f"{name}: non-finite values [seed {seed}]"
    worst = float(np.max(err / bound))
    assert worst <= 1.0, f"{name}: error {worst:.3g}x the bound (rtol {rtol}) [seed {seed}]"


def logit_floor(terms):
    """assert_close's floor for logits: the largest Σ|W/σ|·|h| of the batch."""
    return float(terms["logits"].max())


def rel_err(got, want):
    """Largest |got − want| over the largest |want|, worst tensor (norm-wise)."""
    return max(float(np.max(np.abs(np.asarray(got[k], np.float64) - want[k].numpy()))
                     / np.max(np.abs(want[k].numpy()))) for k in want)


def placed(queue, host, rng, dtype):
    """A device copy of host at a random non-zero offset inside a bigger buffer."""
    off = int(rng.integers(1, 20))
    whole = cla.to_device(queue, np.concatenate([np.full(off, np.nan), host.ravel(),
                                                 np.full(7, np.nan)]).astype(dtype))
    return whole[off:off + host.size].reshape(host.shape)
