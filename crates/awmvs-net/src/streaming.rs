//! Streaming inference as a resumable pass: one [`Streaming::step`] per depth slice, so that
//! callers can show progress (a 1600x1200 view at D = 512 takes hours on a laptop CPU) and
//! benchmarks can watch memory slice by slice.
//!
//! Memory is `O(B·H·W)` whatever D: the features of the V views, the five cells' states, the
//! offset head's two rings of slices and the online-softmax read-out (all in
//! [`crate::sweep`], the code training runs too). The state between steps is the same set of
//! tensors at every slice, which `tests/memory.rs` checks to the byte.

use crate::NetError;
use crate::sweep::{InferOutput, SweepPass};

/// One streaming pass over the slices of a batch; see [`AwmvsNet::streaming`](crate::AwmvsNet::streaming).
pub struct Streaming<'a> {
    pass: SweepPass<'a>,
}

impl<'a> Streaming<'a> {
    pub(crate) fn new(pass: SweepPass<'a>) -> Self {
        Self { pass }
    }

    /// Number of depth slices D.
    pub fn num_slices(&self) -> usize {
        self.pass.num_slices()
    }

    /// Slices that have been through the regulariser so far (`0..=D`).
    pub fn slices_done(&self) -> usize {
        self.pass.steps_done().min(self.num_slices())
    }

    /// Steps taken so far: slices, then (with the offset head) two ring flushes.
    pub fn steps_done(&self) -> usize {
        self.pass.steps_done()
    }

    /// All steps of the pass: `D`, or `D + 2` with the offset head.
    pub fn num_steps(&self) -> usize {
        self.pass.num_steps()
    }

    /// Whether every step has run (then [`finish`](Self::finish) only reads the result).
    pub fn is_done(&self) -> bool {
        self.steps_done() >= self.num_steps()
    }

    /// Runs the next step (the next slice, or a ring flush at the end); `false` once done.
    /// Only the read-out is kept: each slice's logit and offset are dropped here.
    pub fn step(&mut self) -> bool {
        self.pass.step().is_some()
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
        self.pass.finish()
    }

    /// Runs the remaining steps and returns the depth maps.
    pub fn finish(self) -> Result<InferOutput, NetError> {
        self.finish_with(|_, _| {})
    }
}
