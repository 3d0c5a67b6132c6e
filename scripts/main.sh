#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine:
#   bash scripts/main.sh
# Until training lands this is the demonstration: list the OpenCL devices,
# build every kernel family and check kernels against the CPU, then render a
# small built-in chair dataset (Aubry layout) into out/chairs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$(bash scripts/install-deps.sh | tail -n 1)"
export PATH="$VENV/bin:$PATH"
BUILD="${GRAF_CL_BUILD:-build}"
[ -d "$BUILD" ] || meson setup "$BUILD" >/dev/null
ninja -C "$BUILD" >/dev/null
"$BUILD/graf-cl" devices
"$BUILD/graf-cl" smoke
"$BUILD/graf-cl" dataset chairs --out out/chairs --models 8 --size 64 --seed 1
echo "main: chair renders in out/chairs"
