//! [`reconstruct_and_evaluate`]: predict a scene with ground truth, score the depth maps,
//! fuse them and score the cloud (what `awmvs demo` and each run of `awmvs ablate` do).

use crate::error::Context;
use crate::{PipelineConfig, PipelineError, PredictRun, Progress, fuse_folder, predict_scene};
use awmvs_eval::{DepthEvalConfig, DepthReport, PointEvalConfig, PointEvaluation};
use awmvs_fusion::{FusionError, FusionResult};
use awmvs_io::Scene;
use std::path::Path;

/// How a reconstruction is scored: the metric settings and the ground-truth cloud.
#[derive(Debug, Clone, Copy)]
pub struct EvalTargets<'a> {
    pub depth: &'a DepthEvalConfig,
    pub points: &'a PointEvalConfig,
    /// The ground-truth cloud, in scene units.
    pub gt_points: &'a [[f32; 3]],
}

/// What [`reconstruct_and_evaluate`] measured.
#[derive(Debug)]
pub struct SceneScores {
    /// The depth maps against the scene's GT depth (all GT-valid pixels, before filtering).
    pub depth: DepthReport,
    /// The fused cloud, or why fusion failed: a result, not an error (the depth metrics stand).
    pub fused: Result<FusionResult, PipelineError>,
    /// The fused cloud against the GT cloud (`None` when fusion failed).
    pub points: Option<PointEvaluation>,
}

impl SceneScores {
    /// Why fusion left no pixel, when that is why it failed.
    pub fn nothing_left(&self) -> Option<&str> {
        let mut e = self.fused.as_ref().err()?;
        loop {
            match e {
                PipelineError::Context { source, .. } => e = source,
                PipelineError::Fusion(FusionError::NothingLeft(why)) => return Some(why),
                _ => return None,
            }
        }
    }
}

/// Predicts `scene` with `pipeline` into the prediction folder `out` (written afresh when
/// `run.overwrite`), scores the depth maps, fuses them with `pipeline.fusion` and scores the
/// cloud; `progress` hears the prediction and the fusion.
pub fn reconstruct_and_evaluate(
    scene: &Scene,
    pipeline: &PipelineConfig,
    out: &Path,
    run: &PredictRun,
    targets: EvalTargets<'_>,
    progress: &mut dyn Progress,
) -> Result<SceneScores, PipelineError> {
    predict_scene(scene, pipeline, out, run, &mut |e| progress.predict(e))?;
    let depth = awmvs_eval::eval_depth(out, scene, targets.depth)
        .with_context(|| format!("evaluating the depth maps of {}", out.display()))?;
    let progress = &*progress;
    let fused = fuse_folder(
        out,
        &pipeline.fusion,
        &|steps| progress.fuse_started(steps),
        &|done| progress.fuse_progress(done),
    )
    .with_context(|| format!("fusing the views of {}", out.display()));
    let points = match &fused {
        Ok(f) => Some(
            awmvs_eval::eval_points(
                &f.cloud.positions,
                targets.gt_points,
                targets.points,
                None,
                None,
            )
            .with_context(|| format!("evaluating {}", out.join("points.ply").display()))?,
        ),
        Err(_) => None,
    };
    Ok(SceneScores {
        depth,
        fused,
        points,
    })
}
