//! The sweep over the depth slices, written once for both forward modes: the features and
//! warp geometry of a batch ([`Sweep`]), the cost and HU-LSTM step of each slice, the offset
//! head's rings ([`OffsetRing`]) and the read-out of the depth map ([`DepthReadout`]: an
//! online softmax over the slices giving the mode with its offset, its probability and the
//! expectation).
//!
//! [`SweepPass::step`] runs one slice. Training (`AwmvsNet::forward_train`) drives a pass to the
//! end and keeps every slice's logit and offset for the losses; streaming inference
//! ([`Streaming`](crate::streaming::Streaming)) drives the same pass one step at a time and keeps
//! only the read-out. So `tests/modes.rs`, which compares the two modes, guards one code path.

use crate::NetError;
use crate::batch::{BatchDims, HypothesisPlanes, MvsBatch};
use crate::cost::{CostAccumulator, CostMode};
use crate::drenet::{DreNet, FEATURE_CHANNELS};
use crate::feature_cache::FeatureCache;
use crate::gate::GateNet;
use crate::hu_lstm::{HuLstm, HuLstmState};
use crate::kernels::SampleSource;
use crate::offset_head::{OffsetHead, OffsetRange, OffsetRing, bound_offset};
use crate::warp::WarpGeometry;
use awmvs_core::Camera;
use burn::tensor::Tensor;

/// Depth maps read out of a pass over all slices.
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
    /// One `[B, 32, H, W]` map per source view, prepared for sampling at every slice.
    sources: Vec<SampleSource>,
    /// One geometry (B pairs: each item's reference and that source) per source view.
    geometry: Vec<WarpGeometry>,
}

impl Sweep {
    /// Features and warp geometry of a batch.
    ///
    /// `per_view` runs DRENet one view at a time (lower peak memory at inference), taking each
    /// view's features from `cache` when it has them (the cache returns exactly what DRENet
    /// computed); otherwise all `B·V` images go through in one call.
    pub(crate) fn prepare(
        feature: &DreNet,
        batch: &MvsBatch,
        per_view: bool,
        mut cache: Option<&mut FeatureCache>,
    ) -> Result<Self, NetError> {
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
                        Some(c) => c.get_or_compute(image, |x| feature.forward(x)),
                        None => feature.forward(image),
                    }
                })
                .collect()
        } else {
            let all = feature
                .forward(batch.images.clone().reshape([b * v, 3, h, w]))
                .reshape([b, v, c, h, w]);
            (0..v).map(|i| view(&all, i, c)).collect()
        };
        let sources = feats
            .split_off(1)
            .into_iter()
            .map(SampleSource::new)
            .collect();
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
        Ok(Self {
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
    fn slice_cost(
        &self,
        mode: CostMode,
        gatenet: &GateNet,
        depths: &Tensor<2>,
        d: usize,
    ) -> Tensor<4> {
        let depth = depths.clone().narrow(1, d, 1).reshape([self.dims.batch]);
        let mut acc = CostAccumulator::new(mode, gatenet, self.reference.clone());
        for (src, geometry) in self.sources.iter().zip(&self.geometry) {
            acc.add_sampled(src, geometry.grid(depth.clone()));
        }
        acc.finish()
    }
}

/// The read-out of the depth map as an online softmax over the slices, in any order of
/// arrival: the running max `M` of the logits, `S = Σ exp(l − M)`, `E = Σ exp(l − M)·d` and the
/// refined depth `d + u·s` of the best slice so far.
struct DepthReadout {
    max: Tensor<3>,
    sum: Tensor<3>,
    weighted_depth: Tensor<3>,
    best_depth: Tensor<3>,
}

impl DepthReadout {
    /// Starts from the first slice: `M = l`, `S = 1`, `E = d`.
    ///
    /// # Shapes
    /// `logit [B, H, W]`, `depth [B, 1, 1]`, `refined [B, H, W]` (`d + u·s`)
    fn new(logit: Tensor<3>, depth: Tensor<3>, refined: Tensor<3>) -> Self {
        let sum = logit.ones_like();
        let weighted_depth = sum.clone() * depth;
        Self {
            max: logit,
            sum,
            weighted_depth,
            best_depth: refined,
        }
    }

    /// Adds a slice: rescales when the max grows; the mode moves only on a strictly greater
    /// logit (ties keep the earlier slice, as `argmax`).
    ///
    /// # Shapes
    /// `logit [B, H, W]`, `depth [B, 1, 1]`, `refined [B, H, W]`
    fn update(&mut self, logit: Tensor<3>, depth: Tensor<3>, refined: Tensor<3>) {
        let better = logit.clone().greater(self.max.clone());
        let new_max = self.max.clone().max_pair(logit.clone());
        let rescale = (self.max.clone() - new_max.clone()).exp();
        let e = (logit - new_max.clone()).exp();
        self.sum = self.sum.clone() * rescale.clone() + e.clone();
        self.weighted_depth = self.weighted_depth.clone() * rescale + e * depth;
        self.best_depth = self.best_depth.clone().mask_where(better, refined);
        self.max = new_max;
    }

    /// `confidence = 1/S` (the mode has `l = M`), `expectation = E/S`.
    ///
    /// # Shapes
    /// → three `[B, H, W]`
    fn finish(self) -> InferOutput {
        InferOutput {
            depth: self.best_depth,
            confidence: self.sum.clone().recip(),
            expectation: self.weighted_depth / self.sum,
        }
    }
}

/// The layers a pass runs, borrowed from the network.
pub(crate) struct SweepLayers<'a> {
    pub(crate) gatenet: &'a GateNet,
    pub(crate) cost_regularization: &'a HuLstm,
    pub(crate) cost: CostMode,
    /// The offset head and the range its offsets are bounded to; `None` reads out the plain
    /// hypothesis depth (`use_offset = false`).
    pub(crate) offset: Option<(&'a OffsetHead, OffsetRange)>,
}

/// What one [`SweepPass::step`] produced.
pub(crate) struct StepOutput {
    /// `[B, H, W]` regularised logit of the step's slice (`None` for a ring flush).
    pub(crate) logit: Option<Tensor<3>>,
    /// `[B, H, W]` bounded offset, in spacing units, of the slice two steps back (the head's
    /// window is complete only then); `None` without the offset head and for the first two steps.
    pub(crate) offset_units: Option<Tensor<3>>,
}

/// One pass over the slices of a batch: `D` steps, plus two that flush the offset head's rings.
pub(crate) struct SweepPass<'a> {
    layers: SweepLayers<'a>,
    sweep: Sweep,
    hypotheses: &'a HypothesisPlanes,
    state: HuLstmState,
    ring: OffsetRing,
    /// Logits of slices `d − 2`, `d − 1`, waiting for their offsets.
    l_m2: Option<Tensor<3>>,
    l_m1: Option<Tensor<3>>,
    readout: Option<DepthReadout>,
    /// Steps taken.
    next: usize,
}

