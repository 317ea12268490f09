//! DRENet, D²HC-RMVSNet's feature net: dilated 3x3 convs at full resolution (no downsampling).

use crate::layers::{ConvGnRelu, conv2d};
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};

/// Number of feature channels DRENet produces.
pub const FEATURE_CHANNELS: usize = 32;

/// Three dilated branches (d1, d3, d4) from a shared stem, fused by a plain conv.
///
/// Field names follow D²HC's `FeatNet` (PyTorch keys `feature.conv0_0.0.weight`, ...).
#[derive(Module, Debug)]
pub struct DreNet {
    pub conv0_0: ConvGnRelu,
    pub conv0_1: ConvGnRelu,
    pub conv0_2: ConvGnRelu,
    pub conv0_3: ConvGnRelu,
    pub conv1_1: ConvGnRelu,
    pub conv1_2: ConvGnRelu,
    pub conv2_1: ConvGnRelu,
    pub conv2_2: ConvGnRelu,
    pub conv: Conv2d,
}

impl DreNet {
    pub fn new(device: &Device) -> Self {
        Self {
            conv0_0: ConvGnRelu::new(3, 16, 3, 1, device),
            conv0_1: ConvGnRelu::new(16, 32, 3, 1, device),
            conv0_2: ConvGnRelu::new(32, 32, 3, 2, device),
            conv0_3: ConvGnRelu::new(32, 32, 3, 1, device),
            conv1_1: ConvGnRelu::new(32, 32, 3, 3, device),
            conv1_2: ConvGnRelu::new(32, 32, 3, 1, device),
            conv2_1: ConvGnRelu::new(32, 32, 3, 4, device),
            conv2_2: ConvGnRelu::new(32, 32, 3, 1, device),
            conv: conv2d(96, FEATURE_CHANNELS, 3, 1, device),
        }
    }

    /// Features of standardised images.
    ///
    /// # Shapes
    /// `[N, 3, H, W] → [N, 32, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self
            .conv0_2
            .forward(self.conv0_1.forward(self.conv0_0.forward(x)));
        let a = self.conv0_3.forward(x.clone());
        let b = self.conv1_2.forward(self.conv1_1.forward(x.clone()));
        let c = self.conv2_2.forward(self.conv2_1.forward(x));
        crate::kernels::conv2d_cat(&self.conv, vec![a, b, c])
    }
}
