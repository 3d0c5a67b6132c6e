#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine:
#   bash scripts/main.sh
# Until training lands this is the smoke demonstration: list the OpenCL
# devices, build every kernel family and check kernels against the CPU.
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
