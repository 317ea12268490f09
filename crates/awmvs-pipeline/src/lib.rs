//! awmvs-pipeline: the stages above the network and the fusion, as library calls that the
//! commands (`predict`, `reconstruct`, `fuse`, `adapt`, `train`, `demo`, `ablate`) adapt.
//!
//! - [`Weights`]: which parameters the network runs with (built in, a file, random, none).
//! - [`PipelineConfig`]: one config for predict and fuse (`OUT/predict.toml`).
//! - [`predict_scene`]: a depth and confidence map per view of a scene into a prediction
//!   folder, resuming an interrupted run; progress through a callback.
//! - [`adapt_scene`]: self-supervised fine-tuning of the network on one scene (pseudo-labels
//!   from a consistency-checked prediction), before predicting it.
//! - [`fuse_folder`]: filters and fuses a prediction folder into `points.ply`.
//! - [`reconstruct_and_evaluate`]: predict → score depth → fuse → score the cloud, on a scene
//!   with ground truth.
//! - [`train`]: a training run's config, overrides, scenes and trainer (`awmvs train`).
//! - [`demo`]: the whole pipeline on a synthetic scene (`awmvs demo`).
//! - [`ablate`]: the loss/offset ablation (`awmvs ablate`).
//!
//! Long calls report through [`Progress`] (and their own event types); the library draws no
//! progress bars.

pub mod ablate;
pub mod adapt;
pub mod config;
pub mod demo;
pub mod error;
pub mod evaluate;
pub mod fuse;
pub mod predict;
pub mod progress;
pub mod scene;
pub mod train;
pub mod weights;

pub use adapt::{AdaptConfig, AdaptEvent, AdaptResult, AdaptRun, adapt_scene};
pub use config::PipelineConfig;
pub use error::PipelineError;
pub use evaluate::{EvalTargets, SceneScores, reconstruct_and_evaluate};
pub use fuse::fuse_folder;
pub use predict::{PredictEvent, PredictRun, predict_scene};
pub use progress::{NoProgress, Progress};
pub use scene::{load_scene, validate_scene, write_synth_scene};
pub use weights::{BUILTIN_BYTES, BUILTIN_NAME, Weights, load_net};
