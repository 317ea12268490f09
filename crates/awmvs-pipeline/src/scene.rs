//! Scene folders the pipeline writes and reads itself: synthetic scenes, loaded and checked.

use crate::error::Context;
use crate::{PipelineError, Progress};
use awmvs_io::{CamFormat, Scene, SceneSummary};
use awmvs_synth::{SynthConfig, SynthScene};
use std::path::Path;

/// Locates a scene (layout detected from the folder) and reads its cameras (MVSNet `cam.txt`)
/// and pair list, with no validation beyond parsing.
pub fn load_scene(dir: &Path) -> Result<Scene, PipelineError> {
    let files = awmvs_io::locate(dir, None)?;
    Ok(awmvs_io::load_scene(&files, CamFormat::Mvsnet)?)
}

/// Validates a loaded scene; one error listing every problem.
pub fn validate_scene(dir: &Path, scene: &Scene) -> Result<SceneSummary, PipelineError> {
    awmvs_io::validate(scene).map_err(|problems| PipelineError::invalid_scene(dir, &problems))
}

/// Generates one synthetic scene and writes it to `out` (reported as a step of unknown
/// length); returns it for callers that go on.
pub fn write_synth_scene(
    cfg: &SynthConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<SynthScene, PipelineError> {
    progress.working(Some(&format!(
        "ray-tracing {} views at {}x{}",
        cfg.num_views, cfg.width, cfg.height
    )));
    let scene = awmvs_synth::generate(cfg).context("generating the synthetic scene")?;
    progress.working(Some(&format!("writing {}", out.display())));
    awmvs_synth::write_scene(&scene, out, cfg)
        .with_context(|| format!("writing {}", out.display()))?;
    progress.working(None);
    tracing::info!(
        "wrote {} views at {}x{} (seed {}) to {}",
        cfg.num_views,
        cfg.width,
        cfg.height,
        cfg.seed,
        out.display()
    );
    Ok(scene)
}
