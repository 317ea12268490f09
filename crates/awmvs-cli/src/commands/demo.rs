//! `awmvs demo`: the whole pipeline on a built-in synthetic scene, everything under one folder.
//!
//! Today: synthesize, validate as `awmvs info` does, write GT depth previews. Prediction, fusion
//! and evaluation join as their stages land.

use crate::commands::info;
use anyhow::{Context, Result};
use awmvs_core::colormap::colorize_depth;
use awmvs_synth::SynthConfig;
use std::path::PathBuf;

/// Synthesize a scene, check it, write pictures and print a summary.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for everything the demo writes (created; existing files are replaced).
    #[arg(long, default_value = "awmvs-demo")]
    pub out: PathBuf,
    /// Number of views of the synthetic scene.
    #[arg(long, default_value_t = 5)]
    pub views: usize,
    /// Image width in pixels.
    #[arg(long, default_value_t = 320)]
    pub width: usize,
    /// Image height in pixels.
    #[arg(long, default_value_t = 256)]
    pub height: usize,
    /// Seed of the synthetic scene.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
}

pub fn run(args: Args) -> Result<()> {
    let cfg = SynthConfig {
        num_views: args.views,
        width: args.width,
        height: args.height,
        seed: args.seed,
        ..SynthConfig::default()
    };
    cfg.validate()?;
    let scene_dir = args.out.join("scene");
    let scene = super::synth::write_one(&cfg, &scene_dir)?;

    let summary = info::inspect(&scene_dir, &info::LayoutArgs::default())
        .context("the synthetic scene failed validation")?;

    let previews = args.out.join("previews");
    for (view, (depth, range)) in scene.depths.iter().zip(&scene.depth_ranges).enumerate() {
        let picture = colorize_depth(depth, Some((range.min() as f32, range.max() as f32)));
        let path = previews.join(format!("gt_depth_{view:08}.png"));
        awmvs_io::image::write_png_rgb8(&path, &picture)?;
    }

    println!("awmvs demo: {}", args.out.display());
    println!("{summary}");
    println!(
        "ground-truth cloud: {} points ({})",
        scene.gt_points.len(),
        scene_dir.join("gt_points.ply").display()
    );
    println!(
        "pictures: {} (GT depth, Turbo colour map over each view's depth range)",
        previews.display()
    );
    println!(
        "no trained weights are shipped yet: reconstruct a scene with `awmvs reconstruct SCENE --out OUT --weights W` (see README.md)"
    );
    Ok(())
}
