//! The gate network of the gated cost: a per-pixel weight in (0, 1) for each source view.

use crate::layers::{ConvGnRelu, conv2d, group_norm};
use burn::module::Module;
use burn::nn::GroupNorm;
use burn::nn::conv::Conv2d;
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};

/// D²HC's `ResnetBlockGn` with 1x1 convs: `relu(stem(x) + x)`.
///
/// PyTorch keys: `stem.0.*` (convgnrelu) → `stem0`, `stem.1` → `stem1`, `stem.2` → `stem2`.
#[derive(Module, Debug)]
pub struct ResBlockGn {
    pub stem0: ConvGnRelu,
    pub stem1: Conv2d,
    pub stem2: GroupNorm,
}

impl ResBlockGn {
    pub fn new(channels: usize, device: &Device) -> Self {
        Self {
            stem0: ConvGnRelu::new(channels, channels, 1, 1, device),
            stem1: conv2d(channels, channels, 1, 1, device),
            stem2: group_norm(channels, device),
        }
    }

    /// # Shapes
    /// `[N, C, H, W] → [N, C, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let s = crate::kernels::group_norm(
            &self.stem2,
            crate::kernels::conv2d(&self.stem1, self.stem0.forward(x.clone())),
            false,
        );
        relu(s + x)
    }
}

/// `sigmoid(conv1x1(res(convgnrelu3x3(sq))))`, D²HC's `gatenet(gn=True, 32)`.
///
/// PyTorch keys: `gatenet.0` → `conv0`, `gatenet.1` → `res`, `gatenet.2` → `out`.
#[derive(Module, Debug)]
pub struct GateNet {
    pub conv0: ConvGnRelu,
    pub res: ResBlockGn,
    pub out: Conv2d,
}

impl GateNet {
    pub fn new(in_channels: usize, device: &Device) -> Self {
        Self {
            conv0: ConvGnRelu::new(in_channels, 4, 3, 1, device),
            res: ResBlockGn::new(4, device),
            out: conv2d(4, 1, 1, 1, device),
        }
    }

    /// Weight of a squared feature difference.
    ///
    /// # Shapes
    /// `[N, 32, H, W] → [N, 1, H, W]`, values in (0, 1)
    pub fn forward(&self, sq: Tensor<4>) -> Tensor<4> {
        sigmoid(crate::kernels::conv2d(
            &self.out,
            self.res.forward(self.conv0.forward(sq)),
        ))
    }
}
