//! `awmvs reconstruct`: `predict` then `fuse`, with one config.

use crate::progress;
use anyhow::{Context, Result};
use awmvs_fusion::{FusionConfig, FusionResult};
use awmvs_pipeline::Progress;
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
    /// Fusion defaults: `adaptive` (default; tolerances that follow the resolution and the
    /// plane count) or `paper` (D²HC's fixed 0.25 px and 1/1300 per level). With --config, put
    /// `preset = "paper"` in its `[fusion]` table instead.
    #[arg(long, value_enum, conflicts_with = "config")]
    pub preset: Option<super::fuse::PresetName>,
    /// First fine-tune the network on the scene itself (`awmvs adapt`, into OUT/adapt; the
    /// config's `[adapt]` table and the flags below set it up), then predict with the result.
    #[arg(long)]
    pub adapt: bool,
    #[command(flatten)]
    pub adapt_args: super::adapt::AdaptArgs,
}

/// [`awmvs_pipeline::fuse_folder`] with a progress bar.
pub fn fuse_folder(out: &Path, cfg: &FusionConfig) -> Result<FusionResult> {
    let mut bars = progress::Bars::new();
    let result =
        awmvs_pipeline::fuse_folder(out, cfg, &|steps| bars.fuse_started(steps), &|done| {
            bars.fuse_progress(done)
        });
    bars.finish();
    result.with_context(|| format!("fusing the views of {}", out.display()))
}

pub fn run(args: Args) -> Result<()> {
    let mut file = args.predict.effective()?;
    if let Some(p) = args.preset {
        file.fusion = p.config();
    }
    if let Some(v) = args.conf_threshold {
        file.fusion.conf_threshold = v;
    }
    file.fusion
        .validate()
        .context("fusion config (after the command-line flags)")?;
    let p = &args.predict;
    let scene = super::info::load(&p.scene, &p.layout)?;
    if args.adapt {
        let adapt = args.adapt_args.effective(&file)?;
        let run_dir = p.out.join("adapt");
        let Some(weights) = super::adapt::adapt_scene(&scene, &file, &adapt, &run_dir, p)? else {
            return Ok(());
        };
        file.adapt = Some(adapt);
        file.weights = Some(awmvs_pipeline::Weights::File(weights));
    }
    super::predict::predict_scene(&scene, &file, &p.out, &p.run_options())?;
    let result = fuse_folder(&p.out, &file.fusion)?;
    print!("{}", result.summary());
    println!(
        "wrote {} ({} points)",
        p.out.join("points.ply").display(),
        result.cloud.len()
    );
    Ok(())
}
