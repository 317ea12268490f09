//! `awmvs train`: train the network from a TOML config, with checkpoints, exact resume,
//! metrics and curves in one run folder (set up by [`awmvs_pipeline::train`]).

use crate::progress;
use anyhow::{Context, Result};
use awmvs_pipeline::train::{TrainOverrides, TrainSession, TrainStart, start_training};
use awmvs_train::{Event, RunOutcome, Split};
use std::path::PathBuf;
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

impl Args {
    fn overrides(&self) -> TrainOverrides {
        TrainOverrides {
            epochs: self.epochs,
            steps_per_epoch: self.steps_per_epoch,
            lr: self.lr,
            batch_size: self.batch_size,
            views: self.views,
            crop_width: self.width,
            crop_height: self.height,
            depth_num: self.depth_num,
            loss: self.loss.clone(),
            seed: self.seed,
            device: self.device.clone(),
            checkpoint_every: self.checkpoint_every,
            val_every: self.val_every,
        }
    }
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
    let start = match &args.resume {
        Some(run) => TrainStart::Resume {
            run: run.clone(),
            config: args.config.clone(),
        },
        None => TrainStart::New {
            config: args
                .config
                .clone()
                .context("--config is required for a new run")?,
            out: args.out.clone(),
            init: args.init.clone(),
        },
    };
    let pb = progress::bar(0, "scenes");
    let session = start_training(&start, &args.overrides(), &|total| {
        pb.set_length(total as u64);
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    let TrainSession {
        mut trainer,
        run_dir,
        samples: (n_train, n_val),
    } = session;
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
