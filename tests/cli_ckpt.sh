#!/usr/bin/env bash
# CLI checks of `rpf convert` / `rpf ckpt inspect` (issue 11, bad input): every bad file gives one
# line on stderr naming the file and the problem, exit code 1, and no output or temporary file;
# a good conversion writes the file. Usage: cli_ckpt.sh RPF_BINARY TESTS_DATA_DIR
set -u
rpf=$(realpath "$1")
data=$(realpath "$2")
tmp=$(mktemp -d /tmp/rpf-cli-ckpt-XXXXXX)
mkdir -p "$tmp/in" "$tmp/out"
trap 'rm -rf "$tmp"' EXIT
fail=0
cfg="$data/ckpt_full_encoder.json"

# expect_error NAME FILE PATTERN [convert options...]
expect_error() {
    local name=$1 file=$2 pattern=$3
    shift 3
    local out="$tmp/out/out.safetensors"
    "$rpf" convert "$file" --out "$out" "$@" >"$tmp/stdout" 2>"$tmp/stderr"
    local rc=$?
    local lines
    lines=$(wc -l <"$tmp/stderr")
    if [ "$rc" -ne 1 ]; then echo "FAIL $name: exit code $rc (want 1)"; fail=1; fi
    if [ "$lines" -ne 1 ]; then echo "FAIL $name: $lines lines on stderr (want 1):"; cat "$tmp/stderr"; fail=1; fi
    if ! grep -qF -- "$(basename "$file")" "$tmp/stderr"; then echo "FAIL $name: stderr does not name the file:"; cat "$tmp/stderr"; fail=1; fi
    if ! grep -qE -- "$pattern" "$tmp/stderr"; then echo "FAIL $name: stderr lacks /$pattern/:"; cat "$tmp/stderr"; fail=1; fi
    if [ -n "$(ls -A "$tmp/out")" ]; then echo "FAIL $name: left files:"; ls -A "$tmp/out"; fail=1; fi
    rm -f "$tmp"/std*
}

printf 'not a checkpoint\n' >"$tmp/in/text.ckpt"
expect_error "not a zip" "$tmp/in/text.ckpt" "not a PyTorch checkpoint"
head -c 100000 "$data/ckpt_pretrain.ckpt" >"$tmp/in/cut.ckpt"
expect_error "truncated" "$tmp/in/cut.ckpt" "truncated" --encoder-config "$cfg"
expect_error "big-endian" "$data/ckpt_bigendian.pt" "big-endian"
expect_error "no model" "$data/ckpt_dtypes.pt" "not an RPF checkpoint"
expect_error "state_dict value is a call" "$data/ckpt_evil_state.ckpt" "'norm.weight' is object made by posix.system \(not run\)"
expect_error "no heads for a custom PTv3" "$data/ckpt_full.ckpt" "give them with --encoder-config"
expect_error "anchor-fixed on an encoder" "$data/ckpt_pretrain.ckpt" "--anchor-fixed applies to a full model" --encoder-config "$cfg" --anchor-fixed
printf '{"enc_num_head": [3, 3, 3], "dec_num_head": [1, 1]}' >"$tmp/in/bad.json"
expect_error "heads that do not divide" "$data/ckpt_full.ckpt" "enc_num_head\[0\] = 3" --encoder-config "$tmp/in/bad.json"
python_marker="$tmp/out/rpf-pwned-system"

# good conversions
(cd "$tmp/out" && "$rpf" convert "$data/ckpt_evil.ckpt" --out "$tmp/enc.safetensors" --encoder-config "$cfg" >"$tmp/log" 2>&1) \
    || { echo "FAIL: converting ckpt_evil.ckpt"; cat "$tmp/log"; fail=1; }
grep -q "posix.system" "$tmp/log" || { echo "FAIL: convert does not name the foreign globals"; cat "$tmp/log"; fail=1; }
[ ! -e "$python_marker" ] || { echo "FAIL: a payload ran"; fail=1; }
"$rpf" convert "$data/ckpt_full.ckpt" --out "$tmp/full.safetensors" --encoder-config "$cfg" >"$tmp/log" 2>&1 \
    || { echo "FAIL: converting ckpt_full.ckpt"; cat "$tmp/log"; fail=1; }
[ -s "$tmp/full.safetensors" ] || { echo "FAIL: no output file"; fail=1; }
"$rpf" ckpt inspect "$data/ckpt_full.ckpt" --json --encoder-config "$cfg" >"$tmp/inspect.json" 2>&1 \
    || { echo "FAIL: rpf ckpt inspect"; cat "$tmp/inspect.json"; fail=1; }
grep -q '"global_step": 287000' "$tmp/inspect.json" && grep -q '"collections.Counter": 1' "$tmp/inspect.json" \
    && grep -q '"embed_dim": 64' "$tmp/inspect.json" \
    || { echo "FAIL: inspect --json lacks the step, the foreign globals or the config"; head -40 "$tmp/inspect.json"; fail=1; }
# recipe flags out of range (issue 15): refused by name before any work, exit 1, no output folder
for bad in "--ema 0" "--ema 1" "--ema -0.5" "--lr -1" "--t-sampling bogus" "--warmup-steps 5 --steps 5"; do
    # shellcheck disable=SC2086
    "$rpf" train --data "$tmp/in" --out "$tmp/out/train" $bad >"$tmp/stdout" 2>"$tmp/stderr"
    rc=$?
    flag=${bad%% *}
    if [ "$rc" -ne 1 ] || ! grep -qF -- "$flag" "$tmp/stderr" || [ -e "$tmp/out/train" ]; then
        echo "FAIL rpf train $bad: exit $rc, stderr:"; cat "$tmp/stderr"; fail=1
    fi
done
[ "$fail" -eq 0 ] && echo "cli_ckpt: all checks passed"
exit "$fail"
