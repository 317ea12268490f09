//! The full network and its two forward modes over one set of weights:
//! training (full probability and offset volumes, differentiable) and streaming inference
//! (one pass over the slices, online softmax, memory independent of D; see [`crate::streaming`]).

use crate::NetError;
use crate::batch::{BatchDims, MvsBatch};
use crate::cost::{CostAccumulator, CostMode};
use crate::drenet::{DreNet, FEATURE_CHANNELS};
use crate::feature_cache::FeatureCache;
use crate::gate::GateNet;
use crate::hu_lstm::{HuLstm, HuLstmState};
use crate::offset_head::{OffsetHead, OffsetRange, bound_offset};
use crate::streaming::Streaming;
use crate::warp::WarpGeometry;
use awmvs_core::{Camera, DepthSampling};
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

/// Depth maps from streaming inference.
#[derive(Debug, Clone)]
pub struct InferOutput {
    /// `[B, H, W]` depth at the mode plus its offset.
    pub depth: Tensor<3>,
    /// `[B, H, W]` probability of the mode.
    pub confidence: Tensor<3>,
    /// `[B, H, W]` soft-argmin expectation.
    pub expectation: Tensor<3>,
}

/// Per-sample state shared by all slices: features and warp coefficients, computed once.
pub(crate) struct Sweep {
    pub(crate) dims: BatchDims,
    /// `[B, 32, H, W]`
    reference: Tensor<4>,
    /// One `[B, 32, H, W]` map per source view.
    sources: Vec<Tensor<4>>,
    /// One geometry (B pairs: each item's reference and that source) per source view.
    geometry: Vec<WarpGeometry>,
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

    /// Features and warp geometry of a batch.
    ///
    /// `per_view` runs DRENet one view at a time (lower peak memory at inference); otherwise
    /// all `B·V` images go through in one call.
    pub(crate) fn prepare(&self, batch: &MvsBatch, per_view: bool) -> Result<Sweep, NetError> {
        self.prepare_cached(batch, per_view, None)
    }

    /// [`prepare`](Self::prepare), taking each view's features from `cache` when it has them
    /// (per view only; the cache returns exactly what DRENet computed).
    pub(crate) fn prepare_cached(
        &self,
        batch: &MvsBatch,
        per_view: bool,
        mut cache: Option<&mut FeatureCache>,
    ) -> Result<Sweep, NetError> {
        let dims = batch.dims()?;
        let BatchDims {
            batch: b,
            views: v,
            height: h,
            width: w,
            ..
        } = dims;
        let c = FEATURE_CHANNELS;
        let device = batch.images.device();
        let view =
            |t: &Tensor<5>, i: usize, ch: usize| t.clone().narrow(1, i, 1).reshape([b, ch, h, w]);
        let mut feats: Vec<Tensor<4>> = if per_view {
            (0..v)
                .map(|i| {
                    let image = view(&batch.images, i, 3);
                    match cache.as_deref_mut() {
                        Some(c) => c.get_or_compute(image, |x| self.feature.forward(x)),
                        None => self.feature.forward(image),
                    }
                })
                .collect()
        } else {
            let all = self
                .feature
                .forward(batch.images.clone().reshape([b * v, 3, h, w]))
                .reshape([b, v, c, h, w]);
            (0..v).map(|i| view(&all, i, c)).collect()
        };
        let sources = feats.split_off(1);
        let reference = feats.swap_remove(0);
        let geometry = (1..v)
            .map(|i| {
                let pairs: Vec<(&Camera, &Camera)> = batch
                    .cameras
                    .iter()
                    .map(|cams| (&cams[0], &cams[i]))
                    .collect();
                WarpGeometry::new(&pairs, h, w, &device)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Sweep {
            dims,
            reference,
            sources,
            geometry,
        })
    }

    /// The cost of slice `d` (before negation), adding one source view at a time.
    ///
    /// # Shapes
    /// `depths [B, D]` → `[B, 32, H, W]`
    pub(crate) fn slice_cost(&self, sweep: &Sweep, depths: &Tensor<2>, d: usize) -> Tensor<4> {
        let depth = depths.clone().narrow(1, d, 1).reshape([sweep.dims.batch]);
        let mut acc =
            CostAccumulator::new(self.config.cost, &self.gatenet, sweep.reference.clone());
        for (src, geometry) in sweep.sources.iter().zip(&sweep.geometry) {
            acc.add(geometry.warp(src.clone(), depth.clone()));
        }
        acc.finish()
    }

    /// Training mode: logits, probabilities and offsets of all slices, with the tape kept over D.
    ///
    /// Run it on an autodiff device to train; `Device::flex().autodiff().gradient_checkpointing()`
    /// makes burn recompute memory-bound activations in the backward pass instead of keeping them.
    ///
    /// # Shapes
    /// see [`TrainOutput`]; `B, D, H, W` from the batch
    pub fn forward_train(&self, batch: &MvsBatch) -> Result<TrainOutput, NetError> {
        let sweep = self.prepare(batch, false)?;
        let BatchDims {
            batch: b,
            depths: num_d,
            height: h,
            width: w,
            ..
        } = sweep.dims;
        let device = batch.images.device();
        let mut state = HuLstmState::zeros(b, h, w, &device);
        let mut logits = Vec::with_capacity(num_d);
        let mut states = Vec::with_capacity(num_d);
        for d in 0..num_d {
            let cost = self.slice_cost(&sweep, &batch.hypotheses.depths, d);
            let (logit, h4) = self.cost_regularization.step(cost.neg(), &mut state);
            logits.push(logit);
            if self.config.use_offset {
                states.push(h4);
            }
        }
        let logits = Tensor::cat(logits, 1);
        let prob = softmax(logits.clone(), 1);
        let offset_units = if self.config.use_offset {
            let raw = self.offset_head.forward(Tensor::stack(states, 2));
            bound_offset(raw, self.config.offset_range)
        } else {
            Tensor::zeros([b, num_d, h, w], &device)
        };
        let depths = batch.hypotheses.depths.clone();
        let spacing = batch.hypotheses.spacing.clone();
        let depth_vol = depths.clone().reshape([b, num_d, 1, 1]);
        let refined =
            offset_units.clone() * spacing.clone().reshape([b, num_d, 1, 1]) + depth_vol.clone();
        let mode = prob.clone().argmax(1);
        let depth = refined.gather(1, mode.clone()).reshape([b, h, w]);
        let confidence = prob.clone().gather(1, mode).reshape([b, h, w]);
        let expectation = (prob.clone() * depth_vol).sum_dim(1).reshape([b, h, w]);
        Ok(TrainOutput {
            logits,
            prob,
            offset_units,
            depths,
            spacing,
            depth,
            confidence,
            expectation,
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
        Streaming::new(self, batch, None)
    }

    /// [`streaming`](Self::streaming) with each view's DRENet features taken from `cache` when
    /// it holds them (and kept there otherwise): the same numbers, computed once per view of a
    /// scene instead of once per reference that uses it.
    pub fn streaming_cached<'a>(
        &'a self,
        batch: &'a MvsBatch,
        cache: &mut FeatureCache,
    ) -> Result<Streaming<'a>, NetError> {
        Streaming::new(self, batch, Some(cache))
    }
}
