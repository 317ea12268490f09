//! HU-LSTM: five ConvLSTM cells in a U (H, H/2, H/4, H/2, H) regularising the cost slice by slice.

use crate::convlstm::ConvLstmCell;
use crate::layers::{DeconvGnRelu, conv2d};
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};

/// `(input channels, state channels, downscale)` of the five cells.
pub const CELL_DIMS: [(usize, usize, usize); 5] = [
    (32, 16, 1),
    (16, 16, 2),
    (16, 16, 4),
    (32, 16, 2),
    (32, 8, 1),
];

/// Channels of the last cell's state `h4`, the input of the offset head.
pub const H4_CHANNELS: usize = 8;

/// D²HC's `UNetConvLSTM` with `input_dim [32, 16, 16, 32, 32]`, `hidden_dim [16, 16, 16, 16, 8]`.
#[derive(Module, Debug)]
pub struct HuLstm {
    pub cell_list: Vec<ConvLstmCell>,
    pub deconv_0: DeconvGnRelu,
    pub deconv_1: DeconvGnRelu,
    pub conv_0: Conv2d,
}

/// The `(h, c)` of the five cells, carried from slice to slice.
#[derive(Debug, Clone)]
pub struct HuLstmState {
    pub h: Vec<Tensor<4>>,
    pub c: Vec<Tensor<4>>,
}

impl HuLstmState {
    /// Zero states sized from the input (the regulariser is size-agnostic).
    ///
    /// `height` and `width` must be multiples of 4 (checked by the callers that take images).
    ///
    /// # Shapes
    /// cell k: `h, c [batch, C_k, height / s_k, width / s_k]` with `(C_k, s_k)` from [`CELL_DIMS`]
    pub fn zeros(batch: usize, height: usize, width: usize, device: &Device) -> Self {
        let make = || {
            CELL_DIMS
                .iter()
                .map(|&(_, ch, s)| Tensor::zeros([batch, ch, height / s, width / s], device))
                .collect::<Vec<_>>()
        };
        Self {
            h: make(),
            c: make(),
        }
    }
}

impl HuLstm {
    pub fn new(device: &Device) -> Self {
        Self {
            cell_list: CELL_DIMS
                .iter()
                .map(|&(i, h, _)| ConvLstmCell::new(i, h, device))
                .collect(),
            deconv_0: DeconvGnRelu::new(16, 16, device),
            deconv_1: DeconvGnRelu::new(16, 16, device),
            conv_0: conv2d(H4_CHANNELS, 1, 3, 1, device),
        }
    }

    /// Cell `k` on the input `cat(xs, 1)`.
    fn cell(&self, k: usize, xs: Vec<Tensor<4>>, state: &mut HuLstmState) -> Tensor<4> {
        // `c` moved out of the state (`h` left in its place until `c'` comes), so that at
        // inference the step can write `c'` over it where no one else holds it.
        let h = state.h[k].clone();
        let c = std::mem::replace(&mut state.c[k], h.clone());
        let (h, c) = self.cell_list[k].forward_parts(xs, h, c);
        state.h[k] = h.clone();
        state.c[k] = c;
        h
    }

    /// One depth slice: regularise `x = −cost_d` and update the states.
    ///
    /// # Shapes
    /// `x [B, 32, H, W]` → `(logit [B, 1, H, W], h4 [B, 8, H, W])`
    pub fn step(&self, x: Tensor<4>, state: &mut HuLstmState) -> (Tensor<4>, Tensor<4>) {
        let pool = crate::kernels::max_pool2x2;
        let h0 = self.cell(0, vec![x], state);
        let h1 = self.cell(1, vec![pool(h0.clone())], state);
        let h2 = self.cell(2, vec![pool(h1.clone())], state);
        let h3 = self.cell(3, vec![self.deconv_0.forward(h2), h1], state);
        let h4 = self.cell(4, vec![self.deconv_1.forward(h3), h0], state);
        (crate::kernels::conv2d(&self.conv_0, h4.clone()), h4)
    }
}
