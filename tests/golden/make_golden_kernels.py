"""Golden data for awmvs-net's own CPU kernels (`crates/awmvs-net/src/kernels/`): conv2d and
bilinear grid_sample, values and gradients, from PyTorch.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden_kernels.py   # writes tests/golden/data/kernels.safetensors

Generated with PyTorch 2.15.0 (CPU), safetensors, numpy. Inputs are float32; outputs and
gradients are PyTorch's float64 evaluation of those float32 values (as in make_golden.py), so the
Rust tests' 1e-4 budget is all theirs. The loss is `sum(out * dout)` with a fixed random `dout`,
so each gradient is the op's vector-Jacobian product with `dout`.

Cases (`conv{i}.*`): odd sizes that are no multiple of any tile, 1 and 3 channels, dilation 1-4,
3x3 and 1x1, batch 1 and 2; padding d*(k-1)/2 ("same"), stride 1, bias.
Per case: `x` [N,Cin,H,W], `weight` [Cout,Cin,k,k], `bias` [Cout], `dout` [N,Cout,H,W],
`out`, `dx`, `dweight`, `dbias`; `meta` int64 [dilation, padding].

`grid.*`: `src` [2,3,7,9], `grid` [2,5,6,2] (coordinates in [-1.2, 1.2], so some taps fall
outside), `dout` [2,3,5,6] -> `out`, `dsrc`, `dgrid`; bilinear, zeros padding,
align_corners=True.

`conv3d.*`: the offset head's conv3d 3x3x3 with zero padding 1 (stride 1, bias) run as conv2d
slices: `x` [2,3,5,7,9], `weight` [2,3,3,3,3], `bias` [2], `dout` [2,2,5,7,9] -> `out`, `dx`,
`dweight`, `dbias`.

`gn.*` and `gn_relu.*`: GroupNorm (2 groups of 4 channels, eps 1e-5, affine), without and with
a ReLU after it: `x` [2,8,5,7], `gamma`, `beta` [8], `dout` [2,8,5,7] -> `out`, `dx`, `dgamma`,
`dbeta`.

`lstm.*`: the ConvLSTM gate arithmetic: `gates` [2,12,5,7] (i, f, o, g blocks of 3 channels),
`c` [2,3,5,7], `dh`, `dc` [2,3,5,7] -> `h_next`, `c_next`, `dgates`, `dc_prev` for the loss
`sum(h_next * dh + c_next * dc)`, with `c_next = sigmoid(f) c + sigmoid(i) tanh(g)` and
`h_next = sigmoid(o) tanh(c_next)` (D2HC's ConvLSTMCell).
"""

import argparse
import pathlib

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

CONV_CASES = [
    # (batch, c_in, c_out, height, width, k, dilation)
    (2, 3, 5, 13, 11, 3, 1),
    (1, 1, 4, 9, 17, 3, 2),
    (1, 4, 1, 23, 7, 3, 3),
    (2, 5, 3, 10, 12, 3, 4),
    (1, 6, 2, 7, 9, 1, 1),
    (1, 3, 8, 37, 45, 3, 1),
]


def conv_case(i, batch, c_in, c_out, h, w, k, d, gen):
    p = d * (k - 1) // 2
    x = torch.randn(batch, c_in, h, w, generator=gen)
    weight = torch.randn(c_out, c_in, k, k, generator=gen) * 0.3
    bias = torch.randn(c_out, generator=gen)
    dout = torch.randn(batch, c_out, h, w, generator=gen)
    x64 = x.double().requires_grad_()
    w64 = weight.double().requires_grad_()
    b64 = bias.double().requires_grad_()
    out = F.conv2d(x64, w64, b64, stride=1, padding=p, dilation=d)
    assert out.shape == dout.shape, (out.shape, dout.shape)
    (out * dout.double()).sum().backward()
    pre = f"conv{i}."
    return {
        pre + "x": x,
        pre + "weight": weight,
        pre + "bias": bias,
        pre + "dout": dout,
        pre + "out": out.detach(),
        pre + "dx": x64.grad,
        pre + "dweight": w64.grad,
        pre + "dbias": b64.grad,
        pre + "meta": torch.tensor([d, p], dtype=torch.int64),
    }


