//! Streaming inference as a resumable pass: one [`Streaming::step`] per depth slice, so that
//! callers can show progress (a 1600x1200 view at D = 512 takes hours on a laptop CPU) and
//! benchmarks can watch memory slice by slice.
//!
//! Memory is `O(B·H·W)` whatever D: the features of the V views, the five cells' states, two
//! rings of three 8-channel slices for the offset head (slice `d − 2` is finished when slice `d`
//! arrives) and the online-softmax accumulators. The state between steps is the same set of
//! tensors at every slice, which `tests/memory.rs` checks to the byte.

use crate::NetError;
use crate::batch::{BatchDims, MvsBatch};
use crate::feature_cache::FeatureCache;
use crate::hu_lstm::{H4_CHANNELS, HuLstmState};
use crate::model::{AwmvsNet, InferOutput, Sweep};
use crate::offset_head::bound_offset;
use burn::tensor::Tensor;

/// The online-softmax accumulators of streaming inference.
struct OnlineSoftmax {
    max: Tensor<3>,
    sum: Tensor<3>,
    weighted_depth: Tensor<3>,
    best_depth: Tensor<3>,
}

impl OnlineSoftmax {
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

    /// Adds a slice: rescales when the max grows; the argmax moves only on a strictly greater
    /// logit (ties keep the first slice, as `argmax`).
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

/// One streaming pass over the slices of a batch; see [`AwmvsNet::streaming`].
pub struct Streaming<'a> {
    net: &'a AwmvsNet,
    batch: &'a MvsBatch,
    sweep: Sweep,
    state: HuLstmState,
    /// Steps taken. With the offset head there are `D + 2`: the last two only flush the rings.
    next: usize,
    acc: Option<OnlineSoftmax>,
    /// `[B, 8, H, W]` zeros: an h4 or first-block slice outside `[0, D)`.
    zeros: Tensor<4>,
    // Rings indexed relative to the arriving slice d: h4 at d−2, d−1; r = relu(conv0) at
    // d−3, d−2; logits at d−2, d−1. `None` is a slice outside [0, D): zero.
    h_m2: Option<Tensor<4>>,
    h_m1: Option<Tensor<4>>,
    r_m3: Option<Tensor<4>>,
    r_m2: Option<Tensor<4>>,
    l_m2: Option<Tensor<3>>,
    l_m1: Option<Tensor<3>>,
}

impl<'a> Streaming<'a> {
    pub(crate) fn new(
        net: &'a AwmvsNet,
        batch: &'a MvsBatch,
        cache: Option<&mut FeatureCache>,
    ) -> Result<Self, NetError> {
        let sweep = net.prepare_cached(batch, true, cache)?;
        let BatchDims {
            batch: b,
            height: h,
            width: w,
            ..
        } = sweep.dims;
        let device = batch.images.device();
        Ok(Self {
            net,
            batch,
            state: HuLstmState::zeros(b, h, w, &device),
            zeros: Tensor::zeros([b, H4_CHANNELS, h, w], &device),
            sweep,
            next: 0,
            acc: None,
            h_m2: None,
            h_m1: None,
            r_m3: None,
            r_m2: None,
            l_m2: None,
            l_m1: None,
        })
    }

    /// Number of depth slices D.
    pub fn num_slices(&self) -> usize {
        self.sweep.dims.depths
    }

    /// Slices that have been through the regulariser so far (`0..=D`).
    pub fn slices_done(&self) -> usize {
        self.next.min(self.num_slices())
    }

    /// Steps taken so far: slices, then (with the offset head) two ring flushes.
    pub fn steps_done(&self) -> usize {
        self.next
    }

    /// All steps of the pass: `D`, or `D + 2` with the offset head.
    pub fn num_steps(&self) -> usize {
        self.num_slices() + if self.net.config.use_offset { 2 } else { 0 }
    }

    /// Whether every step has run (then [`finish`](Self::finish) only reads the result).
    pub fn is_done(&self) -> bool {
        self.next >= self.num_steps()
    }

