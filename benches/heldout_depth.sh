#!/usr/bin/env bash
# Held-out depth scores of weights files (issue 14): photo-like scenes 9201-9204
# (`awmvs synth --config configs/synth_photo.toml --seed S`, never trained on) and the default
# generator's 9001 at 160x128 (CI's weights.rs scene). Every method predicts every view with 3 views per
# sample and 48 uniform planes; `awmvs eval depth` over all GT-valid pixels. Photo scenes: the share
# within 1% and 2% of each view's range (1.91 and 3.82 of its 192-plane intervals); 9001: MAE in
# intervals and the share within 3 intervals. One line per method, scene by scene, then the means.
#
#   AWMVS=target/release/awmvs OUT=/tmp/heldout benches/heldout_depth.sh [NAME=WEIGHTS ...]
#
# With no arguments it scores the built-in weights and the plane sweep. Other photo-like scenes:
# PHOTO_SEEDS, PHOTO_CONFIG (a synth config) and PHOTO_ARGS (more `awmvs synth` flags), e.g. the
# photo-textured scenes with held-out photos:
#
#   PHOTO_SEEDS="9301 9302 9303 9304" PHOTO_CONFIG=configs/synth_phototex.toml \
#       PHOTO_ARGS="--photo-dir data/photos/heldout" benches/heldout_depth.sh ...
set -euo pipefail
. "$(dirname "$0")/methods.sh"
A=${AWMVS:-target/release/awmvs}
OUT=${OUT:-runs/heldout_depth}
PHOTO=${PHOTO_SEEDS:-9201 9202 9203 9204}
PHOTO_CONFIG=${PHOTO_CONFIG:-configs/synth_photo.toml}
read -r -a PHOTO_EXTRA <<< "${PHOTO_ARGS:-}"

mkdir -p "$OUT"
for s in $PHOTO; do
    [ -d "$OUT/scenes/photo_s$s" ] || $A synth --config "$PHOTO_CONFIG" "${PHOTO_EXTRA[@]}" --seed "$s" --out "$OUT/scenes/photo_s$s" -q >/dev/null
done
[ -d "$OUT/scenes/default_s9001" ] || $A synth --views 5 --width 160 --height 128 --seed 9001 --out "$OUT/scenes/default_s9001" -q >/dev/null
METHODS=("builtin=" "sweep=plane-sweep")
[ $# -gt 0 ] && METHODS=("$@")
for m in "${METHODS[@]}"; do
    parse_method "$m"
    line="$name"
    for s in $PHOTO; do
        S=$OUT/scenes/photo_s$s
        $A predict "$S" --out "$OUT/pred/$name/photo_s$s" --views 3 --depth-num 48 --overwrite -q "${extra[@]}" >/dev/null
        $A eval depth "$OUT/pred/$name/photo_s$s" "$S" --interval-multiples 1.91,3.82 --json "$OUT/$name.photo_s$s.json" -q >/dev/null
        line+=" $(python3 -c "
import json; o=json.load(open('$OUT/$name.photo_s$s.json'))['overall']['interval_thresholds']
print('%d:%.3f/%.3f' % ($s, o[0]['share'], o[1]['share']))")"
    done
    S=$OUT/scenes/default_s9001
    $A predict "$S" --out "$OUT/pred/$name/default_s9001" --views 3 --depth-num 48 --overwrite -q "${extra[@]}" >/dev/null
    $A eval depth "$OUT/pred/$name/default_s9001" "$S" --interval-multiples 1,3 --json "$OUT/$name.default_s9001.json" -q >/dev/null
    line+=" $(python3 -c "
import json, glob
o=json.load(open('$OUT/$name.default_s9001.json'))['overall']
p=[json.load(open(f))['overall']['interval_thresholds'] for f in sorted(glob.glob('$OUT/$name.photo_s*.json'))]
m1=sum(x[0]['share'] for x in p)/len(p); m2=sum(x[1]['share'] for x in p)/len(p)
print('9001:%.2f/%.1f%% photo-mean:%.3f/%.3f' % (o['mean_abs_error_intervals'], 100*o['interval_thresholds'][1]['share'], m1, m2))")"
    echo "$line"
done
