//! `awmvs demo`: the whole pipeline on a built-in synthetic scene, everything under one folder.
//!
//! Synthesize a scene with exact ground truth, reconstruct it with the built-in weights (predict
//! and fuse, as `awmvs reconstruct` does), run the classical plane-sweep baseline through the
//! same fusion, and score both against the ground truth (`awmvs eval depth` and `eval points`).
//! Thresholds of the point metrics are in units of the scene's mean depth interval, because a
//! synthetic scene has no millimetres.

use crate::commands::info;
use crate::commands::predict::predict_scene;
use crate::commands::reconstruct::fuse_folder;
use anyhow::{Context, Result};
use awmvs_core::colormap::colorize_depth;
use awmvs_eval::{DepthEvalConfig, DepthReport, PointEvalConfig, PointReport};
use awmvs_net::DeviceKind;
use awmvs_net::predict::DepthMethod;
use awmvs_pipeline::{PipelineConfig, PredictRun, Weights};
use awmvs_synth::SynthConfig;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Synthesize a scene and run everything awmvs can do on it; writes under one folder.
///
/// Synthesize a scene, reconstruct it with the built-in weights and with the plane-sweep
/// baseline, score both against the ground truth, write pictures and print a summary.
///
/// Writes OUT/scene (the synthetic scene, MVSNet layout, GT depth and GT cloud), OUT/network and
/// OUT/plane_sweep (depth/confidence maps, previews, masks, points.ply, eval JSON and
/// histograms), OUT/previews (GT depth pictures) and OUT/summary.txt.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for everything the demo writes (created; existing files are replaced).
    #[arg(long, default_value = "awmvs-demo")]
    pub out: PathBuf,
    /// Number of views of the synthetic scene.
    #[arg(long, default_value_t = 7)]
    pub views: usize,
    /// Image width in pixels (the built-in weights were trained on 160x128 scenes).
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Image height in pixels.
    #[arg(long, default_value_t = 128)]
    pub height: usize,
    /// Seed of the synthetic scene (the built-in weights never saw seed 7's scene).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Depth hypotheses per view.
    #[arg(long, default_value_t = 48)]
    pub depth_num: usize,
    /// Views per network sample, the reference included.
    #[arg(long, default_value_t = 3)]
    pub views_per_sample: usize,
    /// Network weights instead of the built-in ones.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Skip the plane-sweep baseline.
    #[arg(long)]
    pub no_baseline: bool,
    /// Compute device: cpu, wgpu or cuda.
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    /// TOML with the metric thresholds ([`DemoMetrics`]' fields); the flags below override it.
    /// The effective table is written to OUT/demo_metrics.toml.
    #[arg(long)]
    pub metrics_config: Option<PathBuf>,
    /// Voxel size of the clouds before `eval points`, in depth intervals [default: 0.25].
    #[arg(long)]
    pub downsample_intervals: Option<f64>,
    /// Distances beyond this are outliers in `eval points`, in depth intervals [default: 20].
    #[arg(long)]
    pub max_dist_intervals: Option<f64>,
    /// F-score thresholds of `eval points`, in depth intervals [default: 1,2,5].
    #[arg(long, value_delimiter = ',')]
    pub tau_intervals: Option<Vec<f64>>,
    /// Absolute depth-error thresholds of `eval depth`, in depth intervals [default: 1,2,4].
    #[arg(long, value_delimiter = ',')]
    pub depth_thresholds_intervals: Option<Vec<f64>>,
}

/// The demo's metric thresholds, in units of the scene's mean depth interval: a synthetic
/// scene has no millimetres, and its interval plays the part of DTU's 2.5 mm plane spacing.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemoMetrics {
    /// Voxel size of both clouds before `eval points` (DTU: 0.2 mm, a tenth of its interval;
    /// a quarter keeps the demo's clouds fast to score).
    pub downsample_intervals: f64,
    /// Distances beyond this are outliers (DTU: 20 mm, 8 intervals; a coarse 160x128 scene
    /// needs more room).
    pub max_dist_intervals: f64,
    /// F-score thresholds (the summary's F column is the second).
    pub tau_intervals: Vec<f64>,
    /// Absolute depth-error thresholds of `eval depth`.
    pub depth_thresholds_intervals: Vec<f64>,
}

impl Default for DemoMetrics {
    fn default() -> Self {
        Self {
            downsample_intervals: 0.25,
            max_dist_intervals: 20.0,
            tau_intervals: vec![1.0, 2.0, 5.0],
            depth_thresholds_intervals: vec![1.0, 2.0, 4.0],
        }
    }
}

