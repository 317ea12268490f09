//! `awmvs ablate`: the paper's loss and offset ablations (Tables 3 and 4) on synthetic scenes;
//! the runner is [`awmvs_pipeline::ablate`], this module adds the Ctrl-C handler and the bars.

use crate::progress::{self, Bars};
use anyhow::{Context, Result};
use awmvs_pipeline::PredictEvent;
use awmvs_pipeline::Progress;
use awmvs_pipeline::ablate::{AblateEvent, AblateOutcome, AblateProgress, Ablation, Shard};
use awmvs_train::Event;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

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
    /// Also keep each finished run's result as DIR/<variant>_s<seed>.json (its eval.json with
    /// its training config), and count a matching result found there as finished: a small
    /// folder to commit, so an ablation longer than one machine's life goes on from another
    /// (e.g. docs/ablation/medium/results for configs/ablate_medium.toml).
    #[arg(long, value_name = "DIR")]
    pub results: Option<PathBuf>,
    /// Only every N-th run from the K-th (config order), and no report: N processes share the
    /// CPU better than one (e.g. `RAYON_NUM_THREADS=1 awmvs ablate ... --shard 1/2 --out A`
    /// and `--shard 2/2 --out B`, both with the same --results DIR; then the same command
    /// without --shard finds every result there and writes the report).
    #[arg(long, value_name = "K/N", value_parser = parse_shard, requires = "results")]
    pub shard: Option<Shard>,
}

/// `--shard K/N`: two whole numbers, then [`Shard::new`]'s range check.
fn parse_shard(s: &str) -> Result<Shard, String> {
    let bad = || format!("`{s}`: expected K/N, two whole numbers (e.g. 1/2)");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    Shard::new(k, n).map_err(|e| e.to_string())
}

static STOP: AtomicBool = AtomicBool::new(false);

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

/// The ablation's bars: the runs, the current run's training, the scenes it loads, and the
/// predictions and fusions of its evaluation.
struct AblateBars {
    mp: MultiProgress,
    runs: ProgressBar,
    scenes: ProgressBar,
    train: Option<(ProgressBar, u64, String)>,
    bars: Bars,
}

impl Progress for AblateBars {
    fn working(&mut self, what: Option<&str>) {
        self.bars.working(what)
    }
    fn predict(&mut self, event: PredictEvent) {
        self.bars.predict(event)
    }
    fn fuse_started(&self, steps: usize) {
        self.bars.fuse_started(steps)
    }
    fn fuse_progress(&self, done: usize) {
        self.bars.fuse_progress(done)
    }
}

impl AblateProgress for AblateBars {
    fn scene_loaded(&self, total: usize) {
        self.scenes.set_length(total as u64);
        self.scenes.inc(1);
    }

    fn event(&mut self, event: AblateEvent<'_>) {
        match event {
            AblateEvent::RunStarted { name } => self.runs.set_message(name.to_string()),
            AblateEvent::RunSkipped { name } => {
                self.mp
                    .suspend(|| tracing::info!("{name}: finished earlier, skipped"));
                self.runs.inc(1);
            }
            AblateEvent::RunCarried { name } => {
                self.mp
                    .suspend(|| tracing::info!("{name}: result carried from --results, skipped"));
                self.runs.inc(1);
            }
            AblateEvent::CarriedMismatch { name, path } => self.mp.suspend(|| {
                tracing::warn!(
                    "{name}: {} is a result of another config or evaluation; running again",
                    path.display()
                )
            }),
            AblateEvent::TrainStarted {
                name,
                variant,
                start,
                until,
            } => {
                self.scenes.finish_and_clear();
                let pb = self
                    .mp
                    .add(progress::bar(until.saturating_sub(start), "train"));
                pb.set_message(name.to_string());
                self.train = Some((pb, start, variant.to_string()));
            }
            AblateEvent::Train(e) => {
                let Some((pb, start, variant)) = &self.train else {
                    return;
                };
                match e {
                    Event::Step(r) => {
                        pb.set_position(r.step - start);
                        pb.set_message(format!(
                            "{variant} | loss {:.3} | err {:.2} iv",
                            r.loss, r.mae_intervals
                        ));
                    }
                    Event::Validation(r) => pb.suspend(|| {
                        tracing::debug!(
                            "{} step {}: validation error {:.3} intervals",
                            self.runs.message(),
                            r.step,
                            r.mae_intervals
                        )
                    }),
                    _ => {}
                }
            }
            AblateEvent::TrainDone => {
                if let Some((pb, ..)) = self.train.take() {
                    pb.finish_and_clear();
                    self.mp.remove(&pb);
                }
            }
            AblateEvent::EvalStarted => self.mp.set_draw_target(ProgressDrawTarget::hidden()),
            AblateEvent::RunDone {
                name,
                result,
                train_seconds,
            } => {
                self.bars.finish();
                self.mp.set_draw_target(ProgressDrawTarget::stderr());
                self.mp.suspend(|| {
                    tracing::info!(
                        "{name}: step {}, {:.0} s training, depth error {:.3} intervals, overall {}",
                        result.final_step,
                        train_seconds,
                        result.mean.mae_intervals.unwrap_or(f64::NAN),
                        result.mean.overall.map_or(
                            "– (no fused point within the outlier cut)".into(),
                            |o| format!("{o:.4}")
                        )
                    )
                });
                self.runs.inc(1);
            }
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let mut bars = Bars::new();
    let ablation = Ablation::prepare(&args.config, args.out.as_deref(), &mut bars);
    bars.finish();
    let mut ablation = ablation?;
    if let Some(dir) = args.results.clone() {
        ablation = ablation.with_results(dir);
    }
    if let Some(shard) = args.shard {
        ablation = ablation.with_shard(shard);
    }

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
    let runs = mp.add(progress::bar(ablation.num_runs() as u64, "runs"));
    let scenes = progress::bar(0, "scenes");
    let mut bars = AblateBars {
        mp,
        runs,
        scenes,
        train: None,
        bars: Bars::new(),
    };
    let outcome = ablation.run(&command_line(), &STOP, &mut bars);
    bars.bars.finish();
    bars.scenes.finish_and_clear();
    bars.runs.finish_and_clear();
    match outcome? {
        AblateOutcome::Finished {
            runs,
            report,
            chart,
        } => println!(
            "{runs} runs evaluated\nreport {}\nchart {}",
            report.display(),
            chart.display()
        ),
        AblateOutcome::StoppedDuring { run } => println!(
            "interrupted during {run}: its checkpoint is saved; run the same command again to continue"
        ),
        AblateOutcome::StoppedAfter { run } => {
            println!("interrupted after {run}: run the same command again to continue")
        }
        AblateOutcome::ShardFinished { runs, total } => println!(
            "{runs} runs of this shard evaluated (of {total}); no report: once every shard is done, run the command without --shard (with the same --results) to write it"
        ),
    }
    Ok(())
}
