#!/usr/bin/env bash
# The GPU check of issue 12, for a machine with a GPU and no Rust toolchain: runs a wgpu build of
# awmvs made elsewhere, times the network on the GPU and checks that the GPU's depth maps agree
# with the CPU's on the demo scene. About 5 minutes on one GPU and 16 cores; every step has its
# own time limit, so the whole script ends within 8 minutes whatever happens.
#
#   bash benches/gpu_check.sh [BIN] [OUT]
#
#   BIN  the awmvs binary, or it gzipped (default: awmvs or awmvs.gz beside this script, else
#        target/release/awmvs); a .gz is unpacked into OUT first
#   OUT  folder for the logs and outputs (default: $OUT if set, else gpu-check); GPU.md there
#        is the report to paste into docs/performance.md
#
# Making BIN, on the development machine (a separate target dir keeps the CPU build intact):
#
#   CARGO_TARGET_DIR=target-wgpu cargo build --release -p awmvs-cli --features wgpu  # ~30 min
#   strip -o awmvs target-wgpu/release/awmvs && gzip -9 awmvs
#
# (552 MB as built, 78 MB stripped, 22 MB gzipped: the device copy limit is 64 MiB.)
#
# The binary needs the machine's Vulkan loader (libvulkan.so.1) and the GPU's Vulkan driver,
# nothing else. Steps (each logged to OUT/NN-*.log):
#   1. `awmvs --version` and the GPU (nvidia-smi or vulkaninfo, where present)
#   2. `awmvs bench net --device wgpu --quick`: the network's training step and streaming
#      inference on the GPU, estimates from small probes (JSON in OUT/bench-wgpu.json)
#   3. `awmvs demo --device cpu` and `awmvs demo --device wgpu` on the same synthetic scene
#   4. `awmvs eval depth` of the GPU's depth maps against the CPU's (the CPU's maps put in place
#      of the scene's GT): the share within 1 and 3 depth intervals and the mean difference;
#      float rounding differs between the devices, so expect agreement, not identity
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
bin="${1:-}"
if [[ -z "$bin" ]]; then
    for b in "$here/awmvs" "$here/awmvs.gz" "$here/../target/release/awmvs"; do
        if [[ -f "$b" ]]; then bin="$b"; break; fi
    done
fi
out="${2:-${OUT:-gpu-check}}"
mkdir -p "$out"
if [[ "$bin" == *.gz && -f "$bin" ]]; then
    gzip -dc "$bin" > "$out/awmvs" && chmod +x "$out/awmvs" && bin="$out/awmvs"
fi
report="$out/GPU.md"
start=$(date +%s)

if [[ ! -x "$bin" ]]; then
    echo "gpu_check.sh: no awmvs binary at $bin (see the comment at the top of this script)" >&2
    exit 2
fi

# step NAME LIMIT_S CMD...: runs CMD with a time limit, logs it, records its status.
step() {
    local name="$1" limit="$2"
    shift 2
    local t0=$(date +%s)
    echo "== $name (limit ${limit}s): $*"
    timeout --kill-after=10 "$limit" "$@" > "$out/$name.log" 2>&1
    local rc=$?
    echo "   rc=$rc after $(( $(date +%s) - t0 )) s (log: $out/$name.log)"
    echo "| $name | $rc | $(( $(date +%s) - t0 )) s |" >> "$out/steps.md"
    return $rc
}

: > "$out/steps.md"
step 01-version 30 "$bin" --version
{ nvidia-smi 2>/dev/null || vulkaninfo --summary 2>/dev/null || echo "no nvidia-smi or vulkaninfo"; } \
    > "$out/01-gpu.log" 2>&1

step 02-bench-wgpu 200 "$bin" bench net --device wgpu --quick --json "$out/bench-wgpu.json"
bench_rc=$?

step 03-demo-cpu 150 "$bin" -q demo --device cpu --out "$out/demo-cpu"
cpu_rc=$?
step 04-demo-wgpu 100 "$bin" -q demo --device wgpu --out "$out/demo-wgpu"
gpu_rc=$?

agree_rc=1
if [[ $cpu_rc -eq 0 && $gpu_rc -eq 0 ]]; then
    # The CPU's depth maps in place of the GT: a scene folder with them as depths/.
    rm -rf "$out/cpu-as-gt"
    cp -r "$out/demo-cpu/scene" "$out/cpu-as-gt"
    cp "$out/demo-cpu/network/depth/"*.pfm "$out/cpu-as-gt/depths/"
    step 05-agreement 60 "$bin" eval depth "$out/demo-wgpu/network" "$out/cpu-as-gt" \
        --json "$out/agreement.json"
    agree_rc=$?
fi

{
    echo "# GPU check ($(date -u +%Y-%m-%d), $(( $(date +%s) - start )) s)"
    echo
    echo '```'
    head -n 20 "$out/01-gpu.log"
    echo '```'
    echo
    echo "| step | rc | time |"
    echo "| --- | ---: | ---: |"
    cat "$out/steps.md"
    echo
    echo "## bench net --device wgpu --quick"
    echo '```'
    if [[ $bench_rc -eq 0 ]]; then cat "$out/02-bench-wgpu.log"; else tail -n 30 "$out/02-bench-wgpu.log"; fi
    echo '```'
    for step in 03-demo-cpu 04-demo-wgpu; do
        echo
        echo "## ${step#0?-}"
        echo '```'
        cat "$out/${step#0?-}/summary.txt" 2>/dev/null || tail -n 20 "$out/$step.log"
        echo '```'
    done
    echo
    echo "## GPU depth maps against the CPU's (CPU as GT)"
    echo '```'
    cat "$out/05-agreement.log" 2>/dev/null || echo "not run: a demo failed"
    echo '```'
} > "$report"

echo "report: $report"
[[ $bench_rc -eq 0 && $agree_rc -eq 0 ]]
