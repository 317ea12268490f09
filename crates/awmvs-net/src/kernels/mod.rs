//! Our own CPU kernels for the ops that dominate the network on burn's flex backend (the
//! profile in docs/performance.md): 2-D convolution and bilinear grid sampling, forward and
//! backward, plugged into burn as a backend extension on `Flex` and `Autodiff<Flex>`.
//!
//! The network calls [`conv2d`] and [`grid_sample_bilinear_zeros`]; on a flex device (with or
//! without autodiff, any checkpointing strategy) these run the kernels of [`conv2d`](mod@conv2d)
//! and [`grid_sample`](mod@grid_sample) and register hand-written backward steps, on any other
//! device (wgpu, cuda) or an unsupported geometry they run burn's own op. Same numbers either
//! way (tests against burn's op and the PyTorch golden files, 1e-4 relative).

pub mod conv2d;
mod extension;
pub mod grid_sample;

use burn::backend::Dispatch;
use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{DType, Device, Tensor};
pub use conv2d::Conv2dGeometry;
use extension::AwmvsKernels;
pub use grid_sample::GridSampleGeometry;

/// Whether tensors on `device` run on flex (the CPU backend), with or without autodiff.
pub fn is_flex(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// `conv.forward(x)` through our kernel where it applies (flex, f32, stride 1, one group, bias,
/// explicit symmetric padding), burn's op otherwise.
///
/// # Shapes
/// `x [N, C_in, H, W]` → `[N, C_out, H_out, W_out]`
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    match conv_geometry(conv, &x) {
        Some(g) => {
            let bias = conv.bias.as_ref().map(Param::val);
            let Some(bias) = bias else {
                return conv.forward(x);
            };
            Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_conv2d(
                x.into_dispatch(),
                conv.weight.val().into_dispatch(),
                bias.into_dispatch(),
                g.dilation[0],
                g.dilation[1],
                g.padding[0],
                g.padding[1],
            ))
        }
        None => conv.forward(x),
    }
}

/// The geometry of `conv` on `x` when our kernel handles it.
fn conv_geometry(conv: &Conv2d, x: &Tensor<4>) -> Option<Conv2dGeometry> {
    if !is_flex(&x.device()) || x.dtype() != DType::F32 || conv.bias.is_none() {
        return None;
    }
    if conv.stride != [1, 1] || conv.groups != 1 {
        return None;
    }
    let PaddingConfig2d::Explicit(top, left, bottom, right) = conv.padding.clone() else {
        return None;
    };
    if top != bottom || left != right {
        return None;
    }
    let [batch, c_in, height, width] = x.dims();
    let [c_out, c_in_w, kh, kw] = conv.weight.dims();
    if c_in_w != c_in {
        return None;
    }
    let g = Conv2dGeometry {
        batch,
        c_in,
        c_out,
        height,
        width,
        kh,
        kw,
        dilation: conv.dilation,
        padding: [top, left],
    };
    g.supported().then_some(g)
}

/// `grid_sample_2d` with bilinear taps, zeros outside and `align_corners = true`, through our
/// kernel on flex (f32), burn's op otherwise.
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
pub fn grid_sample_bilinear_zeros(src: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    let [n, _, h_in, w_in] = src.dims();
    let [n_grid, _, _, two] = grid.dims();
    let ours = is_flex(&src.device())
        && src.dtype() == DType::F32
        && grid.dtype() == DType::F32
        && n == n_grid
        && two == 2
        && h_in > 0
        && w_in > 0;
    if ours {
        return Tensor::from_dispatch(<Dispatch as AwmvsKernels>::awmvs_grid_sample(
            src.into_dispatch(),
            grid.into_dispatch(),
        ));
    }
    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Zeros)
        .with_align_corners(true);
    src.grid_sample_2d(grid, options)
}
