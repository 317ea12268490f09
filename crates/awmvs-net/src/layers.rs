//! Small building blocks shared by several network blocks (D²HC's `convgnrelu`, `deConvGnReLU`).

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor};

/// GroupNorm with D²HC's group count `max(1, C/8)`, eps 1e-5, affine.
pub fn group_norm(channels: usize, device: &Device) -> GroupNorm {
    GroupNormConfig::new((channels / 8).max(1), channels)
        .with_epsilon(1e-5)
        .init(device)
}

/// A `k`x`k` convolution with "same" padding `d·(k−1)/2` and bias.
pub fn conv2d(c_in: usize, c_out: usize, k: usize, dilation: usize, device: &Device) -> Conv2d {
    let p = dilation * (k - 1) / 2;
    Conv2dConfig::new([c_in, c_out], [k, k])
        .with_dilation([dilation, dilation])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .init(device)
}

/// `Conv2d → GroupNorm → ReLU` (PyTorch keys `<name>.0.*`, `<name>.1.*`).
#[derive(Module, Debug)]
pub struct ConvGnRelu {
    pub conv: Conv2d,
    pub gn: GroupNorm,
}

impl ConvGnRelu {
    /// A `k`x`k` conv with dilation `d` and same-size output, then GN and ReLU.
    pub fn new(c_in: usize, c_out: usize, k: usize, dilation: usize, device: &Device) -> Self {
        Self {
            conv: conv2d(c_in, c_out, k, dilation, device),
            gn: group_norm(c_out, device),
        }
    }

    /// # Shapes
    /// `[N, C_in, H, W] → [N, C_out, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        crate::kernels::group_norm(&self.gn, crate::kernels::conv2d(&self.conv, x), true)
    }
}

/// `ConvTranspose2d(k3, s2, p1, output_padding 1) → GroupNorm → ReLU`: exact 2x upsampling.
#[derive(Module, Debug)]
pub struct DeconvGnRelu {
    pub conv: ConvTranspose2d,
    pub gn: GroupNorm,
}

impl DeconvGnRelu {
    pub fn new(c_in: usize, c_out: usize, device: &Device) -> Self {
        Self {
            conv: ConvTranspose2dConfig::new([c_in, c_out], [3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1])
                .with_padding_out([1, 1])
                .init(device),
            gn: group_norm(c_out, device),
        }
    }

    /// # Shapes
    /// `[N, C_in, H, W] → [N, C_out, 2H, 2W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        crate::kernels::group_norm(
            &self.gn,
            crate::kernels::conv_transpose2d_x2(&self.conv, x),
            true,
        )
    }
}
