#!/usr/bin/env bash
# Reproduces model/weights/cylinders-small.safetensors: the paper's cylinder toy set (section
# "Shape Prior Learning": heights and diameters U[0.2, 1.0] m, two capped parts from a horizontal
# cut; 6,000 train / 600 test objects), the `small` preset with the MLP encoder, anchor-free,
# 500 points per object, batch 8, 1,000 AdamW steps at lr 5e-4 (the official 1e-4 is tuned for
# 2,000 epochs on 8 GPUs), then evaluation on the horizontal, axial and random-cut test splits.
# About 75 minutes of training on a 2-core CPU (measured: 1000 steps in 57 min at load 4-6),
# plus about 4 minutes per evaluated split. Usage: scripts/train_cylinders.sh [WORKDIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-${TMPDIR:-/tmp}/rpf-cylinders}
RPF=$ROOT/build/rpf
STEPS=${RPF_CYL_STEPS:-1000}
EVAL_LIMIT=${RPF_CYL_EVAL_LIMIT:-100}   # objects per test split (600 take ~25 min each on 2 cores)
mkdir -p "$WORK"
if [ ! -f "$WORK/data/cylinders.hdf5" ]; then
  "$RPF" data gen cylinders --out "$WORK/data" --seed 0
fi
"$RPF" train --data "$WORK/data" --datasets cylinders --out "$WORK/run" --preset small \
  --num-points 500 --batch-size 8 --steps "$STEPS" --lr 5e-4 --seed 0 --workers 1 \
  --val-every 200 --val-limit 32 --val-steps 20 --ckpt-every 50
"$RPF" export --ckpt "$WORK/run/best.safetensors" --out "$ROOT/model/weights/cylinders-small.safetensors" --dtype f16
for ds in cylinders cylinders_axial cylinders_random; do
  echo "== $ds (val split, first $EVAL_LIMIT objects, 50 Euler steps)"
  "$RPF" sample --ckpt "$ROOT/model/weights/cylinders-small.safetensors" --data "$WORK/data" \
    --datasets "$ds" --split val --limit "$EVAL_LIMIT" --json | tee "$WORK/eval_$ds.json"
done
