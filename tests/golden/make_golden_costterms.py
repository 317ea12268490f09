"""Golden data for awmvs-net's fused cost and warp arithmetic
(`crates/awmvs-net/src/kernels/cost_terms.rs`, `kernels/plane_grid.rs`): the gated cost's
`(warped - reference)^2` and `sq * (1 + w)`, and the plane sweep's sampling grid, values and
gradients of every input, from PyTorch.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_costterms.py   # writes tests/golden/data/costterms.safetensors

Generated with PyTorch 2.15.0 (CPU), safetensors. Inputs are float32. Each loss is
`sum(out * dout)` with a fixed random `dout`.

Cases:
- `sqdiff{i}.*`: `a`, `b` [N,C,H,W], `dout`, `out = (a - b)^2`, `da`, `db`.
- `gatescale{i}.*`: `sq` [N,C,H,W] (non-negative), `w` [N,1,H,W] (a sigmoid's range), `dout`,
  `out = sq * (1 + w)`, `dsq`, `dw`.
- `planegrid{i}.*`: `a` [N,H,W,3], `b` [N,1,1,3], `d` [N], `dout` [N,H,W,2], `out` (the grid:
  `p = a*d + b`, `p_xy / clamp_min(p_z, 1e-6) - 1`, -4 where `p_z <= 1e-6`), `da`, `db`, `dd`.
  Some points of every case lie behind the camera (`p_z < 0`).
Sizes are odd (not multiples of a vector), with 1, 3 and the network's 32 channels, batch 1 and 2.
"""

import argparse
import pathlib

import torch
from safetensors.torch import save_file

ELEMENTWISE = [
    # (batch, channels, height, width)
    (2, 3, 7, 9),
    (1, 32, 5, 7),
    (1, 1, 5, 3),
]
GRIDS = [
    # (pairs, height, width)
    (2, 7, 9),
    (3, 5, 11),
]
MIN_DEPTH = 1e-6
OUTSIDE = -4.0


def sq_diff(i, n, c, h, w, gen):
    a = torch.randn(n, c, h, w, generator=gen)
    b = torch.randn(n, c, h, w, generator=gen)
    dout = torch.randn(n, c, h, w, generator=gen)
    ag, bg = a.clone().requires_grad_(), b.clone().requires_grad_()
    diff = ag - bg
    out = diff * diff
    (out * dout).sum().backward()
    pre = f"sqdiff{i}."
    return {pre + "a": a, pre + "b": b, pre + "dout": dout, pre + "out": out.detach(),
            pre + "da": ag.grad, pre + "db": bg.grad}


def gate_scale(i, n, c, h, w, gen):
    sq = torch.randn(n, c, h, w, generator=gen) ** 2
    wt = torch.sigmoid(torch.randn(n, 1, h, w, generator=gen))
    dout = torch.randn(n, c, h, w, generator=gen)
    sqg, wg = sq.clone().requires_grad_(), wt.clone().requires_grad_()
    out = sqg * (wg + 1.0)
    (out * dout).sum().backward()
    pre = f"gatescale{i}."
    return {pre + "sq": sq, pre + "w": wt, pre + "dout": dout, pre + "out": out.detach(),
            pre + "dsq": sqg.grad, pre + "dw": wg.grad}


def plane_grid(i, n, h, w, gen):
    # Rays with x, y in about [-1, 1] and z around 1, some pointing backwards; depths 1-3.
    a = torch.rand(n, h, w, 3, generator=gen) * 2.0 - 1.0
    a[..., 2] = 1.0 + 0.8 * a[..., 2]
    a[:, 0, :2, 2] = -0.7
    b = (torch.rand(n, 1, 1, 3, generator=gen) - 0.5) * 0.4
    d = 1.0 + 2.0 * torch.rand(n, generator=gen)
    dout = torch.randn(n, h, w, 2, generator=gen)
    ag, bg, dg = (t.clone().requires_grad_() for t in (a, b, d))
    p = ag * dg.view(n, 1, 1, 1) + bg
    z = p[..., 2:3]
    behind = z <= MIN_DEPTH
    xy = p[..., 0:2] / z.clamp_min(MIN_DEPTH) - 1.0
    out = xy.masked_fill(behind.expand(n, h, w, 2), OUTSIDE)
    assert behind.any(), "the case needs points behind the camera"
    (out * dout).sum().backward()
    pre = f"planegrid{i}."
    return {pre + "a": a, pre + "b": b, pre + "d": d, pre + "dout": dout,
            pre + "out": out.detach(), pre + "da": ag.grad, pre + "db": bg.grad,
            pre + "dd": dg.grad}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = pathlib.Path(__file__).resolve().parent
    ap.add_argument("--out", type=pathlib.Path,
                    default=root / "data" / "costterms.safetensors")
    a = ap.parse_args()
    gen = torch.Generator().manual_seed(1618)
    tensors = {}
    for i, c in enumerate(ELEMENTWISE):
        tensors.update(sq_diff(i, *c, gen))
        tensors.update(gate_scale(i, *c, gen))
    for i, c in enumerate(GRIDS):
        tensors.update(plane_grid(i, *c, gen))
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    save_file(tensors, str(a.out))
    print(f"wrote {len(tensors)} tensors to {a.out}")


if __name__ == "__main__":
    main()
