"""Golden data for the training losses of `awmvs-net` (crates/awmvs-net/src/loss.rs, docs/network.md
"Losses"), from an independent PyTorch implementation of the same equations.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_losses.py          # writes the file
    /work/venv-torch/bin/python tests/golden/make_golden_losses.py --check  # compares bytes

Writes `tests/golden/data/losses.safetensors` (read by `crates/awmvs-net/tests/losses.rs`). The
network is not needed: the loss inputs are drawn directly.

Inputs (float32): B = 4, D = 8, H = 4, W = 5.
* `depths`, `spacing` [4, 8]: item 0 uniform 2.0 … 5.5 near to far; item 1 inverse depth over
  [1.5, 9] far to near (reversed); item 2 uniform over [3, 10] far to near; item 3 inverse depth
  over [0.8, 4] near to far. Spacing = mean distance to the neighbours (one-sided at the ends), as
  `HypothesisPlanes`.
* `logits` [4, 8, 4, 5] ~ N(0, 1.5²); `offset_units` [4, 8, 4, 5] ~ U(−0.5, 0.5).
* `gt` [4, 4, 5]: valid depths inside each item's range (two on the range ends), and invalid
  pixels: 0, NaN, +inf, −inf, negative, just below the minimum, just above the maximum. Item 3
  has no valid pixel at all (it must be left out of the batch mean). Valid GT values are kept away
  from ties between two planes and from |Δ| ≈ 0 (the kink of |·|).
* `valid` [4, 4, 5] u8, `num_valid` [1].

Outputs (float64, from the float64 evaluation of the float32 inputs), for each case `<c>`:
`<c>.total` [1], `<c>.part.<name>` [1] for each unweighted term, `<c>.grad_logits` and
`<c>.grad_offset_units` [4, 8, 4, 5] (d total / d input; zeros where the loss does not use the
offsets). The cases and their `LossConfig` (JSON, as the Rust config) are in the metadata entry
`golden` (`{"generator": ..., "cases": {name: config}}`).

Also `metrics.pred` [4, 4, 5] (float32) and `metrics.{mean_abs_err, mean_abs_err_intervals,
frac_within_1, frac_within_3}` [1] (float64) for `depth_metrics`.

Definitions (the contract; see docs/network.md): valid = finite, > 0, inside [min, max] of the
item's planes; k = argmin_d |d − gt|; s_gt = spacing[k]; Δ_d = (d + u_d·s_d − gt)/s_gt;
masked mean per image over the valid pixels, then mean over the images with any valid pixel.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

OUT = Path(__file__).resolve().parent / "data" / "losses.safetensors"
SEED = 20240611
B, D, H, W = 4, 8, 4, 5
EPS = 1e-6

CASES = {
    "l1": {"kind": "l1"},
    "ce": {"kind": "ce"},
    "ce_offset": {"kind": "ce_offset", "offset_l1_weight": 0.7},
    "w1": {"kind": "wasserstein", "p": 1},
    "w2": {"kind": "wasserstein", "p": 2},
    "w1_no_offset": {"kind": "wasserstein", "p": 1, "use_offset": False},
    "w2_no_offset": {"kind": "wasserstein", "p": 2, "use_offset": False},
    "ada_w1": {"kind": "adaptive_wasserstein", "p": 1},
    "ada_w2": {"kind": "adaptive_wasserstein", "p": 2, "ce_weight": 0.5},
}
DEFAULTS = {
    "kind": "adaptive_wasserstein",
    "p": 1,
    "use_offset": True,
    "ce_weight": 1.0,
    "offset_l1_weight": 1.0,
    "eps": EPS,
}


def uniform(lo, hi, n):
    return torch.linspace(lo, hi, n, dtype=torch.float64)


def inverse(lo, hi, n):
    """Inverse-depth planes, near to far (1/d uniform)."""
    return 1.0 / torch.linspace(1.0 / lo, 1.0 / hi, n, dtype=torch.float64)


def spacing_of(d):
    s = torch.empty_like(d)
    s[0] = (d[1] - d[0]).abs()
    s[-1] = (d[-1] - d[-2]).abs()
    s[1:-1] = 0.5 * (d[2:] - d[:-2]).abs()
    return s


def planes():
    sets = [
        uniform(2.0, 5.5, D),
        inverse(1.5, 9.0, D).flip(0),
        uniform(3.0, 10.0, D).flip(0),
        inverse(0.8, 4.0, D),
    ]
    depths = torch.stack(sets).float().double()  # rounded to float32 first: the Rust inputs
    spacing = torch.stack([spacing_of(d) for d in depths]).float().double()
    return depths, spacing


def target(depths, spacing, gt):
    """valid, gt with invalid pixels replaced by plane 0, index k [B,1,H,W], plane d_k, s_gt."""
    lo = depths.min(1).values[:, None, None]
    hi = depths.max(1).values[:, None, None]
    valid = torch.isfinite(gt) & (gt > 0) & (gt >= lo) & (gt <= hi)
    gt_s = torch.where(valid, gt, depths[:, :1, None].expand_as(gt))
    dv = depths[:, :, None, None].expand(B, D, H, W)
    sv = spacing[:, :, None, None].expand(B, D, H, W)
    k = (dv - gt_s[:, None]).abs().argmin(1, keepdim=True)
    return valid, gt_s, k, dv.gather(1, k)[:, 0], sv.gather(1, k)[:, 0]


def masked_mean(m, valid):
    v = valid.double()
    count = v.sum((1, 2))
    per_image = (torch.where(valid, m, torch.zeros_like(m))).sum((1, 2)) / count.clamp(min=1)
    return per_image.sum() / (count > 0).double().sum().clamp(min=1)


def loss_terms(cfg, logits, u, depths, spacing, gt):
    """[(name, weight, per-pixel map [B,H,W])] of `cfg`, and the valid mask."""
    valid, gt_s, k, plane, s_gt = target(depths, spacing, gt)
    logp = F.log_softmax(logits, 1)
    prob = logp.exp()
    dv = depths[:, :, None, None]
    sv = spacing[:, :, None, None]
    ce = -logp.gather(1, k)[:, 0]

    def wass():
        moved = dv + u * sv if cfg["use_offset"] else dv.expand(B, D, H, W)
        delta = (moved - gt_s[:, None]) / s_gt[:, None]
        if cfg["p"] == 2:
            return ((prob * delta**2).sum(1) + cfg["eps"]).sqrt() - cfg["eps"] ** 0.5
        return (prob * delta.abs()).sum(1)

    kind = cfg["kind"]
    if kind == "l1":
        exp = (prob * dv).sum(1)
        terms = [("l1", 1.0, (exp - gt_s).abs() / s_gt)]
    elif kind == "ce":
        terms = [("ce", 1.0, ce)]
    elif kind == "ce_offset":
        u_k = u.gather(1, k)[:, 0]
        off = (plane + u_k * s_gt - gt_s).abs() / s_gt
        terms = [("ce", 1.0, ce), ("offset_l1", cfg["offset_l1_weight"], off)]
    elif kind == "wasserstein":
        terms = [("wasserstein", 1.0, wass())]
    else:
        terms = [("wasserstein", 1.0, wass()), ("ce", cfg["ce_weight"], ce)]
    return terms, valid


def make_gt(gen, depths, spacing, offsets):
    lo = depths.min(1).values
    hi = depths.max(1).values
    gt = torch.empty(B, H, W, dtype=torch.float64)
    for b in range(B):
        gt[b] = lo[b] + (hi[b] - lo[b]) * torch.rand(H, W, generator=gen, dtype=torch.float64)
    gt = gt.float().double()
    # keep valid GT away from plane midpoints (argmin ties) and from |Δ_d| ≈ 0
    for _ in range(100):
        valid, gt_s, k, plane, s_gt = target(depths, spacing, gt)
        d_sorted = depths.sort(1).values
        mids = 0.5 * (d_sorted[:, 1:] + d_sorted[:, :-1])
        near_mid = ((gt[:, None] - mids[:, :, None, None]).abs() < 0.02 * s_gt[:, None]).any(1)
        moved = depths[:, :, None, None] + offsets * spacing[:, :, None, None]
        for m in (moved, depths[:, :, None, None].expand(B, D, H, W)):
            near_mid |= ((m - gt[:, None]).abs() < 0.02 * s_gt[:, None]).any(1)
        if not near_mid.any():
            break
        fresh = lo[:, None, None] + (hi - lo)[:, None, None] * torch.rand(B, H, W, generator=gen, dtype=torch.float64)
        gt = torch.where(near_mid, fresh.float().double(), gt)
    else:
        raise RuntimeError("could not draw tie-free GT")
    # range ends (valid, inclusive)
    gt[0, 0, 0] = depths[0].min()
    gt[1, 3, 4] = depths[1].max()
    # invalid pixels
    bad = [0.0, float("nan"), float("inf"), float("-inf"), -1.0]
    spots = [(0, 0, 1), (0, 1, 2), (0, 2, 3), (0, 3, 0), (1, 0, 0), (1, 2, 2), (2, 1, 1), (2, 3, 3), (2, 0, 4)]
    for i, (b, y, x) in enumerate(spots):
        gt[b, y, x] = bad[i % len(bad)]
    gt[0, 1, 0] = float(torch.tensor(depths[0].min().item() * (1 - 1e-3)).float())  # just below
    gt[1, 1, 4] = float(torch.tensor(depths[1].max().item() * (1 + 1e-3)).float())  # just above
    gt[2, 2, 0] = 100.0
    gt[3] = torch.tensor([0.0, float("nan"), 0.5, 5.0, -2.0] * H, dtype=torch.float64).reshape(H, W)
    return gt


def build():
    torch.manual_seed(SEED)
    gen = torch.Generator().manual_seed(SEED)
    depths, spacing = planes()
    logits = (1.5 * torch.randn(B, D, H, W, generator=gen, dtype=torch.float64)).float().double()
    offsets = (torch.rand(B, D, H, W, generator=gen, dtype=torch.float64) - 0.5).float().double()
    gt = make_gt(gen, depths, spacing, offsets)
    valid = target(depths, spacing, gt)[0]
    assert not valid[3].any() and valid[:3].any(1).any(1).all()

    out = {
        "depths": depths.float(),
        "spacing": spacing.float(),
        "logits": logits.float(),
        "offset_units": offsets.float(),
        "gt": gt.float(),
        "valid": valid.to(torch.uint8),
        "num_valid": torch.tensor([float(valid.sum())], dtype=torch.float64),
    }
    configs = {}
    for name, over in CASES.items():
        cfg = dict(DEFAULTS, **over)
        configs[name] = cfg
        lt = logits.clone().requires_grad_(True)
        ut = offsets.clone().requires_grad_(True)
        terms, _ = loss_terms(cfg, lt, ut, depths, spacing, gt)
        total = torch.zeros((), dtype=torch.float64)
        for part, weight, m in terms:
            mean = masked_mean(m, valid)
            out[f"{name}.part.{part}"] = mean.detach().reshape(1)
            total = total + weight * mean
        total.backward()
        out[f"{name}.total"] = total.detach().reshape(1)
        out[f"{name}.grad_logits"] = lt.grad.detach().clone()
        out[f"{name}.grad_offset_units"] = (
            ut.grad.detach().clone() if ut.grad is not None else torch.zeros_like(offsets)
        )
        assert torch.isfinite(out[f"{name}.grad_logits"]).all()
        print(f"{name:14s} total {total.item():.6f}  max|grad_logits| {lt.grad.abs().max().item():.3e}")

    # depth metrics of a perturbed prediction
    _, gt_s, _, _, s_gt = target(depths, spacing, gt)
    noise = torch.randn(B, H, W, generator=gen, dtype=torch.float64) * 2.0
    pred = (gt_s + noise * s_gt).float().double()
    err = (pred - gt_s).abs()
    units = err / s_gt
    out["metrics.pred"] = pred.float()
    out["metrics.mean_abs_err"] = masked_mean(err, valid).reshape(1)
    out["metrics.mean_abs_err_intervals"] = masked_mean(units, valid).reshape(1)
    out["metrics.frac_within_1"] = masked_mean((units <= 1).double(), valid).reshape(1)
    out["metrics.frac_within_3"] = masked_mean((units <= 3).double(), valid).reshape(1)
    meta = {"generator": f"tests/golden/make_golden_losses.py, torch {torch.__version__}", "cases": configs}
    return out, json.dumps(meta, sort_keys=True)


def write(path: Path):
    tensors, meta = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    # one metadata entry only: safetensors writes the metadata map in hash order
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(path), metadata={"golden": meta})
    print(f"wrote {path} ({path.stat().st_size} bytes)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--check", action="store_true", help="regenerate into a temp dir and compare bytes")
    args = ap.parse_args()
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(1)
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / OUT.name
            write(p)
            same = p.read_bytes() == OUT.read_bytes()
            print("identical" if same else "DIFFERENT")
            sys.exit(0 if same else 1)
    write(OUT)


if __name__ == "__main__":
    main()
