#!/usr/bin/env bash
# Recipe study at a fixed CPU budget on the cylinder task (issue 15, part 2): every run gets the
# same CPU seconds (user + system of the training process: fairer than wall time on a shared
# machine), turned into steps with the CPU cost per step of its cost class, measured beforehand
# on the same machine (25-step runs, steps 5-25; see model/README.md): small preset at 256 points
# and batch 8 1.072 s/step; 128 points 0.554; batch 16 1.919; batch 4 0.510; tiny preset 0.274.
# Each run then is sampled by `rpf sample` on the first 100 objects of the horizontal val split
# (20 Euler steps), from its EMA weights and from its raw weights. Runs go JOBS at a time, niced.
# Usage: scripts/recipe_study.sh DATA_ROOT WORKDIR [BUDGET_CPU_S=600] [JOBS=3] [RUN...]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
RPF=${RPF:-$ROOT/build/rpf}
DATA=$1
WORK=$2
BUDGET=${3:-600}
JOBS=${4:-3}
shift $(( $# < 4 ? $# : 4 ))
mkdir -p "$WORK"
# name | CPU s/step | options (beside the common ones)
RUNS=(
  "official|1.072|"
  "cosine|1.072|--lr-schedule cosine --warmup-steps 50 --min-lr 1e-5"
  "logitnormal|1.072|--t-sampling logit_normal"
  "uniform|1.072|--t-sampling uniform"
  "points128|0.554|--num-points 128"
  "batch16|1.919|--batch-size 16"
  "batch4|0.510|--batch-size 4"
  "tiny|0.274|--preset tiny"
  "anchorfree|1.072|ANCHOR_FREE"
)
COMMON="--datasets cylinders --lr 1e-3 --seed 0 --workers 1 --ema 0.995 --val-every 0 --val-limit 8 --val-steps 20 --ckpt-every 100"
# The study's base recipe; a row that sets one of these replaces it (rpf train refuses a flag
# given twice).
BASE=(--preset small --num-points 256 --batch-size 8)
base_for() {  # the BASE flags the row's options do not set
  local opts=" $1 " out=() i
  for ((i = 0; i < ${#BASE[@]}; i += 2)); do
    [[ $opts == *" ${BASE[i]} "* ]] || out+=("${BASE[i]}" "${BASE[i + 1]}")
  done
  echo "${out[@]}"
}
run_one() {
  local name=$1 cost=$2 opts=$3
  local steps mode="--anchor-fixed"
  steps=$(python3 -c "print(max(1, round($BUDGET / $cost)))")
  [ "$opts" = "ANCHOR_FREE" ] && { mode=""; opts=""; }
  local out=$WORK/$name
  mkdir -p "$out"
  # shellcheck disable=SC2086
  if ! nice -n 10 "$RPF" train --data "$DATA" --out "$out" $COMMON $(base_for "$opts") $opts $mode \
      --steps "$steps" > "$out/train.json" 2> "$out/train.err"; then
    echo "$name FAILED: $(tail -n 3 "$out/train.err")" >&2
    return 1
  fi
  for w in ema raw; do
    local flag=""
    [ $w = raw ] && flag="--raw-weights"
    # shellcheck disable=SC2086
    nice -n 10 "$RPF" sample --ckpt "$out/last.safetensors" --data "$DATA" --datasets cylinders \
      --split val --limit 100 --steps 20 --json $flag > "$out/eval_$w.json" 2> /dev/null
  done
  echo "$name done: $(cat "$out/train.json")"
}
selected=("$@")
for r in "${RUNS[@]}"; do
  IFS='|' read -r name cost opts <<< "$r"
  if [ ${#selected[@]} -gt 0 ] && [[ ! " ${selected[*]} " =~ " $name " ]]; then continue; fi
  [ -f "$WORK/$name/eval_raw.json" ] && { echo "$name: already done"; continue; }
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do sleep 5; done
  run_one "$name" "$cost" "$opts" &
done
wait
python3 - "$WORK" <<'PY'
import json, os, sys
work = sys.argv[1]
print("| run | steps | CPU s | wall s | PA (EMA) | CD (EMA) | RE (EMA) | PA (raw) | CD (raw) | RE (raw) |")
print("|---|---|---|---|---|---|---|---|---|---|")
for name in sorted(os.listdir(work)):
    d = os.path.join(work, name)
    try:
        t = json.load(open(f"{d}/train.json"))
        e = json.load(open(f"{d}/eval_ema.json"))
        r = json.load(open(f"{d}/eval_raw.json"))
    except (OSError, ValueError):
        continue
    print(f"| {name} | {t['steps']} | {t['cpu_seconds']:.0f} | {t['seconds']:.0f} | "
          f"{100*e['part_accuracy']:.1f} | {e['object_chamfer']:.4f} | {e['rotation_error_deg']:.1f} | "
          f"{100*r['part_accuracy']:.1f} | {r['object_chamfer']:.4f} | {r['rotation_error_deg']:.1f} |")
PY
