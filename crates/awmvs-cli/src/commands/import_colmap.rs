//! `awmvs import-colmap`: a COLMAP sparse model and its undistorted images → an MVSNet scene.

use anyhow::{Context, Result};
use awmvs_colmap::{DepthNum, ImportConfig, ModelFormat, RangePoints};
use std::path::{Path, PathBuf};

/// Import a COLMAP sparse model and its undistorted images as an MVSNet scene.
///
/// Import a COLMAP sparse model (cameras/images/points3D, .bin or .txt) with its undistorted
/// images as an MVSNet scene: images/%08d.{jpg,png} (copied), cams/%08d_cam.txt (depth range =
/// the z-depths of all 3-D points inside the image, isolated outliers trimmed, ± 10%),
/// pair.txt (colmap2mvsnet score), image_names.txt (view id, COLMAP image id, name) and
/// import.toml (the effective config; `--range-points observed --depth-margin 0
/// --depth-outlier-gap 0` with `depth_percentiles_pct = [1, 99]` is colmap2mvsnet's range).
/// View ids follow the sorted image names; images without 3-D points are skipped with a warning.
/// Run `colmap image_undistorter --output_type COLMAP` first and pass dense/sparse and dense/images.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The sparse model folder (e.g. dense/sparse after `colmap image_undistorter`).
    pub sparse_dir: PathBuf,
    /// The folder the model's image names are relative to (e.g. dense/images).
    pub images_dir: PathBuf,
    /// Output scene folder (written atomically: complete or absent).
    #[arg(long)]
    pub out: PathBuf,
    /// A TOML file with any fields of the import config (unknown fields are an error); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which model files to read: auto (.bin when all three exist, else .txt), bin or txt.
    #[arg(long)]
    pub format: Option<ModelFormat>,
    /// DEPTH_NUM on each cam's depth line: a count (default 192) or `auto` (colmap2mvsnet's
    /// inverse-depth rule: about one pixel of disparity per plane at the near end).
    #[arg(long)]
    pub depth_num: Option<DepthNum>,
    /// Which 3-D points bound each view's depth range: frustum (every point inside the image,
    /// the default: far surfaces other views triangulated count) or observed (the image's own
    /// points, colmap2mvsnet).
    #[arg(long)]
    pub range_points: Option<RangePoints>,
    /// Depth range margin, a fraction of the range added on each side (default 0.1).
    #[arg(long)]
    pub depth_margin: Option<f64>,
    /// Outlier trimming: the range stops at the first gap between sorted point depths wider
    /// than this fraction of the middle 90%'s width (default 0.5; 0 keeps every point).
    #[arg(long)]
    pub depth_outlier_gap: Option<f64>,
    /// colmap2mvsnet's interval_scale: DEPTH_INTERVAL = (max − min)/(DEPTH_NUM − 1)/scale (default 1).
    #[arg(long)]
    pub interval_scale: Option<f64>,
    /// Most source views per reference view in pair.txt (default 10).
    #[arg(long)]
    pub max_sources: Option<usize>,
    /// Replace an existing, non-empty output folder.
    #[arg(long)]
    pub overwrite: bool,
}

impl Args {
    /// The effective config: defaults, then the TOML file, then the flags.
    pub fn config(&self) -> Result<ImportConfig> {
        let mut cfg = match &self.config {
            Some(path) => load_config(path)?,
            None => ImportConfig::default(),
        };
        if let Some(v) = self.format {
            cfg.format = v;
        }
        if let Some(v) = self.depth_num {
            cfg.depth_num = v;
        }
        if let Some(v) = self.range_points {
            cfg.depth_range_points = v;
        }
        if let Some(v) = self.depth_margin {
            cfg.depth_margin = v;
        }
        if let Some(v) = self.depth_outlier_gap {
            cfg.depth_outlier_gap = v;
        }
        if let Some(v) = self.interval_scale {
            cfg.interval_scale = v;
        }
        if let Some(v) = self.max_sources {
            cfg.view_selection.max_sources = v;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Reads an import config from TOML, naming the file in errors.
pub fn load_config(path: &Path) -> Result<ImportConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    ImportConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))
}

pub fn run(args: Args) -> Result<()> {
    let cfg = args.config()?;
    let summary = awmvs_colmap::import_colmap(
        &args.sparse_dir,
        &args.images_dir,
        &args.out,
        &cfg,
        args.overwrite,
    )
    .with_context(|| {
        format!(
            "importing the COLMAP model {} with images {}",
            args.sparse_dir.display(),
            args.images_dir.display()
        )
    })?;
    let views = &summary.plan.views;
    let points: usize = views.iter().map(|v| v.num_points).sum();
    tracing::info!(
        "imported {} views ({} skipped) from the {} model, {:.0} points per view on average, to {}",
        views.len(),
        summary.plan.skipped.len(),
        if summary.model_files.binary {
            ".bin"
        } else {
            ".txt"
        },
        points as f64 / views.len().max(1) as f64,
        summary.out.display()
    );
    let mut sizes: Vec<(usize, usize)> = views.iter().map(|v| v.image_size).collect();
    sizes.sort_unstable();
    sizes.dedup();
    if sizes.len() > 1 {
        tracing::info!(
            "the images have {} sizes ({}x{} .. {}x{}): every stage uses each view at its own size with its own camera",
            sizes.len(),
            sizes[0].0,
            sizes[0].1,
            sizes[sizes.len() - 1].0,
            sizes[sizes.len() - 1].1
        );
    }
    Ok(())
}
