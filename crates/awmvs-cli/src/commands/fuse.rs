//! `awmvs fuse`: filter the predicted depth maps and fuse them into one point cloud.

use anyhow::{Context, Result};
use awmvs_fusion::{
    DepthTolerance, FusionConfig, FusionMethod, FusionPreset, PixelTolerance, PlyEncoding,
};
use awmvs_io::PredictionFolder;
use std::path::{Path, PathBuf};

/// Filter depth maps (confidence + D²HC dynamic consistency) and fuse them into a point cloud.
///
/// Filter depth maps (photometric: confidence; geometric: D²HC dynamic consistency, or
/// Vis-MVSNet-style visibility) and fuse the consistent depths into a coloured point cloud.
///
/// Reads OUT/depth/%08d.pfm, OUT/confidence/%08d.pfm (optional), OUT/cams/%08d_cam.txt (cameras
/// of the depth maps' resolution), OUT/images/%08d.png (optional, for colours) and OUT/pair.txt —
/// what `awmvs predict` writes. Writes OUT/points.ply (binary: x y z, red green blue, num_views),
/// OUT/masks/%08d_{photo,geo,final}.png and OUT/fusion.toml (the effective config).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The prediction folder (see above).
    pub out: PathBuf,
    /// A TOML file with any fields of the fusion config (unknown fields are an error); flags
    /// override it. OUT/fusion.toml of an earlier run is such a file.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Named defaults: `adaptive` (default: tolerances in hypothesis spacings and pixels per
    /// plane, read from OUT/cams/; equal to the paper's on DTU at 1600x1200 with 512 planes) or
    /// `paper` (D²HC's fixed 0.25 px and 1/1300 per level). In a --config file: `preset = "paper"`.
    #[arg(long, value_enum, conflicts_with = "config")]
    pub preset: Option<PresetName>,
    /// Photometric filter: keep pixels with confidence >= this (default 0.25).
    #[arg(long)]
    pub conf_threshold: Option<f32>,
    /// Geometric filter and fusion: `dynamic` (D²HC, default) or `visibility` (Vis-MVSNet style).
    #[arg(long, value_enum)]
    pub method: Option<MethodName>,
    /// Use at most this many source views per reference view, from pair.txt (default 10).
    #[arg(long)]
    pub max_sources: Option<usize>,
    /// Dynamic check: tightest level (default 2).
    #[arg(long)]
    pub min_level: Option<u32>,
    /// Dynamic check: loosest level (default 10).
    #[arg(long)]
    pub max_level: Option<u32>,
    /// Dynamic check: a fixed reprojection error allowed per level, pixels (the paper's 0.25;
    /// sets the pixel tolerance to fixed).
    #[arg(long)]
    pub reproj_px_per_level: Option<f64>,
    /// Dynamic check: a fixed relative depth error allowed per level (the paper's 1/1300; sets
    /// the depth tolerance to relative).
    #[arg(long)]
    pub rel_depth_per_level: Option<f64>,
    /// Visibility method: at least this many source views must agree (default 3).
    #[arg(long)]
    pub min_source_views: Option<usize>,
    /// Emit a point for every N-th pixel in each direction only (default 1).
    #[arg(long)]
    pub stride: Option<usize>,
    /// Do not write the masks.
    #[arg(long)]
    pub no_masks: bool,
    /// Write points.ply as ASCII instead of binary.
    #[arg(long)]
    pub ascii: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PresetName {
    /// Tolerances that follow the resolution and the plane count (default).
    Adaptive,
    /// The paper's (D²HC's) fixed thresholds.
    Paper,
}

impl PresetName {
    /// The fusion defaults of this preset.
    pub fn config(self) -> FusionConfig {
        FusionConfig::preset(match self {
            PresetName::Adaptive => FusionPreset::Adaptive,
            PresetName::Paper => FusionPreset::Paper,
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodName {
    /// D²HC-RMVSNet dynamic geometric consistency + mean fusion.
    Dynamic,
    /// Visibility-based fusion (median, then mean; three passes).
    Visibility,
}

impl Args {
    /// The effective config: defaults, then the TOML file, then the flags.
    pub fn config(&self) -> Result<FusionConfig> {
        let mut cfg = match &self.config {
            Some(path) => load_config(path)?,
            None => self
                .preset
                .map_or_else(FusionConfig::default, PresetName::config),
        };
        if let Some(v) = self.conf_threshold {
            cfg.conf_threshold = v;
        }
        if let Some(m) = self.method {
            cfg.method = match m {
                MethodName::Dynamic => FusionMethod::Dynamic,
                MethodName::Visibility => FusionMethod::Visibility,
            };
        }
        if let Some(v) = self.max_sources {
            cfg.max_sources = v;
        }
        if let Some(v) = self.min_level {
            cfg.min_level = v;
        }
        if let Some(v) = self.max_level {
            cfg.max_level = v;
        }
        if let Some(v) = self.reproj_px_per_level {
            cfg.reproj_px_per_level = v;
            cfg.pixel_tolerance = PixelTolerance::Fixed;
        }
        if let Some(v) = self.rel_depth_per_level {
            cfg.rel_depth_per_level = v;
            cfg.depth_tolerance = DepthTolerance::Relative;
        }
        if let Some(v) = self.min_source_views {
            cfg.visibility.min_source_views = v;
        }
        if let Some(v) = self.stride {
            cfg.stride = v;
        }
        if self.no_masks {
            cfg.write_masks = false;
        }
        if self.ascii {
            cfg.ply_encoding = PlyEncoding::Ascii;
        }
        cfg.validate()
            .context("fusion config (after the command-line flags)")?;
        Ok(cfg)
    }
}

/// Reads a fusion config from TOML, naming the file in errors.
pub fn load_config(path: &Path) -> Result<FusionConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    FusionConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))
}

pub fn run(args: Args) -> Result<()> {
    let cfg = args.config()?;
    let out = &args.out;
    tracing::info!(
        "fusing {} ({} method, conf_threshold {}, up to {} sources)",
        out.display(),
        cfg.method,
        cfg.conf_threshold,
        cfg.max_sources
    );
    let result = super::reconstruct::fuse_folder(out, &cfg)?;
    let folder = PredictionFolder::new(out);
    print!("{}", result.summary());
    println!(
        "wrote {} ({} points){}, {}",
        folder.points().display(),
        result.cloud.len(),
        if cfg.write_masks {
            format!(
                ", masks {}",
                out.join("masks")
                    .join("%08d_{photo,geo,final}.png")
                    .display()
            )
        } else {
            String::new()
        },
        folder.fusion_config().display()
    );
    Ok(())
}
