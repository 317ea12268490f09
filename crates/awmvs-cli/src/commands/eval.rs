//! `awmvs eval depth` and `awmvs eval points`: metrics of predicted depth maps and point clouds
//! (the work is in awmvs-eval; this parses flags, prints, and writes the JSON and PNG files).

use crate::commands::info::{CamFormatName, LayoutArgs, LayoutName};
use anyhow::{Context, Result};
use awmvs_eval::{DepthEvalConfig, ObsMask, PointEvalConfig};
use awmvs_io::{CamFormat, LayoutKind, PlyFormat, PointCloud};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Metrics: `eval depth` (depth maps vs GT) and `eval points` (DTU accuracy/completeness, F-score).
///
/// Evaluate a reconstruction: depth maps against GT depth maps, or a point cloud against a GT
/// cloud (DTU protocol + Tanks-and-Temples F-score).
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Depth maps: per view and overall coverage, mean/median |error|, and the share of
    /// GT-valid pixels within absolute thresholds and within multiples of the depth interval
    /// (a missing prediction is a miss). Predictions are PRED_DIR/NNNNNNNN.pfm (or in
    /// PRED_DIR/depth/ or PRED_DIR/depth_est/), matched to views by id, at any resolution: one
    /// of another size or crop is scored on its own pixels, each mapped onto the GT through its
    /// camera (cams/NNNNNNNN_cam.txt beside its folder) and the scene's, the GT interpolated
    /// there (GT depth edges and holes left out).
    Depth(DepthArgs),
    /// Point clouds, DTU protocol: thin PRED to a minimum spacing (random greedy order, seeded),
    /// accuracy = mean PRED→GT distance below --max-dist (inside the observability mask when
    /// given), completeness = GT→PRED likewise (GT above the ground plane when given),
    /// overall = their mean; plus precision/recall/F-score at each τ.
    Points(PointsArgs),
}

#[derive(Debug, clap::Args)]
pub struct DepthArgs {
    /// Folder of predicted depth maps (NNNNNNNN.pfm, or a depth/ or depth_est/ subfolder of them).
    pub pred_dir: PathBuf,
    /// The scene folder with the GT depth maps and cameras.
    pub scene: PathBuf,
    #[command(flatten)]
    pub layout: LayoutArgs,
    /// A TOML file with fields of the depth-eval config (unknown fields are an error); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Absolute error thresholds in scene units, comma-separated (default 1,2,4: mm on DTU).
    #[arg(long, value_delimiter = ',')]
    pub abs_thresholds: Option<Vec<f64>>,
    /// Thresholds in multiples of each view's depth interval, comma-separated (default 1,3).
    #[arg(long, value_delimiter = ',')]
    pub interval_multiples: Option<Vec<f64>>,
    /// Write the full report (per view and overall) as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Histogram PNG of absolute errors (default: beside the JSON as <stem>_histogram.png, else
    /// PRED_DIR/error_histogram.png). Bins and counts are in the JSON and on stdout.
    #[arg(long)]
    pub histogram: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct PointsArgs {
    /// The predicted cloud (PLY).
    pub pred: PathBuf,
    /// The ground-truth cloud (PLY; DTU: Points/stl/stl{scan:03}_total.ply).
    pub gt: PathBuf,
    /// A TOML file with fields of the point-eval config (unknown fields are an error); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// F-score thresholds τ in scene units, comma-separated or repeated (default 1,2,5).
    /// JSON keys are written as precision@τ, recall@τ, fscore@τ (e.g. fscore@5).
    #[arg(long, value_delimiter = ',')]
    pub tau: Option<Vec<f64>>,
    /// Outlier cut in scene units: distances at or above it are left out of the means (default 20).
    #[arg(long)]
    pub max_dist: Option<f64>,
    /// Minimum spacing the prediction is thinned to, scene units (default 0.2; 0 disables).
    #[arg(long)]
    pub downsample: Option<f64>,
    /// DTU observability mask, ObsMask/ObsMask{scan}_10.mat (MAT v5, read directly).
    #[arg(long)]
    pub mask: Option<PathBuf>,
    /// DTU ground plane, ObsMask/Plane{scan}.mat (variable P).
    #[arg(long)]
    pub plane: Option<PathBuf>,
    /// Seed of the thinning order (default 0): the same seed gives the same numbers.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the report as JSON here (keys accuracy, completeness, overall, precision@τ, …).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Histogram PNG of the distances, PRED→GT above and GT→PRED below (default: beside the
    /// JSON as <stem>_histogram.png; none without --json).
    #[arg(long)]
    pub histogram: Option<PathBuf>,
    /// Write the thinned prediction (binary PLY) here, e.g. to score it with another tool.
    #[arg(long)]
    pub save_downsampled: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    match args.what {
        What::Depth(a) => run_depth(a),
        What::Points(a) => run_points(a),
    }
}

/// `T` from a TOML file (unknown fields rejected by `T`), or `T::default()` without one.
pub fn load_toml<T: DeserializeOwned + Default>(path: Option<&Path>) -> Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("in {}", path.display()))
}