    /// `[B, 1, 1]` depth (or spacing) of slice `d`.
    fn per_slice(t: &Tensor<2>, b: usize, d: usize) -> Tensor<3> {
        t.clone().narrow(1, d, 1).reshape([b, 1, 1])
    }

    /// Adds slice `k` to the online softmax, its depth moved by `units` spacings.
    ///
    /// # Shapes
    /// `logit [B, H, W]`, `units [B, H, W]`
    fn add(&mut self, logit: Tensor<3>, k: usize, units: Option<Tensor<3>>) {
        let b = self.sweep.dims.batch;
        let depth = Self::per_slice(&self.batch.hypotheses.depths, b, k);
        let refined = match units {
            Some(u) => u * Self::per_slice(&self.batch.hypotheses.spacing, b, k) + depth.clone(),
            None => logit.zeros_like() + depth.clone(),
        };
        match self.acc.as_mut() {
            None => self.acc = Some(OnlineSoftmax::new(logit, depth, refined)),
            Some(a) => a.update(logit, depth, refined),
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
        let cost = self
            .net
            .slice_cost(&self.sweep, &self.batch.hypotheses.depths, d);
        let (logit, h4) = self
            .net
            .cost_regularization
            .step(cost.neg(), &mut self.state);
        (logit.reshape([b, h, w]), h4)
    }

    /// Runs the next step (the next slice, or a ring flush at the end); `false` once done.
    pub fn step(&mut self) -> bool {
        if self.is_done() {
            return false;
        }
        let d = self.next;
        let num_d = self.num_slices();
        self.next += 1;
        if !self.net.config.use_offset {
            let (logit, _) = self.regularise(d);
            self.add(logit, d, None);
            return true;
        }
        let (l_0, h_0) = if d < num_d {
            let (logit, h4) = self.regularise(d);
            (Some(logit), Some(h4))
        } else {
            (None, None)
        };
        let or_zero =
            |t: &Option<Tensor<4>>, zeros: &Tensor<4>| t.clone().unwrap_or_else(|| zeros.clone());
        let head = &self.net.offset_head;
        // relu(conv0) at d − 1 needs h4 at d − 2, d − 1, d.
        let r_m1 = (d >= 1 && d - 1 < num_d).then(|| {
            head.stream_conv0(
                or_zero(&self.h_m2, &self.zeros),
                or_zero(&self.h_m1, &self.zeros),
                or_zero(&h_0, &self.zeros),
            )
        });
        // The raw offset at d − 2 needs relu(conv0) at d − 3, d − 2, d − 1.
        if d >= 2 {
            let raw = head.stream_conv1(
                or_zero(&self.r_m3, &self.zeros),
                or_zero(&self.r_m2, &self.zeros),
                or_zero(&r_m1, &self.zeros),
            );
            let units = bound_offset(raw, self.net.config.offset_range);
            if let Some(logit) = self.l_m2.take() {
                self.add(logit, d - 2, Some(units));
            }
        }
        self.h_m2 = std::mem::replace(&mut self.h_m1, h_0);
        self.r_m3 = std::mem::replace(&mut self.r_m2, r_m1);
        self.l_m2 = std::mem::replace(&mut self.l_m1, l_0);
        true
    }

    /// Runs the remaining steps, calling `on_slice(done, D)` after each slice, and returns the
    /// depth maps.
    pub fn finish_with(
        mut self,
        mut on_slice: impl FnMut(usize, usize),
    ) -> Result<InferOutput, NetError> {
        let total = self.num_slices();
        while self.step() {
            on_slice(self.slices_done(), total);
        }
        self.acc
            .map(OnlineSoftmax::finish)
            .ok_or_else(|| NetError::Invalid("no depth hypotheses".into()))
    }

    /// Runs the remaining steps and returns the depth maps.
    pub fn finish(self) -> Result<InferOutput, NetError> {
        self.finish_with(|_, _| {})
    }
}
