"""Golden data for awmvs-net's max pool (`crates/awmvs-net/src/kernels/max_pool.rs`): the
HU-LSTM's `max_pool2d(kernel 2, stride 2)` (floor sizes), values and input gradients, from
PyTorch.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_maxpool.py   # writes tests/golden/data/maxpool.safetensors

Generated with PyTorch 2.15.0 (CPU), safetensors. Inputs are float32; the maxima and their
gradients are exact (one input value each). The loss is `sum(out * dout)` with a fixed random
`dout`.

Cases (`maxpool{i}.*`): odd sizes (a row and a column left out), 1 and 3 channels, the network's
16 channels, batch 1 and 2, and one case with ties (values rounded to a coarse grid), where the
first maximum of each window in row-major order takes the gradient.
Per case: `x` [N,C,H,W], `dout` [N,C,H/2,W/2], `out`, `dx`.
"""

import argparse
import pathlib

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

CASES = [
    # (batch, channels, height, width, ties)
    (2, 3, 7, 9, False),
    (1, 1, 2, 2, False),
    (1, 16, 12, 10, False),
    (2, 4, 5, 6, True),
]


def case(i, batch, channels, h, w, ties, gen):
    x = torch.randn(batch, channels, h, w, generator=gen)
    if ties:
        x = torch.round(x * 1.5) / 1.5
    dout = torch.randn(batch, channels, h // 2, w // 2, generator=gen)
    xg = x.clone().requires_grad_()
    out = F.max_pool2d(xg, kernel_size=2, stride=2)
    (out * dout).sum().backward()
    pre = f"maxpool{i}."
    return {
        pre + "x": x,
        pre + "dout": dout,
        pre + "out": out.detach(),
        pre + "dx": xg.grad,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = pathlib.Path(__file__).resolve().parent
    ap.add_argument("--out", type=pathlib.Path, default=root / "data" / "maxpool.safetensors")
    a = ap.parse_args()
    gen = torch.Generator().manual_seed(2718)
    tensors = {}
    for i, c in enumerate(CASES):
        tensors.update(case(i, *c, gen))
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    save_file(tensors, str(a.out))
    print(f"wrote {len(tensors)} tensors to {a.out}")


if __name__ == "__main__":
    main()
