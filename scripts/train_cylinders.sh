#!/usr/bin/env bash
# Reproduces model/weights/cylinders-small.safetensors: the paper's cylinder toy set (section
# "Shape Prior Learning": heights and diameters U[0.2, 1.0] m, two capped parts from a horizontal
# cut; 6,000 train / 600 test objects), the `small` preset with the MLP encoder, ANCHOR-FIXED
# (the mode of the paper's v1 results; in anchor-free mode a horizontally cut cylinder's moving
# part is ambiguous above/below the anchor), 256 points per object, batch 8, 6,500 AdamW steps at
# lr 1e-3 halved at 50/60/70/80/90 % (the official 1e-4 is tuned for 2,000 epochs on 8 GPUs),
# then evaluation on the horizontal, axial and random-cut test splits.
# Measured (2-core AVX2 EPYC): 6,500 steps in 67 min at 1.62 step/s (1.5-2.3 step/s; part of
# the time other work shared the cores). Validation PA (32 objects) 0.56 / 0.59 / 0.63 / 0.67 /
# 0.63 / 0.72 at steps 1000 / 2000 / 3000 / 4000 / 5000 / 6000; best (lowest object Chamfer) is
# step 6000. On 100 test objects per split (50 Euler steps) the shipped weights give PA 73.5 %
# horizontal, 67.0 % axial, 68.0 % random (paper: 100.0 / 97.0 / 97.8 %, after thousands of
# epochs; this is 8.7 epochs). Usage: scripts/train_cylinders.sh [WORKDIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-${TMPDIR:-/tmp}/rpf-cylinders}
RPF=$ROOT/build/rpf
STEPS=${RPF_CYL_STEPS:-6500}
EVAL_LIMIT=${RPF_CYL_EVAL_LIMIT:-100}   # objects per test split (600 take ~25 min each on 2 cores)
mkdir -p "$WORK"
if [ ! -f "$WORK/data/cylinders.hdf5" ]; then
  "$RPF" data gen cylinders --out "$WORK/data" --seed 0
fi
"$RPF" train --data "$WORK/data" --datasets cylinders --out "$WORK/run" --preset small \
  --num-points 256 --batch-size 8 --steps "$STEPS" --lr 1e-3 --seed 0 --workers 1 --anchor-fixed \
  --val-every 500 --val-limit 32 --val-steps 20 --ckpt-every 50
"$RPF" export --ckpt "$WORK/run/best.safetensors" --out "$ROOT/model/weights/cylinders-small.safetensors" --dtype f16
for ds in cylinders cylinders_axial cylinders_random; do
  echo "== $ds (val split, first $EVAL_LIMIT objects, 50 Euler steps)"
  "$RPF" sample --ckpt "$ROOT/model/weights/cylinders-small.safetensors" --data "$WORK/data" \
    --datasets "$ds" --split val --limit "$EVAL_LIMIT" --json | tee "$WORK/eval_$ds.json"
done