def grid_case(gen):
    src = torch.randn(2, 3, 7, 9, generator=gen)
    grid = torch.rand(2, 5, 6, 2, generator=gen) * 2.4 - 1.2
    dout = torch.randn(2, 3, 5, 6, generator=gen)
    s64 = src.double().requires_grad_()
    g64 = grid.double().requires_grad_()
    out = F.grid_sample(s64, g64, mode="bilinear", padding_mode="zeros", align_corners=True)
    (out * dout.double()).sum().backward()
    return {
        "grid.src": src,
        "grid.grid": grid,
        "grid.dout": dout,
        "grid.out": out.detach(),
        "grid.dsrc": s64.grad,
        "grid.dgrid": g64.grad,
    }


def conv3d_case(gen):
    x = torch.randn(2, 3, 5, 7, 9, generator=gen)
    weight = torch.randn(2, 3, 3, 3, 3, generator=gen) * 0.3
    bias = torch.randn(2, generator=gen)
    dout = torch.randn(2, 2, 5, 7, 9, generator=gen)
    x64 = x.double().requires_grad_()
    w64 = weight.double().requires_grad_()
    b64 = bias.double().requires_grad_()
    out = F.conv3d(x64, w64, b64, stride=1, padding=1)
    (out * dout.double()).sum().backward()
    return {
        "conv3d.x": x,
        "conv3d.weight": weight,
        "conv3d.bias": bias,
        "conv3d.dout": dout,
        "conv3d.out": out.detach(),
        "conv3d.dx": x64.grad,
        "conv3d.dweight": w64.grad,
        "conv3d.dbias": b64.grad,
    }


def gn_case(name, relu, gen):
    x = torch.randn(2, 8, 5, 7, generator=gen)
    gamma = torch.randn(8, generator=gen)
    beta = torch.randn(8, generator=gen)
    dout = torch.randn(2, 8, 5, 7, generator=gen)
    x64 = x.double().requires_grad_()
    g64 = gamma.double().requires_grad_()
    b64 = beta.double().requires_grad_()
    out = F.group_norm(x64, 2, g64, b64, eps=1e-5)
    if relu:
        out = torch.relu(out)
    (out * dout.double()).sum().backward()
    return {
        f"{name}.x": x,
        f"{name}.gamma": gamma,
        f"{name}.beta": beta,
        f"{name}.dout": dout,
        f"{name}.out": out.detach(),
        f"{name}.dx": x64.grad,
        f"{name}.dgamma": g64.grad,
        f"{name}.dbeta": b64.grad,
    }


def lstm_case(gen):
    gates = torch.randn(2, 12, 5, 7, generator=gen) * 2.0
    c = torch.randn(2, 3, 5, 7, generator=gen)
    dh = torch.randn(2, 3, 5, 7, generator=gen)
    dc = torch.randn(2, 3, 5, 7, generator=gen)
    g64 = gates.double().requires_grad_()
    c64 = c.double().requires_grad_()
    i, f, o, g = torch.split(g64, 3, dim=1)
    c_next = torch.sigmoid(f) * c64 + torch.sigmoid(i) * torch.tanh(g)
    h_next = torch.sigmoid(o) * torch.tanh(c_next)
    (h_next * dh.double() + c_next * dc.double()).sum().backward()
    return {
        "lstm.gates": gates,
        "lstm.c": c,
        "lstm.dh": dh,
        "lstm.dc": dc,
        "lstm.h_next": h_next.detach(),
        "lstm.c_next": c_next.detach(),
        "lstm.dgates": g64.grad,
        "lstm.dc_prev": c64.grad,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=pathlib.Path,
        default=pathlib.Path(__file__).parent / "data" / "kernels.safetensors",
    )
    a = ap.parse_args()
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(20261217)
    tensors = {}
    for i, case in enumerate(CONV_CASES):
        tensors.update(conv_case(i, *case, gen))
    tensors.update(grid_case(gen))
    tensors.update(lstm_case(gen))
    tensors.update(conv3d_case(gen))
    tensors.update(gn_case("gn", False, gen))
    tensors.update(gn_case("gn_relu", True, gen))
    tensors = {k: v.contiguous() for k, v in tensors.items()}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(a.out))
    print(f"wrote {len(tensors)} tensors to {a.out} ({a.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
