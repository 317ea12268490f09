//! `awmvs average-weights`: the mean of several weight files (checkpoint averaging).

use anyhow::{Result, bail};
use awmvs_train::checkpoint::{average_models, last_checkpoints};
use std::path::PathBuf;

/// Average the weights of several checkpoints into one file.
///
/// The mean of the last few checkpoints of a run is usually a steadier model than the last
/// checkpoint alone (fairseq's `average_checkpoints.py`; weight averaging): it smooths the noise
/// of the final updates without more training. Every weight is averaged in f64 and rounded
/// once to f32. The files must be weights of the same network (`model.safetensors` of
/// checkpoints, or files `awmvs train` / `adapt` wrote); the output is used with `--weights`.
///
/// Either name the files, or take the last N checkpoints of a run:
///   awmvs average-weights --run runs/photo --last 3 --out avg.safetensors
///   awmvs average-weights a.safetensors b.safetensors --out avg.safetensors
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// Weight files (safetensors) to average.
    #[arg(required_unless_present = "run", conflicts_with = "run")]
    pub files: Vec<PathBuf>,
    /// A training run folder: average its last `--last` checkpoints (each verified against
    /// its manifest first).
    #[arg(long, requires = "last")]
    pub run: Option<PathBuf>,
    /// How many of the run's newest checkpoints to average.
    #[arg(long)]
    pub last: Option<usize>,
    /// The averaged weights (safetensors), written atomically.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let models = match (&args.run, args.last) {
        (Some(run), Some(n)) => last_checkpoints(run, n)?
            .iter()
            .map(|c| c.model())
            .collect(),
        _ => args.files.clone(),
    };
    if models.len() < 2 {
        bail!(
            "average-weights needs at least 2 weight files, got {}",
            models.len()
        );
    }
    average_models(&models, &args.out)?;
    for m in &models {
        tracing::info!("averaged {}", m.display());
    }
    println!(
        "wrote {} (mean of {} files)",
        args.out.display(),
        models.len()
    );
    Ok(())
}
