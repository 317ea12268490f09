//! The paper's loss and offset ablations (Tables 3 and 4) on synthetic scenes (`awmvs ablate`).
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
//!
//! With a results folder ([`Ablation::with_results`]) each finished run's `eval.json` is also
//! kept as `RESULTS/<variant>_s<seed>.json`, and a result found there counts as finished when
//! its training config and evaluation settings are the run's: a small folder to commit, so an
//! ablation longer than one machine's life goes on from another machine.

pub mod config;
pub mod report;

use crate::error::Context;
use crate::evaluate::{EvalTargets, reconstruct_and_evaluate};
use crate::scene::{load_scene, write_synth_scene};
use crate::train::{load_all, train_source};
use crate::{PipelineConfig, PipelineError, PredictRun, Progress, Weights};
use awmvs_net::loss::LossKind;
use awmvs_train::checkpoint::{self, MODEL_FILE};
use awmvs_train::data::{SceneSource, ValSplit};
use awmvs_train::{DataConfig, Event, RunOutcome, TrainConfig, TrainData, Trainer};
use config::{AblateConfig, EvalSettings, Variant};
use report::{Metrics, Provenance, RunEval, SceneResult, VariantSummary};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

type Result<T, E = PipelineError> = std::result::Result<T, E>;

/// What an ablation reports as it goes, beside the [`Progress`] of its predictions.
#[derive(Debug)]
pub enum AblateEvent<'a> {
    /// Run `name` starts.
    RunStarted { name: &'a str },
    /// Run `name` was finished by an earlier invocation: skipped.
    RunSkipped { name: &'a str },
    /// Run `name`'s result was found in the results folder (finished elsewhere): skipped.
    RunCarried { name: &'a str },
    /// `path` holds a result for run `name` made with another config: it is run again.
    CarriedMismatch { name: &'a str, path: &'a Path },
    /// Training of run `name` (of `variant`) starts at step `start` and goes to `until`.
    TrainStarted {
        name: &'a str,
        variant: &'a str,
        start: u64,
        until: u64,
    },
    /// The training loop of the current run.
    Train(Event<'a>),
    /// Training of the current run ended.
    TrainDone,
    /// The held-out scenes of the current run are predicted and scored.
    EvalStarted,
    /// Run `name` is evaluated: trained to `result.final_step` in `train_seconds`.
    RunDone {
        name: &'a str,
        result: &'a RunEval,
        train_seconds: f64,
    },
}

/// Receives an ablation's progress.
pub trait AblateProgress: Progress {
    fn event(&mut self, _event: AblateEvent<'_>) {}
    /// One more training scene of `total` is loaded (called from worker threads).
    fn scene_loaded(&self, _total: usize) {}
}

/// How [`Ablation::run`] ended.
#[derive(Debug, Clone, PartialEq)]
pub enum AblateOutcome {
    /// Every run is evaluated; the report and the chart are written.
    Finished {
        runs: usize,
        report: PathBuf,
        chart: PathBuf,
    },
    /// Stopped during the training of run `run` (its checkpoint is saved).
    StoppedDuring { run: String },
    /// Stopped after run `run` was evaluated.
    StoppedAfter { run: String },
    /// Every run of this shard ([`Ablation::with_shard`]) is evaluated: `runs` of the
    /// ablation's `total`. No report: that is written by a run without a shard.
    ShardFinished { runs: usize, total: usize },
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

fn write_text(path: &Path, text: &str) -> Result<()> {
    awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))
}

/// Generates (or reuses, when its `synth.toml` matches) and loads each held-out scene.
fn eval_scenes(
    dir: &Path,
    eval: &EvalSettings,
    progress: &mut dyn Progress,
) -> Result<Vec<EvalScene>> {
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
            write_synth_scene(&cfg, &root, progress)?;
        }
        let scene = load_scene(&root)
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
        let (source, split) = train_source(cfg)?;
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

/// Trains `run` to its last step (fresh or resumed); `None` when `stop` ended it.
fn train_run(
    run: &RunPlan,
    stop: &AtomicBool,
    progress: &mut dyn AblateProgress,
) -> Result<Option<Trained>> {
    let t0 = Instant::now();
    {
        let progress = &*progress;
        load_all(&run.source, &|total| progress.scene_loaded(total))?;
    }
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
    progress.event(AblateEvent::TrainStarted {
        name: &run.name(),
        variant: &run.variant.name,
        start,
        until,
    });
    let outcome = trainer.run(until, stop, &mut |e| progress.event(AblateEvent::Train(e)));
    progress.event(AblateEvent::TrainDone);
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
    trained: (&Path, u64, f64),
    eval: &EvalSettings,
    scenes: &[EvalScene],
    progress: &mut dyn Progress,
) -> Result<RunEval> {
    let (checkpoint, step, train_seconds) = trained;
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
        let targets = EvalTargets {
            depth: &eval.depth,
            points: &eval.points,
            gt_points: &s.gt_points,
        };
        let scores = reconstruct_and_evaluate(&s.scene, &file, &out, &options, targets, progress)?;
        let nothing_left = scores.nothing_left().map(str::to_string);
        let crate::SceneScores {
            depth,
            fused,
            points,
        } = scores;
        let share = |k: f64| {
            depth
                .overall
                .interval_thresholds
                .iter()
                .find(|t| t.threshold == k)
                .map(|t| t.share)
        };
        // Nothing passing the filters is a result (an empty cloud), not a failure.
        let fused_points = match (fused, nothing_left) {
            (Ok(f), _) => f.cloud.len(),
            (Err(_), Some(why)) => {
                tracing::warn!("{}: held-out scene {}: {why}", run.name(), s.index);
                0
            }
            (Err(e), None) => return Err(e),
        };
        let mut metrics = Metrics {
            mae_intervals: depth.overall.mean_abs_error_intervals,
            within_1: share(1.0),
            within_3: share(3.0),
            ..Metrics::default()
        };
        if let Some(p) = &points {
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
            fused_points,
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
        train_toml: Some(run.train.to_toml()?),
    };
    write_text(
        &run.dir.join("eval.json"),
        &serde_json::to_string_pretty(&result)?,
    )?;
    Ok(result)
}

/// One of `n` interleaved parts of an ablation: runs `k − 1, k − 1 + n, k − 1 + 2n, …` in
/// config order (variants, then seeds); `1 ≤ k ≤ n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    k: usize,
    n: usize,
}

impl Shard {
    /// Shard `k` of `n` (1-based), or an error naming what `K/N` must be.
    pub fn new(k: usize, n: usize) -> Result<Self> {
        if n == 0 || k == 0 || k > n {
            return Err(PipelineError::Invalid(format!(
                "shard {k}/{n}: expected K/N with 1 <= K <= N"
            )));
        }
        Ok(Self { k, n })
    }
}

/// An ablation ready to run: its config checked, its runs planned, `DIR/ablate.toml` and the
/// held-out scenes written.
pub struct Ablation {
    cfg: AblateConfig,
    eval: EvalSettings,
    out: PathBuf,
    runs: Vec<RunPlan>,
    scenes: Vec<EvalScene>,
    /// Where finished runs' results are kept and carried from ([`Ablation::with_results`]).
    results: Option<PathBuf>,
    /// Only every n-th run from the k-th ([`Ablation::with_shard`]).
    shard: Option<Shard>,
}

/// What the results folder holds for one run.
enum Carried {
    Absent,
    Matching(Box<RunEval>),
    /// A result of another config or evaluation, at this path.
    Mismatch(PathBuf),
}

impl Ablation {
    /// Reads and checks the config at `config_path`, plans its runs into `out` (default: the
    /// config's `out`, else `runs/<config file stem>`), writes the effective config and
    /// generates (or reuses) the held-out scenes.
    pub fn prepare(
        config_path: &Path,
        out: Option<&Path>,
        progress: &mut dyn Progress,
    ) -> Result<Self> {
        let mut cfg = AblateConfig::load(config_path)?;
        cfg.validate()
            .with_context(|| format!("in {}", config_path.display()))?;
        let out = match (out, &cfg.out) {
            (Some(o), _) => o.to_path_buf(),
            (None, Some(o)) => o.clone(),
            (None, None) => {
                let stem = config_path
                    .file_stem()
                    .map_or("ablate".into(), |s| s.to_string_lossy().into_owned());
                PathBuf::from("runs").join(stem)
            }
        };
        let eval = cfg
            .resolve_eval()
            .with_context(|| format!("in {}", config_path.display()))?;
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
        let scenes = eval_scenes(&out.join("eval_scenes"), &eval, progress)?;
        Ok(Self {
            cfg,
            eval,
            out,
            runs,
            scenes,
            results: None,
            shard: None,
        })
    }

    /// Keeps each finished run's result in `dir` (`<variant>_s<seed>.json`) and counts a
    /// matching result found there as finished, without its run folder.
    pub fn with_results(mut self, dir: PathBuf) -> Self {
        self.results = Some(dir);
        self
    }

    /// Runs only the runs of `shard` and writes no report, so that `n` processes (e.g. one
    /// thread each, with their own output folders and one results folder) share an ablation;
    /// a run without a shard then finds every result and writes the report.
    pub fn with_shard(mut self, shard: Shard) -> Self {
        self.shard = Some(shard);
        self
    }

    /// The result of `run` in the results folder, if any.
    fn carried(&self, run: &RunPlan) -> Result<Carried> {
        let Some(dir) = &self.results else {
            return Ok(Carried::Absent);
        };
        let path = dir.join(format!("{}.json", run.name()));
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(Carried::Absent);
        };
        let saved: RunEval = serde_json::from_str(&text).map_err(|e| {
            PipelineError::Invalid(format!(
                "{}: expected an ablation run's result (eval.json): {e}",
                path.display()
            ))
        })?;
        let want = run.train.to_toml()?;
        let matches = saved.eval == self.eval
            && saved.variant == run.variant.name
            && saved.seed == run.seed
            && saved.train_toml.as_deref() == Some(want.as_str());
        Ok(if matches {
            Carried::Matching(Box::new(saved))
        } else {
            Carried::Mismatch(path)
        })
    }

    /// Writes `result` of `run` to the results folder, with its training config.
    fn keep(&self, run: &RunPlan, result: &RunEval) -> Result<()> {
        let Some(dir) = &self.results else {
            return Ok(());
        };
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut kept = result.clone();
        kept.train_toml = Some(run.train.to_toml()?);
        write_text(
            &dir.join(format!("{}.json", run.name())),
            &serde_json::to_string_pretty(&kept)?,
        )
    }

    /// The number of (variant, seed) runs this invocation goes through (its shard's).
    pub fn num_runs(&self) -> usize {
        self.planned().count()
    }

    /// The runs of this invocation: all, or the shard's.
    fn planned(&self) -> impl Iterator<Item = &RunPlan> {
        let Shard { k, n } = self.shard.unwrap_or(Shard { k: 1, n: 1 });
        self.runs.iter().skip(k - 1).step_by(n)
    }

    /// Trains and evaluates every run not finished earlier, then writes `DIR/report.md`
    /// (which records `command`, the command line) and `DIR/ablation.png`. `stop` (Ctrl-C)
    /// ends training after the current step with a checkpoint, or the ablation after the
    /// current run's evaluation.
    pub fn run(
        &self,
        command: &str,
        stop: &AtomicBool,
        progress: &mut dyn AblateProgress,
    ) -> Result<AblateOutcome> {
        let mut results: Vec<RunEval> = Vec::new();
        for run in self.planned() {
            let name = run.name();
            progress.event(AblateEvent::RunStarted { name: &name });
            if let Some(done) = finished(run, &self.eval) {
                progress.event(AblateEvent::RunSkipped { name: &name });
                self.keep(run, &done)?;
                results.push(done);
                continue;
            }
            match self.carried(run)? {
                Carried::Matching(done) => {
                    progress.event(AblateEvent::RunCarried { name: &name });
                    results.push(*done);
                    continue;
                }
                Carried::Mismatch(path) => progress.event(AblateEvent::CarriedMismatch {
                    name: &name,
                    path: &path,
                }),
                Carried::Absent => {}
            }
            let Some(t) = train_run(run, stop, progress)? else {
                return Ok(AblateOutcome::StoppedDuring { run: name });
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
            progress.event(AblateEvent::EvalStarted);
            let result = evaluate_run(
                run,
                (&ckpt, step, seconds),
                &self.eval,
                &self.scenes,
                progress,
            )?;
            progress.event(AblateEvent::RunDone {
                name: &name,
                result: &result,
                train_seconds: seconds,
            });
            self.keep(run, &result)?;
            results.push(result);
            if stop.load(Ordering::SeqCst) {
                return Ok(AblateOutcome::StoppedAfter { run: name });
            }
        }
        if self.shard.is_some() {
            return Ok(AblateOutcome::ShardFinished {
                runs: results.len(),
                total: self.runs.len(),
            });
        }

        let summaries: Vec<VariantSummary> = self
            .cfg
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
            return Err(PipelineError::Invalid(
                "internal: a variant has no runs".into(),
            ));
        }
        let prov = Provenance {
            command: command.to_string(),
            commit: report::commit(),
            out: self.out.clone(),
        };
        let md = report::markdown(&self.cfg, &self.eval, &summaries, &prov);
        let (report, chart) = (self.out.join("report.md"), self.out.join("ablation.png"));
        write_text(&report, &md)?;
        report::draw_chart(&chart, &summaries)?;
        Ok(AblateOutcome::Finished {
            runs: results.len(),
            report,
            chart,
        })
    }
}
