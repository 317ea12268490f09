"""Golden data for awmvs-net's transposed convolution (`crates/awmvs-net/src/kernels/deconv.rs`):
the HU-LSTM's `ConvTranspose2d(k 3, stride 2, padding 1, output padding 1)` with bias, values
and gradients, from PyTorch.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_deconv.py   # writes tests/golden/data/deconv.safetensors

Generated with PyTorch 2.15.0 (CPU), safetensors. Inputs are float32; outputs and gradients are
PyTorch's float64 evaluation of those float32 values (as in make_golden_kernels.py). The loss is
`sum(out * dout)` with a fixed random `dout`.

Cases (`deconv{i}.*`): odd sizes, 1 and 3 channels, the network's 16 -> 16, batch 1 and 2.
Per case: `x` [N,Cin,H,W], `weight` [Cin,Cout,3,3], `bias` [Cout], `dout` [N,Cout,2H,2W],
`out`, `dx`, `dweight`, `dbias`.
"""

import argparse
import pathlib

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

CASES = [
    # (batch, c_in, c_out, height, width)
    (2, 3, 5, 5, 7),
    (1, 1, 4, 1, 3),
    (1, 16, 16, 9, 6),
    (2, 4, 1, 6, 11),
]


def case(i, batch, c_in, c_out, h, w, gen):
    x = torch.randn(batch, c_in, h, w, generator=gen)
    weight = torch.randn(c_in, c_out, 3, 3, generator=gen) * 0.3
    bias = torch.randn(c_out, generator=gen)
    dout = torch.randn(batch, c_out, 2 * h, 2 * w, generator=gen)
    x64 = x.double().requires_grad_()
    w64 = weight.double().requires_grad_()
    b64 = bias.double().requires_grad_()
    out = F.conv_transpose2d(x64, w64, b64, stride=2, padding=1, output_padding=1)
    (out * dout.double()).sum().backward()
    pre = f"deconv{i}."
    return {
        pre + "x": x,
        pre + "weight": weight,
        pre + "bias": bias,
        pre + "dout": dout,
        pre + "out": out.detach().float(),
        pre + "dx": x64.grad.float(),
        pre + "dweight": w64.grad.float(),
        pre + "dbias": b64.grad.float(),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = pathlib.Path(__file__).resolve().parent
    ap.add_argument("--out", type=pathlib.Path, default=root / "data" / "deconv.safetensors")
    a = ap.parse_args()
    gen = torch.Generator().manual_seed(1212)
    tensors = {}
    for i, c in enumerate(CASES):
        tensors.update(case(i, *c, gen))
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    save_file(tensors, str(a.out))
    print(f"wrote {len(tensors)} tensors to {a.out}")


if __name__ == "__main__":
    main()
