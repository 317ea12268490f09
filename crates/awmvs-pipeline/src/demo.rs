//! [`run_demo`]: the whole pipeline on a built-in synthetic scene, everything under one folder
//! (`awmvs demo`).
//!
//! Synthesize a scene with exact ground truth, reconstruct it with the built-in weights (predict
//! and fuse, as `awmvs reconstruct` does), run the classical plane-sweep baseline through the
//! same fusion, and score both against the ground truth (`awmvs eval depth` and `eval points`).
//! Thresholds of the point metrics are in units of the scene's mean depth interval, because a
//! synthetic scene has no millimetres.

use crate::error::Context;
use crate::evaluate::{EvalTargets, SceneScores, reconstruct_and_evaluate};
use crate::scene::{load_scene, validate_scene, write_synth_scene};
use crate::{PipelineConfig, PipelineError, PredictRun, Progress, Weights};
use awmvs_core::colormap::colorize_depth;
use awmvs_eval::{DepthEvalConfig, PointEvalConfig};
use awmvs_net::DeviceKind;
use awmvs_net::predict::DepthMethod;
use awmvs_synth::SynthConfig;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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
    /// The point and depth metric settings for a scene whose interval is `unit`.
    pub fn configs(
        &self,
        unit: f64,
        depth_num: usize,
    ) -> Result<(PointEvalConfig, DepthEvalConfig), PipelineError> {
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

/// What the demo does (the flags of `awmvs demo`).
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    /// Folder for everything the demo writes.
    pub out: PathBuf,
    /// Views of the synthetic scene.
    pub views: usize,
    /// Image size in pixels.
    pub width: usize,
    pub height: usize,
    /// Seed of the synthetic scene.
    pub seed: u64,
    /// Depth hypotheses per view.
    pub depth_num: usize,
    /// Views per network sample, the reference included.
    pub views_per_sample: usize,
    /// Network weights instead of the built-in ones.
    pub weights: Option<PathBuf>,
    /// Also run the plane-sweep baseline.
    pub baseline: bool,
    /// Compute device of the network.
    pub device: DeviceKind,
    /// The metric thresholds.
    pub metrics: DemoMetrics,
}

/// Depth and cloud metrics of one method on the demo scene.
struct Scores {
    name: &'static str,
    scores: SceneScores,
    dir: PathBuf,
}

impl Scores {
    /// Why there is no cloud, as the summary says it.
    fn no_cloud(&self) -> Option<String> {
        self.scores.fused.as_ref().err().map(PipelineError::chain)
    }
}

/// What [`run_demo`] wrote and found.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoResult {
    /// The summary (also `OUT/summary.txt`).
    pub summary: String,
    /// Why the network's depth maps gave no cloud, when they gave none.
    pub network_no_cloud: Option<String>,
}

