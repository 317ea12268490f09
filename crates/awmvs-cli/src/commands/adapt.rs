//! `awmvs adapt`: self-supervised fine-tuning of the network on the user's own scene.

use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_net::predict::DepthMethod;
use awmvs_pipeline::adapt::{LabelSource, Supervision};
use awmvs_pipeline::{AdaptConfig, AdaptEvent, AdaptRun, PipelineConfig, PredictEvent};
use std::path::{Path, PathBuf};

/// Fine-tune the network on a scene's own images, without ground truth (pseudo-labels or photometric).
///
/// Pseudo-labels (default): every view is predicted once by the label source (the classical
/// plane sweep by default, or the network itself); the pixels whose depth at least one other
/// view confirms (fusion's round trip, within 1 px and 1% depth by default) become training
/// targets (predicted at twice the size and planes, where the images allow, then brought down
/// to the prediction's pixels: --label-scale), and the network (the built-in weights, or --weights) is fine-tuned on them with
/// the paper's loss. `--supervision photometric` trains on the images alone instead: each
/// source warped into the reference through the predicted depth must look like it (SSIM + L1,
/// the best source per pixel), plus edge-aware smoothness; `both` adds the two. The
/// prediction flags (--views, --depth-num, --max-width, ...) set the resolution the labels and
/// the training images have: use the ones you will predict with.
///
/// Writes RUN/model.safetensors (use it with `awmvs predict --weights`), RUN/adapt.toml, the
/// labels under RUN/labels/, and the training run (metrics.jsonl, curves.png, checkpoints/).
/// A rerun into the same RUN resumes; Ctrl-C saves a checkpoint first.
/// `awmvs reconstruct --adapt` runs this first, then predicts and fuses with the result.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub predict: super::predict::Args,
    #[command(flatten)]
    pub adapt: AdaptArgs,
}

