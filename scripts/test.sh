#!/usr/bin/env bash
# The one command that runs every test on a fresh Debian 12 machine:
#   bash scripts/test.sh
# Installs dependencies, builds with meson, runs the C suite and the pytest
# suite through `meson test`, then checks the installed library (pkg-config,
# the example program, pip install of pygraf_cl).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV="$(bash scripts/install-deps.sh | tail -n 1)"
export PATH="$VENV/bin:$PATH"   # meson's python3 for pytest is the venv's
BUILD="${GRAF_CL_BUILD:-build}"

if [ -d "$BUILD" ]; then meson setup --reconfigure "$BUILD" >/dev/null
else meson setup "$BUILD" >/dev/null; fi
ninja -C "$BUILD"

meson test -C "$BUILD" --suite c --print-errorlogs
meson test -C "$BUILD" --suite python --print-errorlogs
bash tests/install_check.sh "$BUILD" "$VENV"
