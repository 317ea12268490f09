//! awmvs-eval: how good a reconstruction is.
//!
//! - [`eval_depth`]: depth maps against a scene's GT depth maps (coverage, mean/median
//!   absolute error, shares under absolute thresholds and under multiples of the depth
//!   interval; a missing prediction is a miss).
//! - [`eval_points`]: a point cloud against a GT cloud with the DTU protocol (greedy thinning,
//!   observability mask, ground plane, accuracy/completeness/overall) and Tanks-and-Temples
//!   precision/recall/F-score at τ; k-d tree nearest neighbours (kiddo), in parallel, and
//!   deterministic for a seed.
//! - [`mat`]: the subset of MAT v5 needed to read DTU's `ObsMask*.mat` and `Plane*.mat`
//!   directly, so no one-time conversion is needed.
//!
//! Units are the scene's (mm on DTU). Nothing here panics on bad input; errors name the file.
//!
//! Checked against a second implementation: `tests/eval_agreement.py` recomputes every point
//! metric with numpy and scipy's cKDTree, following DTUeval-python line by line, on the same
//! (thinned) clouds. On 0.4M-point clouds with mask, plane and thinning the largest relative
//! difference was 2.3e-14 and the point counts after each filter were identical (target: 0.5%);
//! `tests/data/eval/golden.json` freezes its numbers for the Rust tests.

pub mod config;
pub mod depth;
pub mod error;
pub mod histogram;
pub mod mask;
pub mod mat;
pub mod points;

pub use config::{DepthEvalConfig, PointEvalConfig};
pub use depth::{
    DepthReport, DepthStats, ThresholdShare, ViewDepthReport, depth_interval, eval_depth,
    prediction_files,
};
pub use error::EvalError;
pub use histogram::{Histogram, render as render_histograms};
pub use mask::{ObsMask, above_plane, read_plane};
pub use mat::{MatClass, MatData, MatVar, parse_mat, read_mat};
pub use points::{
    PointCounts, PointEvaluation, PointReport, TauScores, downsample, eval_points,
    nearest_distances,
};
