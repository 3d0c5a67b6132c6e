#!/usr/bin/env bash
# After `meson install` into a staging folder: pkg-config finds graf_cl, the
# example compiles against the installed header and library and runs, the
# .cl sources are installed, and pygraf_cl pip-installs with its kernels.
set -euo pipefail
BUILD="${1:-build}"
VENV="${2:-}"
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
kdir="$($PC --variable=kernel_dir graf_cl)"
for f in "$ROOT"/kernels/*.cl*; do cmp -s "$f" "$kdir/$(basename "$f")" || { echo "install_check: $f not installed"; exit 1; }; done
echo "install_check: installed library, header, pkg-config file, kernels and example: ok"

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
