//! `awmvs train`: train the network from a TOML config, with checkpoints, exact resume,
//! metrics and curves in one run folder.

use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_net::DeviceKind;
use awmvs_net::data::{CachedSource, DataError, SceneData, SceneSource, ValSplit};
use awmvs_net::loss::LossKind;
use awmvs_net::train::{
    DataConfig, Event, RunOutcome, Split, SyntheticData, TrainConfig, TrainData, Trainer,
};
use awmvs_synth::SynthConfig;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Train the network from a TOML config (checkpoints, exact --resume, metrics, curves).
///
/// Train the awmvs network (paper defaults: Adam lr 1e-3 ×0.9 per epoch, batch 2, 160x128,
/// 7 views, 192 planes, adaptive Wasserstein loss).
///
/// The run folder gets train.toml (the effective config), metrics.jsonl (one JSON line per step,
/// validation and epoch), curves.png (redrawn every epoch) and checkpoints/ (atomic, verified).
/// Ctrl-C saves a checkpoint and exits cleanly; `--resume RUN` continues exactly where it stopped.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The training config (TOML; every field has the paper's default, unknown fields are an
    /// error). Not needed with --resume, which reads the run's own config.
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Run folder (default: runs/<config file name>).
    #[arg(long, conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Start from these weights (.safetensors or PyTorch .pth; a D²HC checkpoint without the
    /// offset head is accepted): fine-tuning.
    #[arg(long, conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Continue the run in this folder from its newest checkpoint.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Train until this many steps in total (default: all epochs).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Number of epochs.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Steps per epoch (0: one pass over the training samples).
    #[arg(long)]
    pub steps_per_epoch: Option<usize>,
    /// Initial learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Samples per step.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Views per sample (reference + sources).
    #[arg(long)]
    pub views: Option<usize>,
    /// Crop width (a multiple of 4).
    #[arg(long)]
    pub width: Option<usize>,
    /// Crop height (a multiple of 4).
    #[arg(long)]
    pub height: Option<usize>,
    /// Depth hypotheses per sample.
    #[arg(long)]
    pub depth_num: Option<usize>,
    /// Loss: l1, ce, ce_offset, wasserstein, adaptive_wasserstein.
    #[arg(long)]
    pub loss: Option<String>,
    /// Training seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Backend: cpu, wgpu, cuda.
    #[arg(long)]
    pub device: Option<String>,
    /// Checkpoint every N steps (0: only at epoch ends and at the end).
    #[arg(long)]
    pub checkpoint_every: Option<usize>,
    /// Validate every N steps (0: at epoch ends).
    #[arg(long)]
    pub val_every: Option<usize>,
}

/// Reads a training config, resolving relative data paths against the file's folder.
pub fn load_config(path: &Path) -> Result<TrainConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut cfg =
        TrainConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
    cfg.resolve_paths(path.parent().unwrap_or(Path::new(".")));
    Ok(cfg)
}

impl Args {
    fn apply_overrides(&self, cfg: &mut TrainConfig) -> Result<()> {
        macro_rules! set {
            ($field:expr, $value:expr) => {
                if let Some(v) = $value {
                    $field = v;
                }
            };
        }
        set!(cfg.epochs, self.epochs);
        set!(cfg.steps_per_epoch, self.steps_per_epoch);
        set!(cfg.optim.lr, self.lr);
        set!(cfg.optim.batch_size, self.batch_size);
        set!(cfg.sample.views, self.views);
        set!(cfg.sample.crop_width, self.width);
        set!(cfg.sample.crop_height, self.height);
        set!(cfg.net.num_hypotheses_train, self.depth_num);
        set!(cfg.seed, self.seed);
        set!(cfg.checkpoint_every, self.checkpoint_every);
        set!(cfg.val_every, self.val_every);
        if let Some(l) = &self.loss {
            cfg.loss.kind = parse_loss(l)?;
        }
        if let Some(d) = &self.device {
            cfg.device = d.parse::<DeviceKind>()?;
        }
        Ok(())
    }
}

fn parse_loss(name: &str) -> Result<LossKind> {
    let all = [
        LossKind::L1,
        LossKind::Ce,
        LossKind::CeOffset,
        LossKind::Wasserstein,
        LossKind::AdaptiveWasserstein,
    ];
    all.into_iter().find(|k| k.name() == name).with_context(|| {
        format!(
            "unknown loss `{name}`: expected one of {}",
            all.map(LossKind::name).join(", ")
        )
    })
}

