"""The chairs generator in torch: a transcription of the authors' released
network (chairs.md §A.2, graf_cl/chairs.h) — the reference the C library is
compared with in tests/test_chairs.py (float64).

Names and layouts are the checkpoint's: ``chairs.<layer>.weight/.bias``,
Linear [out, in], ConvTranspose2d [in, out, 5, 5]. ``forward`` can take the
ReLU masks of another run (the C library's float32 pass): every ReLU then
multiplies by the given 0/1 mask instead of testing its own sign, so a
float64 reference follows the same branch as the float32 run and the
comparison measures rounding only.
"""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

HIDDEN, CAT, TRUNK = 512, 1536, 1024
VIEW_DIM, THETA_DIM = 4, 8
CHANNELS = {64: {"rgb": (256, 256, 92, 3), "mask": (128, 92, 32, 3)},
            128: {"rgb": (256, 256, 92, 92, 3), "mask": (128, 92, 32, 32, 3)}}
# The post-ReLU activations in network order (graf_chairs_activation's list).


def activation_names(size):
    n_up = len(CHANNELS[size]["rgb"]) - 1
    names = ["fc1_class", "fc1_view", "fc1_theta", "fc2", "fc3", "fc4"]
    for s in ("rgb", "mask"):
        names += [f"fc5_{s}"] + [f"upconv{l + 1}_{s}" for l in range(n_up - 1)]
    return names


class ChairsGenerator(nn.Module):
    def __init__(self, classes, size=64, dtype=torch.float64):
        super().__init__()
        self.size = size
        lin = lambda i, o: nn.Linear(i, o, dtype=dtype)  # noqa: E731
        self.fc1_class, self.fc2_class = lin(classes, HIDDEN), lin(HIDDEN, HIDDEN)
        self.fc1_view, self.fc2_view = lin(VIEW_DIM, HIDDEN), lin(HIDDEN, HIDDEN)
        self.fc1_theta, self.fc2_theta = lin(THETA_DIM, HIDDEN), lin(HIDDEN, HIDDEN)
        self.fc3, self.fc4 = lin(CAT, TRUNK), lin(TRUNK, TRUNK)
        ch = CHANNELS[size]
        self.fc5_rgb = lin(TRUNK, ch["rgb"][0] * 64)
        self.fc5_mask = lin(TRUNK, ch["mask"][0] * 64)
        for s in ("rgb", "mask"):
            c = ch[s]
            for l in range(len(c) - 1):
                setattr(self, f"upconv{l + 1}_{s}",
                        nn.ConvTranspose2d(c[l], c[l + 1], 5, stride=2, padding=2, output_padding=1, dtype=dtype))

    def forward(self, c, v, t, masks=None):
        """(rgb, mask) [B, 3, S, S]; masks: name → 0/1 tensor per ReLU (or None)."""
        acts = {}

        def relu(name, z):
            y = z * masks[name] if masks is not None else F.relu(z)
            acts[name] = y
            return y

        h = [relu("fc1_class", self.fc1_class(c)), relu("fc1_view", self.fc1_view(v)),
             relu("fc1_theta", self.fc1_theta(t))]
        cat = relu("fc2", torch.cat([self.fc2_class(h[0]), self.fc2_view(h[1]), self.fc2_theta(h[2])], 1))
        h4 = relu("fc4", self.fc4(relu("fc3", self.fc3(cat))))
        out = {}
        for s in ("rgb", "mask"):
            c0 = CHANNELS[self.size][s][0]
            x = relu(f"fc5_{s}", getattr(self, f"fc5_{s}")(h4)).view(-1, c0, 8, 8)
            n_up = len(CHANNELS[self.size][s]) - 1
            for l in range(n_up):
                x = getattr(self, f"upconv{l + 1}_{s}")(x)
                if l + 1 < n_up:
                    x = relu(f"upconv{l + 1}_{s}", x)
            out[s] = x
        self.activations = acts
        return out["rgb"], out["mask"]

    def state(self):
        """The checkpoint's names → tensors."""
        return {"chairs." + k: v for k, v in self.state_dict().items()}

    def load(self, tensors):
        self.load_state_dict({k[len("chairs."):]: torch.as_tensor(v) for k, v in tensors.items()
                              if k.startswith("chairs.")})


def loss(rgb, mask, t_rgb, t_mask, lam=0.1, bce=False):
    """(total, rgb term, mask term): per-image sums, batch means (graf_chairs_loss)."""
    B = rgb.shape[0]
    l_rgb = ((rgb - t_rgb) ** 2).sum() / B
    if bce:
        l_mask = F.binary_cross_entropy_with_logits(mask, t_mask, reduction="sum") / B
    else:
        l_mask = ((mask - t_mask) ** 2).sum() / B
    return l_rgb + lam * l_mask, l_rgb, l_mask


def kaiming_std(name, shape):
    """The std graf_chairs_init draws with: sqrt(2 / torch's fan_out)."""
    if name.endswith(".bias"):
        return 0.0
    fan_out = shape[0] * (math.prod(shape[2:]) if len(shape) > 2 else 1)
    return math.sqrt(2.0 / fan_out)
