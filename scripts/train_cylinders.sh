#!/usr/bin/env bash
# Reproduces model/weights/cylinders-small.safetensors: the paper's cylinder toy set (section
# "Shape Prior Learning": heights and diameters U[0.2, 1.0] m, two capped parts from a horizontal
# cut; 6,000 train / 600 test objects), the `small` preset with the MLP encoder, ANCHOR-FIXED
# (the mode of the paper's v1 results; in anchor-free mode a horizontally cut cylinder's moving
# part is ambiguous above/below the anchor), 256 points per object, batch 8, 1,400 AdamW steps at
# lr 1e-3 halved at 50/60/70/80/90 % (the official 1e-4 is tuned for 2,000 epochs on 8 GPUs),
# then evaluation on the horizontal, axial and random-cut test splits.
# Measured: 1,400 steps in about 90 minutes at 0.26 step/s while the 2 cores were shared with
# other jobs (load 8-12); about 0.6 step/s on a quiet machine. Usage: scripts/train_cylinders.sh [WORKDIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-${TMPDIR:-/tmp}/rpf-cylinders}
RPF=$ROOT/build/rpf
STEPS=${RPF_CYL_STEPS:-1400}
EVAL_LIMIT=${RPF_CYL_EVAL_LIMIT:-100}   # objects per test split (600 take ~25 min each on 2 cores)
mkdir -p "$WORK"
if [ ! -f "$WORK/data/cylinders.hdf5" ]; then
  "$RPF" data gen cylinders --out "$WORK/data" --seed 0
fi
"$RPF" train --data "$WORK/data" --datasets cylinders --out "$WORK/run" --preset small \
  --num-points 256 --batch-size 8 --steps "$STEPS" --lr 1e-3 --seed 0 --workers 1 --anchor-fixed \
  --val-every 350 --val-limit 16 --val-steps 20 --ckpt-every 50
"$RPF" export --ckpt "$WORK/run/best.safetensors" --out "$ROOT/model/weights/cylinders-small.safetensors" --dtype f16
for ds in cylinders cylinders_axial cylinders_random; do
  echo "== $ds (val split, first $EVAL_LIMIT objects, 50 Euler steps)"
  "$RPF" sample --ckpt "$ROOT/model/weights/cylinders-small.safetensors" --data "$WORK/data" \
    --datasets "$ds" --split val --limit "$EVAL_LIMIT" --json | tee "$WORK/eval_$ds.json"
done