impl<'a> SweepPass<'a> {
    pub(crate) fn new(
        layers: SweepLayers<'a>,
        sweep: Sweep,
        hypotheses: &'a HypothesisPlanes,
    ) -> Self {
        let BatchDims {
            batch: b,
            height: h,
            width: w,
            ..
        } = sweep.dims;
        let device = sweep.reference.device();
        Self {
            layers,
            state: HuLstmState::zeros(b, h, w, &device),
            sweep,
            hypotheses,
            ring: OffsetRing::default(),
            l_m2: None,
            l_m1: None,
            readout: None,
            next: 0,
        }
    }

    /// Number of depth slices D.
    pub(crate) fn num_slices(&self) -> usize {
        self.sweep.dims.depths
    }

    /// All steps of the pass: `D`, or `D + 2` with the offset head.
    pub(crate) fn num_steps(&self) -> usize {
        self.num_slices() + if self.layers.offset.is_some() { 2 } else { 0 }
    }

    /// Steps taken so far.
    pub(crate) fn steps_done(&self) -> usize {
        self.next
    }

    /// `[B, 1, 1]` depth (or spacing) of slice `d`.
    fn per_slice(&self, t: &Tensor<2>, d: usize) -> Tensor<3> {
        t.clone()
            .narrow(1, d, 1)
            .reshape([self.sweep.dims.batch, 1, 1])
    }

    /// Adds slice `k` to the read-out, its depth moved by `units` spacings.
    ///
    /// # Shapes
    /// `logit [B, H, W]`, `units [B, H, W]`
    fn read_out(&mut self, logit: Tensor<3>, k: usize, units: Option<Tensor<3>>) {
        let depth = self.per_slice(&self.hypotheses.depths, k);
        let refined = match units {
            Some(u) => u * self.per_slice(&self.hypotheses.spacing, k) + depth.clone(),
            None => logit.zeros_like() + depth.clone(),
        };
        match self.readout.as_mut() {
            None => self.readout = Some(DepthReadout::new(logit, depth, refined)),
            Some(r) => r.update(logit, depth, refined),
        }
    }

    /// Cost and regulariser of slice `d`: its logit `[B, H, W]` and cell-4 state `[B, 8, H, W]`.
    fn regularise(&mut self, d: usize) -> (Tensor<3>, Tensor<4>) {
        let BatchDims {
            batch: b,
            height: h,
            width: w,
            ..
        } = self.sweep.dims;
        let cost = self.sweep.slice_cost(
            self.layers.cost,
            self.layers.gatenet,
            &self.hypotheses.depths,
            d,
        );
        let (logit, h4) = self
            .layers
            .cost_regularization
            .step(cost.neg(), &mut self.state);
        (logit.reshape([b, h, w]), h4)
    }

    /// Runs the next step (the next slice, or a ring flush at the end); `None` once done.
    pub(crate) fn step(&mut self) -> Option<StepOutput> {
        if self.next >= self.num_steps() {
            return None;
        }
        let d = self.next;
        self.next += 1;
        let (logit, h4) = match (d < self.num_slices()).then(|| self.regularise(d)) {
            Some((logit, h4)) => (Some(logit), Some(h4)),
            None => (None, None),
        };
        let Some((head, range)) = self.layers.offset else {
            if let Some(l) = &logit {
                self.read_out(l.clone(), d, None);
            }
            return Some(StepOutput {
                logit,
                offset_units: None,
            });
        };
        let units = self.ring.push(head, h4).map(|raw| bound_offset(raw, range));
        if let Some(u) = &units
            && let Some(l) = self.l_m2.take()
        {
            self.read_out(l, d - 2, Some(u.clone()));
        }
        self.l_m2 = std::mem::replace(&mut self.l_m1, logit.clone());
        Some(StepOutput {
            logit,
            offset_units: units,
        })
    }

    /// The depth maps, once every step has run.
    pub(crate) fn finish(self) -> Result<InferOutput, NetError> {
        self.readout
            .map(DepthReadout::finish)
            .ok_or_else(|| NetError::Invalid("no depth hypotheses".into()))
    }
}
