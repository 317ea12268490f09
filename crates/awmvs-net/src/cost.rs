//! Matching cost of one depth slice from the reference features and the warped source features.

use crate::gate::GateNet;
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// How per-view matching costs are aggregated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CostMode {
    /// D²HC: `Σ_i (1 + w_i)·(warped_i − ref)² / (V − 1)` with a learned gate `w_i`.
    #[default]
    Gated,
    /// MVSNet: the variance of the features over all views (no gate).
    Variance,
}

/// The gated cost: squared differences weighted by `1 + gate`, averaged over source views.
///
/// All `B·S` gate evaluations run as one batch.
///
/// # Shapes
/// `reference [B, C, H, W]`, `warped [B, S, C, H, W]` → `[B, C, H, W]`
pub fn gated_cost(gate: &GateNet, reference: Tensor<4>, warped: Tensor<5>) -> Tensor<4> {
    let [b, s, c, h, w] = warped.dims();
    let diff = warped - reference.unsqueeze_dim::<5>(1);
    let sq = diff.clone() * diff;
    let weight = gate.forward(sq.clone().reshape([b * s, c, h, w]));
    let weighted = sq * weight.reshape([b, s, 1, h, w]).add_scalar(1.0);
    weighted
        .sum_dim(1)
        .div_scalar(s as f64)
        .reshape([b, c, h, w])
}

/// The variance cost `mean_v(f²) − mean_v(f)²` over the reference and all warped sources.
///
/// # Shapes
/// `reference [B, C, H, W]`, `warped [B, S, C, H, W]` → `[B, C, H, W]`
pub fn variance_cost(reference: Tensor<4>, warped: Tensor<5>) -> Tensor<4> {
    let [b, s, c, h, w] = warped.dims();
    let views = (s + 1) as f64;
    let sum = warped.clone().sum_dim(1).reshape([b, c, h, w]) + reference.clone();
    let sum_sq =
        (warped.clone() * warped).sum_dim(1).reshape([b, c, h, w]) + reference.clone() * reference;
    let mean = sum.div_scalar(views);
    sum_sq.div_scalar(views) - mean.clone() * mean
}
