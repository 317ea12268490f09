//! [`fuse_folder`]: a prediction folder → `points.ply`, masks and `fusion.toml`.

use crate::PipelineError;
use awmvs_fusion::{
    FusionConfig, FusionResult, fuse_scene, load_views, progress_steps, write_outputs,
};
use std::path::Path;

/// Filters and fuses the predictions under `out` (what `awmvs fuse` does) and writes its
/// outputs. `on_start(steps)` is called once the views are read, `on_progress(done)` as the
/// fusion advances (for progress bars). Notes about absent optional files are logged.
pub fn fuse_folder(
    out: &Path,
    cfg: &FusionConfig,
    on_start: &dyn Fn(usize),
    on_progress: &(dyn Fn(usize) + Sync),
) -> Result<FusionResult, PipelineError> {
    let loaded = load_views(out)?;
    for note in &loaded.notes {
        tracing::warn!("{note}");
    }
    on_start(progress_steps(loaded.views.len(), cfg));
    let result = fuse_scene(&loaded.views, cfg, on_progress)?;
    write_outputs(out, &result, cfg)?;
    Ok(result)
}
