#!/usr/bin/env bash
# Memory of streaming inference at 1600x1200 against the number of hypotheses D, slice by slice,
# without waiting for whole sweeps (≈40 min at D = 128 and ≈2.5 h at D = 512 on 2 CPU cores).
#
# Each D runs in its own `awmvs bench net-case --kind infer` process (3 views, the bench rig)
# with `--trace`: after every streaming step it writes the live heap (the binary's counting
# allocator: what the program holds, to the byte), that step's peak heap, VmRSS and VmHWM.
# `--max-slices K` stops each pass after K slices. A pass is the same computation at every slice
# (same shapes, same tensors alive between steps), so if the live heap between steps and the
# per-step peak are flat over the first K slices (from the fourth, once the offset rings are full), the peak of the whole sweep is that of one
# slice whatever D is; the summary prints both ranges and the ratio of the D's peaks.
#
#   benches/predict_memory_probe.sh                 # D = 128 and 512, 40 slices each
#   MAX_SLICES= benches/predict_memory_probe.sh     # whole sweeps (hours)
#
# Environment: AWMVS (binary, default target/release/awmvs), DEPTHS ("128 512"), MAX_SLICES (40;
# empty for whole sweeps), THREADS (RAYON_NUM_THREADS per run, default 1), PARALLEL (1: run the
# D's at the same time, default 1), WIDTH x HEIGHT (1600 x 1200), OUT (a temporary folder),
# SUMMARY_ONLY (1: only summarise the traces already in OUT).
set -euo pipefail
AWMVS=${AWMVS:-target/release/awmvs}
DEPTHS=${DEPTHS:-"128 512"}
MAX_SLICES=${MAX_SLICES-40}
THREADS=${THREADS:-1}
PARALLEL=${PARALLEL:-1}
WIDTH=${WIDTH:-1600}
HEIGHT=${HEIGHT:-1200}
OUT=${OUT:-$(mktemp -d)}
mkdir -p "$OUT"
limit=()
[ -n "$MAX_SLICES" ] && limit=(--max-slices "$MAX_SLICES")
pids=()
[ "${SUMMARY_ONLY:-0}" = 1 ] && DO_RUN="" || DO_RUN=$DEPTHS
for d in $DO_RUN; do
  RAYON_NUM_THREADS=$THREADS "$AWMVS" -q bench net-case --kind infer --width "$WIDTH" --height "$HEIGHT" \
    --views 3 --depths "$d" "${limit[@]}" --trace "$OUT/trace_$d.tsv" > "$OUT/case_$d.json" &
  pids+=($!)
  [ "$PARALLEL" = 1 ] || wait "${pids[-1]}"
done
[ ${#pids[@]} -eq 0 ] || wait "${pids[@]}"
echo "traces in $OUT"
printf '%-6s %6s %22s %22s %12s %12s\n' D rows "live heap MiB (≥4)" "step peak MiB (≥4)" "peak heap" "VmHWM MiB"
for d in $DEPTHS; do
  # Rows of this D (the D = 2 warm-up pass comes first); the steady range is the slice steps
  # from the fourth on (the offset rings are full), without the flushes and the end row.
  awk -F'\t' -v d="$d" 'NR > 1 && $1 == d {
      n++; if ($5 > peak) peak = $5; if ($7 > hwm) hwm = $7
      if ($2 != "end" && $2 >= 4 && $2 <= d) {
        if (!s || $4 < lmin) lmin = $4; if (!s || $4 > lmax) lmax = $4
        if (!s || $5 < pmin) pmin = $5; if (!s || $5 > pmax) pmax = $5; s = 1
      }
    }
    END { printf "%-6s %6d %10.1f..%-10.1f %10.1f..%-10.1f %12.1f %12.1f\n",
                 d, n, lmin, lmax, pmin, pmax, peak, hwm }' "$OUT/trace_$d.tsv"
done | tee "$OUT/summary.txt"
set -- $DEPTHS
if [ $# -ge 2 ]; then
  awk -v a="$1" -v b="${!#}" '$1 == a {pa = $(NF-1); ha = $NF} $1 == b {pb = $(NF-1); hb = $NF}
    END { printf "peak heap D=%s / D=%s: %+.2f%%   VmHWM: %+.2f%%\n", b, a, 100 * (pb / pa - 1), 100 * (hb / ha - 1) }' \
    "$OUT/summary.txt"
fi
