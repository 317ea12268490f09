//! A convolutional LSTM cell (no normalisation), D²HC's `ConvLSTMCell`.

use crate::layers::conv2d;
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor};

/// One 3x3 conv computes all four gates at once (i, f, o, g in that order), the fastest layout.
#[derive(Module, Debug)]
pub struct ConvLstmCell {
    pub conv: Conv2d,
}

impl ConvLstmCell {
    /// A cell reading `input_dim` channels with `hidden_dim` state channels.
    pub fn new(input_dim: usize, hidden_dim: usize, device: &Device) -> Self {
        Self {
            conv: conv2d(input_dim + hidden_dim, 4 * hidden_dim, 3, 1, device),
        }
    }

    /// Number of state channels.
    pub fn hidden_dim(&self) -> usize {
        self.conv.weight.dims()[0] / 4
    }

    /// One recurrence step: `c' = σ(f)·c + σ(i)·tanh(g)`, `h' = σ(o)·tanh(c')`.
    ///
    /// # Shapes
    /// `x [N, C_in, H, W]`, `h, c [N, C_h, H, W]` → `(h', c')`, both `[N, C_h, H, W]`
    pub fn forward(&self, x: Tensor<4>, h: Tensor<4>, c: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        self.forward_parts(vec![x], h, c)
    }

    /// [`forward`](Self::forward) with the input given as channel blocks `x = cat(xs, 1)`: at
    /// inference neither `cat([..xs, h], 1)` nor the gates are written out where our kernel
    /// can ([`crate::kernels::conv_lstm_cat`]).
    ///
    /// # Shapes
    /// `xs[p] [N, C_p, H, W]` with `Σ C_p = C_in`, `h, c [N, C_h, H, W]` → `(h', c')`
    pub fn forward_parts(
        &self,
        mut xs: Vec<Tensor<4>>,
        h: Tensor<4>,
        c: Tensor<4>,
    ) -> (Tensor<4>, Tensor<4>) {
        xs.push(h);
        crate::kernels::conv_lstm_cat(&self.conv, xs, c)
    }
}
