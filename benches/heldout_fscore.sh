#!/usr/bin/env bash
# Fused clouds of the held-out photo-like scenes (issue 14's done-when): `awmvs reconstruct`
# (3 views, 48 planes, default fusion) per method, then `awmvs eval points` against the GT cloud.
# Thresholds in units of the scene's mean cam interval, as the demo's: tau 1, 2, 5; max distance
# 20; voxel 0.25. The scenes are benches/heldout_depth.sh's (made here when missing).
#
#   AWMVS=target/release/awmvs OUT=/tmp/heldout benches/heldout_fscore.sh [NAME=WEIGHTS ...]
#
# NAME=WEIGHTS is a weights file, NAME= the built-in weights, NAME=plane-sweep the plane sweep;
# with no arguments: the built-in weights and the plane sweep.
set -euo pipefail
. "$(dirname "$0")/methods.sh"
A=${AWMVS:-target/release/awmvs}
OUT=${OUT:-runs/heldout_depth}
SEEDS=${PHOTO_SEEDS:-9201 9202 9203 9204}
METHODS=("builtin=" "sweep=plane-sweep")
[ $# -gt 0 ] && METHODS=("$@")
for s in $SEEDS; do
  S=$OUT/scenes/photo_s$s
  [ -d "$S" ] || $A synth --config configs/synth_photo.toml --seed "$s" --out "$S" -q >/dev/null
  unit=$(python3 -c "
import glob
v=[float(open(f).read().split('\n')[11].split()[1]) for f in sorted(glob.glob('$S/cams/*_cam.txt'))]
print(sum(v)/len(v))")
  for m in "${METHODS[@]}"; do
    parse_method "$m"
    R=$OUT/fscore/$s/$name
    $A reconstruct "$S" --out "$R" --views 3 --depth-num 48 --overwrite -q "${extra[@]}" > /dev/null
    tau1=$(python3 -c "print(1*$unit)"); tau2=$(python3 -c "print(2*$unit)")
    $A eval points "$R/points.ply" "$S/gt_points.ply" --tau "$tau1,$tau2,$(python3 -c "print(5*$unit)")" --max-dist "$(python3 -c "print(20*$unit)")" --downsample "$(python3 -c "print(0.25*$unit)")" --json "$R.json" -q > /dev/null
    python3 -c "
import json; o=json.load(open('$R.json')); u=$unit
fs=[round(v,3) for k,v in sorted(((k,v) for k,v in o.items() if k.startswith('fscore@')), key=lambda kv: float(kv[0][7:]))]
print('$s', '$name', 'acc', round(o['accuracy']/u,2), 'comp', round(o['completeness']/u,2), 'F@1,2,5', fs, 'pts', o['counts']['pred_input'])"
  done
done
