#!/usr/bin/env bash
# A real-photo test (issue 14): the Middlebury 2014 "Motorcycle" pair from scikit-image, scored
# for every method with `awmvs eval depth`. Never trained on. Offline and deterministic.
#
#   python3 -m venv /tmp/venv-sk && /tmp/venv-sk/bin/pip install scikit-image==0.26.0
#   cargo build --release
#   PYTHON=/tmp/venv-sk/bin/python benches/real_photo.sh [OUT] [--adapt] [--weights W ...]
#
# Settings of the issue: 2 views, 96 uniform planes over the GT range (+3% margin), predicted
# at 368x240 (the 741x500 images shrunk to fit, then cropped to multiples of 4: 356x240).
# The score is the share of GT pixels whose error is within 1% (and 2%) of the depth range;
# a missing prediction counts as a miss. --adapt also runs `awmvs adapt` (default settings)
# and scores the adapted weights; --weights W adds a weights file to the table (repeatable).
set -euo pipefail
PY=${PYTHON:-python3}
AWMVS=${AWMVS:-target/release/awmvs}
OUT=runs/motorcycle
ADAPT=0
WEIGHTS=()
while [ $# -gt 0 ]; do
    case "$1" in
        --adapt) ADAPT=1 ;;
        --weights) WEIGHTS+=("$2"); shift ;;
        *) OUT=$1 ;;
    esac
    shift
done
SCENE=$OUT/scene
"$PY" tools/motorcycle_scene.py "$SCENE" >/dev/null
ONE=$("$PY" -c "import json,sys; print(json.load(open(sys.argv[1]))['one_percent_of_range_mm'])" "$SCENE/motorcycle.json")
TWO=$("$PY" -c "print(2*$ONE)")
COMMON=(--views 2 --depth-num 96 --max-width 368 --max-height 240 -q)

score() { # name, prediction folder
    "$AWMVS" eval depth "$2" "$SCENE" --abs-thresholds "$ONE,$TWO" --json "$OUT/$1.json" -q >/dev/null
}
declare -a NAMES=()
run_method() { # name, seconds-file, predict flags...
    local name=$1; shift
    local t0=$SECONDS
    "$AWMVS" predict "$SCENE" --out "$OUT/pred_$name" --only 0 --overwrite "${COMMON[@]}" "$@"
    echo $((SECONDS - t0)) >"$OUT/$name.seconds"
    score "$name" "$OUT/pred_$name"
    NAMES+=("$name")
}
run_method plane_sweep --method plane-sweep
run_method builtin
for w in "${WEIGHTS[@]}"; do
    run_method "$(basename "$(dirname "$w")")_$(basename "$w" .safetensors)" --weights "$w"
done
if [ "$ADAPT" = 1 ]; then
    t0=$SECONDS
    "$AWMVS" adapt "$SCENE" --out "$OUT/adapt" "${COMMON[@]}"
    adapt_s=$((SECONDS - t0))
    run_method adapted --weights "$OUT/adapt/model.safetensors"
    echo $(($(cat "$OUT/adapted.seconds") + adapt_s)) >"$OUT/adapted.seconds"
fi
"$PY" - "$OUT" "$ONE" "${NAMES[@]}" <<'EOF'
import json, sys
out, one, names = sys.argv[1], float(sys.argv[2]), sys.argv[3:]
print(f"Motorcycle, 2 views, 96 planes, 356x240; 1% of the range = {one:.1f} mm")
print("| method | within 1% of range | within 2% | median abs err [mm] | mean abs err [mm] | coverage | s |")
print("|---|---|---|---|---|---|---|")
for n in names:
    o = json.load(open(f"{out}/{n}.json"))["overall"]
    a = o["abs_thresholds"]
    s = open(f"{out}/{n}.seconds").read().strip()
    print(f"| {n} | {a[0]['share']:.3f} | {a[1]['share']:.3f} | {o['median_abs_error']:.1f} | "
          f"{o['mean_abs_error']:.1f} | {o['coverage']:.3f} | {s} |")
EOF