impl DemoMetrics {
    /// The file's values (or the defaults), with the flags that were given on top.
    fn from_args(args: &Args) -> Result<Self> {
        let mut m: DemoMetrics = super::eval::load_toml(args.metrics_config.as_deref())?;
        if let Some(v) = args.downsample_intervals {
            m.downsample_intervals = v;
        }
        if let Some(v) = args.max_dist_intervals {
            m.max_dist_intervals = v;
        }
        if let Some(v) = &args.tau_intervals {
            m.tau_intervals = v.clone();
        }
        if let Some(v) = &args.depth_thresholds_intervals {
            m.depth_thresholds_intervals = v.clone();
        }
        Ok(m)
    }

    /// The point and depth metric settings for a scene whose interval is `unit`.
    fn configs(&self, unit: f64, depth_num: usize) -> Result<(PointEvalConfig, DepthEvalConfig)> {
        let point_cfg = PointEvalConfig {
            downsample: self.downsample_intervals * unit,
            max_dist: self.max_dist_intervals * unit,
            tau: self.tau_intervals.iter().map(|t| t * unit).collect(),
            ..PointEvalConfig::default()
        };
        point_cfg
            .validate()
            .context("in the demo's metric thresholds")?;
        let depth_cfg = DepthEvalConfig {
            abs_thresholds: self
                .depth_thresholds_intervals
                .iter()
                .map(|t| t * unit)
                .collect(),
            depth_num,
            ..DepthEvalConfig::default()
        };
        depth_cfg
            .validate()
            .context("in the demo's metric thresholds")?;
        Ok((point_cfg, depth_cfg))
    }
}

/// Depth and cloud metrics of one method on the demo scene.
struct Scores {
    name: &'static str,
    depth: DepthReport,
    /// The fused cloud's metrics and size, or why fusion left nothing.
    cloud: Result<(PointReport, usize), String>,
    dir: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let metrics = DemoMetrics::from_args(&args)?;
    // Bad thresholds are refused before any work (the interval is positive, so a unit of 1
    // checks the same signs).
    metrics.configs(1.0, args.depth_num)?;
    let cfg = SynthConfig {
        num_views: args.views,
        width: args.width,
        height: args.height,
        seed: args.seed,
        ..SynthConfig::default()
    };
    cfg.validate()?;
    let scene_dir = args.out.join("scene");
    let synth = super::synth::write_one(&cfg, &scene_dir)?;
    let summary = info::inspect(&scene_dir, &info::LayoutArgs::default())
        .context("the synthetic scene failed validation")?;
    let previews = args.out.join("previews");
    for (view, (depth, range)) in synth.depths.iter().zip(&synth.depth_ranges).enumerate() {
        let picture = colorize_depth(depth, Some((range.min() as f32, range.max() as f32)));
        let path = previews.join(format!("gt_depth_{view:08}.png"));
        awmvs_io::image::write_png_rgb8(&path, &picture)?;
    }
    let scene = info::load(&scene_dir, &info::LayoutArgs::default())?;

    let mut file = PipelineConfig::default();
    file.predict.views = args.views_per_sample;
    file.predict.depth_num = args.depth_num;
    file.predict.validate()?;
    file.weights = Some(match &args.weights {
        Some(w) => Weights::File(w.clone()),
        None => Weights::Builtin,
    });
    // Thresholds in units of the mean depth interval of the scene's cam files (the range over
    // `cfg.depth_num` planes), the unit `eval depth` counts intervals in.
    let unit = synth
        .depth_ranges
        .iter()
        .map(|r| (r.max() - r.min()) / (cfg.depth_num.max(2) - 1) as f64)
        .sum::<f64>()
        / synth.depth_ranges.len().max(1) as f64;
    let (point_cfg, depth_cfg) = metrics.configs(unit, args.depth_num)?;
    let text = toml::to_string_pretty(&metrics)?;
    awmvs_io::write_atomic(&args.out.join("demo_metrics.toml"), |w| {
        w.write_all(text.as_bytes())
    })?;
    let gt_cloud = awmvs_io::read_ply(&scene_dir.join("gt_points.ply"))?;

