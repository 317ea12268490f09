//! `awmvs ablate`: the paper's loss and offset ablations (Tables 3 and 4) on synthetic scenes.
//!
//! ```text
//! DIR/ablate.toml                    the effective config
//! DIR/eval_scenes/scene_NNNN/        the held-out scenes (MVSNet layout, gt_points.ply)
//! DIR/runs/<variant>_s<seed>/        an `awmvs train` run folder, plus
//!     eval/scene_NNNN/               its predictions and fused cloud per held-out scene
//!     eval.json                      its metrics ([`report::RunEval`])
//! DIR/report.md, DIR/ablation.png    mean ± std over seeds per variant
//! ```
//! A run is finished when `eval.json` names a checkpoint that exists, at the run's last step,
//! made with the current evaluation settings; re-running skips finished runs, resumes
//! interrupted training exactly (the trainer's checkpoints) and re-evaluates the rest.

pub mod config;
pub mod report;

use crate::commands::info::LayoutArgs;
use crate::commands::predict::predict_scene;
use crate::commands::reconstruct::fuse_folder;
use crate::commands::train as train_cmd;
use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_fusion::FusionError;
use awmvs_net::data::{SceneSource, ValSplit};
use awmvs_net::loss::LossKind;
use awmvs_net::train::checkpoint::{self, MODEL_FILE};
use awmvs_net::train::{DataConfig, Event, RunOutcome, TrainConfig, TrainData, Trainer};
use awmvs_pipeline::{PipelineConfig, PipelineError, PredictRun, Weights};
use config::{AblateConfig, EvalSettings, Variant};
use indicatif::MultiProgress;
use report::{Metrics, Provenance, RunEval, SceneResult, VariantSummary};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Loss and offset ablation (paper Tables 3 and 4): train variants over seeds, evaluate, report.
///
/// Train every variant of the loss/offset ablation with the same budget and seeds, evaluate
/// each on held-out synthetic scenes (depth metrics, fused-cloud accuracy/completeness), and
/// write DIR/report.md (Tables 3 and 4, mean ± std over seeds) and DIR/ablation.png.
///
/// Runs live in DIR/runs/<variant>_s<seed>/ (awmvs train run folders); an interrupted ablation
/// continues where it stopped when run again with the same command.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The ablation config (TOML; see docs/ablation/README.md; unknown fields are an error).
    #[arg(long)]
    pub config: PathBuf,
    /// Output folder (default: the config's `out`, else runs/<config file stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// One (variant, seed) run.
struct RunPlan {
    variant: Variant,
    seed: u64,
    dir: PathBuf,
    /// With its effective generator table filled in (what the run's `train.toml` records).
    train: TrainConfig,
    source: Arc<dyn SceneSource>,
    split: ValSplit,
}

impl RunPlan {
    fn name(&self) -> String {
        format!("{}_s{}", self.variant.name, self.seed)
    }
}

/// A held-out scene on disk, loaded.
struct EvalScene {
    index: usize,
    seed: u64,
    scene: awmvs_io::Scene,
    gt_points: Vec<[f32; 3]>,
}

static STOP: AtomicBool = AtomicBool::new(false);

