"""`python -m pygraf_cl.convert_graf --to-torch`: a libgraf_cl checkpoint back
into GRAF's own model.pt dict. GRAF's train.py/eval.py load it with
CheckpointIO (each module's load_state_dict, the optimisers' too) and then
rebuild MultiStepLR with last_epoch=it; the tests do exactly that with the
GRAF modules transcribed in tests/ (graf_torch.NeRF, the DCDiscriminator),
fresh random weights each run."""
import copy
import json
import os
import subprocess
import sys

import pytest
import torch
from safetensors.torch import save_file

import graf_torch as gt
from pygraf_cl import convert_graf
from discriminator_torch import torch_discriminator

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(*args):
    return subprocess.run([sys.executable, "-m", "pygraf_cl.convert_graf", *args], capture_output=True, text=True,
                          cwd=ROOT)


def _graf_models(seed):
    """GRAF's three modules at a small size (8+8 latent, 32² patches, ndf 4)."""
    torch.manual_seed(seed)
    gen = gt.NeRF(depth=4, width=16, input_ch=63 + 8, input_ch_views=27 + 8, skips=(1,)).float()
    gen_test = gt.NeRF(depth=4, width=16, input_ch=63 + 8, input_ch_views=27 + 8, skips=(1,)).float()
    disc = torch_discriminator(imsize=32, ndf=4).float()
    return gen, gen_test, disc


def _optimisers(gen, disc):
    """GRAF's build_optimizers (RMSprop, alpha 0.99, eps 1e-8)."""
    g_opt = torch.optim.RMSprop(gen.parameters(), lr=5e-4, alpha=0.99, eps=1e-8)
    d_opt = torch.optim.RMSprop(disc.parameters(), lr=1e-4, alpha=0.99, eps=1e-8)
    return g_opt, d_opt


def _schedulers(g_opt, d_opt, it=-1, milestones=(50000, 100000, 200000)):
    """GRAF's build_lr_scheduler(last_epoch=it): resuming needs initial_lr."""
    return [torch.optim.lr_scheduler.MultiStepLR(opt, list(milestones), gamma=0.5, last_epoch=it)
            for opt in (g_opt, d_opt)]


def _train_a_little(gen, disc, g_opt, d_opt, seed, steps=3):
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        for model, opt in ((gen, g_opt), (disc, d_opt)):
            opt.zero_grad()
            for p in model.parameters():
                p.grad = torch.randn(p.shape, generator=g)
            opt.step()


def _graf_checkpoint(seed):
    gen, gen_test, disc = _graf_models(seed)
    g_opt, d_opt = _optimisers(gen, disc)
    _schedulers(g_opt, d_opt)
    _train_a_little(gen, disc, g_opt, d_opt, seed)
    return {"generator": gen.state_dict(), "generator_test": gen_test.state_dict(),
            "discriminator": disc.state_dict(), "g_optimizer": g_opt.state_dict(),
            "d_optimizer": d_opt.state_dict(), "it": 1233, "epoch_idx": 5, "fid_best": 41.5,
            "kid_best": float("inf")}


def _graf_loads(path, it_expected, milestones=(50000, 100000, 200000)):
    """What GRAF's train.py does on resume; returns the loaded dict."""
    loaded = torch.load(path, map_location="cpu", weights_only=True)
    kept = copy.deepcopy(loaded)  # loading may share tensors, which the step below changes
    gen, gen_test, disc = _graf_models(12345)  # other weights: the load must replace them
    g_opt, d_opt = _optimisers(gen, disc)
    for module, key in ((gen, "generator"), (gen_test, "generator_test"), (disc, "discriminator"),
                        (g_opt, "g_optimizer"), (d_opt, "d_optimizer")):
        module.load_state_dict(loaded[key])
    assert loaded["it"] == it_expected
    d_lr, g_lr = d_opt.param_groups[0]["lr"], g_opt.param_groups[0]["lr"]
    _schedulers(g_opt, d_opt, it=loaded["it"], milestones=milestones)  # raises without initial_lr
    d_opt.param_groups[0]["lr"], g_opt.param_groups[0]["lr"] = d_lr, g_lr
    _train_a_little(gen, disc, g_opt, d_opt, 7, steps=1)  # and the optimiser state works
    return kept


