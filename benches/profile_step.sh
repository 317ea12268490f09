#!/usr/bin/env bash
# Profiles one `awmvs bench net-case` with perf and prints the breakdown by phase (forward /
# backward) and op kind (benches/profile_breakdown.py), for docs/performance.md.
#
#   benches/profile_step.sh train|infer WIDTH HEIGHT VIEWS D [OUT_DIR]
#
# One compute thread (RAYON_NUM_THREADS=1): the case runs on its own rayon pool's thread, so
# every op runs inline and perf's DWARF unwinding sees whole stacks from the step to the kernel.
# Set AWMVS_KERNELS=burn to profile burn's own ops instead of awmvs's kernels. Needs `perf`
# (Debian: linux-perf) with user-space sampling allowed (perf_event_paranoid <= 2) and a release
# build (`cargo build --release -p awmvs-cli`; $AWMVS_BIN overrides the binary). The samples
# include the case's unreported warm-up pass at D = 2.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ $# -lt 5 ]]; then
    sed -n '2,/^set -e/p' "$0" | grep '^#' | sed 's/^# \{0,1\}//'
    exit 2
fi
kind="$1" width="$2" height="$3" views="$4" d="$5"
out="${6:-$root/target/profile}"
bin="${AWMVS_BIN:-$root/target/release/awmvs}"
mkdir -p "$out"
tag="${kind}_${width}x${height}_v${views}_d${d}_${AWMVS_KERNELS:-ours}"
RAYON_NUM_THREADS=1 perf record -q --call-graph dwarf,32768 -F 49 -o "$out/$tag.perf" \
    "$bin" -q bench net-case --kind "$kind" --width "$width" --height "$height" \
    --views "$views" --depths "$d" | tee "$out/$tag.json"
perf script -i "$out/$tag.perf" -F comm,ip,sym 2>/dev/null > "$out/$tag.txt"
python3 "$root/benches/profile_breakdown.py" "$out/$tag.txt" --top 16
