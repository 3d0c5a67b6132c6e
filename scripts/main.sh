#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine: train GRAF on the built-in chairs.
#   bash scripts/main.sh [--minutes M]        (default 15; GRAF_CL_OUT=folder, default out/main)
# 1. installs what is missing (apt packages, a Python venv) and builds;
# 2. samples the checkpoint shipped in models/chairs_small/ (trained longer by
#    this code) so a trained result is there at once: out/main/shipped/;
# 3. renders the built-in chairs in GRAF's layout (data/chairs_graf/);
# 4. trains configs/chairs_small.yaml for M minutes: out/main/train/
#    (model.safetensors, log.jsonl, samples/grid_*.png every 100 iterations);
# 5. samples the result (grid, rotation GIF) and plots the losses.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
MINUTES=15
while (($#)); do
  case "$1" in
    --minutes) MINUTES="${2:?--minutes needs a number}"; shift 2 ;;
    *) echo "usage: bash scripts/main.sh [--minutes M]" >&2; exit 2 ;;
  esac
done
VENV="$(bash scripts/install-deps.sh | tail -n 1)"
export PATH="$VENV/bin:$PATH"
BUILD="${GRAF_CL_BUILD:-build}"
[ -d "$BUILD" ] || meson setup "$BUILD" >/dev/null
ninja -C "$BUILD" >/dev/null
G="$BUILD/graf-cl"
OUT="${GRAF_CL_OUT:-out/main}"
mkdir -p "$OUT"
"$G" devices

SHIPPED=models/chairs_small/model.safetensors
if [ -f "$SHIPPED" ]; then
  echo "main: 1/4 the shipped model ($SHIPPED) → $OUT/shipped"
  "$G" sample "$SHIPPED" --grid --rotate --size 64 --out "$OUT/shipped"
else
  echo "main: 1/4 no shipped model at $SHIPPED (skipped)"
fi

echo "main: 2/4 the built-in chairs in GRAF's layout → data/chairs_graf"
[ -d data/chairs_graf/images ] ||
  "$G" dataset chairs --out data/chairs_graf --models 32 --size 32 --layout graf --seed 1

echo "main: 3/4 training configs/chairs_small.yaml for $MINUTES minutes → $OUT/train"
rm -rf "$OUT/train"
"$G" train configs/chairs_small.yaml --out "$OUT/train" --minutes "$MINUTES"

echo "main: 4/4 sampling the trained model, plotting the losses"
"$G" sample "$OUT/train/model.safetensors" --grid --rotate --size 64 --out "$OUT/train/final"
python -m pygraf_cl.plot_log "$OUT/train/log.jsonl" "$OUT/train/losses.png"
echo "main: done. Look at:"
echo "  $OUT/shipped/rotate_rgb.gif, $OUT/shipped/grid_rgb.png   (the shipped model)"
echo "  $OUT/train/final/rotate_rgb.gif, $OUT/train/final/grid_rgb.png, $OUT/train/losses.png, $OUT/train/log.jsonl"
