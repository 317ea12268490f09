#!/usr/bin/env bash
# Depth maps of the built-in (or given) weights against the untrained network and the classical
# plane sweep over the same planes, on held-out synthetic scenes (issue 4's comparison; the table
# in weights/PROVENANCE.md comes from this script).
#
#   benches/compare_depth_methods.sh [WEIGHTS.safetensors]
#
# Environment: AWMVS (binary, default target/release/awmvs), SEEDS (default "9001 9002 9003
# 9004": not training seeds), VIEWS (scene views, 7), SIZE ("160 128"), DEPTH_NUM (48),
# SAMPLE_VIEWS (3), OUT (default a temporary folder). Needs python3 (stdlib) for the table.
set -euo pipefail
AWMVS=${AWMVS:-target/release/awmvs}
SEEDS=${SEEDS:-"9001 9002 9003 9004"}
VIEWS=${VIEWS:-7}
read -r W H <<<"${SIZE:-160 128}"
DEPTH_NUM=${DEPTH_NUM:-48}
SAMPLE_VIEWS=${SAMPLE_VIEWS:-3}
OUT=${OUT:-$(mktemp -d)}
weights=()
[ $# -ge 1 ] && weights=(--weights "$1")
mkdir -p "$OUT"
for seed in $SEEDS; do
  s="$OUT/scene_$seed"
  "$AWMVS" -q synth --out "$s" --views "$VIEWS" --width "$W" --height "$H" --seed "$seed"
  for method in trained untrained plane_sweep; do
    case $method in
      trained) extra=("${weights[@]}") ;;
      untrained) extra=(--random-init) ;;
      plane_sweep) extra=(--method plane-sweep) ;;
    esac
    p="$OUT/${method}_$seed"
    start=$(date +%s.%N)
    "$AWMVS" -q predict "$s" --out "$p" --views "$SAMPLE_VIEWS" --depth-num "$DEPTH_NUM" "${extra[@]}"
    end=$(date +%s.%N)
    "$AWMVS" -q eval depth "$p" "$s" --json "$p/eval_depth.json" > /dev/null
    python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$start" "$end" > "$p/seconds.txt"
  done
done
python3 - "$OUT" "$SEEDS" <<'PY'
import json, statistics, sys
out, seeds = sys.argv[1], sys.argv[2].split()
print("| method | MAE [intervals] | median abs err | within 1 interval | within 3 intervals | s per scene |")
print("|---|---|---|---|---|---|")
for m in ["trained", "untrained", "plane_sweep"]:
    rows = []
    for s in seeds:
        r = json.load(open(f"{out}/{m}_{s}/eval_depth.json"))["overall"]
        share = {t["threshold"]: t["share"] for t in r["interval_thresholds"]}
        secs = float(open(f"{out}/{m}_{s}/seconds.txt").read())
        rows.append((r["mean_abs_error_intervals"], r["median_abs_error"], share[1.0], share[3.0], secs))
    cols = list(zip(*rows))
    fmt = lambda xs, p=1, pct=False: (f"{100*statistics.mean(xs):.{p}f}% ± {100*statistics.pstdev(xs):.{p}f}" if pct
                                      else f"{statistics.mean(xs):.{p}f} ± {statistics.pstdev(xs):.{p}f}")
    print(f"| {m} | {fmt(cols[0], 2)} | {fmt(cols[1], 4)} | {fmt(cols[2], 1, True)} | {fmt(cols[3], 1, True)} | {statistics.mean(cols[4]):.1f} |")
print(f"\nscenes: seeds {' '.join(seeds)} (mean ± std over scenes); outputs in {out}")
PY