/// `<dir>/<stem>_histogram.png` beside a JSON path.
fn beside(json: &Path) -> PathBuf {
    let stem = json
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "eval".into());
    json.with_file_name(format!("{stem}_histogram.png"))
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))?;
    tracing::info!("wrote {}", path.display());
    Ok(())
}

fn write_histogram(path: &Path, hists: &[&awmvs_eval::Histogram]) -> Result<()> {
    let img = awmvs_eval::render_histograms(hists).map_err(anyhow::Error::msg)?;
    awmvs_io::write_png_rgb8(path, &img)?;
    tracing::info!("wrote {}", path.display());
    Ok(())
}

/// The scene for depth evaluation. Like `info`, but a DTU layout without --scan is
/// auto-detected (first scan): the light index does not matter for GT depths.
fn load_scene(dir: &Path, layout: &LayoutArgs) -> Result<awmvs_io::Scene> {
    let kind = match layout.layout {
        None => None,
        Some(LayoutName::Mvsnet) => Some(LayoutKind::Mvsnet),
        Some(LayoutName::Blendedmvs) => Some(LayoutKind::BlendedMvs),
        Some(LayoutName::Dtu) => layout.scan.map(|scan| LayoutKind::DtuTraining {
            scan,
            light: layout.light,
        }),
    };
    let cam_format = match layout.cam_format {
        CamFormatName::Mvsnet => CamFormat::Mvsnet,
        CamFormatName::MinMax => CamFormat::PatchmatchMinMax,
    };
    let files = awmvs_io::locate(dir, kind)?;
    for n in &files.notes {
        tracing::info!("{n}");
    }
    Ok(awmvs_io::load_scene(&files, cam_format)?)
}

fn run_depth(a: DepthArgs) -> Result<()> {
    let mut cfg: DepthEvalConfig = load_toml(a.config.as_deref())?;
    if let Some(v) = a.abs_thresholds {
        cfg.abs_thresholds = v;
    }
    if let Some(v) = a.interval_multiples {
        cfg.interval_multiples = v;
    }
    cfg.validate()?;
    let scene = load_scene(&a.scene, &a.layout)?;
    let t = Instant::now();
    let report = awmvs_eval::eval_depth(&a.pred_dir, &scene, &cfg).with_context(|| {
        format!(
            "evaluating {} against {}",
            a.pred_dir.display(),
            a.scene.display()
        )
    })?;
    tracing::info!(
        "evaluated {} views in {:.2} s",
        report.views.len(),
        t.elapsed().as_secs_f64()
    );
    print!("{}", report.table());
    if let Some(path) = &a.json {
        write_json(path, &serde_json::to_value(&report)?)?;
    }
    let hist = a
        .histogram
        .or_else(|| a.json.as_deref().map(beside))
        .unwrap_or_else(|| a.pred_dir.join("error_histogram.png"));
    write_histogram(&hist, &[&report.histogram])?;
    Ok(())
}

fn run_points(a: PointsArgs) -> Result<()> {
    let mut cfg: PointEvalConfig = load_toml(a.config.as_deref())?;
    if let Some(v) = a.tau {
        cfg.tau = v;
    }
    if let Some(v) = a.max_dist {
        cfg.max_dist = v;
    }
    if let Some(v) = a.downsample {
        cfg.downsample = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    cfg.validate()?;
    let t = Instant::now();
    let pred: PointCloud = awmvs_io::read_ply(&a.pred)?;
    let gt = awmvs_io::read_ply(&a.gt)?;
    let mask = a.mask.as_deref().map(ObsMask::read).transpose()?;
    let plane = a.plane.as_deref().map(awmvs_eval::read_plane).transpose()?;
    tracing::info!(
        "read {} predicted and {} GT points in {:.2} s",
        pred.len(),
        gt.len(),
        t.elapsed().as_secs_f64()
    );
    let t = Instant::now();
    let e = awmvs_eval::eval_points(&pred.positions, &gt.positions, &cfg, mask.as_ref(), plane)
        .with_context(|| format!("evaluating {} against {}", a.pred.display(), a.gt.display()))?;
    tracing::info!("evaluated in {:.2} s", t.elapsed().as_secs_f64());
    print!("{}", e.report.table());
    if let Some(path) = &a.json {
        write_json(path, &e.report.to_json())?;
    }
    if let Some(path) = a.histogram.or_else(|| a.json.as_deref().map(beside)) {
        let [h0, h1] = &e.report.histograms;
        write_histogram(&path, &[h0, h1])?;
    }
    if let Some(path) = &a.save_downsampled {
        let pick = |i: &usize| pred.positions[*i];
        let thinned = PointCloud {
            positions: e.downsampled.iter().map(pick).collect(),
            colors: pred.colors.as_ref().map(|c| {
                e.downsampled
                    .iter()
                    .map(|&i| c.get(i).copied().unwrap_or_default())
                    .collect()
            }),
            normals: None,
            scalars: Vec::new(),
        };
        awmvs_io::write_ply(path, &thinned, PlyFormat::BinaryLittleEndian)?;
        tracing::info!(
            "wrote {} thinned points to {}",
            thinned.len(),
            path.display()
        );
    }
    Ok(())
}
