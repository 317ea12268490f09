#!/usr/bin/env bash
# Peak memory of `awmvs predict` on one 1600x1200 view against the number of hypotheses, without
# waiting for the whole sweep (≈40 min at D = 128 and ≈2.5 h at D = 512 on 2 CPU cores): each run
# is sampled every 2 s (VmRSS, VmHWM from /proc) for SECONDS and then stopped. Streaming inference
# keeps O(H·W) state whatever D is, but at 1600x1200 each slice's temporaries make the RSS swing
# by about 1 GB, so the running peak (VmHWM) keeps creeping up for minutes: measured 2026-12-12
# with RAYON_NUM_THREADS=1 and 180 s a run, D = 128 reached 2690 MiB and D = 512 2955 MiB, both
# still rising. Use a SECONDS_PER_RUN of 10+ minutes, or the full `awmvs bench net` cases, for a
# number that settles the "under 10% from D = 128 to 512" question; the printed curves show
# whether the peak has settled.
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
