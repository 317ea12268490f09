#!/usr/bin/env bash
# Times awmvs-fusion's per-view filtering + fusion (photometric filter, D²HC dynamic check,
# mean fusion, back-projection with colours; one reference view, 10 sources) at 640x512 and
# 1600x1200 against the plain numpy implementation of the same algorithm
# (benches/numpy_fusion.py) on the same inputs, and prints both with the ratio numpy / Rust and
# whether the two keep the same pixels and points.
#
#   benches/compare_fusion.sh [--python PATH] [--out DIR] [--sizes 640x512,1600x1200] [--repeat N]
#
#   --python PATH  a Python with numpy (default: $NUMPY_PYTHON, else /work/venv-torch/bin/python,
#                  else python3)
#   --out DIR      where the synthetic inputs and results go (default: target/bench-fusion);
#                  inputs already there are reused
#   --sizes LIST   image sizes (default 640x512,1600x1200)
#   --repeat N     timed runs per case, the median is reported (default 5 for Rust, 3 for numpy)
#
# The Rust side is `cargo run -p awmvs-fusion --release --example fusion_bench` ($CARGO_TARGET_DIR
# is honoured); it renders the inputs on first use. Wall-clock timings: run it on a quiet
# machine; the load average is printed before and after.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${NUMPY_PYTHON:-}"
if [[ -z "$python" ]]; then
    if [[ -x /work/venv-torch/bin/python ]]; then python=/work/venv-torch/bin/python; else python=python3; fi
fi
out="$root/target/bench-fusion"
sizes="640x512,1600x1200"
repeat=""
while [[ $# -gt 0 ]]; do
    case "$1" in
        --python) python="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        --sizes) sizes="$2"; shift 2 ;;
        --repeat) repeat="$2"; shift 2 ;;
        -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "compare_fusion.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
if ! "$python" -c "import numpy" 2>/dev/null; then
    echo "compare_fusion.sh: $python has no numpy; pass --python or set NUMPY_PYTHON" >&2
    exit 1
fi
mkdir -p "$out"

echo "== load average before: $(cut -d' ' -f1-3 /proc/loadavg) ($(nproc) cores)"
echo "== Rust (awmvs-fusion example fusion_bench)"
(cd "$root" && cargo run -q -p awmvs-fusion --release --example fusion_bench -- \
    --out "$out" --sizes "$sizes" --repeat "${repeat:-5}")

dirs=()
IFS=',' read -ra list <<< "$sizes"
for s in "${list[@]}"; do dirs+=("$out/$s"); done
echo "== numpy ($python)"
"$python" "$root/benches/numpy_fusion.py" "${dirs[@]}" --repeat "${repeat:-3}" --json "$out/compare.json"
echo "== load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
