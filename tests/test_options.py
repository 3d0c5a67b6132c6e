"""The C option builder (graf-cl options) and pygraf_cl's emit the same bytes,
and every kernel family compiles standalone (no options at all)."""
import glob
import itertools
import os
import subprocess

import numpy as np
import pyopencl as cl
import pytest

from pygraf_cl.options import FEATURES, BuildOptions
from pygraf_cl.program import kernel_dir, load_source, random123_dir
from oracle import build_path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _graf_cl():
    return build_path("graf-cl")


def _c_string(opts):
    args = [_graf_cl(), "options", "--dtype", np.dtype(opts.dtype).name,
            "--wg-x", str(opts.wg_x), "--wg-y", str(opts.wg_y),
            "--tile-m", str(opts.tile_m), "--tile-n", str(opts.tile_n)]
    if opts.fast_math:
        args.append("--fast-math")
    if opts.features:
        args += ["--features", ",".join(sorted(opts.features))]
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout.rstrip("\n")


def _random_options(rng):
    return BuildOptions(
        dtype=rng.choice([np.float32, np.float64]),
        fast_math=bool(rng.integers(2)),
        wg_x=int(rng.choice([1, 8, 16, 64, 256, 1024])),
        wg_y=int(rng.choice([1, 2, 4, 16])),
        tile_m=int(rng.integers(0, 9)), tile_n=int(rng.integers(0, 9)),
        features=frozenset(f for f in FEATURES if rng.integers(2)))


def test_default_string():
    assert BuildOptions().to_string() == "-cl-std=CL1.2 -DGRAF_DTYPE=0 -DGRAF_WG_X=64 -DGRAF_WG_Y=1"


def test_c_and_python_emit_identical_strings(oracle):
    cases = [BuildOptions(), BuildOptions(features=frozenset(FEATURES), fast_math=True)]
    cases += [_random_options(oracle.rng) for _ in range(12)]
    for opts in cases:
        assert _c_string(opts) == opts.to_string(), f"{opts} [seed {oracle.seed}]"


@pytest.mark.parametrize("bad", [dict(wg_x=5000), dict(tile_m=65), dict(features=frozenset({"bloom"})),
                                 dict(dtype=np.int32)])
def test_python_rejects_what_c_rejects(bad):
    with pytest.raises(ValueError):
        BuildOptions(**bad).to_string()


FAMILIES = sorted(os.path.basename(p)[:-3] for p in glob.glob(os.path.join(kernel_dir(), "*.cl")))


def _include_flags(source):
    """The include path the runtime adds for Random123 users (not an option)."""
    return f"-I {random123_dir()}" if "<Random123/" in source else ""


@pytest.mark.parametrize("family", FAMILIES)
def test_family_compiles_standalone(queue, family):
    """Guarded defaults: no -D at all is a valid build."""
    src = load_source(family + ".cl")
    cl.Program(queue.context, src).build(options=_include_flags(src))


@pytest.mark.parametrize("family", FAMILIES)
def test_family_compiles_in_float64_and_fast_math(queue, family):
    src = load_source(family + ".cl")
    for opts in (BuildOptions(dtype=np.float64), BuildOptions(fast_math=True)):
        cl.Program(queue.context, src).build(options=(opts.to_string() + " " + _include_flags(src)).strip())


def test_every_kernel_file_is_embedded():
    """meson.build's kernel list and kernels/ agree (a new .cl file must be embedded)."""
    out = subprocess.run([_graf_cl(), "kernels"], check=True, capture_output=True, text=True).stdout
    assert sorted(name[:-3] for name in out.split()) == FAMILIES
