#!/usr/bin/env bash
# Runs the PyTorch baseline (benches/pytorch_net_bench.py) and `awmvs bench net` on the same
# shapes on this machine, one after the other, and prints awmvs's table with the PyTorch time,
# RSS and the ratios awmvs / PyTorch beside each case.
#
#   benches/compare_net.sh [--quick] [--python PATH] [--out DIR] [--threads N] [--max-rss-gb GB]
#                          [-- AWMVS_ARGS...]
#
#   --quick        estimates from small probes only (about a minute each)
#   --python PATH  the Python of a venv with torch (default: $TORCH_PYTHON, else
#                  /work/venv-torch/bin/python); without torch, only awmvs's table is printed
#   --out DIR      where pytorch.json, awmvs.json and the logs go (default: target/bench-net)
#   --threads N    compute threads for both (default: one per core; 1 is far steadier on a
#                  loaded machine)
#   --max-rss-gb GB  cases estimated above this peak RSS are not run, by either (default 16)
#   -- ARGS        passed on to `awmvs bench net` (e.g. --views-infer 5)
#
# The awmvs binary is built with `cargo build --release -p awmvs-cli` ($CARGO_TARGET_DIR is
# honoured) unless $AWMVS_BIN names one. Wall-clock timings: run it on a quiet machine; both
# print the load average.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${TORCH_PYTHON:-/work/venv-torch/bin/python}"
out="$root/target/bench-net"
quick=()
threads=()
max_rss=(--max-rss-gb 16)
extra=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --quick) quick=(--quick); shift ;;
        --python) python="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        --threads) threads=(--threads "$2"); shift 2 ;;
        --) shift; extra=("$@"); break ;;
        --max-rss-gb) max_rss=(--max-rss-gb "$2"); shift 2 ;;
        -h|--help) sed -n '2,/^set -e/p' "$0" | grep '^#' | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) echo "compare_net.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
mkdir -p "$out"

if [[ -n "${AWMVS_BIN:-}" ]]; then
    awmvs="$AWMVS_BIN"
else
    echo "== building awmvs (release)"
    cargo build --release -q -p awmvs-cli --manifest-path "$root/Cargo.toml"
    awmvs="${CARGO_TARGET_DIR:-$root/target}/release/awmvs"
fi

baseline=()
echo "== load average: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo n/a)"
if [[ -x "$python" ]] && "$python" -c "import torch" 2>/dev/null; then
    echo "== PyTorch baseline ($python)"
    rm -f "$out/pytorch.json"
    if "$python" "$root/benches/pytorch_net_bench.py" "${quick[@]}" "${threads[@]}" "${max_rss[@]}" \
        --json "$out/pytorch.json" | tee "$out/pytorch.log"; then
        baseline=(--baseline "$out/pytorch.json")
    else
        echo "== the PyTorch bench failed (see above); printing awmvs's numbers only"
    fi
else
    echo "== PyTorch is absent: no Python with torch at '$python' (pass --python PATH or set"
    echo "   TORCH_PYTHON); printing awmvs's numbers only, without ratios"
fi

echo "== awmvs bench net"
"$awmvs" bench net "${quick[@]}" "${threads[@]}" "${max_rss[@]}" "${baseline[@]}" \
    --json "$out/awmvs.json" "${extra[@]}" | tee "$out/awmvs.log"
echo "== results in $out: $(cd "$out" && ls -- *.json *.log 2>/dev/null | tr '\n' ' ')"
