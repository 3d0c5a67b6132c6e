#!/usr/bin/env bash
# Installs what libgraf_cl needs on Debian 12: the system packages (apt) and a
# Python virtual environment outside the clone (torch from PyPI is ~5 GB, so
# an existing venv is reused). Idempotent; prints the venv path last.
set -euo pipefail

VENV="${GRAF_CL_VENV:-$HOME/.cache/graf_cl-venv}"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

APT_PACKAGES=(
  build-essential pkg-config meson ninja-build python3 python3-venv
  ocl-icd-opencl-dev opencl-headers ocl-icd-libopencl1 pocl-opencl-icd clinfo
  librandom123-dev libyaml-dev libcjson-dev libopenimageio-dev g++
  libopenmpi-dev openmpi-bin   # optional: graf-cl train over MPI (meson -Dmpi=auto, docs/mpi.md)
  clang libclang-rt-14-dev  # the fuzz targets' libFuzzer build (tests/fuzz/)
)

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install-deps: apt-get install ${missing[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "install-deps: creating $VENV" >&2
  python3 -m venv "$VENV"
fi
# pip is quick when everything is already satisfied.
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$ROOT/requirements-test.txt" >&2
echo "$VENV"
