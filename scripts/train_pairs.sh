#!/usr/bin/env bash
# Reproduces model/weights/pairs-small.safetensors, the registration model of `rpf register`
# (issue 15 part 4), and its comparison with the classical baseline:
#   1. meshes: 48 distinct objects of Debian's libcgal-demo, gmsh-doc and assimp-testmodels
#      (scripts/fetch_meshes.sh --set pairs);
#   2. data: `rpf data gen pairs`, two depth scans per pair (z-buffer views covering 20-55 % of
#      the surface, depth noise 1 % of the diagonal, 5-40 % outliers, overlap 0.3-0.9), split BY
#      MESH: 38 training meshes x 64 pairs, 10 held-out meshes x 12 pairs (120 evaluation pairs);
#   3. the baseline (Open3D FPFH + RANSAC + point-to-plane ICP) tuned on 24 training pairs
#      (scripts/pairs_eval.py tune);
#   4. `rpf train`: small preset, MLP encoder, anchor-free, 256 points per pair (128 per scan),
#      batch 8, AdamW lr 1e-3 halved at 50-90 % of the steps, seed 0; resumable (re-run the
#      script, it continues from $WORK/run/last.safetensors);
#   5. export to f16 with the task marker, and the evaluation of both methods on the held-out
#      pairs in one run, through `rpf register` on the unposed scan files.
# Each knob is an environment variable (below). Measured figures and the time it takes: see
# model/README.md ("The registration model"). Usage: scripts/train_pairs.sh [WORKDIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=${1:-${TMPDIR:-/tmp}/rpf-pairs}
RPF=${RPF:-$ROOT/build/rpf}
PY=${PY:-/usr/bin/python3}                 # Debian's python3 with python3-open3d
STEPS=${RPF_PAIRS_STEPS:-8000}
POINTS=${RPF_PAIRS_POINTS:-256}
BATCH=${RPF_PAIRS_BATCH:-8}
LR=${RPF_PAIRS_LR:-1e-3}
SEED=${RPF_PAIRS_SEED:-0}
NICE=${RPF_PAIRS_NICE:-10}                 # the development machine is shared
GENERATIONS=${RPF_PAIRS_GENERATIONS:-4}    # hypotheses per pair at evaluation
EXTRA=${RPF_PAIRS_TRAIN_ARGS:-}            # more `rpf train` options (e.g. recipe flags)

[ -x "$RPF" ] || { echo "error: $RPF not found (build the rpf target or set RPF=...)" >&2; exit 1; }
mkdir -p "$WORK"
if [ ! -f "$WORK/data/pairs.hdf5" ]; then
  MESHES=$(bash "$ROOT/scripts/fetch_meshes.sh" --set pairs | tail -n 1)
  nice -n "$NICE" "$RPF" data gen pairs --out "$WORK/data" --input "$MESHES"/* --per-input 64 --val-per-input 12 --on-bad-object skip \
    --val-fraction 0.2 --seed "$SEED" --points 2048
fi
"$RPF" data info "$WORK/data"
if [ ! -f "$WORK/baseline_params.json" ]; then
  nice -n "$NICE" "$PY" "$ROOT/scripts/pairs_eval.py" tune --scans "$WORK/data/pairs_scans" --limit 24 \
    --out "$WORK/baseline_params.json"
fi
nice -n "$NICE" "$RPF" train --data "$WORK/data" --datasets pairs --out "$WORK/run" --preset small \
  --num-points "$POINTS" --batch-size "$BATCH" --steps "$STEPS" --lr "$LR" --seed "$SEED" --workers 1 \
  --val-every 500 --val-limit 120 --val-steps 10 --ckpt-every 25 $EXTRA
"$RPF" export --ckpt "$WORK/run/best.safetensors" --out "$ROOT/model/weights/pairs-small.safetensors" --dtype f16 \
  --task registration
nice -n "$NICE" "$RPF" sample --ckpt "$ROOT/model/weights/pairs-small.safetensors" --data "$WORK/data" \
  --datasets pairs --split val --json | tee "$WORK/eval_sample.json"
nice -n "$NICE" "$PY" "$ROOT/scripts/pairs_eval.py" eval --scans "$WORK/data/pairs_scans" \
  --params "$WORK/baseline_params.json" --ours register --rpf "$RPF" \
  --ckpt "$ROOT/model/weights/pairs-small.safetensors" --generations "$GENERATIONS" --out "$WORK/eval_register.json"
