#!/usr/bin/env bash
# Fused clouds of the held-out photo-like scenes (issue 14's done-when): `awmvs reconstruct`
# (3 views, 48 planes, default fusion) with the built-in weights, stage 1's weights and the plane
# sweep, then `awmvs eval points` against the GT cloud. Thresholds in units of the scene's mean
# cam interval, as the demo's: tau 1, 2, 5; max distance 20; voxel 0.25.
#
#   for s in 9201 9202; do awmvs synth --config configs/synth_photo.toml --seed $s --out SCENES/photo_s$s; done
#   git show 1dc6f6c^:weights/awmvs_synthetic.safetensors > /tmp/stage1.safetensors
#   AWMVS=target/release/awmvs SCENES=... OUT=/tmp/fs benches/heldout_fscore.sh
set -euo pipefail
A=${AWMVS:-target/release/awmvs}
SCENES=${SCENES:-runs/heldout}
mkdir -p "${OUT:=/tmp/fs}"
for s in 9201 9202; do
  S=$SCENES/photo_s$s
  unit=$(python3 -c "
import glob
v=[float(open(f).read().split('\n')[11].split()[1]) for f in sorted(glob.glob('$S/cams/*_cam.txt'))]
print(sum(v)/len(v))")
  for m in builtin stage1 sweep; do
    case $m in builtin) extra=();; stage1) extra=(--weights "${STAGE1:-/tmp/stage1.safetensors}");; sweep) extra=(--method plane-sweep);; esac
    $A reconstruct $S --out $OUT/$s/$m --views 3 --depth-num 48 --overwrite -q "${extra[@]}" > /dev/null
    tau1=$(python3 -c "print(1*$unit)"); tau2=$(python3 -c "print(2*$unit)")
    $A eval points $OUT/$s/$m/points.ply $S/gt_points.ply --tau $tau1,$tau2,$(python3 -c "print(5*$unit)") --max-dist $(python3 -c "print(20*$unit)") --downsample $(python3 -c "print(0.25*$unit)") --json $OUT/$s/$m.json -q > /dev/null
    python3 -c "
import json; o=json.load(open('$OUT/$s/$m.json')); u=$unit
fs=[round(v,3) for k,v in sorted(((k,v) for k,v in o.items() if k.startswith('fscore@')), key=lambda kv: float(kv[0][7:]))]
print('$s', '$m', 'acc', round(o['accuracy']/u,2), 'comp', round(o['completeness']/u,2), 'F@1,2,5', fs, 'pts', o['counts']['pred_input'])"
  done
done
