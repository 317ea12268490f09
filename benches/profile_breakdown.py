#!/usr/bin/env python3
"""Break a `perf script` dump of one `awmvs bench net-case` down by phase and op kind.

Reads `perf script -F comm,ip,sym` text (one stack per sample, innermost frame first; record
with `--call-graph dwarf` and one compute thread so that every stack is whole; see
benches/profile_step.sh) and prints a Markdown table: share of the samples and estimated
seconds (the samples' share of the given wall time) per (phase, op).

- phase: `backward` when the stack passes through burn-autodiff's backward pass, `forward` when
  it passes through the network's forward (`AwmvsNet`), `other` for the rest (set-up, loss
  read-out, allocator).
- op: the outermost burn op on the stack: a module op (`conv2d`, `conv_transpose2d`,
  `grid_sample_2d`, `interpolate`, ...), a conv gradient (`conv2d dx`, `conv2d dW`, ...) or a
  tensor op (`float_mul`, `float_exp`, ...), so a composite's pieces count as the composite
  (e.g. GroupNorm's mean/var/mul count as `group_norm` where burn builds it from tensor ops).

Usage: profile_breakdown.py PERF_SCRIPT.txt [--seconds S] [--top N]
"""

import argparse
import collections
import re
import sys

# Conv gradients (burn-backend's generic defaults) and module ops, most specific first.
GRADIENT_PATTERNS = [
    (re.compile(r"conv2d_x_backward"), "conv2d dx"),
    (re.compile(r"conv2d_weight_backward"), "conv2d dW"),
    (re.compile(r"conv2d_bias_backward"), "conv2d db"),
    (re.compile(r"conv_transpose2d_x_backward"), "conv_transpose2d dx"),
    (re.compile(r"conv_transpose2d_weight_backward"), "conv_transpose2d dW"),
    (re.compile(r"conv_transpose2d_bias_backward"), "conv_transpose2d db"),
    (re.compile(r"conv3d_x_backward"), "conv3d dx"),
    (re.compile(r"conv3d_weight_backward"), "conv3d dW"),
    (re.compile(r"conv3d_bias_backward"), "conv3d db"),
    (re.compile(r"conv_transpose3d_x_backward"), "conv_transpose3d dx"),
    (re.compile(r"conv_transpose3d_weight_backward"), "conv_transpose3d dW"),
]
# Our own kernels (awmvs_net::kernels), named by their file.
OWN_KERNEL = re.compile(
    r"awmvs_net::kernels::(conv2d|grid_sample|lstm_gates|group_norm|max_pool|cost_terms|plane_grid)::(?:backward::)?(forward|backward|input_grad|weight_grad|bias_grad|src_grad|grid_grad|cell_state_backward|cell_state|hidden_backward|hidden|sq_diff_backward|sq_diff|gate_scale_backward|gate_scale)\b"
)
# burn's module-level composites and ops (burn-tensor's `module` and `activation` functions, and
# burn-nn modules built from tensor ops).
MODULE_OP = re.compile(
    r"burn_tensor::tensor::(?:module|activation)::(?:base::)?(\w+)"
    r"|burn_nn::modules::[\w:]*?(\w+)::forward"
    r"|burn_tensor::tensor::api::[\w:<>, ]*?::(grid_sample_2d)\b"
)
# A backward step of burn-autodiff (the struct names the op whose gradient it computes).
BACKWARD_STEP = re.compile(r"<burn_autodiff::ops::[\w:]*?(\w+) as burn_autodiff::ops::backward")
# A backend op on flex.
FLEX_OP = re.compile(r"for burn_flex::backend::Flex>::(\w+)")

BACKWARD_MARKERS = ("AutodiffServer::execute_steps", "autodiff::backward_impl")
FORWARD_MARKERS = ("awmvs_net::model::AwmvsNet", "awmvs_net::streaming")


def classify(frames):
    """(phase, op) of one stack, frames innermost first."""
    text = "\n".join(frames)
    if any(m in text for m in BACKWARD_MARKERS):
        phase = "backward"
    elif any(m in text for m in FORWARD_MARKERS):
        phase = "forward"
    else:
        phase = "other"
    outer_first = list(reversed(frames))
    for f in outer_first:
        m = OWN_KERNEL.search(f)
        if m:
            return phase, f"awmvs {m.group(1)} {m.group(2)}"
    # burn's grid_sample (a composite of gathers; its backward scatters) and our warp over it.
    if any("grid_sample" in f or "WarpGeometry::warp" in f for f in frames):
        if phase == "backward" and any("scatter" in f for f in frames):
            return phase, "grid_sample_2d (burn, scatter)"
        if phase != "backward":
            return phase, "grid_sample_2d (burn)"
    for f in outer_first:
        for pat, name in GRADIENT_PATTERNS:
            if pat.search(f):
                return phase, name
    if phase == "backward":
        for f in outer_first:
            m = BACKWARD_STEP.search(f)
            if m:
                return phase, f"{m.group(1)} (bwd step)"
    for f in outer_first:
        m = MODULE_OP.search(f)
        if m:
            return phase, m.group(1) or m.group(2) or m.group(3)
    for f in outer_first:
        m = FLEX_OP.search(f)
        if m:
            return phase, m.group(1)
    return phase, "(no burn op)"


def stacks(lines):
    """Yields each sample's frames (symbol text), innermost first."""
    frames = []
    for line in lines:
        if not line.strip():
            if frames:
                yield frames
            frames = []
            continue
        if not line.startswith(("\t", " ")):
            if frames:
                yield frames
            frames = []
            continue
        parts = line.strip().split(" ", 1)
        frames.append(parts[1] if len(parts) == 2 else parts[0])
    if frames:
        yield frames


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dump")
    ap.add_argument("--seconds", type=float, help="wall time of the profiled step(s)")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--show", help="also list the commonest frames of the samples of this op")
    a = ap.parse_args()
    counts = collections.Counter()
    phases = collections.Counter()
    shown_frames = collections.Counter()
    with open(a.dump, errors="replace") as f:
        for frames in stacks(f):
            phase, op = classify(frames)
            counts[(phase, op)] += 1
            phases[phase] += 1
            if a.show and op == a.show:
                for fr in frames[:12]:
                    shown_frames[fr] += 1
    total = sum(counts.values())
    if total == 0:
        sys.exit(f"{a.dump}: no samples")
    print(f"{total} samples; " + ", ".join(f"{p} {100 * n / total:.1f}%" for p, n in phases.most_common()))
    print()
    head = "| phase | op | share |" + (" est. s |" if a.seconds else "")
    print(head)
    print("| --- | --- | ---: |" + (" ---: |" if a.seconds else ""))
    shown = 0
    for (phase, op), n in counts.most_common():
        if shown >= a.top:
            break
        shown += 1
        row = f"| {phase} | {op} | {100 * n / total:.1f}% |"
        if a.seconds:
            row += f" {a.seconds * n / total:.2f} |"
        print(row)
    for fr, n in shown_frames.most_common(25):
        print(f"  {n:5d} {fr[:160]}")
    rest = sum(n for _, n in counts.most_common()[a.top:])
    if rest:
        print(f"| | (the rest) | {100 * rest / total:.1f}% |" + (f" {a.seconds * rest / total:.2f} |" if a.seconds else ""))


if __name__ == "__main__":
    main()
