"""The usage examples at the top of the public headers compile: each is cut
out of its header comment, wrapped in a function whose parameters are the
names the example takes as given (a context, a checkpoint, host arrays …),
and compiled against host/include with the C compiler and warnings that
catch wrong argument counts and types as errors. An example's "..." stands
for the caller's own code and becomes `return;` ({...}: {0}).
graf_cl.h's tour is examples/relu_demo.c, which meson builds."""
import os
import re
import shutil
import subprocess

import pytest

from oracle import skip_unless_ci

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
INCLUDE = os.path.join(ROOT, "host", "include")

# header → the declarations its example assumes (function parameters)
GIVEN = {
    "generator.h": "graf_context *ctx, const graf_safetensors *st, char *err, size_t n, const float *z, "
                   "const float *c2w, size_t B, double focal, float *rgb, float *depth, float *acc",
    "discriminator.h": "graf_context *ctx, const graf_safetensors *st, char *err, size_t n",
    "chairs.h": "graf_context *ctx, uint64_t seed, const graf_tensor onehot, const graf_tensor view, "
                "const graf_tensor theta, const graf_tensor rgb, const graf_tensor mask, const graf_tensor t_rgb, "
                "const graf_tensor t_mask, const graf_chairs_loss_config loss_cfg, graf_chairs_loss_value loss, "
                "const graf_tensor d_rgb, const graf_tensor d_mask",
    "config.h": "void",
    "image_folder.h": "graf_context *ctx, char *err, const graf_tensor params, const graf_tensor patches",
    "scene.h": "graf_context *ctx, uint64_t seed, unsigned model_index, char *err, "
               "const graf_render_settings settings, const graf_camera *cams, size_t n_views, float *rgb, "
               "float *mask, float *depth",
    "trainer.h": "graf_context *ctx, char *err, size_t n, const graf_image_folder_options dataset_options",
    "augment.h": "graf_context *ctx, double iteration, uint64_t seed, uint32_t stream, size_t first_image, "
                 "graf_tensor theta, cl_mem images, cl_mem indices, const size_t nhwc[4], "
                 "graf_tensor rgb, graf_tensor mask",
}


def example(header):
    """The first block of lines indented 5 spaces in the header's opening comment."""
    with open(os.path.join(INCLUDE, "graf_cl", header)) as f:
        lines = f.read().split("\n")
    block, started = [], False
    for line in lines[:80]:
        m = re.match(r"^ \*     (.*)$", line)
        if m:
            block.append(m.group(1))
            started = True
        elif started:
            break
    code = "\n".join(block)
    return code.replace("{...}", "{0}").replace("...", "return;").replace("time to save", "1")


def _compiler():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        skip_unless_ci("no C compiler to compile the header examples with")
    return cc


@pytest.mark.parametrize("header", sorted(GIVEN))
def test_header_example_compiles(tmp_path, header):
    code = example(header)
    assert code.count(";") >= 3, f"graf_cl/{header}: no example found at the top of the header"
    src = tmp_path / "example.c"
    src.write_text('#include "graf_cl.h"\n#include <stdint.h>\n#include <stdio.h>\n\n'
                   f"void example_{header[:-2]}({GIVEN[header]});\n"
                   f"void example_{header[:-2]}({GIVEN[header]})\n{{\n{code}\n}}\n")
    r = subprocess.run([_compiler(), "-std=c11", "-fsyntax-only", "-Wall", "-Wno-unused-variable",
                        "-Wno-unused-but-set-variable", "-Werror", "-Werror=implicit-function-declaration",
                        "-Werror=incompatible-pointer-types", "-Werror=int-conversion",
                        "-DCL_TARGET_OPENCL_VERSION=120", f"-I{INCLUDE}", str(src)],
                       capture_output=True, text=True)
    assert r.returncode == 0, f"graf_cl/{header}'s example does not compile:\n{code}\n\n{r.stderr}"
