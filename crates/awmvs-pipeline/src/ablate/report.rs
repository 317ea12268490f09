//! Per-run results (`eval.json`), their aggregation over seeds, `report.md` and `ablation.png`.

use super::config::{AblateConfig, EvalSettings, Variant, sampling_name};
use crate::PipelineError;
use awmvs_train::{Bar, BarPanel, DataConfig};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The metrics of one held-out scene, or their mean over scenes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Mean |depth error| in depth intervals (one hypothesis spacing), over covered pixels.
    pub mae_intervals: Option<f64>,
    /// Share (0..1) of GT-valid pixels within 1 interval (misses count).
    pub within_1: Option<f64>,
    /// Share (0..1) within 3 intervals.
    pub within_3: Option<f64>,
    /// Fused cloud → GT cloud mean distance (scene units).
    pub accuracy: Option<f64>,
    /// GT cloud → fused cloud mean distance.
    pub completeness: Option<f64>,
    /// (accuracy + completeness) / 2.
    pub overall: Option<f64>,
}

/// Metric keys in table order, with their column headers and bar-chart titles.
pub const METRICS: [(&str, &str, &str); 6] = [
    (
        "accuracy",
        "Acc.",
        "accuracy (scene units, lower is better)",
    ),
    ("completeness", "Comp.", "completeness (lower is better)"),
    ("overall", "Overall", "overall (lower is better)"),
    (
        "mae_intervals",
        "MAE (intervals)",
        "depth MAE (intervals, lower is better)",
    ),
    (
        "within_1",
        "≤ 1 interval (%)",
        "within 1 interval (%, higher is better)",
    ),
    (
        "within_3",
        "≤ 3 intervals (%)",
        "within 3 intervals (%, higher is better)",
    ),
];

impl Metrics {
    /// The value of a [`METRICS`] key; shares in percent.
    pub fn get(&self, key: &str) -> Option<f64> {
        match key {
            "mae_intervals" => self.mae_intervals,
            "within_1" => self.within_1.map(|v| 100.0 * v),
            "within_3" => self.within_3.map(|v| 100.0 * v),
            "accuracy" => self.accuracy,
            "completeness" => self.completeness,
            "overall" => self.overall,
            _ => None,
        }
    }

    /// The mean over `all` of each metric, over the entries that have it.
    pub fn mean_of(all: &[Metrics]) -> Metrics {
        let m = |f: fn(&Metrics) -> Option<f64>| {
            let v: Vec<f64> = all.iter().filter_map(f).collect();
            mean_std(&v).map(|s| s.mean)
        };
        Metrics {
            mae_intervals: m(|x| x.mae_intervals),
            within_1: m(|x| x.within_1),
            within_3: m(|x| x.within_3),
            accuracy: m(|x| x.accuracy),
            completeness: m(|x| x.completeness),
            overall: m(|x| x.overall),
        }
    }
}

/// One held-out scene's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneResult {
    pub scene: usize,
    pub seed: u64,
    /// Points of the fused cloud (0: no pixel passed the filters; no point metrics).
    pub fused_points: usize,
    /// GT-valid pixels with a prediction.
    pub coverage: f64,
    #[serde(flatten)]
    pub metrics: Metrics,
}

/// `runs/<variant>_s<seed>/eval.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEval {
    pub variant: String,
    pub loss: String,
    pub use_offset: bool,
    pub seed: u64,
    /// The step of the checkpoint evaluated (the run's last).
    pub final_step: u64,
    pub checkpoint: PathBuf,
    /// Wall time of training in the invocation(s) that did it (0 when it was already done).
    pub train_seconds: f64,
    pub eval_seconds: f64,
    /// The evaluation settings used: a run is re-evaluated when they change.
    pub eval: EvalSettings,
    pub scenes: Vec<SceneResult>,
    /// Mean over the held-out scenes.
    pub mean: Metrics,
    /// The run's effective training config (TOML): what a result carried to another machine
    /// (`awmvs ablate --results`) is matched against. Absent in results from before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_toml: Option<String>,
}

/// Mean and sample standard deviation (n − 1; `None` for a single value) of some values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanStd {
    pub mean: f64,
    pub std: Option<f64>,
    pub n: usize,
}

/// Mean ± sample standard deviation of `values` (`None` when empty).
pub fn mean_std(values: &[f64]) -> Option<MeanStd> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let std = (n > 1).then(|| {
        let ss: f64 = values.iter().map(|v| (v - mean) * (v - mean)).sum();
        (ss / (n - 1) as f64).sqrt()
    });
    Some(MeanStd { mean, std, n })
}