/// The adaptation's own flags (over the config's `[adapt]` table).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct AdaptArgs {
    /// What supervises the fine-tuning: consistency-checked pseudo-labels (default), the
    /// photometric loss (SSIM + L1 reprojection between the views, edge-aware smoothness) or
    /// both.
    #[arg(long, value_enum)]
    pub supervision: Option<SupervisionName>,
    /// Where the pseudo-labels come from.
    #[arg(long, value_enum)]
    pub labels: Option<LabelName>,
    /// The label source predicts at up to this many times the prediction's size and planes
    /// (default 2; never above the images' own size), and its confirmed depths are brought down
    /// to the prediction's pixels. 1: labels at the prediction's size.
    #[arg(long)]
    pub label_scale: Option<f64>,
    /// Fine-tuning steps (default 200).
    #[arg(long)]
    pub adapt_steps: Option<u64>,
    /// Fine-tuning learning rate (default 1e-4, constant).
    #[arg(long)]
    pub adapt_lr: Option<f64>,
    /// Depth planes of a training sample (default: the prediction's --depth-num, at most 128).
    #[arg(long)]
    pub adapt_depth_num: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SupervisionName {
    PseudoLabels,
    Photometric,
    Both,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LabelName {
    PlaneSweep,
    Network,
}

impl AdaptArgs {
    /// The `[adapt]` table of `file` (or the defaults), with these flags over it.
    pub fn effective(&self, file: &PipelineConfig) -> Result<AdaptConfig> {
        let mut cfg = file.adapt.clone().unwrap_or_default();
        if let Some(v) = self.supervision {
            cfg.supervision = match v {
                SupervisionName::PseudoLabels => Supervision::PseudoLabels,
                SupervisionName::Photometric => Supervision::Photometric,
                SupervisionName::Both => Supervision::Both,
            };
        }
        if let Some(l) = self.labels {
            cfg.labels.source = match l {
                LabelName::PlaneSweep => LabelSource::PlaneSweep,
                LabelName::Network => LabelSource::Network,
            };
        }
        if let Some(v) = self.label_scale {
            cfg.labels.scale = v;
        }
        if let Some(v) = self.adapt_steps {
            cfg.train.steps = v;
        }
        if let Some(v) = self.adapt_lr {
            cfg.train.lr = v;
        }
        if let Some(v) = self.adapt_depth_num {
            cfg.train.depth_num = v;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// [`awmvs_pipeline::adapt_scene`] with progress bars; returns the adapted weights, or `None`
/// when Ctrl-C stopped the run (its checkpoint is saved and a rerun resumes).
pub fn adapt_scene(
    scene: &awmvs_io::Scene,
    file: &PipelineConfig,
    adapt: &AdaptConfig,
    run_dir: &Path,
    predict: &super::predict::Args,
) -> Result<Option<PathBuf>> {
    if file.predict.method == DepthMethod::PlaneSweep {
        bail!("adaptation fine-tunes the network: drop --method plane-sweep");
    }
    let stop = super::train::stop_flag()?;
    let run = AdaptRun {
        device: predict.device,
        feature_cache_mb: Some(predict.feature_cache_mb),
    };
    let labels_pb = progress::bar(0, "labels");
    let train_pb = progress::bar(0, "adapt");
    train_pb.finish_and_clear();
    let mut per_view = 1u64;
    let mut view_start = 0u64;
    let mut train_start = 0u64;
    let mut last_val = None;
    let result =
        awmvs_pipeline::adapt_scene(scene, file, adapt, run_dir, &run, stop, &mut |e| match e {
            AdaptEvent::Labels(PredictEvent::Planned {
                todo,
                steps_per_view,
                ..
            }) => {
                per_view = steps_per_view as u64;
                labels_pb.set_length(todo as u64 * per_view);
            }
            AdaptEvent::Labels(PredictEvent::ViewStarted { id, n }) => {
                labels_pb.set_message(format!("view {id}"));
                view_start = n as u64 * per_view;
                labels_pb.set_position(view_start);
            }
            AdaptEvent::Labels(PredictEvent::Step { done }) => {
                labels_pb.set_position(view_start + done as u64)
            }
            AdaptEvent::Labels(PredictEvent::ViewSkipped { why, .. }) => {
                labels_pb.suspend(|| tracing::warn!("skipping: {why}"))
            }
            AdaptEvent::Labels(PredictEvent::ViewDone { .. }) => {
                labels_pb.set_position(view_start + per_view)
            }
            AdaptEvent::LabelsDone { kept } => {
                labels_pb.finish_and_clear();
                let mean = kept.iter().map(|(_, k)| k).sum::<f64>() / kept.len().max(1) as f64;
                tracing::info!(
                    "pseudo-labels: {:.1}% of the pixels on average ({} views)",
                    100.0 * mean,
                    kept.len()
                );
            }
            AdaptEvent::TrainPlanned { start, steps } => {
                train_start = start;
                train_pb.reset();
                train_pb.set_length(steps.saturating_sub(start));
            }
            AdaptEvent::Train(e) => super::train::observe(&train_pb, train_start, &mut last_val, e),
        });
    labels_pb.finish_and_clear();
    train_pb.finish_and_clear();
    let result = result.with_context(|| format!("adapting in {}", run_dir.display()))?;
    match &result.weights {
        Some(w) => println!(
            "adapted for {} steps: {}\nmetrics {}",
            result.step,
            w.display(),
            run_dir.join("metrics.jsonl").display()
        ),
        None => println!(
            "interrupted at step {}: saved {}\ncontinue by running the same command again",
            result.step,
            result.checkpoint.display()
        ),
    }
    Ok(result.weights)
}

pub fn run(args: Args) -> Result<()> {
    let file = args.predict.effective()?;
    let adapt = args.adapt.effective(&file)?;
    let scene = super::info::load(&args.predict.scene, &args.predict.layout)?;
    adapt_scene(&scene, &file, &adapt, &args.predict.out, &args.predict)?;
    Ok(())
}