/// The generator config of the synthetic data: the user's `data.synth` table over the
/// generator's defaults, with the image size defaulting to the crop and the number of views to
/// two more than a sample uses (so references have sources to spare).
pub fn synth_config(data: &SyntheticData, cfg: &TrainConfig) -> Result<SynthConfig> {
    if data.synth.contains_key("seed") {
        bail!(
            "data.synth.seed is not used: scene k is generated with a seed derived from data.seed and k; set data.seed instead"
        );
    }
    let mut table = data.synth.clone();
    let mut default = |key: &str, v: usize| {
        table
            .entry(key.to_string())
            .or_insert(toml::Value::Integer(v as i64));
    };
    default("width", cfg.sample.crop_width);
    default("height", cfg.sample.crop_height);
    default("num_views", cfg.sample.views + 2);
    let synth: SynthConfig = toml::Value::Table(table)
        .try_into()
        .context("in data.synth (the fields of `awmvs synth --config`)")?;
    synth.validate().context("in data.synth")?;
    Ok(synth)
}

/// The effective `data.synth` table: every generator field, without the per-scene seed.
fn synth_table(synth: &SynthConfig) -> Result<toml::Table> {
    let mut table = toml::Table::try_from(synth).context("serialising the synth config")?;
    table.remove("seed");
    Ok(table)
}

/// A synthetic scene in the training format: every view has exact GT depth.
pub fn scene_data(s: awmvs_synth::SynthScene, name: String) -> SceneData {
    SceneData::with_gt(
        name,
        &s.cameras,
        s.images,
        s.depths,
        &s.depth_ranges,
        &s.pairs,
    )
}

/// `num_scenes` synthetic scenes generated on first use (scene k from `scene_seed(seed, k)`).
fn synthetic_source(data: &SyntheticData, synth: SynthConfig) -> Arc<dyn SceneSource> {
    let base = data.seed;
    Arc::new(CachedSource::new(data.num_scenes, move |k| {
        let cfg = SynthConfig {
            seed: awmvs_synth::scene_seed(base, k),
            ..synth.clone()
        };
        let scene = awmvs_synth::generate(&cfg)
            .map_err(|e| DataError::Sample(format!("synthetic scene {k}: {e}")))?;
        Ok(scene_data(
            scene,
            format!("synthetic scene {k} (seed {})", cfg.seed),
        ))
    }))
}

/// The scenes of `cfg.data` and its validation split; synthetic configs get their effective
/// generator table written back into `cfg`.
pub(crate) fn source(cfg: &mut TrainConfig) -> Result<(Arc<dyn SceneSource>, ValSplit)> {
    if let DataConfig::Synthetic(data) = &cfg.data {
        let synth = synth_config(data, cfg)?;
        let source = synthetic_source(data, synth.clone());
        let split = data.val;
        if let DataConfig::Synthetic(d) = &mut cfg.data {
            d.synth = synth_table(&synth)?;
        }
        return Ok((source, split));
    }
    Ok(TrainData::folder_source(&cfg.data)?)
}

/// Loads (or generates) every scene, in parallel, with a progress bar.
pub(crate) fn load_all(source: &Arc<dyn SceneSource>) -> Result<()> {
    let n = source.len();
    let pb = progress::bar(n as u64, "scenes");
    (0..n)
        .into_par_iter()
        .map(|k| {
            let r = source.scene(k).map(|_| ());
            pb.inc(1);
            r
        })
        .collect::<Result<Vec<()>, DataError>>()
        .context("loading the training scenes")?;
    pb.finish_and_clear();
    Ok(())
}

static STOP: AtomicBool = AtomicBool::new(false);

/// The flag a training loop polls: the first Ctrl-C raises it (finish the current step, save,
/// exit 0), the second quits at once (the last checkpoint stays as it was), for a step that
/// takes too long to wait for. Installs the handler on first use.
pub(crate) fn stop_flag() -> Result<&'static AtomicBool> {
    static INSTALLED: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    if INSTALLED.get().is_none() {
        ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::SeqCst) {
                eprintln!(
                    "\ninterrupted again: exiting without saving (the last checkpoint is intact)"
                );
                std::process::exit(130);
            }
            eprintln!(
                "\nCtrl-C: saving a checkpoint after this step (Ctrl-C again to quit without saving)"
            );
        })
        .context("installing the Ctrl-C handler")?;
        let _ = INSTALLED.set(());
    }
    Ok(&STOP)
}