/// One variant over its seeds.
#[derive(Debug, Clone)]
pub struct VariantSummary {
    pub variant: Variant,
    pub runs: Vec<RunEval>,
}

impl VariantSummary {
    /// Mean ± std over the seeds of a [`METRICS`] key.
    pub fn stat(&self, key: &str) -> Option<MeanStd> {
        let v: Vec<f64> = self.runs.iter().filter_map(|r| r.mean.get(key)).collect();
        mean_std(&v)
    }

    /// `mean ± std`, `mean (n=1)`, with ` (n=k of N)` when some runs have no value; `–` for none.
    pub fn cell(&self, key: &str) -> String {
        let Some(s) = self.stat(key) else {
            return "–".into();
        };
        let mut cell = match s.std {
            Some(sd) => format!("{:.4} ± {:.4}", s.mean, sd),
            None => format!("{:.4}", s.mean),
        };
        if s.n < self.runs.len() || s.n == 1 {
            let _ = write!(cell, " (n={} of {})", s.n, self.runs.len());
        }
        cell
    }
}

/// What the report says about how it was made.
#[derive(Debug, Clone)]
pub struct Provenance {
    pub command: String,
    pub commit: String,
    pub out: PathBuf,
}

/// `git rev-parse HEAD` of the working directory, with `(dirty)` for uncommitted changes to
/// tracked files; the report says when it cannot tell.
pub fn commit() -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(hash) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            format!(
                "{hash}{} (awmvs {})",
                if dirty { " (dirty)" } else { "" },
                env!("CARGO_PKG_VERSION")
            )
        }
        None => format!(
            "unknown: not run inside a git checkout (awmvs {})",
            env!("CARGO_PKG_VERSION")
        ),
    }
}

