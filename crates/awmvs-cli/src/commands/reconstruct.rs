//! `awmvs reconstruct`: `predict` then `fuse`, with one config.

use crate::progress;
use anyhow::{Context, Result};
use awmvs_fusion::{
    FusionConfig, FusionResult, fuse_scene, load_views, progress_steps, write_outputs,
};
use std::path::Path;

/// Predict depth maps and fuse them into a point cloud (predict + fuse, one config).
///
/// Predict a depth map per view, then filter and fuse them into OUT/points.ply.
///
/// One config file (`--config`, the same format as OUT/predict.toml) holds the `[predict]`,
/// `[net]` and `[fusion]` tables; flags override it. Writes everything `awmvs predict` and
/// `awmvs fuse` write.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub predict: super::predict::Args,
    /// Photometric filter of the fusion: keep pixels with confidence >= this (default 0.25).
    #[arg(long)]
    pub conf_threshold: Option<f32>,
}

/// Filters and fuses the predictions under `out` (see `awmvs fuse`), writing its outputs.
pub fn fuse_folder(out: &Path, cfg: &FusionConfig) -> Result<FusionResult> {
    let loaded =
        load_views(out).with_context(|| format!("reading the views of {}", out.display()))?;
    for note in &loaded.notes {
        tracing::warn!("{note}");
    }
    let pb = progress::bar(progress_steps(loaded.views.len(), cfg) as u64, "fusing");
    let result = fuse_scene(&loaded.views, cfg, &|done| pb.set_position(done as u64));
    pb.finish_and_clear();
    let result = result.with_context(|| format!("fusing the views of {}", out.display()))?;
    write_outputs(out, &result, cfg)
        .with_context(|| format!("writing the results under {}", out.display()))?;
    Ok(result)
}

pub fn run(args: Args) -> Result<()> {
    let mut file = args.predict.effective()?;
    if let Some(v) = args.conf_threshold {
        file.fusion.conf_threshold = v;
    }
    file.fusion
        .validate()
        .context("fusion config (after the command-line flags)")?;
    let p = &args.predict;
    let scene = super::info::load(&p.scene, &p.layout)?;
    super::predict::predict_scene(
        &scene,
        &file,
        &p.out,
        p.device,
        p.only.as_deref(),
        p.overwrite,
    )?;
    let result = fuse_folder(&p.out, &file.fusion)?;
    print!("{}", result.summary());
    println!(
        "wrote {} ({} points)",
        p.out.join("points.ply").display(),
        result.cloud.len()
    );
    Ok(())
}