/// `git rev-parse HEAD` of the working directory, with `(dirty)` for uncommitted changes to
/// tracked files; the report says when it cannot tell.
fn commit() -> String {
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

fn command_line() -> String {
    std::env::args()
        .map(|a| {
            if a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./=:,".contains(c))
            {
                a
            } else {
                format!("'{}'", a.replace('\'', r"'\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn write_text(path: &Path, text: &str) -> Result<()> {
    awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))
}

/// Generates (or reuses, when its `synth.toml` matches) and loads each held-out scene.
fn eval_scenes(dir: &Path, eval: &EvalSettings) -> Result<Vec<EvalScene>> {
    let mut out = Vec::new();
    for k in 0..eval.num_scenes {
        let cfg = eval.scene_config(k);
        let root = dir.join(awmvs_synth::write::scene_dir_name(k));
        let want = cfg.to_toml()?;
        let have = std::fs::read_to_string(root.join(awmvs_synth::write::CONFIG_FILE)).ok();
        if have.as_deref() != Some(want.as_str()) {
            if root.exists() {
                std::fs::remove_dir_all(&root)
                    .with_context(|| format!("replacing {}", root.display()))?;
            }
            crate::commands::synth::write_one(&cfg, &root)?;
        }
        let scene = crate::commands::info::load(&root, &LayoutArgs::default())
            .with_context(|| format!("loading held-out scene {}", root.display()))?;
        let gt = awmvs_io::read_ply(&root.join(awmvs_synth::write::GT_POINTS_FILE))?;
        out.push(EvalScene {
            index: k,
            seed: cfg.seed,
            scene,
            gt_points: gt.positions,
        });
    }
    Ok(out)
}

/// The scenes of each distinct training data config, generated once and shared by the runs.
#[derive(Default)]
struct Sources {
    made: Vec<(DataConfig, Arc<dyn SceneSource>, ValSplit)>,
}

impl Sources {
    /// The source of `cfg.data`, filling in its effective generator table as `awmvs train`
    /// does (cheap: scenes are generated on first use, so a shared source is made once).
    fn get(&mut self, cfg: &mut TrainConfig) -> Result<(Arc<dyn SceneSource>, ValSplit)> {
        let key = cfg.data.clone();
        let (source, split) = train_cmd::source(cfg)?;
        if let Some((_, s, v)) = self.made.iter().find(|(d, _, _)| *d == key) {
            return Ok((s.clone(), *v));
        }
        self.made.push((key, source.clone(), split));
        Ok((source, split))
    }
}

/// The evaluation of `run` if it is finished and needs nothing more.
fn finished(run: &RunPlan, eval: &EvalSettings) -> Option<RunEval> {
    let text = std::fs::read_to_string(run.dir.join("eval.json")).ok()?;
    let saved: RunEval = serde_json::from_str(&text).ok()?;
    let latest = checkpoint::latest(&run.dir).ok()??;
    let state = checkpoint::open(&latest).ok()?.state;
    let total = run.train.epochs as u64 * state.steps_per_epoch;
    let same_config = Trainer::saved_config(&run.dir)
        .ok()
        .is_some_and(|c| run.train.resume_conflicts(&c).is_empty() && c.epochs == run.train.epochs);
    (saved.eval == *eval
        && saved.final_step == state.step
        && state.step == total
        && saved.checkpoint == latest
        && same_config)
        .then_some(saved)
}

/// How a run's training ended.
struct Trained {
    checkpoint: PathBuf,
    step: u64,
    /// Steps done by this invocation (0: it was already at its last step).
    steps_done: u64,
    seconds: f64,
}

/// Trains `run` to its last step (fresh or resumed); `None` when Ctrl-C stopped it.
fn train_run(run: &RunPlan, mp: &MultiProgress) -> Result<Option<Trained>> {
    let t0 = Instant::now();
    mp.suspend(|| train_cmd::load_all(&run.source))?;
    let data = TrainData::from_source(run.source.clone(), run.split, &run.train)?;
    let resume = checkpoint::latest(&run.dir)?.is_some();
    let mut trainer = if resume {
        Trainer::resume(run.train.clone(), &run.dir, data)
            .with_context(|| format!("resuming {}", run.dir.display()))?
    } else {
        Trainer::new(run.train.clone(), &run.dir, data, None)
            .with_context(|| format!("starting {}", run.dir.display()))?
    };
    let until = trainer.total_steps();
    let start = trainer.step();
    let pb = mp.add(progress::bar(until.saturating_sub(start), "train"));
    pb.set_message(run.name());
    let mut observer = |e: Event<'_>| match e {
        Event::Step(r) => {
            pb.set_position(r.step - start);
            pb.set_message(format!(
                "{} | loss {:.3} | err {:.2} iv",
                run.variant.name, r.loss, r.mae_intervals
            ));
        }
        Event::Validation(r) => pb.suspend(|| {
            tracing::debug!(
                "{}_s{} step {}: validation error {:.3} intervals",
                run.variant.name,
                run.seed,
                r.step,
                r.mae_intervals
            )
        }),
        _ => {}
    };
    let outcome = trainer.run(until, &STOP, &mut observer);
    pb.finish_and_clear();
    mp.remove(&pb);
    match outcome? {
        RunOutcome::Finished { checkpoint } => Ok(Some(Trained {
            checkpoint,
            step: trainer.step(),
            steps_done: trainer.step() - start,
            seconds: t0.elapsed().as_secs_f64(),
        })),
        RunOutcome::Stopped { .. } => Ok(None),
    }
}

/// Predicts, scores and fuses every held-out scene with the weights of `checkpoint`.
fn evaluate_run(
    run: &RunPlan,
    checkpoint: &Path,
    step: u64,
    train_seconds: f64,
    eval: &EvalSettings,
    scenes: &[EvalScene],
) -> Result<RunEval> {
    let t0 = Instant::now();
    let file = PipelineConfig {
        predict: eval.predict.clone(),
        net: run.train.net.clone(),
        fusion: eval.fusion.clone(),
        weights: Some(Weights::File(checkpoint.join(MODEL_FILE))),
        adapt: None,
    };
    let mut results = Vec::new();
    for s in scenes {
        let out = run
            .dir
            .join("eval")
            .join(awmvs_synth::write::scene_dir_name(s.index));
        if out.exists() {
            std::fs::remove_dir_all(&out).with_context(|| format!("clearing {}", out.display()))?;
        }
        // The L1 baseline is trained on the soft-argmin, so that is its depth.
        let expectation = run.variant.loss == LossKind::L1;
        let options = PredictRun {
            device: run.train.device,
            expectation,
            overwrite: true,
            ..PredictRun::default()
        };
        predict_scene(&s.scene, &file, &out, &options)?;
        let depth = awmvs_eval::eval_depth(&out.join("depth"), &s.scene, &eval.depth)
            .with_context(|| format!("depth metrics of {}", out.display()))?;
        let share = |k: f64| {
            depth
                .overall
                .interval_thresholds
                .iter()
                .find(|t| t.threshold == k)
                .map(|t| t.share)
        };
        // Nothing passing the filters is a result (an empty cloud), not a failure.
        let fused = match fuse_folder(&out, &eval.fusion) {
            Ok(f) => Some(f),
            Err(e) => match e.downcast_ref::<PipelineError>() {
                Some(PipelineError::Fusion(FusionError::NothingLeft(why))) => {
                    tracing::warn!("{}: held-out scene {}: {why}", run.name(), s.index);
                    None
                }
                _ => return Err(e),
            },
        };
        let cloud = fused.as_ref().map(|f| &f.cloud);
        let mut metrics = Metrics {
            mae_intervals: depth.overall.mean_abs_error_intervals,
            within_1: share(1.0),
            within_3: share(3.0),
            ..Metrics::default()
        };
        if let Some(cloud) = cloud.filter(|c| !c.is_empty()) {
            let p =
                awmvs_eval::eval_points(&cloud.positions, &s.gt_points, &eval.points, None, None)
                    .with_context(|| format!("point metrics of {}", out.display()))?;
            metrics.accuracy = p.report.accuracy;
            metrics.completeness = p.report.completeness;
            metrics.overall = p.report.overall;
            let text = serde_json::to_string_pretty(&p.report.to_json())?;
            write_text(&out.join("points_eval.json"), &text)?;
        } else {
            tracing::warn!(
                "{}: no fused points on held-out scene {} (no point metrics)",
                run.name(),
                s.index
            );
        }
        write_text(
            &out.join("depth_eval.json"),
            &serde_json::to_string_pretty(&depth.overall)?,
        )?;
        results.push(SceneResult {
            scene: s.index,
            seed: s.seed,
            fused_points: cloud.map_or(0, |c| c.len()),
            coverage: depth.overall.coverage,
            metrics,
        });
    }
    let mean = Metrics::mean_of(
        &results
            .iter()
            .map(|r| r.metrics.clone())
            .collect::<Vec<_>>(),
    );
    let result = RunEval {
        variant: run.variant.name.clone(),
        loss: run.variant.loss.name().into(),
        use_offset: run.variant.use_offset,
        seed: run.seed,
        final_step: step,
        checkpoint: checkpoint.to_path_buf(),
        train_seconds,
        eval_seconds: t0.elapsed().as_secs_f64(),
        eval: eval.clone(),
        scenes: results,
        mean,
    };
    write_text(
        &run.dir.join("eval.json"),
        &serde_json::to_string_pretty(&result)?,
    )?;
    Ok(result)
}

pub fn run(args: Args) -> Result<()> {
    let mut cfg = AblateConfig::load(&args.config)?;
    cfg.validate()
        .with_context(|| format!("in {}", args.config.display()))?;
    let out = match (&args.out, &cfg.out) {
        (Some(o), _) | (None, Some(o)) => o.clone(),
        (None, None) => {
            let stem = args
                .config
                .file_stem()
                .map_or("ablate".into(), |s| s.to_string_lossy().into_owned());
            PathBuf::from("runs").join(stem)
        }
    };
    let eval = cfg
        .resolve_eval()
        .with_context(|| format!("in {}", args.config.display()))?;
    let mut runs = Vec::new();
    let mut sources = Sources::default();
    for v in &cfg.variants {
        for &seed in &cfg.seeds {
            let mut train = cfg.run_config(v, seed)?;
            let (source, split) = sources.get(&mut train)?;
            train
                .validate()
                .with_context(|| format!("the training config of variant `{}`", v.name))?;
            let dir = out.join("runs").join(format!("{}_s{seed}", v.name));
            runs.push(RunPlan {
                variant: v.clone(),
                seed,
                dir,
                train,
                source,
                split,
            });
        }
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    cfg.out = Some(out.clone());
    write_text(&out.join("ablate.toml"), &cfg.to_toml()?)?;
    tracing::info!(
        "{} variants × {} seeds = {} runs in {}",
        cfg.variants.len(),
        cfg.seeds.len(),
        runs.len(),
        out.display()
    );
    let scenes = eval_scenes(&out.join("eval_scenes"), &eval)?;

    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            eprintln!(
                "\ninterrupted again: exiting (finished runs and the last checkpoint are kept)"
            );
            std::process::exit(130);
        }
        eprintln!("\nCtrl-C: saving a checkpoint after this step (Ctrl-C again to quit at once)");
    })
    .context("installing the Ctrl-C handler")?;

    let mp = MultiProgress::new();
    let bar = mp.add(progress::bar(runs.len() as u64, "runs"));
    let mut results: Vec<RunEval> = Vec::new();
    for run in &runs {
        bar.set_message(run.name());
        if let Some(done) = finished(run, &eval) {
            mp.suspend(|| tracing::info!("{}: finished earlier, skipped", run.name()));
            results.push(done);
            bar.inc(1);
            continue;
        }
        let Some(t) = train_run(run, &mp)? else {
            bar.finish_and_clear();
            println!(
                "interrupted during {}: its checkpoint is saved; run the same command again to continue",
                run.name()
            );
            return Ok(());
        };
        let (ckpt, step) = (t.checkpoint, t.step);
        // Trained by an earlier invocation: keep the time recorded then (0 if none was).
        let seconds = if t.steps_done == 0 {
            std::fs::read_to_string(run.dir.join("eval.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<RunEval>(&t).ok())
                .filter(|r| r.checkpoint == ckpt)
                .map_or(0.0, |r| r.train_seconds)
        } else {
            t.seconds
        };
        let result = mp.suspend(|| evaluate_run(run, &ckpt, step, seconds, &eval, &scenes))?;
        mp.suspend(|| {
            tracing::info!(
                "{}: step {step}, {:.0} s training, depth error {:.3} intervals, overall {}",
                run.name(),
                seconds,
                result.mean.mae_intervals.unwrap_or(f64::NAN),
                result.mean.overall.map_or(
                    "– (no fused point within the outlier cut)".into(),
                    |o| format!("{o:.4}")
                )
            )
        });
        results.push(result);
        bar.inc(1);
        if STOP.load(Ordering::SeqCst) {
            bar.finish_and_clear();
            println!(
                "interrupted after {}: run the same command again to continue",
                run.name()
            );
            return Ok(());
        }
    }
    bar.finish_and_clear();

    let summaries: Vec<VariantSummary> = cfg
        .variants
        .iter()
        .map(|v| VariantSummary {
            variant: v.clone(),
            runs: results
                .iter()
                .filter(|r| r.variant == v.name)
                .cloned()
                .collect(),
        })
        .collect();
    if summaries.iter().any(|v| v.runs.is_empty()) {
        bail!("internal: a variant has no runs");
    }
    let prov = Provenance {
        command: command_line(),
        commit: commit(),
        out: out.clone(),
    };
    let md = report::markdown(&cfg, &eval, &summaries, &prov);
    write_text(&out.join("report.md"), &md)?;
    report::draw_chart(&out.join("ablation.png"), &summaries)?;
    println!(
        "{} runs evaluated\nreport {}\nchart {}",
        results.len(),
        out.join("report.md").display(),
        out.join("ablation.png").display()
    );
    Ok(())
}