/// `report.md`.
pub fn markdown(
    cfg: &AblateConfig,
    eval: &EvalSettings,
    summaries: &[VariantSummary],
    prov: &Provenance,
) -> String {
    let t = &cfg.train;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Ablation of the loss and of the offset module (paper Tables 3 and 4), synthetic scenes\n"
    );
    let _ = writeln!(s, "- command: `{}`", prov.command);
    let _ = writeln!(s, "- commit: {}", prov.commit);
    let _ = writeln!(
        s,
        "- effective config: `{}` (per run: `runs/<variant>_s<seed>/train.toml`, results in `eval.json`)",
        prov.out.join("ablate.toml").display()
    );
    let steps = |spe: usize| {
        if spe == 0 {
            format!("{} epochs of one pass over the samples", t.epochs)
        } else {
            format!(
                "{} epochs × {} steps = {} steps",
                t.epochs,
                spe,
                t.epochs * spe
            )
        }
    };
    let _ = writeln!(
        s,
        "- budget (every run, unless a variant overrides it): {}, batch {}, {}x{} crops, {} views, D = {} ({} sampling), Adam lr {} ({:?} schedule), device {:?}",
        steps(t.steps_per_epoch),
        t.optim.batch_size,
        t.sample.crop_width,
        t.sample.crop_height,
        t.sample.views,
        t.net.num_hypotheses_train,
        sampling_name(t.net.depth_sampling),
        t.optim.lr,
        t.optim.schedule,
        t.device
    );
    let overrides: Vec<String> = cfg
        .variants
        .iter()
        .filter(|v| !v.train.is_empty())
        .map(|v| format!("`{}`: `{}`", v.name, toml::Value::Table(v.train.clone())))
        .collect();
    if !overrides.is_empty() {
        let _ = writeln!(s, "- variant overrides: {}", overrides.join("; "));
    }
    let data = match &t.data {
        DataConfig::Synthetic(d) => format!(
            "{} synthetic scenes from data seed {} (scene k: `scene_seed({}, k)`), validation {:?}",
            d.num_scenes, d.seed, d.seed, d.val
        ),
        other => format!("{other:?}"),
    };
    let _ = writeln!(s, "- training data (the same for every run): {data}");
    let _ = writeln!(
        s,
        "- training seeds (weight init, sample order, crops): {:?}",
        cfg.seeds
    );
    let scene_seeds: Vec<u64> = (0..eval.num_scenes)
        .map(|k| eval.scene_config(k).seed)
        .collect();
    let _ = writeln!(
        s,
        "- held-out scenes: {} from eval seed {} (scene seeds {:?}), {}x{}, {} views; predicted with {} views, D = {} over each view's GT range; fused with `{}` consistency (confidence ≥ {}, levels {}–{}, {} px and {} relative depth per level); point metrics with thinning {}, outlier cut {} (scene units)",
        eval.num_scenes,
        eval.seed,
        scene_seeds,
        eval.synth.width,
        eval.synth.height,
        eval.synth.num_views,
        eval.predict.views,
        eval.predict.depth_num,
        eval.fusion.method,
        eval.fusion.conf_threshold,
        eval.fusion.min_level,
        eval.fusion.max_level,
        eval.fusion.reproj_px_per_level,
        eval.fusion.rel_depth_per_level,
        eval.points.downsample,
        eval.points.max_dist
    );
    let (train_s, eval_s) = summaries
        .iter()
        .flat_map(|v| &v.runs)
        .fold((0.0, 0.0), |a, r| {
            (a.0 + r.train_seconds, a.1 + r.eval_seconds)
        });
    let _ = writeln!(
        s,
        "- wall time recorded: {:.0} s training, {:.0} s evaluation (runs finished by an earlier invocation keep their times)\n",
        train_s, eval_s
    );
    let _ = writeln!(
        s,
        "Every cell is the mean ± sample standard deviation (n − 1) over the training seeds of each run's mean over the held-out scenes. Accuracy, completeness and overall are in scene units (the objects span about 3); an interval is one hypothesis spacing of the evaluation sweep. The depth of `l1` is the soft-argmin, of the others the mode plane plus its offset (the mode plane without the offset module). A cell marked n=k has fewer values than runs (an empty fused cloud has no point metrics).\n"
    );

    let header = |s: &mut String, first: &[&str]| {
        let cols: Vec<&str> = first
            .iter()
            .copied()
            .chain(METRICS.iter().map(|m| m.1))
            .collect();
        let _ = writeln!(s, "| {} |", cols.join(" | "));
        let _ = writeln!(s, "|{}", "---|".repeat(cols.len()));
    };
    let cells = |v: &VariantSummary| -> String {
        METRICS
            .iter()
            .map(|m| v.cell(m.0))
            .collect::<Vec<_>>()
            .join(" | ")
    };

    let _ = writeln!(s, "## Table 3 analogue: loss functions\n");
    let _ = writeln!(
        s,
        "Paper (DTU, mm): L1 0.423 / 0.408 / 0.416, CE (+ offsets) 0.385 / 0.372 / 0.379, W 0.364 / 0.354 / 0.359.\n"
    );
    header(&mut s, &["Loss", "variant"]);
    for v in summaries.iter().filter(|v| v.variant.tables().contains(&3)) {
        let _ = writeln!(
            s,
            "| {} | `{}` | {} |",
            v.variant.label(),
            v.variant.name,
            cells(v)
        );
    }
    let _ = writeln!(s, "\n## Table 4 analogue: the offset module\n");
    let _ = writeln!(
        s,
        "Paper (DTU, mm): W × 0.385 / 0.368 / 0.377, W ✓ 0.364 / 0.354 / 0.359, CE × 0.395 / 0.378 / 0.386, CE ✓ 0.385 / 0.372 / 0.379.\n"
    );
    header(&mut s, &["Loss", "Offsets", "variant"]);
    let mut t4: Vec<&VariantSummary> = summaries
        .iter()
        .filter(|v| v.variant.tables().contains(&4))
        .collect();
    // Grouped as in the paper: W rows first, without before with offsets.
    t4.sort_by_key(|v| {
        (
            v.variant.label() != "W",
            v.variant.label(),
            v.variant.use_offset,
        )
    });
    for v in t4 {
        let _ = writeln!(
            s,
            "| {} | {} | `{}` | {} |",
            v.variant.label(),
            if v.variant.use_offset { "✓" } else { "×" },
            v.variant.name,
            cells(v)
        );
    }
    let _ = writeln!(s, "\n## All variants\n");
    header(&mut s, &["variant", "loss", "offsets", "runs"]);
    for v in summaries {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            v.variant.name,
            v.variant.loss.name(),
            v.variant.use_offset,
            v.runs.len(),
            cells(v)
        );
    }
    let _ = writeln!(s, "\n## Runs\n");
    let _ = writeln!(
        s,
        "| run | step | train (s) | eval (s) | fused points | MAE (intervals) | ≤ 1 (%) | ≤ 3 (%) | Acc. | Comp. | Overall |"
    );
    let _ = writeln!(s, "|{}", "---|".repeat(11));
    let num = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.4}"));
    for r in summaries.iter().flat_map(|v| &v.runs) {
        let points: usize = r.scenes.iter().map(|sc| sc.fused_points).sum();
        let _ = writeln!(
            s,
            "| `{}_s{}` | {} | {:.0} | {:.0} | {} | {} | {} | {} | {} | {} | {} |",
            r.variant,
            r.seed,
            r.final_step,
            r.train_seconds,
            r.eval_seconds,
            points,
            num(r.mean.get("mae_intervals")),
            num(r.mean.get("within_1")),
            num(r.mean.get("within_3")),
            num(r.mean.accuracy),
            num(r.mean.completeness),
            num(r.mean.overall),
        );
    }
    let _ = writeln!(s, "\n![metrics per variant](ablation.png)");
    s
}

