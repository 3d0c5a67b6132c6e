"""Converts a GRAF checkpoint (model.pt) into a libgraf_cl safetensors file, and back.

    python -m pygraf_cl.convert_graf MODEL.pt OUT.safetensors
    python -m pygraf_cl.convert_graf --to-torch CKPT.safetensors model.pt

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
import warnings

MODULES = ("generator", "generator_test", "generator_fine", "generator_fine_test", "discriminator")
OPTIMISERS = ("g_optimizer", "d_optimizer")
SCALARS = ("it", "epoch_idx", "fid_best", "kid_best")


class ConversionError(Exception):
    pass


def _plain_tensor(name, value, storages):
    """A dense CPU copy safetensors can write: each tensor with storage of its
    own (safetensors refuses two names sharing memory, so a shared or
    overlapping one is cloned)."""
    import torch
    if value.layout != torch.strided:
        raise ConversionError(f"'{name}' is a {str(value.layout).replace('torch.', '')} tensor, expected a dense one")
    if value.is_quantized or value.is_complex():
        raise ConversionError(f"'{name}' is a {value.dtype} tensor, which safetensors cannot store")
    t = value.detach().cpu().contiguous()
    key = t.untyped_storage().data_ptr()
    if key in storages and t.numel():
        t = t.clone()
        key = t.untyped_storage().data_ptr()
    storages.add(key)
    return t


def _check_keys(prefix, mapping):
    for key in mapping:
        if not isinstance(key, str):
            raise ConversionError(f"'{prefix}' has a key {key!r} of type {type(key).__name__}, expected strings")


def _tensors_of(prefix, state, storages):
    import torch
    if not isinstance(state, dict):
        raise ConversionError(f"'{prefix}' is a {type(state).__name__}, expected a state dict")
    _check_keys(prefix, state)
    out = {}
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise ConversionError(f"'{prefix}.{key}' is a {type(value).__name__}, expected a tensor")
        out[f"{prefix}.{key}"] = _plain_tensor(f"{prefix}.{key}", value, storages)
    return out


def _json(name, value):
    try:
        return json.dumps(value, default=str)
    except (ValueError, TypeError, RecursionError) as e:  # e.g. a list that holds itself
        raise ConversionError(f"'{name}' cannot be written as JSON ({e})")


def _optimiser(prefix, state, storages):
    import torch
    if not isinstance(state, dict) or "state" not in state or "param_groups" not in state:
        raise ConversionError(f"'{prefix}' is not a torch optimiser state dict")
    if not isinstance(state["state"], dict):
        raise ConversionError(f"'{prefix}.state' is a {type(state['state']).__name__}, expected a dict")
    if not isinstance(state["param_groups"], list):
        raise ConversionError(f"'{prefix}.param_groups' is a {type(state['param_groups']).__name__}, expected a list")
    tensors, scalars = {}, {}
    for index, entry in state["state"].items():
        if not isinstance(index, int) or isinstance(index, bool):
            raise ConversionError(f"'{prefix}.state' has a key {index!r}, expected parameter indices")
        if not isinstance(entry, dict):
            raise ConversionError(f"'{prefix}.state.{index}' is a {type(entry).__name__}, expected a dict")
        _check_keys(f"{prefix}.state.{index}", entry)
        for key, value in entry.items():
            name = f"{prefix}.state.{index}.{key}"
            if isinstance(value, torch.Tensor):
                tensors[name] = _plain_tensor(name, value, storages)
            else:
                scalars[name] = value
    meta = {f"{prefix}.param_groups": _json(f"{prefix}.param_groups", state["param_groups"])}
    if scalars:
        meta[f"{prefix}.scalars"] = _json(f"{prefix}.scalars", scalars)
    return tensors, meta


def convert(checkpoint, out_path):
    """Reads model.pt and writes OUT atomically; returns the tensor count."""
    import torch
    from safetensors.torch import save_file
    try:
        with warnings.catch_warnings():  # torch's notes (e.g. on sparse tensors) would break the one-line error
            warnings.simplefilter("ignore")
            ckpt = torch.load(checkpoint, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ConversionError(f"{checkpoint}: no such file")
    except Exception as e:  # torch raises many kinds for truncated/foreign files
        raise ConversionError(f"{checkpoint}: not a readable torch checkpoint ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else 'no detail'})")
    if not isinstance(ckpt, dict):
        raise ConversionError(f"{checkpoint}: holds a {type(ckpt).__name__}, expected GRAF's checkpoint dict")
    try:
        _check_keys("the checkpoint", ckpt)
    except ConversionError as e:
        raise ConversionError(f"{checkpoint}: {e}")
    if "generator" not in ckpt:
        raise ConversionError(f"{checkpoint}: no 'generator' state dict (keys: {sorted(ckpt)[:8]})")
    tensors, meta = {}, {"format": "libgraf_cl-checkpoint-1", "source": os.path.basename(checkpoint)}
    storages = set()  # every tensor written gets memory of its own
    try:
        for module in MODULES:
            if module in ckpt:
                tensors.update(_tensors_of(module, ckpt[module], storages))
        for opt in OPTIMISERS:
            if opt in ckpt:
                t, m = _optimiser(opt, ckpt[opt], storages)
                tensors.update(t)
                meta.update(m)
    except ConversionError as e:
        raise ConversionError(f"{checkpoint}: {e}")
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
        try:
            save_file(tensors, tmp, metadata=meta)
        except (ValueError, TypeError, RuntimeError) as e:  # e.g. a dtype safetensors has no name for
            raise ConversionError(f"{checkpoint}: safetensors cannot write it ({_first_line(e)})")
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(tensors)


def _first_line(e):
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0][:200]}" if text else type(e).__name__


# ------------------------------------------------------ safetensors → model.pt

# GRAF's NeRF registers its layers in this order, so its state dict (and
# named_parameters(), which the optimiser state indices follow) lists them so.
_LAYER_ORDER = ("pts_linears", "views_linears", "feature_linear", "alpha_linear", "rgb_linear", "output_linear")
_LEAF_ORDER = {"weight": 0, "weight_orig": 0, "bias": 1, "weight_u": 2, "weight_v": 3}
_RMSPROP = {"alpha": 0.99, "eps": 1e-8, "weight_decay": 0, "momentum": 0, "centered": False}
_GRAF_LR = {"g_optimizer": ("training.lr_g", 5e-4), "d_optimizer": ("training.lr_d", 1e-4)}


def _state_dict_order(key):
    parts = key.split(".")
    head = _LAYER_ORDER.index(parts[0]) if parts[0] in _LAYER_ORDER else len(_LAYER_ORDER)
    rest = [(0, int(p), "") if p.isdigit() else (1, _LEAF_ORDER.get(p, 9), p) for p in parts[1:]]
    return head, parts[0], rest


def _lr_now(prefix, config, iteration):
    """GRAF's MultiStepLR after `iteration` steps: lr·gamma^(milestones passed)."""
    key, default = _GRAF_LR[prefix]
    base = float(config.get(key, default))
    gamma = float(config.get("training.lr_anneal", 0.5))
    milestones = [int(m) for m in str(config.get("training.lr_anneal_every", "50000,100000,200000")).split(",") if m]
    return base, base * gamma ** sum(1 for m in milestones if m <= max(iteration, 0))