def _assert_equal(a, b, where):
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape, where
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert set(map(str, a)) == set(map(str, b)), (where, sorted(map(str, a)), sorted(map(str, b)))
        for k in a:
            _assert_equal(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_equal(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def test_round_trip_model_pt_is_unchanged(tmp_path):
    seed = int.from_bytes(os.urandom(4), "little")
    ckpt = _graf_checkpoint(seed)
    src, mid, back = (str(tmp_path / n) for n in ("model.pt", "model.safetensors", "back.pt"))
    torch.save(ckpt, src)
    r = _run(src, mid)
    assert r.returncode == 0, r.stderr
    r = _run("--to-torch", mid, back)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout
    out = _graf_loads(back, 1233)
    for key in ("generator", "generator_test", "discriminator"):
        _assert_equal(ckpt[key], out[key], key)
        assert list(out[key]) == list(ckpt[key]), f"{key}: GRAF's state-dict order"
    for key in ("g_optimizer", "d_optimizer"):
        _assert_equal(ckpt[key]["state"], out[key]["state"], key)
        _assert_equal(ckpt[key]["param_groups"], out[key]["param_groups"], key)
    assert (out["it"], out["epoch_idx"], out["fid_best"], out["kid_best"]) == (1233, 5, 41.5, float("inf"))


def test_libgraf_cl_checkpoint_becomes_graf_model_pt(tmp_path):
    """A checkpoint as the trainer writes it: GRAF's names, square_avg only,
    the resolved config and the iteration count in the metadata."""
    seed = int.from_bytes(os.urandom(4), "little")
    gen, gen_test, disc = _graf_models(seed)
    g = torch.Generator().manual_seed(seed)
    tensors = {f"generator.{k}": v.contiguous() for k, v in gen.state_dict().items()}
    tensors.update({f"generator_test.{k}": v.contiguous() for k, v in gen_test.state_dict().items()})
    tensors.update({f"discriminator.{k}": v.contiguous() for k, v in disc.state_dict().items()})
    square = {}
    for prefix, model in (("g_optimizer", gen), ("d_optimizer", disc)):
        for i, p in enumerate(model.parameters()):
            square[(prefix, i)] = torch.rand(p.shape, generator=g)
            tensors[f"{prefix}.state.{i}.square_avg"] = square[(prefix, i)]
    config = {"training.lr_g": "0.0004", "training.lr_d": "0.0002", "training.lr_anneal": "0.5",
              "training.lr_anneal_every": "3,100", "training.batch_size": "2"}
    meta = {"iteration": "7", "config": json.dumps(config), "dataset.files": json.dumps([f"{i}.png" for i in range(5)]),
            "format": "graf_cl.train/1"}
    src, dst = str(tmp_path / "model.safetensors"), str(tmp_path / "model.pt")
    save_file(tensors, src, metadata=meta)
    r = _run("--to-torch", src, dst)
    assert r.returncode == 0, r.stderr
    out = _graf_loads(dst, 6, milestones=(3, 100))
    for name, v in tensors.items():
        module, key = name.split(".", 1)
        if module.endswith("optimizer"):
            continue
        assert torch.equal(out[module][key], v), name
    for (prefix, i), v in square.items():
        st = out[prefix]["state"][i]
        assert torch.equal(st["square_avg"], v) and float(st["step"]) == 7.0, (prefix, i)
    groups = out["g_optimizer"]["param_groups"]
    assert len(groups) == 1 and groups[0]["params"] == list(range(len(list(gen.parameters()))))
    assert groups[0]["initial_lr"] == 4e-4 and groups[0]["lr"] == pytest.approx(2e-4)  # one milestone passed
    assert groups[0]["alpha"] == 0.99 and groups[0]["eps"] == 1e-8
    assert out["d_optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-4)
    assert out["epoch_idx"] == 3 and out["fid_best"] == float("inf")  # 5 files // batch 2 = 2 batches an epoch


def _bad_optimiser_name(p):
    save_file({"generator.pts_linears.0.weight": torch.zeros(2, 2), "g_optimizer.square_avg": torch.zeros(2)}, p)


@pytest.mark.parametrize("make,message", [
    (lambda p: None, "no such file"),
    (lambda p: open(p, "wb").write(b"definitely not safetensors"), "not a readable safetensors file"),
    (lambda p: save_file({"discriminator.main.0.weight_orig": torch.zeros(1)}, p), "no 'generator.*' tensors"),
    (_bad_optimiser_name, "'g_optimizer.square_avg' is not g_optimizer.state.<index>.<key>"),
    (lambda p: save_file({"generator.a": torch.zeros(1)}, p, metadata={"config": "{oops"}), "'config' is not JSON"),
])
def test_bad_input_gives_one_line_and_exit_2(tmp_path, capsys, make, message):
    # In-process (each subprocess pays torch's import); the command line itself below.
    src, dst = str(tmp_path / "in.safetensors"), str(tmp_path / "model.pt")
    make(src)
    assert convert_graf.main(["--to-torch", src, dst]) == 2
    err = capsys.readouterr().err
    assert message in err and "in.safetensors" in err, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("convert_graf: error: "), err
    assert not os.path.exists(dst)
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]


def test_command_line_errors_exit_2(tmp_path):
    r = _run("--to-torch", str(tmp_path / "missing.safetensors"), str(tmp_path / "model.pt"))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "missing.safetensors: no such file" in r.stderr
    for args in ([], ["--to-torch"], ["--to-torch", "a"], ["--to-torch", "a", "b", "c"], ["--bogus", "a", "b"]):
        assert convert_graf.main(args) == 2, args
