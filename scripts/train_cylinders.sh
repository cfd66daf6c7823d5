#!/usr/bin/env bash
# Reproduces the two cylinder models from scratch (issue 15, part 3), each trained with the
# recipe of the study in model/README.md ("Recipe study"):
#   fixed  model/weights/cylinders-anchorfixed-small.safetensors: the paper's protocol. The
#          paper's cylinder set (heights and diameters U[0.2, 1.0] m, two capped parts, 6,000
#          training objects cut horizontally), ANCHOR-FIXED: the anchor (largest part) keeps its
#          given pose and the model reads where the other part goes from the anchor's offset to
#          the centroid of all points, so it is a reproduction that relies on the anchor's given
#          pose (meaningful in `rpf sample`, where the input is the assembled object; not for a
#          user's unposed parts). Evaluated with `rpf sample` on the horizontal, axial and random
#          test splits (100 objects each).
#   free   model/weights/cylinders-small.safetensors, the default of `rpf assemble`: ANCHOR-FREE
#          (nothing of the input placement leaks), trained on horizontal, axial and random-plane
#          cuts in turn; evaluated as a user meets it by scripts/eval_assemble.py: `rpf assemble`
#          on part files that each arrive under their own random rigid motion, part accuracy after
#          removing the one free global motion, object Chamfer; and with `rpf sample`.
# Both runs are resumable: the same command again (same RPF_CYL_STEPS: the learning-rate
# schedule depends on it) continues from WORKDIR/run-<which>/last.safetensors. Time: see
# model/README.md (CPU seconds per step and the wall time of the shipped runs).
# Usage: scripts/train_cylinders.sh fixed|free [WORKDIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WHICH=${1:?usage: train_cylinders.sh fixed|free [WORKDIR]}
WORK=${2:-${TMPDIR:-/tmp}/rpf-cylinders}
RPF=${RPF:-$ROOT/build/rpf}
EVAL_LIMIT=${RPF_CYL_EVAL_LIMIT:-100}
# The recipe (model/README.md, "Recipe study"); RPF_CYL_STEPS changes the length (a new run).
STEPS=${RPF_CYL_STEPS:-20000}
RECIPE=(--preset small --num-points 256 --batch-size 8 --lr 1e-3 --lr-schedule cosine
        --warmup-steps 200 --min-lr 1e-5 --ema 0.999 --seed 0 --workers 1)
mkdir -p "$WORK"
case "$WHICH" in
  fixed)
    DATA=$WORK/data-horizontal; MODE=(--anchor-fixed); CUTS=horizontal
    OUT=$ROOT/model/weights/cylinders-anchorfixed-small.safetensors ;;
  free)
    DATA=$WORK/data-all; MODE=(); CUTS=all
    OUT=$ROOT/model/weights/cylinders-small.safetensors ;;
  *) echo "usage: train_cylinders.sh fixed|free [WORKDIR]" >&2; exit 2 ;;
esac
if [ ! -f "$DATA/cylinders.hdf5" ]; then
  "$RPF" data gen cylinders --out "$DATA" --seed 0 --train-cuts "$CUTS"
fi
RUN=$WORK/run-$WHICH
start=$(date +%s)
"$RPF" train --data "$DATA" --datasets cylinders --out "$RUN" "${RECIPE[@]}" "${MODE[@]}" \
  --steps "$STEPS" --val-every 1000 --val-limit 32 --val-steps 20 --ckpt-every 50 --save-every 1000
echo "trained in $(( $(date +%s) - start )) s (wall, this invocation)"
"$RPF" export --ckpt "$RUN/best.safetensors" --out "$OUT" --dtype f16 --task assembly
for ds in cylinders cylinders_axial cylinders_random; do
  echo "== rpf sample: $ds (val split, first $EVAL_LIMIT objects, 50 Euler steps)"
  "$RPF" sample --ckpt "$OUT" --data "$DATA" --datasets "$ds" --split val --limit "$EVAL_LIMIT" --json \
    | tee "$WORK/sample_${WHICH}_$ds.json"
  echo "== rpf assemble on parts under random rigid motions: $ds"
  extra=()
  [ "$WHICH" = fixed ] && extra=(--anchor-in-place)
  /usr/bin/python3 "$ROOT/scripts/eval_assemble.py" --rpf "$RPF" --ckpt "$OUT" --data "$DATA" \
    --dataset "$ds" --limit "$EVAL_LIMIT" "${extra[@]}" | tee "$WORK/assemble_${WHICH}_$ds.json"
done
