//! The full network and its two forward modes over one set of weights:
//! training (full probability and offset volumes, differentiable) and streaming inference
//! (one pass over the slices, memory independent of D; see [`crate::streaming`]). Both run the
//! same slice loop, offset head and depth read-out ([`crate::sweep`]).

use crate::NetError;
use crate::batch::{BatchDims, MvsBatch};
use crate::cost::CostMode;
use crate::drenet::{DreNet, FEATURE_CHANNELS};
use crate::feature_cache::FeatureCache;
use crate::gate::GateNet;
use crate::hu_lstm::HuLstm;
use crate::offset_head::{OffsetHead, OffsetRange};
use crate::streaming::Streaming;
use crate::sweep::{InferOutput, Sweep, SweepLayers, SweepPass};
use awmvs_core::DepthSampling;
use burn::module::Module;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Network options. Defaults are the paper's (arXiv 2404.05181) on the D²HC backbone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Cost aggregation: `gated` (D²HC, default) or `variance` (MVSNet, no gate).
    pub cost: CostMode,
    /// Offset bound in spacing units: `symmetric_half` `[−½, ½]` (default: the class label is
    /// the nearest plane) or `zero_to_one` `[0, 1]` (CDN).
    pub offset_range: OffsetRange,
    /// Whether the final depth adds the offset at the mode. `false` gives the plain argmax plane
    /// (as D²HC) and skips the offset head in streaming inference.
    pub use_offset: bool,
    /// Number of depth hypotheses when training (paper: 192).
    pub num_hypotheses_train: usize,
    /// Number of depth hypotheses at test time (paper: 512).
    pub num_hypotheses_test: usize,
    /// How hypotheses are spread over the depth range: `uniform` (DTU) or `inverse_depth`.
    pub depth_sampling: DepthSampling,
    /// Also train on the reversed sweep order (D²HC does).
    pub train_reversed_sweep: bool,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            cost: CostMode::Gated,
            offset_range: OffsetRange::SymmetricHalf,
            use_offset: true,
            num_hypotheses_train: 192,
            num_hypotheses_test: 512,
            depth_sampling: DepthSampling::Uniform,
            train_reversed_sweep: true,
        }
    }
}

impl NetConfig {
    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), NetError> {
        if self.num_hypotheses_train < 2 || self.num_hypotheses_test < 2 {
            return Err(NetError::Config(format!(
                "num_hypotheses_train ({}) and num_hypotheses_test ({}) must be at least 2",
                self.num_hypotheses_train, self.num_hypotheses_test
            )));
        }
        Ok(())
    }
}

/// DRENet + gate + HU-LSTM (D²HC-RMVSNet) + the paper's offset head.
///
/// Field names are D²HC's state-dict prefixes (`feature`, `gatenet`, `cost_regularization`).
#[derive(Module, Debug)]
pub struct AwmvsNet {
    pub feature: DreNet,
    pub gatenet: GateNet,
    pub cost_regularization: HuLstm,
    pub offset_head: OffsetHead,
    #[module(skip)]
    pub config: NetConfig,
}

/// Everything the losses need, for all slices at once.
#[derive(Debug, Clone)]
pub struct TrainOutput {
    /// `[B, D, H, W]` regularised logits (`−cost` after the HU-LSTM), in sweep order.
    pub logits: Tensor<4>,
    /// `[B, D, H, W]` `softmax_D(logits)`.
    pub prob: Tensor<4>,
    /// `[B, D, H, W]` bounded offsets in units of the local spacing (zeros if `use_offset` is off).
    pub offset_units: Tensor<4>,
    /// `[B, D]` hypothesis depths.
    pub depths: Tensor<2>,
    /// `[B, D]` local spacing.
    pub spacing: Tensor<2>,
    /// `[B, H, W]` `d_m + u_m·s_m` at `m = argmax_D prob`.
    pub depth: Tensor<3>,
    /// `[B, H, W]` `prob` at the mode.
    pub confidence: Tensor<3>,
    /// `[B, H, W]` soft-argmin `Σ_d prob·d`.
    pub expectation: Tensor<3>,
}