    let mut methods = vec![("network", DepthMethod::Network)];
    if !args.no_baseline {
        methods.push(("plane_sweep", DepthMethod::PlaneSweep));
    }
    let mut scores = Vec::new();
    for (name, method) in methods {
        let dir = args.out.join(name);
        let mut f = file.clone();
        f.predict.method = method;
        if method == DepthMethod::PlaneSweep {
            f.weights = Some(Weights::None);
        }
        tracing::info!("{name}: predicting {} views", scene.files.views.len());
        let run = PredictRun {
            device: args.device,
            overwrite: true,
            ..PredictRun::default()
        };
        predict_scene(&scene, &f, &dir, &run)?;
        let depth = awmvs_eval::eval_depth(&dir, &scene, &depth_cfg)
            .with_context(|| format!("evaluating the depth maps of {}", dir.display()))?;
        write_json(&dir.join("eval_depth.json"), &serde_json::to_value(&depth)?)?;
        // A method whose maps do not survive the filters still gets its depth numbers.
        let cloud = match fuse_folder(&dir, &f.fusion) {
            Ok(fused) => {
                let e = awmvs_eval::eval_points(
                    &fused.cloud.positions,
                    &gt_cloud.positions,
                    &point_cfg,
                    None,
                    None,
                )
                .with_context(|| format!("evaluating {}", dir.join("points.ply").display()))?;
                write_json(&dir.join("eval_points.json"), &e.report.to_json())?;
                Ok((e.report, fused.cloud.len()))
            }
            Err(err) => {
                tracing::warn!("{name}: {err:#}");
                Err(format!("{err:#}"))
            }
        };
        scores.push(Scores {
            name,
            depth,
            cloud,
            dir,
        });
    }

    let text = report(
        &args,
        &summary.to_string(),
        (unit, cfg.depth_num),
        metrics.tau_intervals.get(1).copied(),
        &scores,
        &synth,
    );
    awmvs_io::write_atomic(&args.out.join("summary.txt"), |w| {
        w.write_all(text.as_bytes())
    })?;
    print!("{text}");
    if let Some(Err(e)) = scores.first().map(|m| &m.cloud) {
        anyhow::bail!("the network's depth maps left no fused points: {e}");
    }
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))
}

fn report(
    args: &Args,
    scene_summary: &str,
    (unit, synth_planes): (f64, usize),
    f_tau_intervals: Option<f64>,
    scores: &[Scores],
    synth: &awmvs_synth::SynthScene,
) -> String {
    let mut s = String::new();
    let f_label = f_tau_intervals.map_or("F".to_string(), |t| format!("F@{t}int"));
    let _ = writeln!(s, "awmvs demo: {}", args.out.display());
    let _ = writeln!(s, "{scene_summary}");
    let _ = writeln!(
        s,
        "ground truth: {} cloud points ({}); {} planes swept per view; unit of the thresholds \
         below: the scene's depth interval, {unit:.4} (its range over {} planes)",
        synth.gt_points.len(),
        args.out.join("scene/gt_points.ply").display(),
        args.depth_num,
        synth_planes,
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<12} {:>9} {:>11} {:>9} {:>9} {:>9} {:>11} {:>11} {:>9} {:>9}",
        "method",
        "coverage",
        "MAE [int]",
        "<=1 int",
        "<=3 int",
        "points",
        "accuracy",
        "complete",
        "overall",
        f_label
    );
    for m in scores {
        let d = &m.depth.overall;
        let share = |k: usize| {
            d.interval_thresholds
                .get(k)
                .map_or("-".to_string(), |t| format!("{:.1}%", 100.0 * t.share))
        };
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.3}", v / unit));
        let mae = d
            .mean_abs_error_intervals
            .map_or("-".to_string(), |v| format!("{v:.3}"));
        let cloud = match &m.cloud {
            Ok((p, n)) => format!(
                "{:>9} {:>11} {:>11} {:>9} {:>9}",
                n,
                opt(p.accuracy),
                opt(p.completeness),
                opt(p.overall),
                p.scores
                    .get(1)
                    .map_or("-".to_string(), |t| format!("{:.1}%", 100.0 * t.fscore))
            ),
            Err(_) => format!("{:>9} {:>11} {:>11} {:>9} {:>9}", 0, "-", "-", "-", "-"),
        };
        let _ = writeln!(
            s,
            "{:<12} {:>8.1}% {:>11} {:>9} {:>9} {cloud}",
            m.name,
            100.0 * d.coverage,
            mae,
            share(0),
            share(1),
        );
    }
    for m in scores {
        if let Err(e) = &m.cloud {
            let _ = writeln!(s, "{}: no cloud: {e}", m.name);
        }
    }
    let _ = writeln!(
        s,
        "\naccuracy/completeness/overall: DTU protocol, mean distances in intervals; {f_label}: \
         F-score at the second threshold of demo_metrics.toml. Depth maps: all GT-valid pixels, \
         before filtering."
    );
    for m in scores {
        let _ = writeln!(
            s,
            "{}: {} (points.ply, depth/, confidence/, previews/, masks/, eval_*.json)",
            m.name,
            m.dir.display()
        );
    }
    let _ = writeln!(
        s,
        "pictures: {} (GT depth), <method>/previews (predicted depth and confidence)",
        args.out.join("previews").display()
    );
    s
}
