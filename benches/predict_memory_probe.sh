#!/usr/bin/env bash
# Peak memory of `awmvs predict` on one 1600x1200 view against the number of hypotheses, without
# waiting for the whole sweep (≈40 min at D = 128 and ≈2.5 h at D = 512 on 2 CPU cores): each run
# is sampled every 2 s (VmRSS, VmHWM from /proc) for SECONDS and then stopped. Streaming inference
# keeps O(H·W) state whatever D is, so the resident size reaches its plateau within the first
# slices; the printed curves show whether it did.
#
#   benches/predict_memory_probe.sh            # D = 128 and 512, 240 s each
#
# Environment: AWMVS (binary, default target/release/awmvs), SECONDS_PER_RUN (240), DEPTHS
# ("128 512"), OUT (a temporary folder). Synthesizes a 3-view 1600x1200 scene (seed 5) first.
set -euo pipefail
AWMVS=${AWMVS:-target/release/awmvs}
SECONDS_PER_RUN=${SECONDS_PER_RUN:-240}
DEPTHS=${DEPTHS:-"128 512"}
OUT=${OUT:-$(mktemp -d)}
scene="$OUT/scene"
[ -d "$scene" ] || "$AWMVS" -q synth --out "$scene" --views 3 --width 1600 --height 1200 --seed 5
for d in $DEPTHS; do
  "$AWMVS" -q predict "$scene" --out "$OUT/pred_$d" --views 3 --depth-num "$d" \
    --max-width 1600 --max-height 1200 --only 0 &
  pid=$!
  log="$OUT/rss_$d.tsv"
  echo -e "seconds\trss_mib\thwm_mib" > "$log"
  for ((t = 0; t < SECONDS_PER_RUN; t += 2)); do
    sleep 2
    [ -r "/proc/$pid/status" ] || break
    rss=$(awk '/VmRSS/ {print $2}' "/proc/$pid/status")
    hwm=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
    echo -e "$((t + 2))\t$((rss / 1024))\t$((hwm / 1024))" >> "$log"
  done
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
  echo "D = $d: peak RSS $(tail -1 "$log" | cut -f3) MiB after $(tail -1 "$log" | cut -f1) s"
  awk 'NR > 1 && (NR - 2) % 15 == 0 {printf "  t=%ss rss=%s MiB hwm=%s MiB\n", $1, $2, $3}' "$log"
done