/// Shows a training loop's events on `pb` (positions counted from step `start`) and in the
/// log; `last_val` keeps the latest validation for the bar's message.
pub(crate) fn observe(
    pb: &indicatif::ProgressBar,
    start: u64,
    last_val: &mut Option<(u64, f64, f64)>,
    e: Event<'_>,
) {
    match e {
        Event::Step(r) => {
            pb.set_position(r.step - start);
            let val = last_val.map_or(String::new(), |(_, mae, w1)| {
                format!(" | val err {mae:.2} iv, {:.0}% ≤1", 100.0 * w1)
            });
            pb.set_message(format!(
                "epoch {} | loss {:.3} | err {:.2} iv | {:.1} samples/s{val}",
                r.epoch,
                r.loss,
                r.mae_intervals,
                r.samples_per_s.unwrap_or(0.0)
            ));
        }
        Event::Validation(r) => {
            *last_val = Some((r.step, r.mae_intervals, r.within_1));
            pb.suspend(|| {
                tracing::info!(
                    "step {}: validation loss {:.4}, depth error {:.4} ({:.3} intervals), within 1 / 3 intervals {:.1}% / {:.1}%",
                    r.step,
                    r.loss,
                    r.mae,
                    r.mae_intervals,
                    100.0 * r.within_1,
                    100.0 * r.within_3
                )
            });
        }
        Event::Epoch(r) => pb.suspend(|| {
            tracing::info!(
                "epoch {} done at step {}: mean loss {:.4}, depth error {:.3} intervals, {:.1} samples/s",
                r.epoch,
                r.step,
                r.loss,
                r.mae_intervals,
                r.samples_per_s.unwrap_or(0.0)
            )
        }),
        Event::Checkpoint(p) => pb.suspend(|| tracing::info!("checkpoint {}", p.display())),
    }
}

pub fn run(args: Args) -> Result<()> {
    let (mut cfg, run_dir) = match &args.resume {
        Some(run) => {
            let cfg = match &args.config {
                Some(p) => load_config(p)?,
                None => Trainer::saved_config(run)?,
            };
            (cfg, run.clone())
        }
        None => {
            let path = args
                .config
                .as_ref()
                .context("--config is required for a new run")?;
            let out = match &args.out {
                Some(o) => o.clone(),
                None => {
                    let stem = path
                        .file_stem()
                        .map_or("train".into(), |s| s.to_string_lossy().into_owned());
                    PathBuf::from("runs").join(stem)
                }
            };
            (load_config(path)?, out)
        }
    };
    args.apply_overrides(&mut cfg)?;
    let (source, split) = source(&mut cfg)?;
    cfg.validate()?;
    load_all(&source)?;
    let data = TrainData::from_source(source, split, &cfg)?;
    let (n_train, n_val) = (data.train.len(), data.val.len());
    let mut trainer = match &args.resume {
        Some(_) => Trainer::resume(cfg, &run_dir, data)
            .with_context(|| format!("resuming {}", run_dir.display()))?,
        None => Trainer::new(cfg, &run_dir, data, args.init.as_deref())
            .with_context(|| format!("starting a run in {}", run_dir.display()))?,
    };
    let until = args.steps.unwrap_or_else(|| trainer.total_steps());
    let start = trainer.step();
    tracing::info!(
        "{} training samples ({} validation of {} held out), {} steps per epoch, steps {start} → {until}, run {}",
        n_train,
        trainer.num_samples().1,
        n_val,
        trainer.steps_per_epoch(),
        run_dir.display()
    );
    if until <= start {
        tracing::warn!(
            "the run is already at step {start}: nothing to do (raise --steps or --epochs)"
        );
    }
    let stop = stop_flag()?;
    let pb = progress::bar(until.saturating_sub(start), "train");
    let mut last_val = None;
    let mut observer = |e: Event<'_>| observe(&pb, start, &mut last_val, e);
    let outcome = trainer.run(until, stop, &mut observer);
    pb.finish_and_clear();
    let outcome = outcome?;
    let val = trainer
        .history()
        .iter()
        .rev()
        .find(|r| r.split == Split::Val)
        .map_or(String::new(), |r| {
            format!(
                "; validation depth error {:.3} intervals, {:.1}% within 1",
                r.mae_intervals,
                100.0 * r.within_1
            )
        });
    match outcome {
        RunOutcome::Finished { checkpoint } => println!(
            "trained to step {}{val}\ncheckpoint {}\nmetrics {}",
            trainer.step(),
            checkpoint.display(),
            run_dir.join("metrics.jsonl").display()
        ),
        RunOutcome::Stopped { step, checkpoint } => println!(
            "interrupted at step {step}: saved {}\ncontinue with: awmvs train --resume {}",
            checkpoint.display(),
            run_dir.display()
        ),
    }
    Ok(())
}