def _optimiser_back(prefix, tensors, meta, n_params, config, iteration):
    """A torch optimiser state dict from <prefix>.state.<i>.<key> tensors and
    the param_groups metadata (torch's RMSprop defaults and GRAF's learning
    rates when there is none)."""
    import torch
    state = {}
    for name, value in tensors.items():
        parts = name[len(prefix) + 1:].split(".")
        if len(parts) != 3 or parts[0] != "state" or not parts[1].isdigit():
            raise ConversionError(f"'{name}' is not {prefix}.state.<index>.<key>")
        state.setdefault(int(parts[1]), {})[parts[2]] = value
    scalars = json.loads(meta.get(f"{prefix}.scalars", "{}"))
    for name, value in scalars.items():
        parts = name[len(prefix) + 1:].split(".")
        if len(parts) == 3 and parts[1].isdigit():
            state.setdefault(int(parts[1]), {})[parts[2]] = value
    if f"{prefix}.param_groups" in meta:
        groups = json.loads(meta[f"{prefix}.param_groups"])
    else:
        initial, lr = _lr_now(prefix, config, iteration)
        groups = [dict(_RMSPROP, lr=lr, initial_lr=initial, foreach=None, maximize=False, differentiable=False,
                       capturable=False, params=list(range(n_params)))]
    n_group = sum(len(g.get("params", [])) for g in groups)
    for index, entry in state.items():
        if index >= n_group:
            raise ConversionError(f"'{prefix}.state.{index}' has no parameter (the optimiser has {n_group})")
        if "square_avg" not in entry:
            raise ConversionError(f"'{prefix}.state.{index}' has no square_avg")
        # torch's RMSprop counts steps in every state entry; one per iteration here.
        entry.setdefault("step", torch.tensor(float(max(iteration, 0))))
    return {"state": dict(sorted(state.items())), "param_groups": groups}


