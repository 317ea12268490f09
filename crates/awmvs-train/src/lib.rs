//! awmvs-train: training of the awmvs network — scenes in memory and the samples cut from them
//! ([`data`]), config, the loop with Adam and its learning-rate schedule, metrics, curves and
//! checkpoints that a run resumes from exactly.
//!
//! ```text
//! RUN/train.toml        the effective config
//! RUN/metrics.jsonl     one line per step, validation and epoch (see [`metrics`])
//! RUN/curves.png        loss and depth error against the step, redrawn every epoch
//! RUN/checkpoints/      step_NNNNNNNN/ directories and LATEST (see [`checkpoint`])
//! ```
//! Determinism: every random draw is a pure function of the seed and the step, the schedule
//! is a function of the epoch, and checkpoints hold the exact f32 weights and Adam moments,
//! so `N` steps, a resume and `N` more steps equal `2N` steps in one go on the CPU backend.

pub mod checkpoint;
pub mod config;
pub mod curves;
pub mod data;
pub mod error;
pub mod metrics;
pub mod params;
pub mod trainer;

pub use config::{
    DataConfig, DtuData, FolderData, OptimConfig, Schedule, SyntheticData, TrainConfig,
};
pub use curves::{Bar, BarPanel, draw_bars};
pub use error::TrainError;
pub use metrics::{MetricsRecord, Split, read_metrics};
pub use trainer::{Event, RunOutcome, TrainData, Trainer};
