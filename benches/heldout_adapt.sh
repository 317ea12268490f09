#!/usr/bin/env bash
# Held-out adaptation check (issue 14, item 3): photo-like scenes that nothing was trained on,
# rendered at 320x256 and predicted at 160x128 (3 views, 48 planes), so that the label sweep has
# larger images than the prediction, as with photos. Per scene: the built-in weights, the plane
# sweep, and `awmvs adapt` ($STEPS steps, default 100; default supervision) with each variant's flags, then the
# adapted weights. `awmvs eval depth` over all views: the share within 1% and 2% of each view's
# range (1.91 and 3.82 of its 192-plane intervals) and the mean error in those intervals.
#
#   AWMVS=target/release/awmvs OUT=/tmp/heldout_adapt benches/heldout_adapt.sh
#   SEEDS="9201 9203" VARIANTS="old=--label-scale 1 --adapt-depth-num 32;new=" benches/heldout_adapt.sh
#
# About 7 minutes per adaptation on 2 cores. Prints one line per method and scene.
set -euo pipefail
A=${AWMVS:-target/release/awmvs}
OUT=${OUT:-runs/heldout_adapt}
SEEDS=${SEEDS:-9201 9202 9203 9204}
VARIANTS=${VARIANTS:-new=}
STEPS=${STEPS:-100}
F=(--views 3 --depth-num 48 --max-width 160 --max-height 128)
mkdir -p "$OUT"
score() { # prediction folder, scene, name
    $A eval depth "$1" "$2" --interval-multiples 1.91,3.82 --json "$OUT/$3.json" -q >/dev/null
    python3 -c "
import json; o=json.load(open('$OUT/$3.json'))['overall']; t=o['interval_thresholds']
print('$3 within 1%%: %.3f  within 2%%: %.3f  mean error [intervals]: %.2f' % (t[0]['share'], t[1]['share'], o['mean_abs_error_intervals']))"
}
for s in $SEEDS; do
    S=$OUT/scene_$s
    [ -d "$S" ] || $A synth --config configs/synth_photo.toml --seed "$s" --width 320 --height 256 --out "$S" -q >/dev/null
    $A predict "$S" --out "$OUT/pred_builtin_$s" "${F[@]}" --overwrite -q >/dev/null
    score "$OUT/pred_builtin_$s" "$S" "builtin_$s"
    $A predict "$S" --out "$OUT/pred_sweep_$s" "${F[@]}" --method plane-sweep --overwrite -q >/dev/null
    score "$OUT/pred_sweep_$s" "$S" "sweep_$s"
    IFS=';' read -ra vs <<<"$VARIANTS"
    for v in "${vs[@]}"; do
        name=${v%%=*}
        read -ra extra <<<"${v#*=}"
        $A adapt "$S" --out "$OUT/adapt_${name}_$s" "${F[@]}" --adapt-steps "$STEPS" "${extra[@]}" -q >"$OUT/adapt_${name}_$s.log" 2>&1
        $A predict "$S" --out "$OUT/pred_${name}_$s" "${F[@]}" --weights "$OUT/adapt_${name}_$s/model.safetensors" --overwrite -q >/dev/null
        score "$OUT/pred_${name}_$s" "$S" "${name}_$s"
    done
done