def to_torch(checkpoint, out_path):
    """Reads a libgraf_cl checkpoint and writes GRAF's model.pt dict
    atomically; returns the tensor count. GRAF's `it` is the index of the
    last finished iteration: metadata `iteration` (iterations done) − 1."""
    import torch
    from safetensors import safe_open
    try:
        with safe_open(checkpoint, "pt") as f:
            meta = f.metadata() or {}
            tensors = {name: f.get_tensor(name) for name in f.keys()}
    except FileNotFoundError:
        raise ConversionError(f"{checkpoint}: no such file")
    except Exception as e:  # safetensors raises its own kinds for foreign/truncated files
        raise ConversionError(f"{checkpoint}: not a readable safetensors file ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else 'no detail'})")
    if not any(name.startswith("generator.") for name in tensors):
        raise ConversionError(f"{checkpoint}: no 'generator.*' tensors (a libgraf_cl checkpoint has them)")
    try:
        config = json.loads(meta["config"]) if "config" in meta else {}
    except ValueError:
        raise ConversionError(f"{checkpoint}: metadata 'config' is not JSON")
    if "iteration" in meta:
        iteration = int(meta["iteration"])
        it = iteration - 1
    else:
        it = int(meta.get("it", -1))
        iteration = it + 1
    out = {}
    for module in MODULES:
        part = {k[len(module) + 1:]: v for k, v in tensors.items() if k.startswith(module + ".")}
        if part:
            out[module] = {k: part[k] for k in sorted(part, key=_state_dict_order)}
    n_params = {"g_optimizer": len(out.get("generator", {})),
                "d_optimizer": sum(1 for k in out.get("discriminator", {}) if not k.endswith(("_u", "_v")))}
    for opt in OPTIMISERS:
        part = {k: v for k, v in tensors.items() if k.startswith(opt + ".")}
        if part or f"{opt}.param_groups" in meta or n_params[opt]:
            try:
                out[opt] = _optimiser_back(opt, part, meta, n_params[opt], config, iteration)
            except (ValueError, TypeError) as e:  # unreadable JSON or numbers in the metadata
                raise ConversionError(f"{checkpoint}: {opt} metadata: {e}")
            except ConversionError as e:
                raise ConversionError(f"{checkpoint}: {e}")
    if "epoch_idx" in meta:
        epoch = int(meta["epoch_idx"])
    else:  # GRAF counts epochs of len(files) // batch_size batches (drop_last)
        files = json.loads(meta.get("dataset.files", "[]"))
        per_epoch = len(files) // int(config.get("training.batch_size", 8)) if files else 0
        epoch = (iteration - 1) // per_epoch if per_epoch and iteration > 0 else -1
    out.update(it=it, epoch_idx=epoch, fid_best=float(meta.get("fid_best", "inf")),
               kid_best=float(meta.get("kid_best", "inf")))
    folder = os.path.dirname(os.path.abspath(out_path))
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(out_path) + ".tmp-", dir=folder)
    os.close(fd)
    try:
        torch.save(out, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, out_path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return len(tensors)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    back = bool(argv) and argv[0] == "--to-torch"
    if back:
        argv = argv[1:]
    if len(argv) != 2 or argv[0] in ("-h", "--help") or argv[0].startswith("--"):
        print("\n".join(line.strip() for line in __doc__.strip().splitlines()[2:4]), file=sys.stderr)
        return 2
    try:
        n = to_torch(argv[0], argv[1]) if back else convert(argv[0], argv[1])
    except ConversionError as e:
        print(f"convert_graf: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"convert_graf: error: {argv[1]}: {e.strerror or e}", file=sys.stderr)
        return 2
    except Exception as e:  # still one line and exit 2, never a traceback
        print(f"convert_graf: error: {argv[0]}: unexpected {_first_line(e)}", file=sys.stderr)
        return 2
    print(f"convert_graf: wrote {n} tensors to {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
