//! `awmvs synth`: procedural scenes with exact ground truth.

use crate::progress;
use anyhow::{Context, Result};
use awmvs_synth::SynthConfig;
use std::path::{Path, PathBuf};

/// Ray-trace procedural scenes with exact ground truth, in the MVSNet layout.
///
/// Ray-trace a procedural scene (or a training set of many) and write it in the MVSNet layout:
/// images/%08d.png, cams/%08d_cam.txt, depths/%08d.pfm (GT z-depth), pair.txt (colmap2mvsnet
/// score), gt_points.ply (points on the visible true surfaces) and synth.toml (the effective config).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder (a scene, or with --scenes a folder of scene_NNNN/ folders).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file with any fields of the synth config (unknown fields are an error); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of views.
    #[arg(long)]
    pub views: Option<usize>,
    /// Image width in pixels.
    #[arg(long)]
    pub width: Option<usize>,
    /// Image height in pixels.
    #[arg(long)]
    pub height: Option<usize>,
    /// Random seed: the same seed and config give byte-identical files.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Number of depth hypotheses written on line 11 of each cam.txt.
    #[arg(long)]
    pub depth_num: Option<usize>,
    /// Write a training set of this many scenes (scene_0000/ …, seeds derived from --seed).
    #[arg(long)]
    pub scenes: Option<usize>,
    /// Folder of photos for `scene.textures.photo_prob` (e.g. held-out photos for test scenes).
    #[arg(long)]
    pub photo_dir: Option<PathBuf>,
}

impl Args {
    /// The effective config: defaults, then the TOML file, then the flags.
    pub fn config(&self) -> Result<SynthConfig> {
        let mut cfg = match &self.config {
            Some(path) => load_config(path)?,
            None => SynthConfig::default(),
        };
        if let Some(v) = self.views {
            cfg.num_views = v;
        }
        if let Some(v) = self.width {
            cfg.width = v;
        }
        if let Some(v) = self.height {
            cfg.height = v;
        }
        if let Some(v) = self.seed {
            cfg.seed = v;
        }
        if let Some(v) = self.depth_num {
            cfg.depth_num = v;
        }
        if let Some(v) = &self.photo_dir {
            cfg.scene.textures.photo_dir = Some(v.clone());
            cfg.resolve_paths(Path::new("."));
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Reads a synth config from TOML, naming the file in errors.
pub fn load_config(path: &Path) -> Result<SynthConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut cfg =
        SynthConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
    cfg.resolve_paths(path.parent().unwrap_or(Path::new(".")));
    Ok(cfg)
}

pub fn run(args: Args) -> Result<()> {
    let cfg = args.config()?;
    match args.scenes {
        Some(n) => {
            let pb = progress::bar(n as u64, "scenes");
            awmvs_synth::write_training_set(&cfg, n, &args.out, &|done| {
                pb.set_position(done as u64)
            })
            .with_context(|| format!("writing a training set to {}", args.out.display()))?;
            pb.finish_and_clear();
            tracing::info!("wrote {n} scenes to {}", args.out.display());
        }
        None => {
            write_one(&cfg, &args.out)?;
        }
    }
    Ok(())
}

/// Generates and writes one scene, with a spinner; returns the scene for callers that go on.
pub fn write_one(cfg: &SynthConfig, out: &Path) -> Result<awmvs_synth::SynthScene> {
    let mut bars = progress::Bars::new();
    let scene = awmvs_pipeline::write_synth_scene(cfg, out, &mut bars);
    bars.finish();
    Ok(scene?)
}
