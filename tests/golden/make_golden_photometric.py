"""Golden data for the photometric loss of `awmvs-net` (crates/awmvs-net/src/photometric.rs), from
an independent PyTorch implementation of the same equations (float64 throughout).

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_photometric.py          # writes the file
    /work/venv-torch/bin/python tests/golden/make_golden_photometric.py --check  # compares bytes

Writes `tests/golden/data/photometric.safetensors` (read by `crates/awmvs-net/tests/golden.rs`).

Inputs (float32): B = 2 items of V = 3 views, C = 3 channels, H = 7, W = 9.
* `images` [2, 3, 3, 7, 9] ~ N(0, 1) (the network's standardised inputs).
* `K`, `R`, `t` [2, 3, ...]: pinhole cameras looking down +z at a scene 2–4 units away, sources
  moved sideways and turned a little, so that part of every reference image falls outside
  some source (the seen/unseen mask is exercised) but every interior pixel is seen by one.
* `depth` [2, 7, 9] ~ U(2, 4).

Definitions (the contract of photometric.rs): the source pixel of reference pixel (u, v) at depth
z is p = K_s (R_rel K_r⁻¹ [u, v, 1]·z + t_rel), R_rel = R_s R_rᵀ, t_rel = t_s − R_rel t_r; the
normalised grid is x_n = (p_x/p_z)·2/(W−1) − 1 (likewise y), sampled with grid_sample(bilinear,
zeros, align_corners=True); a sample is seen when p_z > 1e-6 and |x_n|, |y_n| ≤ 1. On interior
pixels (1..H−2, 1..W−2): e = α(1 − SSIM)/2 + (1 − α) mean_c |ΔI|, SSIM with 3x3 box means and
C1 = 0.01², C2 = 0.03², clamped to [0, 1] and averaged over channels; the minimum (or the mean)
over the sources that see the pixel; masked mean per image then over images. Smoothness of
δ = (1/z)/mean(1/z): mean |∂x δ| exp(−mean_c |∂x I_ref|) + the same in y. total = reprojection +
smoothness_weight · smoothness.

Outputs (float64) per case `<c>`: `<c>.total`, `<c>.reprojection`, `<c>.smoothness` [1],
`<c>.grad_depth` [2, 7, 9] and `<c>.grad_images` [2, 3, 3, 7, 9] (d total / d input). Cases:
`min` (α 0.85, smoothness 1e-3, minimum over sources) and `mean` (α 0.5, smoothness 0.1, mean
over the sources that see the pixel).
"""

from __future__ import annotations

import argparse
import os
import sys

import torch
import torch.nn.functional as F
from safetensors.torch import save

OUT = os.path.join(os.path.dirname(__file__), "data", "photometric.safetensors")
C1, C2, UNSEEN, MIN_PZ = 0.01**2, 0.03**2, 1e4, 1e-6
CASES = {"min": (0.85, 1e-3, True), "mean": (0.5, 0.1, False)}


def rot(ax, ay, az):
    cx, sx = torch.cos(torch.tensor(ax)), torch.sin(torch.tensor(ax))
    cy, sy = torch.cos(torch.tensor(ay)), torch.sin(torch.tensor(ay))
    cz, sz = torch.cos(torch.tensor(az)), torch.sin(torch.tensor(az))
    rx = torch.tensor([[1, 0, 0], [0, cx, -sx], [0, sx, cx]], dtype=torch.float64)
    ry = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=torch.float64)
    rz = torch.tensor([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]], dtype=torch.float64)
    return rz @ ry @ rx


def inputs():
    g = torch.Generator().manual_seed(20261217)
    b, v, c, h, w = 2, 3, 3, 7, 9
    images = torch.randn(b, v, c, h, w, generator=g).float()
    depth = (2 + 2 * torch.rand(b, h, w, generator=g)).float()
    K = torch.zeros(b, v, 3, 3)
    R = torch.zeros(b, v, 3, 3)
    t = torch.zeros(b, v, 3)
    for i in range(b):
        for j in range(v):
            f = 8.0 + 0.5 * i + 0.25 * j
            K[i, j] = torch.tensor([[f, 0, 4.1 + 0.1 * j], [0, f * 1.02, 3.05 - 0.1 * i], [0, 0, 1]])
            if j == 0:
                R[i, j] = rot(0.02 * i, -0.01, 0.0).float()
                t[i, j] = torch.tensor([0.05 * i, 0.0, 0.1])
            else:
                side = 0.35 if j == 1 else -0.3
                R[i, j] = rot(0.03, side * 0.2 + 0.01 * i, 0.02 * j).float()
                t[i, j] = torch.tensor([side, 0.08 * j - 0.1, 0.05 * i])
    return images, depth, K, R, t


