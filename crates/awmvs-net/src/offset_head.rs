//! The paper's offset head: two 3-D conv blocks on the stacked `h4` states, bounded by a tanh.
//!
//! No normalisation on purpose: a norm over D would make the offset of slice d depend on all
//! slices and break streaming inference.

use crate::hu_lstm::H4_CHANNELS;
use burn::module::Module;
use burn::nn::PaddingConfig3d;
use burn::nn::conv::{Conv3d, Conv3dConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// The range the bounded offset lives in, in units of the local hypothesis spacing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OffsetRange {
    /// `[−½, ½]`: the CE label is the nearest plane, so the truth is within half a spacing.
    #[default]
    SymmetricHalf,
    /// `[0, 1]`, as CDN (the offset only moves towards the next plane).
    ZeroToOne,
}

impl OffsetRange {
    /// `(lo, hi)` in spacing units.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            OffsetRange::SymmetricHalf => (-0.5, 0.5),
            OffsetRange::ZeroToOne => (0.0, 1.0),
        }
    }
}

/// Maps a raw head output to `lo + (hi − lo)·(tanh(raw) + 1)/2`, in spacing units.
///
/// Computed as `lo + (hi − lo)·σ(2·raw)`, the same function in fewer, faster ops.
///
/// # Shapes
/// any shape → the same shape
pub fn bound_offset<const D: usize>(raw: Tensor<D>, range: OffsetRange) -> Tensor<D> {
    let (lo, hi) = range.bounds();
    sigmoid(raw.mul_scalar(2.0))
        .mul_scalar(hi - lo)
        .add_scalar(lo)
}

/// `conv1(relu(conv0(s)))`, both Conv3d 3x3x3 with zero padding 1.
#[derive(Module, Debug)]
pub struct OffsetHead {
    pub conv0: Conv3d,
    pub conv1: Conv3d,
}

fn conv3x3x3(c_in: usize, c_out: usize, device: &Device) -> Conv3d {
    Conv3dConfig::new([c_in, c_out], [3, 3, 3])
        .with_padding(PaddingConfig3d::Explicit(1, 1, 1))
        .init(device)
}

impl OffsetHead {
    pub fn new(device: &Device) -> Self {
        Self {
            conv0: conv3x3x3(H4_CHANNELS, H4_CHANNELS, device),
            conv1: conv3x3x3(H4_CHANNELS, 1, device),
        }
    }

    /// Raw (unbounded) offsets of all slices of a stacked volume, through [`OffsetRing`]
    /// (the one code path of both forward modes).
    ///
    /// # Shapes
    /// `states [B, 8, D, H, W] → raw [B, D, H, W]`
    pub fn forward(&self, states: Tensor<5>) -> Tensor<4> {
        let num_d = states.dims()[2];
        let mut ring = OffsetRing::default();
        let raws: Vec<Tensor<3>> = (0..num_d + 2)
            .filter_map(|d| {
                let h4 = (d < num_d).then(|| states.clone().narrow(2, d, 1).squeeze_dim(2));
                ring.push(self, h4)
            })
            .collect();
        Tensor::stack(raws, 1)
    }

    /// First block on one window of `h4` slices `d−1, d, d+1` (zeros outside `[0, D)`).
    ///
    /// # Shapes
    /// three `[B, 8, H, W]` → `relu(conv0)` at slice d, `[B, 8, H, W]`
    pub fn stream_conv0(&self, prev: Tensor<4>, cur: Tensor<4>, next: Tensor<4>) -> Tensor<4> {
        relu(crate::kernels::conv3d_middle_slice_of(
            &self.conv0,
            prev,
            cur,
            next,
        ))
    }

    /// Second block on three first-block outputs `d−1, d, d+1` (zeros outside `[0, D)`).
    ///
    /// # Shapes
    /// three `[B, 8, H, W]` → raw offset of slice d, `[B, H, W]`
    pub fn stream_conv1(&self, prev: Tensor<4>, cur: Tensor<4>, next: Tensor<4>) -> Tensor<3> {
        crate::kernels::conv3d_middle_slice_of(&self.conv1, prev, cur, next).squeeze_dim(1)
    }
}

/// The offset head over a stream of `h4` slices, one at a time, in `O(B·H·W)` memory: the raw
/// offset of slice `d` needs `relu(conv0)` at `d − 1, d, d + 1`, which needs `h4` at
/// `d − 2 … d + 2`, so the ring keeps `h4` at `d − 2, d − 1` and `relu(conv0)` at `d − 3, d − 2`
/// (relative to the arriving slice `d`). A slice outside `[0, D)` is zeros (the 3-D conv's zero
/// padding). Push the `D` slices, then two `None`s to flush the last two offsets.
#[derive(Debug, Default)]
pub struct OffsetRing {
    /// `[B, 8, H, W]` zeros, from the first slice's shape.
    zeros: Option<Tensor<4>>,
    h_m2: Option<Tensor<4>>,
    h_m1: Option<Tensor<4>>,
    r_m3: Option<Tensor<4>>,
    r_m2: Option<Tensor<4>>,
}

impl OffsetRing {
    /// Takes `h4` of the next slice `d` (`None` past the last one) and returns the raw offset of
    /// slice `d − 2` once it is complete (none for the first two pushes).
    ///
    /// # Shapes
    /// `h4 [B, 8, H, W]` → raw offset `[B, H, W]`
    pub fn push(&mut self, head: &OffsetHead, h4: Option<Tensor<4>>) -> Option<Tensor<3>> {
        if self.zeros.is_none() {
            self.zeros = h4.as_ref().map(Tensor::zeros_like);
        }
        let zeros = self.zeros.clone()?;
        let or_zero = |t: &Option<Tensor<4>>| t.clone().unwrap_or_else(|| zeros.clone());
        // relu(conv0) at d − 1 exists when slice d − 1 does.
        let r_m1 = self
            .h_m1
            .as_ref()
            .map(|h_m1| head.stream_conv0(or_zero(&self.h_m2), h_m1.clone(), or_zero(&h4)));
        // The raw offset at d − 2 exists when slice d − 2 does.
        let raw = self
            .r_m2
            .as_ref()
            .map(|r_m2| head.stream_conv1(or_zero(&self.r_m3), r_m2.clone(), or_zero(&r_m1)));
        self.h_m2 = std::mem::replace(&mut self.h_m1, h4);
        self.r_m3 = std::mem::replace(&mut self.r_m2, r_m1);
        raw
    }
}
