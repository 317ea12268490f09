//! The hidden `awmvs bench net-case`: one shape, run in a process of its own so that its peak
//! RSS is its own. Prints one JSON line ([`awmvs_bench::CaseOutput`]) on stdout.

use anyhow::{Context, Result};
use awmvs_bench::{CaseConfig, Kind};
use awmvs_net::DeviceKind;

/// Runs one (kind, H, W, V) for each D given, after one unreported warm-up pass at D = 2.
#[derive(Debug, Clone, clap::Args)]
pub struct CaseArgs {
    /// What to run.
    #[arg(long, value_enum)]
    pub kind: Kind,
    /// Image width (multiple of 4).
    #[arg(long)]
    pub width: usize,
    /// Image height (multiple of 4).
    #[arg(long)]
    pub height: usize,
    /// Views, reference included (≥ 2).
    #[arg(long)]
    pub views: usize,
    /// Depth hypothesis counts to time, ascending (the peak RSS is read after each).
    #[arg(long, value_delimiter = ',', required = true)]
    pub depths: Vec<usize>,
    /// Timed repetitions per D.
    #[arg(long, default_value_t = 1)]
    pub reps: usize,
    /// Compute device.
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    /// Training: burn's balanced gradient checkpointing.
    #[arg(long)]
    pub checkpointing: bool,
    /// Inference: stop each pass after this many slices (memory traces at shapes whose full
    /// sweep takes hours; times are then partial).
    #[arg(long)]
    pub max_slices: Option<usize>,
    /// Inference: write one TSV row per streaming step (seconds, live and peak heap, RSS) here.
    #[arg(long)]
    pub trace: Option<std::path::PathBuf>,
}

/// `awmvs bench net-case`: measure (on a rayon pool of its own, see
/// [`awmvs_bench::measure_in_pool`]) and print one JSON line.
pub fn run(args: CaseArgs) -> Result<()> {
    let cfg = CaseConfig {
        kind: args.kind,
        width: args.width,
        height: args.height,
        views: args.views,
        depths: args.depths.clone(),
        reps: args.reps,
        device: args.device,
        checkpointing: args.checkpointing,
        max_slices: args.max_slices,
        trace: args.trace.clone(),
    };
    let out = awmvs_bench::measure_in_pool(&cfg, &crate::HEAP)
        .with_context(|| format!("bench case {args:?}"))?;
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}
