"""Converts a GRAF checkpoint (model.pt) into a libgraf_cl safetensors file.

    python -m pygraf_cl.convert_graf MODEL.pt OUT.safetensors

Tensor names are GRAF's PyTorch state-dict names with the module as prefix
(generator.pts_linears.0.weight, generator_test.…, discriminator.main.0.weight_orig),
layouts unchanged ([out, in] for linear layers). Optimiser state goes to
g_optimizer.state.<i>.<key> / d_optimizer.…; the scalars it, epoch_idx,
fid_best, kid_best and the optimisers' param_groups go to the metadata.
A file that is not a GRAF checkpoint gives a one-line error and exit code 2.
"""
import json
import math
import os
import sys
import tempfile

MODULES = ("generator", "generator_test", "generator_fine", "generator_fine_test", "discriminator")
OPTIMISERS = ("g_optimizer", "d_optimizer")
SCALARS = ("it", "epoch_idx", "fid_best", "kid_best")


class ConversionError(Exception):
    pass


def _tensors_of(prefix, state):
    import torch
    if not isinstance(state, dict):
        raise ConversionError(f"'{prefix}' is a {type(state).__name__}, expected a state dict")
    out = {}
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise ConversionError(f"'{prefix}.{key}' is a {type(value).__name__}, expected a tensor")
        out[f"{prefix}.{key}"] = value.detach().cpu().contiguous()
    return out


def _optimiser(prefix, state):
    import torch
    if not isinstance(state, dict) or "state" not in state or "param_groups" not in state:
        raise ConversionError(f"'{prefix}' is not a torch optimiser state dict")
    tensors, scalars = {}, {}
    for index, entry in state["state"].items():
        for key, value in entry.items():
            name = f"{prefix}.state.{index}.{key}"
            if isinstance(value, torch.Tensor):
                tensors[name] = value.detach().cpu().contiguous()
            else:
                scalars[name] = value
    meta = {f"{prefix}.param_groups": json.dumps(state["param_groups"], default=str)}
    if scalars:
        meta[f"{prefix}.scalars"] = json.dumps(scalars, default=str)
    return tensors, meta


def convert(checkpoint, out_path):
    """Reads model.pt and writes OUT atomically; returns the tensor count."""
    import torch
    from safetensors.torch import save_file
    try:
        ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConversionError(f"{checkpoint}: no such file")
    except Exception as e:  # torch raises many kinds for truncated/foreign files
        raise ConversionError(f"{checkpoint}: not a readable torch checkpoint ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else 'no detail'})")
    if not isinstance(ckpt, dict):
        raise ConversionError(f"{checkpoint}: holds a {type(ckpt).__name__}, expected GRAF's checkpoint dict")
    if "generator" not in ckpt:
        raise ConversionError(f"{checkpoint}: no 'generator' state dict (keys: {sorted(ckpt)[:8]})")
    tensors, meta = {}, {"format": "libgraf_cl-checkpoint-1", "source": os.path.basename(checkpoint)}
    for module in MODULES:
        if module in ckpt:
            tensors.update(_tensors_of(module, ckpt[module]))
    for opt in OPTIMISERS:
        if opt in ckpt:
            t, m = _optimiser(opt, ckpt[opt])
            tensors.update(t)
            meta.update(m)
    for key in SCALARS:
        if key in ckpt:
            value = ckpt[key]
            if isinstance(value, float) and not math.isfinite(value):
                value = repr(value)
            meta[key] = str(value)
    folder = os.path.dirname(os.path.abspath(out_path))
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(out_path) + ".tmp-", dir=folder)
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata=meta)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(tensors)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        n = convert(argv[0], argv[1])
    except ConversionError as e:
        print(f"convert_graf: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"convert_graf: error: {argv[1]}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"convert_graf: wrote {n} tensors to {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
