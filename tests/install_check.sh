#!/usr/bin/env bash
# After `meson install` into a staging folder: pkg-config finds graf_cl, the
# example compiles against the installed header and library and runs, the
# .cl sources are installed, and pygraf_cl pip-installs with its kernels.
set -euo pipefail
BUILD="${1:-build}"
VENV="${2:-}"
VENV_PY="${VENV:+$VENV/bin/}python3"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
STAGE="$(mktemp -d)"
trap 'rm -rf "$STAGE"' EXIT

# A staged install (DESTDIR); redefining prefix makes pkg-config report the
# staged paths, as it would for a relocated prefix.
meson install -C "$BUILD" --quiet --destdir "$STAGE/root"
PREFIX="$(meson introspect "$BUILD" --buildoptions | python3 -c 'import json,sys; print([o["value"] for o in json.load(sys.stdin) if o["name"]=="prefix"][0])')"
export PKG_CONFIG_PATH="$(dirname "$(find "$STAGE/root" -name graf_cl.pc | head -n 1)")"
PC="pkg-config --define-variable=prefix=$STAGE/root$PREFIX"
$PC --cflags --libs graf_cl
cc "$ROOT/examples/relu_demo.c" $($PC --cflags --libs graf_cl) -o "$STAGE/relu_demo"
out="$(LD_LIBRARY_PATH="$($PC --variable=libdir graf_cl)" "$STAGE/relu_demo")"
[ "$out" = "0 0 0 0 0.5 2 8" ] || { echo "install_check: relu_demo printed '$out'"; exit 1; }
# The generator example: a checkpoint of random weights rendered to a PNG.
"$VENV_PY" - "$STAGE/g.safetensors" "$ROOT/tests" <<'PY'
import sys, torch
sys.path.insert(0, sys.argv[2])
import graf_torch
net = graf_torch.NeRF(depth=2, width=16, input_ch=63 + 8, input_ch_views=27 + 8, skips=(0,))
from safetensors.torch import save_file
save_file({f"generator.{k}": v.contiguous() for k, v in net.state_dict().items()}, sys.argv[1])
PY
cc "$ROOT/examples/render_demo.c" $($PC --cflags --libs graf_cl) -lm -o "$STAGE/render_demo"
LD_LIBRARY_PATH="$($PC --variable=libdir graf_cl)" "$STAGE/render_demo" "$STAGE/g.safetensors" "$STAGE/view.png" 16
[ -s "$STAGE/view.png" ] || { echo "install_check: render_demo wrote no PNG"; exit 1; }
# The rotation example: the same checkpoint turned once around, an animated GIF.
cc "$ROOT/examples/rotate_demo.c" $($PC --cflags --libs graf_cl) -lm -o "$STAGE/rotate_demo"
LD_LIBRARY_PATH="$($PC --variable=libdir graf_cl)" "$STAGE/rotate_demo" "$STAGE/g.safetensors" "$STAGE/turn.gif" 16 6
[ "$(head -c 6 "$STAGE/turn.gif")" = "GIF89a" ] || { echo "install_check: rotate_demo wrote no GIF"; exit 1; }
kdir="$($PC --variable=kernel_dir graf_cl)"
for f in "$ROOT"/kernels/*.cl*; do cmp -s "$f" "$kdir/$(basename "$f")" || { echo "install_check: $f not installed"; exit 1; }; done
echo "install_check: installed library, header, pkg-config file, kernels and examples: ok"

if [ -n "$VENV" ]; then
  "$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation --target "$STAGE/py" "$ROOT" >/dev/null
  (cd "$STAGE" && PYTHONPATH="$STAGE/py" "$VENV/bin/python" - <<'PY'
import os, numpy as np, pyopencl.array as cla, pygraf_cl as pg
assert pg.kernel_dir().startswith(os.path.join(os.getcwd(), "py")), pg.kernel_dir()
q = pg.default_queue()
y = pg.activations.relu_forward(cla.to_device(q, np.array([-1, 2], np.float32))).get()
assert y.tolist() == [0, 2], y
print("install_check: pip-installed pygraf_cl builds its packaged kernels: ok")
PY
  )
fi
