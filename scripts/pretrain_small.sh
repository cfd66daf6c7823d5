#!/usr/bin/env bash
# Overlap pretraining of the small PTv3 preset on CPU (issue 5): generates the data (the cylinder
# toy set and random-plane fractures of the real watertight meshes that scripts/fetch_meshes.sh
# takes from Debian's libcgal-demo), runs `rpf pretrain` with the official optimizer and schedule
# (AdamW 1e-4, weight decay 1e-5, cosine warm restarts, clip 1.0) scaled to a CPU budget, and
# predicts overlap on one fractured validation object with `rpf overlap`. Each knob is an
# environment variable (see below). The defaults are a CPU budget: 400 steps of 4 x 256 points at
# lr 1e-3 (10x the official 1e-4, which learns nothing in so few steps), labels with the
# normalized tau, BatchNorm statistics recalibrated before validation (model/README.md).
# Measured (2026-12-13, 2-core CPU at load ~4): 10 min 37 s (0.63 step/s); val F1 0.721
# (precision 0.708, recall 0.734; 32 objects, 58.5% positive; BCE 0.620 vs 0.679 for the best
# constant): cylinders F1 0.560, fracture F1 0.814.
# Usage: scripts/pretrain_small.sh [WORKDIR]      (RPF=path/to/rpf to use another build)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-${TMPDIR:-/tmp}/rpf-pretrain-small}
RPF=${RPF:-$ROOT/build/rpf}
ENCODER=${RPF_PRE_ENCODER:-ptv3}     # ptv3 | mlp
PRESET=${RPF_PRE_PRESET:-small}
STEPS=${RPF_PRE_STEPS:-400}
BATCH=${RPF_PRE_BATCH:-4}
POINTS=${RPF_PRE_POINTS:-256}
LR=${RPF_PRE_LR:-1e-3}
VAL_EVERY=${RPF_PRE_VAL_EVERY:-100}
VAL_LIMIT=${RPF_PRE_VAL_LIMIT:-16}
SEED=${RPF_PRE_SEED:-0}
NICE=${RPF_PRE_NICE:-10}             # the development machine is shared

[ -x "$RPF" ] || { echo "error: $RPF not found (build the rpf target or set RPF=...)" >&2; exit 1; }
mkdir -p "$WORK/data"
if [ ! -f "$WORK/data/cylinders.hdf5" ]; then
  "$RPF" data gen cylinders --out "$WORK/data" --train 400 --test 40 --seed "$SEED"
fi
if [ ! -f "$WORK/data/fracture.hdf5" ]; then
  MESHES=$(bash "$ROOT/scripts/fetch_meshes.sh" | tail -n 1)
  "$RPF" data gen fracture --out "$WORK/data" --mesh "$MESHES"/*.off --min-parts 2 --max-parts 6 \
    --per-mesh 40 --val-fraction 0.1 --seed "$SEED" --on-bad-object skip
fi
"$RPF" data info "$WORK/data"

nice -n "$NICE" "$RPF" pretrain --data "$WORK/data" --datasets cylinders,fracture --out "$WORK/run" \
  --encoder "$ENCODER" --preset "$PRESET" --steps "$STEPS" --batch "$BATCH" --points "$POINTS" \
  --lr "$LR" --seed "$SEED" --workers 1 --val-every "$VAL_EVERY" --val-limit "$VAL_LIMIT" \
  --ckpt-every 10 --log-every 5 | tee "$WORK/summary.json"

# Overlap on one fractured validation object, as coloured PLY per part.
if [ ! -d "$WORK/ply/fracture" ]; then
  "$RPF" data export-ply "$WORK/data/fracture.hdf5" --out "$WORK/ply" >/dev/null
fi
KEY=$(head -n 1 "$WORK/ply/fracture/data_split/val.txt")
nice -n "$NICE" "$RPF" overlap --ckpt "$WORK/run/encoder.safetensors" "$WORK/ply/fracture/$KEY" \
  --out "$WORK/overlap" --num-points "$POINTS"
echo "log: $WORK/run/log.jsonl  summary: $WORK/summary.json  overlap PLYs: $WORK/overlap"
