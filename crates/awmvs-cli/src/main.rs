//! `awmvs`: learning-based multi-view stereo, from calibrated photos to a measured point cloud.

mod commands;
mod progress;

use awmvs_core::alloc::CountingAlloc;
use clap::{Parser, Subcommand};

/// Counts live and peak heap bytes (`bench net` reports them beside the peak RSS).
#[global_allocator]
pub static HEAP: CountingAlloc = CountingAlloc::new();

/// Learning-based multi-view stereo (adaptive Wasserstein loss + offset module, D²HC-RMVSNet backbone).
///
/// Scenes are folders in the MVSNet layout (images/, cams/, pair.txt), the DTU training layout or
/// BlendedMVS. Cameras follow OpenCV (x right, y down, z forward, X_cam = R X_world + t), pixel
/// centres are at integer coordinates and depth is z-depth.
#[derive(Debug, Parser)]
#[command(name = "awmvs", version, propagate_version = true)]
struct Cli {
    /// More log output: -v for debug, -vv for trace (RUST_LOG overrides).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

/// One variant per subcommand; each `Args` struct's doc comment is its help (the first
/// paragraph for `-h` and the command list, all of it for `--help`).
#[derive(Debug, Subcommand)]
enum Command {
    Synth(commands::synth::Args),
    ImportColmap(commands::import_colmap::Args),
    Info(commands::info::Args),
    Demo(commands::demo::Args),
    Eval(commands::eval::Args),
    Fuse(commands::fuse::Args),
    Predict(commands::predict::Args),
    Reconstruct(commands::reconstruct::Args),
    Adapt(commands::adapt::Args),
    Bench(commands::bench::Args),
    Train(commands::train::Args),
    AverageWeights(commands::average_weights::Args),
    Ablate(commands::ablate::Args),
    #[cfg(feature = "viz")]
    Viz(commands::viz::Args),
}

fn init_logging(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}

fn main() -> std::process::ExitCode {
    // Before any large allocation: fewer page faults for the network's tensors (awmvs-core's
    // alloc module; `AWMVS_MALLOC=system` leaves glibc as it is).
    let tuned = awmvs_core::alloc::tune_system_allocator();
    awmvs_core::alloc::register_global(&HEAP);
    let cli = Cli::parse();
    init_logging(cli.verbose, cli.quiet);
    tracing::debug!(
        tuned,
        "system allocator tuning (AWMVS_MALLOC=system turns it off)"
    );
    let result = match cli.command {
        Command::Synth(args) => commands::synth::run(args),
        Command::Info(args) => commands::info::run(args),
        Command::ImportColmap(args) => commands::import_colmap::run(args),
        Command::Demo(args) => commands::demo::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Fuse(args) => commands::fuse::run(args),
        Command::Predict(args) => commands::predict::run(args),
        Command::Reconstruct(args) => commands::reconstruct::run(args),
        Command::Adapt(args) => commands::adapt::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Train(args) => commands::train::run(args),
        Command::AverageWeights(args) => commands::average_weights::run(args),
        Command::Ablate(args) => commands::ablate::run(args),
        #[cfg(feature = "viz")]
        Command::Viz(args) => commands::viz::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