/// `ablation.png`: one panel per metric, a bar per variant with a ± std whisker.
pub fn draw_chart(path: &Path, summaries: &[VariantSummary]) -> Result<(), PipelineError> {
    let panels: Vec<BarPanel> = METRICS
        .iter()
        .map(|(key, _, title)| BarPanel {
            title: (*title).into(),
            unit: if key.starts_with("within") {
                "%".into()
            } else if *key == "mae_intervals" {
                "intervals".into()
            } else {
                "scene units".into()
            },
            bars: summaries
                .iter()
                .map(|v| {
                    let s = v.stat(key);
                    Bar {
                        label: v.variant.name.clone(),
                        value: s.map(|s| s.mean),
                        err: s.and_then(|s| s.std).unwrap_or(0.0),
                    }
                })
                .collect(),
        })
        .collect();
    Ok(awmvs_train::draw_bars(path, &panels, 3)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_net::loss::LossKind;

    #[test]
    fn mean_std_matches_a_hand_computation() {
        // mean 7/3; squares of deviations 16/9 + 1/9 + 25/9 = 42/9; / (3 − 1) = 7/3.
        let s = mean_std(&[1.0, 2.0, 4.0]).unwrap();
        assert!((s.mean - 7.0 / 3.0).abs() < 1e-12);
        assert!((s.std.unwrap() - (7.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.n, 3);
        let one = mean_std(&[0.5]).unwrap();
        assert_eq!((one.mean, one.std, one.n), (0.5, None, 1));
        assert!(mean_std(&[]).is_none());
    }

    fn run(seed: u64, acc: Option<f64>, w1: f64) -> RunEval {
        let mut cfg = AblateConfig::default();
        let eval = cfg.resolve_eval().unwrap();
        RunEval {
            variant: "ce".into(),
            loss: "ce".into(),
            use_offset: false,
            seed,
            final_step: 10,
            checkpoint: PathBuf::new(),
            train_seconds: 1.0,
            eval_seconds: 1.0,
            eval,
            scenes: Vec::new(),
            mean: Metrics {
                accuracy: acc,
                within_1: Some(w1),
                ..Metrics::default()
            },
            train_toml: None,
        }
    }

    #[test]
    fn cells_aggregate_over_seeds_and_count_missing_values() {
        let v = VariantSummary {
            variant: super::super::config::default_variants()
                .into_iter()
                .find(|v| v.loss == LossKind::Ce)
                .unwrap(),
            runs: vec![
                run(0, Some(0.1), 0.5),
                run(1, None, 0.7),
                run(2, Some(0.3), 0.6),
            ],
        };
        // Shares are shown in percent: 50, 70, 60 → 60 ± 10.
        assert_eq!(v.cell("within_1"), "60.0000 ± 10.0000");
        // Two of three runs have an accuracy: 0.2 ± sqrt(0.02).
        assert_eq!(
            v.cell("accuracy"),
            format!("0.2000 ± {:.4} (n=2 of 3)", 0.02f64.sqrt())
        );
        assert_eq!(v.cell("overall"), "–");
        let scenes = [
            Metrics {
                mae_intervals: Some(1.0),
                ..Metrics::default()
            },
            Metrics {
                mae_intervals: Some(2.0),
                overall: Some(4.0),
                ..Metrics::default()
            },
        ];
        let m = Metrics::mean_of(&scenes);
        assert_eq!(
            (m.mae_intervals, m.overall, m.accuracy),
            (Some(1.5), Some(4.0), None)
        );
    }
}