impl AwmvsNet {
    /// A randomly initialised network (PyTorch's default init laws).
    pub fn new(config: NetConfig, device: &Device) -> Result<Self, NetError> {
        config.validate()?;
        Ok(Self {
            feature: DreNet::new(device),
            gatenet: GateNet::new(FEATURE_CHANNELS, device),
            cost_regularization: HuLstm::new(device),
            offset_head: OffsetHead::new(device),
            config,
        })
    }

    /// Parameters of the D²HC backbone (everything but the offset head): 198,706.
    pub fn backbone_params(&self) -> usize {
        self.feature.num_params()
            + self.gatenet.num_params()
            + self.cost_regularization.num_params()
    }

    /// The layers a [`SweepPass`] runs, with this network's options.
    fn layers(&self) -> SweepLayers<'_> {
        SweepLayers {
            gatenet: &self.gatenet,
            cost_regularization: &self.cost_regularization,
            cost: self.config.cost,
            offset: self
                .config
                .use_offset
                .then_some((&self.offset_head, self.config.offset_range)),
        }
    }

    /// Training mode: logits, probabilities and offsets of all slices, with the tape kept over D.
    ///
    /// Run it on an autodiff device to train; `Device::flex().autodiff().gradient_checkpointing()`
    /// makes burn recompute memory-bound activations in the backward pass instead of keeping them.
    ///
    /// # Shapes
    /// see [`TrainOutput`]; `B, D, H, W` from the batch
    pub fn forward_train(&self, batch: &MvsBatch) -> Result<TrainOutput, NetError> {
        let sweep = Sweep::prepare(&self.feature, batch, false, None)?;
        let BatchDims {
            batch: b,
            depths: num_d,
            height: h,
            width: w,
            ..
        } = sweep.dims;
        let mut pass = SweepPass::new(self.layers(), sweep, &batch.hypotheses);
        let mut logits = Vec::with_capacity(num_d);
        let mut units = Vec::with_capacity(num_d);
        while let Some(step) = pass.step() {
            logits.extend(step.logit);
            units.extend(step.offset_units);
        }
        let read = pass.finish()?;
        let logits = Tensor::stack(logits, 1);
        let prob = softmax(logits.clone(), 1);
        let offset_units = if units.is_empty() {
            Tensor::zeros([b, num_d, h, w], &batch.images.device())
        } else {
            Tensor::stack(units, 1)
        };
        Ok(TrainOutput {
            logits,
            prob,
            offset_units,
            depths: batch.hypotheses.depths.clone(),
            spacing: batch.hypotheses.spacing.clone(),
            depth: read.depth,
            confidence: read.confidence,
            expectation: read.expectation,
        })
    }

    /// Streaming inference: one pass over the slices with an online softmax.
    ///
    /// Peak memory is `O(B·H·W)` whatever D (see [`Streaming`]).
    ///
    /// # Shapes
    /// see [`InferOutput`]; `B, H, W` from the batch
    pub fn infer_streaming(&self, batch: &MvsBatch) -> Result<InferOutput, NetError> {
        self.streaming(batch)?.finish()
    }

    /// [`infer_streaming`](Self::infer_streaming) one slice at a time: features and warp
    /// geometry are computed here, each [`Streaming::step`] then runs one slice.
    pub fn streaming<'a>(&'a self, batch: &'a MvsBatch) -> Result<Streaming<'a>, NetError> {
        let sweep = Sweep::prepare(&self.feature, batch, true, None)?;
        Ok(Streaming::new(SweepPass::new(
            self.layers(),
            sweep,
            &batch.hypotheses,
        )))
    }

    /// [`streaming`](Self::streaming) with each view's DRENet features taken from `cache` when
    /// it holds them (and kept there otherwise): the same numbers, computed once per view of a
    /// scene instead of once per reference that uses it.
    pub fn streaming_cached<'a>(
        &'a self,
        batch: &'a MvsBatch,
        cache: &mut FeatureCache,
    ) -> Result<Streaming<'a>, NetError> {
        let sweep = Sweep::prepare(&self.feature, batch, true, Some(cache))?;
        Ok(Streaming::new(SweepPass::new(
            self.layers(),
            sweep,
            &batch.hypotheses,
        )))
    }
}