def loss(images, depth, K, R, t, alpha, smooth_w, use_min):
    b, v, c, h, w = images.shape
    s = v - 1
    errs, seens = [], []
    ref = images[:, 0]
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], 0).reshape(3, -1)
    for j in range(1, v):
        warped, seen = [], []
        for i in range(b):
            Kr, Rr, tr = K[i, 0].double(), R[i, 0].double(), t[i, 0].double()
            Ks, Rs, ts = K[i, j].double(), R[i, j].double(), t[i, j].double()
            r_rel = Rs @ Rr.T
            t_rel = ts - r_rel @ tr
            a = Ks @ r_rel @ torch.linalg.inv(Kr) @ pix  # [3, HW]
            bb = Ks @ t_rel
            p = a * depth[i].reshape(1, -1) + bb[:, None]
            pz = p[2]
            behind = pz <= MIN_PZ
            xn = (p[0] / pz.clamp_min(MIN_PZ)) * 2 / (w - 1) - 1
            yn = (p[1] / pz.clamp_min(MIN_PZ)) * 2 / (h - 1) - 1
            xn = torch.where(behind, torch.full_like(xn, -1e4), xn)
            yn = torch.where(behind, torch.full_like(yn, -1e4), yn)
            grid = torch.stack([xn, yn], -1).reshape(1, h, w, 2)
            out = F.grid_sample(images[i : i + 1, j], grid, mode="bilinear", padding_mode="zeros", align_corners=True)
            warped.append(out[0])
            seen.append(((xn.abs() <= 1) & (yn.abs() <= 1)).reshape(h, w))
        warped = torch.stack(warped)  # [B, C, H, W]
        seen = torch.stack(seen)  # [B, H, W]

        def box3(x):
            return sum(x[..., dy : dy + h - 2, dx : dx + w - 2] for dy in range(3) for dx in range(3)) / 9

        x, y = ref, warped
        mx, my = box3(x), box3(y)
        sxx = box3(x * x) - mx * mx
        syy = box3(y * y) - my * my
        sxy = box3(x * y) - mx * my
        ssim = ((2 * mx * my + C1) * (2 * sxy + C2)) / ((mx * mx + my * my + C1) * (sxx + syy + C2))
        dssim = ((1 - ssim) / 2).clamp(0, 1).mean(1)
        l1 = (y - x).abs().mean(1)[:, 1 : h - 1, 1 : w - 1]
        errs.append(alpha * dssim + (1 - alpha) * l1)
        seens.append(seen[:, 1 : h - 1, 1 : w - 1])
    err = torch.stack(errs, 1)  # [B, S, h', w']
    seen = torch.stack(seens, 1)
    if use_min:
        per = torch.where(seen, err, torch.full_like(err, UNSEEN)).min(1).values
        counted = per < UNSEEN / 2
    else:
        n = seen.double().sum(1)
        per = (err * seen).sum(1) / n.clamp_min(1)
        counted = n > 0.5
    means = []
    for i in range(b):
        m = counted[i]
        if m.any():
            means.append(per[i][m].mean())
    reproj = torch.stack(means).mean()
    inv = 1 / depth.clamp_min(1e-6)
    delta = inv / inv.reshape(b, -1).mean(1).reshape(b, 1, 1)
    gx = (delta[:, :, 1:] - delta[:, :, :-1]).abs() * torch.exp(-(ref[..., 1:] - ref[..., :-1]).abs().mean(1))
    gy = (delta[:, 1:, :] - delta[:, :-1, :]).abs() * torch.exp(-(ref[:, :, 1:, :] - ref[:, :, :-1, :]).abs().mean(1))
    smooth = gx.mean() + gy.mean()
    return reproj + smooth_w * smooth, reproj, smooth, seen


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    images, depth, K, R, t = inputs()
    out = {"images": images, "depth": depth, "K": K, "R": R, "t": t}
    for name, (alpha, sw, use_min) in CASES.items():
        im = images.double().requires_grad_(True)
        dp = depth.double().requires_grad_(True)
        total, reproj, smooth, seen = loss(im, dp, K, R, t, alpha, sw, use_min)
        total.backward()
        frac = seen.double().mean().item()
        assert 0.3 < frac < 0.999, f"seen fraction {frac}: choose cameras that exercise the mask"
        out[f"{name}.total"] = total.detach().reshape(1)
        out[f"{name}.reprojection"] = reproj.detach().reshape(1)
        out[f"{name}.smoothness"] = smooth.detach().reshape(1)
        out[f"{name}.grad_depth"] = dp.grad
        out[f"{name}.grad_images"] = im.grad
        print(f"{name}: total {total.item():.6f} reprojection {reproj.item():.6f} smoothness {smooth.item():.6f} seen {frac:.3f}")
    data = save({k: v.contiguous() for k, v in sorted(out.items())}, metadata={"generator": "tests/golden/make_golden_photometric.py"})
    if args.check:
        with open(OUT, "rb") as f:
            same = f.read() == data
        print("identical" if same else "DIFFERENT")
        sys.exit(0 if same else 1)
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    with open(OUT + ".tmp", "wb") as f:
        f.write(data)
    os.replace(OUT + ".tmp", OUT)
    print(f"wrote {OUT} ({len(data)} bytes)")


if __name__ == "__main__":
    main()