/// Synthesizes the scene, reconstructs and scores it with each method and writes everything
/// under `cfg.out` (see the module docs); `progress` hears the synthesis, the predictions and
/// the fusions.
pub fn run_demo(
    cfg: &DemoConfig,
    progress: &mut dyn Progress,
) -> Result<DemoResult, PipelineError> {
    let metrics = &cfg.metrics;
    // Bad thresholds are refused before any work (the interval is positive, so a unit of 1
    // checks the same signs).
    metrics.configs(1.0, cfg.depth_num)?;
    let synth_cfg = SynthConfig {
        num_views: cfg.views,
        width: cfg.width,
        height: cfg.height,
        seed: cfg.seed,
        ..SynthConfig::default()
    };
    synth_cfg.validate()?;
    let scene_dir = cfg.out.join("scene");
    let synth = write_synth_scene(&synth_cfg, &scene_dir, progress)?;
    let scene = load_scene(&scene_dir).context("the synthetic scene failed validation")?;
    let summary =
        validate_scene(&scene_dir, &scene).context("the synthetic scene failed validation")?;
    let previews = cfg.out.join("previews");
    for (view, (depth, range)) in synth.depths.iter().zip(&synth.depth_ranges).enumerate() {
        let picture = colorize_depth(depth, Some((range.min() as f32, range.max() as f32)));
        let path = previews.join(format!("gt_depth_{view:08}.png"));
        awmvs_io::image::write_png_rgb8(&path, &picture)?;
    }

    let mut file = PipelineConfig::default();
    file.predict.views = cfg.views_per_sample;
    file.predict.depth_num = cfg.depth_num;
    file.predict.validate()?;
    file.weights = Some(match &cfg.weights {
        Some(w) => Weights::File(w.clone()),
        None => Weights::Builtin,
    });
    // Thresholds in units of the mean depth interval of the scene's cam files (the range over
    // `synth_cfg.depth_num` planes), the unit `eval depth` counts intervals in.
    let unit = synth
        .depth_ranges
        .iter()
        .map(|r| (r.max() - r.min()) / (synth_cfg.depth_num.max(2) - 1) as f64)
        .sum::<f64>()
        / synth.depth_ranges.len().max(1) as f64;
    let (point_cfg, depth_cfg) = metrics.configs(unit, cfg.depth_num)?;
    let text = toml::to_string_pretty(metrics)?;
    awmvs_io::write_atomic(&cfg.out.join("demo_metrics.toml"), |w| {
        w.write_all(text.as_bytes())
    })?;
    let gt_cloud = awmvs_io::read_ply(&scene_dir.join("gt_points.ply"))?;

    let mut methods = vec![("network", DepthMethod::Network)];
    if cfg.baseline {
        methods.push(("plane_sweep", DepthMethod::PlaneSweep));
    }
    let mut all = Vec::new();
    for (name, method) in methods {
        let dir = cfg.out.join(name);
        let mut f = file.clone();
        f.predict.method = method;
        if method == DepthMethod::PlaneSweep {
            f.weights = Some(Weights::None);
        }
        tracing::info!("{name}: predicting {} views", scene.files.views.len());
        let run = PredictRun {
            device: cfg.device,
            overwrite: true,
            ..PredictRun::default()
        };
        let targets = EvalTargets {
            depth: &depth_cfg,
            points: &point_cfg,
            gt_points: &gt_cloud.positions,
        };
        // A method whose maps do not survive the filters still gets its depth numbers.
        let scores = reconstruct_and_evaluate(&scene, &f, &dir, &run, targets, progress)?;
        write_json(
            &dir.join("eval_depth.json"),
            &serde_json::to_value(&scores.depth)?,
        )?;
        match &scores.points {
            Some(e) => write_json(&dir.join("eval_points.json"), &e.report.to_json())?,
            None => tracing::warn!(
                "{name}: {}",
                scores
                    .fused
                    .as_ref()
                    .err()
                    .map_or_else(String::new, PipelineError::chain)
            ),
        }
        all.push(Scores { name, scores, dir });
    }

    let text = report(
        cfg,
        &summary.to_string(),
        (unit, synth_cfg.depth_num),
        metrics.tau_intervals.get(1).copied(),
        &all,
        synth.gt_points.len(),
    );
    awmvs_io::write_atomic(&cfg.out.join("summary.txt"), |w| {
        w.write_all(text.as_bytes())
    })?;
    Ok(DemoResult {
        summary: text,
        network_no_cloud: all.first().and_then(Scores::no_cloud),
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), PipelineError> {
    let text = serde_json::to_string_pretty(value)?;
    awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))
}

fn report(
    cfg: &DemoConfig,
    scene_summary: &str,
    (unit, synth_planes): (f64, usize),
    f_tau_intervals: Option<f64>,
    scores: &[Scores],
    gt_points: usize,
) -> String {
    let mut s = String::new();
    let f_label = f_tau_intervals.map_or("F".to_string(), |t| format!("F@{t}int"));
    let _ = writeln!(s, "awmvs demo: {}", cfg.out.display());
    let _ = writeln!(s, "{scene_summary}");
    let _ = writeln!(
        s,
        "ground truth: {} cloud points ({}); {} planes swept per view; unit of the thresholds \
         below: the scene's depth interval, {unit:.4} (its range over {} planes)",
        gt_points,
        cfg.out.join("scene/gt_points.ply").display(),
        cfg.depth_num,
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
        let d = &m.scores.depth.overall;
        let share = |k: usize| {
            d.interval_thresholds
                .get(k)
                .map_or("-".to_string(), |t| format!("{:.1}%", 100.0 * t.share))
        };
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.3}", v / unit));
        let mae = d
            .mean_abs_error_intervals
            .map_or("-".to_string(), |v| format!("{v:.3}"));
        let cloud = match (&m.scores.fused, &m.scores.points) {
            (Ok(f), Some(e)) => {
                let p = &e.report;
                format!(
                    "{:>9} {:>11} {:>11} {:>9} {:>9}",
                    f.cloud.len(),
                    opt(p.accuracy),
                    opt(p.completeness),
                    opt(p.overall),
                    p.scores
                        .get(1)
                        .map_or("-".to_string(), |t| format!("{:.1}%", 100.0 * t.fscore))
                )
            }
            _ => format!("{:>9} {:>11} {:>11} {:>9} {:>9}", 0, "-", "-", "-", "-"),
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
        if let Some(e) = m.no_cloud() {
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
        cfg.out.join("previews").display()
    );
    s
}
