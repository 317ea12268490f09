//! [`Progress`]: what the longer pipeline calls report as they go, for progress bars and
//! logs (the library draws none).

use crate::PredictEvent;

/// Receives the progress of a pipeline call. Every method does nothing by default.
pub trait Progress: Sync {
    /// A step of unknown length: `Some(what)` starts it or says what it does now, `None`
    /// ends it.
    fn working(&mut self, _what: Option<&str>) {}
    /// An event of a prediction ([`crate::predict_scene`]).
    fn predict(&mut self, _event: PredictEvent) {}
    /// A fusion starts, `steps` long.
    fn fuse_started(&self, _steps: usize) {}
    /// `done` steps of the fusion are finished (called from worker threads).
    fn fuse_progress(&self, _done: usize) {}
}

/// Reports nothing.
pub struct NoProgress;

impl Progress for NoProgress {}
