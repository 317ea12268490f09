//! Matching cost of one depth slice from the reference features and the warped source features.
//!
//! Sources are added one at a time ([`CostAccumulator`]), so that only one warped source map is
//! alive at once: at full resolution that is what bounds inference memory.

use crate::gate::GateNet;
use crate::kernels::SampleSource;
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

/// The gated term of one source view: `(1 + gate(sq))·sq` with `sq = (warped − ref)²`.
///
/// # Shapes
/// `reference [B, C, H, W]`, `warped [B, C, H, W]` → `[B, C, H, W]`
pub fn gated_term(gate: &GateNet, reference: Tensor<4>, warped: Tensor<4>) -> Tensor<4> {
    gated_term_of(gate, crate::kernels::sq_diff(warped, reference))
}

/// [`gated_term`] of the squared difference `sq`.
///
/// # Shapes
/// `sq [B, C, H, W]` → `[B, C, H, W]`
fn gated_term_of(gate: &GateNet, sq: Tensor<4>) -> Tensor<4> {
    let weight = gate.forward(sq.clone());
    crate::kernels::gate_scale(sq, weight)
}

/// Sums the per-source contributions of one slice.
pub struct CostAccumulator<'a> {
    mode: CostMode,
    gate: &'a GateNet,
    reference: Tensor<4>,
    sum: Option<Tensor<4>>,
    sum_sq: Option<Tensor<4>>,
    sources: usize,
}

fn add_to(acc: &mut Option<Tensor<4>>, x: Tensor<4>) {
    *acc = Some(match acc.take() {
        Some(a) => a + x,
        None => x,
    });
}

impl<'a> CostAccumulator<'a> {
    /// An empty sum for the reference features `[B, C, H, W]`.
    pub fn new(mode: CostMode, gate: &'a GateNet, reference: Tensor<4>) -> Self {
        Self {
            mode,
            gate,
            reference,
            sum: None,
            sum_sq: None,
            sources: 0,
        }
    }

    /// Adds one warped source view.
    ///
    /// # Shapes
    /// `warped [B, C, H, W]`
    pub fn add(&mut self, warped: Tensor<4>) {
        self.sources += 1;
        match self.mode {
            CostMode::Gated => {
                let term = gated_term(self.gate, self.reference.clone(), warped);
                add_to(&mut self.sum, term);
            }
            CostMode::Variance => {
                add_to(&mut self.sum_sq, warped.clone() * warped.clone());
                add_to(&mut self.sum, warped);
            }
        }
    }

    /// Adds one source view sampled at `grid`: as [`add`](Self::add) of `source.sample(grid)`,
    /// but for the gated cost the samples' squared difference from the reference comes out of
    /// the sampling pass itself ([`SampleSource::sample_sq_diff`]).
    ///
    /// # Shapes
    /// `grid [B, H, W, 2]`
    pub fn add_sampled(&mut self, source: &SampleSource, grid: Tensor<4>) {
        match self.mode {
            CostMode::Gated => {
                self.sources += 1;
                let sq = source.sample_sq_diff(grid, self.reference.clone());
                add_to(&mut self.sum, gated_term_of(self.gate, sq));
            }
            CostMode::Variance => self.add(source.sample(grid)),
        }
    }

    /// The cost: gated mean over sources, or the variance over the reference and sources.
    /// With no source added, a zero cost.
    ///
    /// # Shapes
    /// → `[B, C, H, W]`
    pub fn finish(self) -> Tensor<4> {
        let reference = self.reference;
        let Some(sum) = self.sum else {
            return reference.zeros_like();
        };
        match self.mode {
            CostMode::Gated => sum.div_scalar(self.sources as f64),
            CostMode::Variance => {
                let views = (self.sources + 1) as f64;
                let sum_sq = match self.sum_sq {
                    Some(s) => s + reference.clone() * reference.clone(),
                    None => reference.clone() * reference.clone(),
                };
                let mean = (sum + reference).div_scalar(views);
                sum_sq.div_scalar(views) - mean.clone() * mean
            }
        }
    }
}

/// The cost of `mode` over a stack of warped sources, through [`CostAccumulator`] (the
/// model's own code, one source at a time): for tests and tools that hold all sources at once.
///
/// # Shapes
/// `reference [B, C, H, W]`, `warped [B, S, C, H, W]` → `[B, C, H, W]`
pub fn cost_of_stack(
    mode: CostMode,
    gate: &GateNet,
    reference: Tensor<4>,
    warped: Tensor<5>,
) -> Tensor<4> {
    let [b, s, c, h, w] = warped.dims();
    let mut acc = CostAccumulator::new(mode, gate, reference);
    for i in 0..s {
        acc.add(warped.clone().narrow(1, i, 1).reshape([b, c, h, w]));
    }
    acc.finish()
}
