//! `awmvs`: learning-based multi-view stereo, from calibrated photos to a measured point cloud.

mod commands;
mod progress;
mod weights;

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

#[derive(Debug, Subcommand)]
enum Command {
    /// Ray-trace procedural scenes with exact ground truth, in the MVSNet layout.
    Synth(commands::synth::Args),
    /// Import a COLMAP sparse model and its undistorted images as an MVSNet scene.
    ImportColmap(commands::import_colmap::Args),
    /// Validate a scene folder and print a summary; non-zero exit naming every problem.
    Info(commands::info::Args),
    /// Synthesize a scene and run everything awmvs can do on it; writes under one folder.
    Demo(commands::demo::Args),
    /// Metrics: `eval depth` (depth maps vs GT) and `eval points` (DTU accuracy/completeness, F-score).
    Eval(commands::eval::Args),
    /// Filter depth maps (confidence + D²HC dynamic consistency) and fuse them into a point cloud.
    Fuse(commands::fuse::Args),
    /// Predict a depth and confidence map per view with the network (streaming over depth).
    Predict(commands::predict::Args),
    /// Predict depth maps and fuse them into a point cloud (predict + fuse, one config).
    Reconstruct(commands::reconstruct::Args),
    /// Benchmarks: `bench net` times the network (training and streaming inference, peak RSS).
    Bench(commands::bench::Args),
    /// Train the network from a TOML config (checkpoints, exact --resume, metrics, curves).
    Train(commands::train::Args),
    /// Loss and offset ablation (paper Tables 3 and 4): train variants over seeds, evaluate, report.
    Ablate(commands::ablate::Args),
    /// Write a rerun recording (.rrd) of a result folder: cameras, images, depth and confidence
    /// maps, the fused cloud (`viz` feature; open it with `rerun FILE.rrd`).
    ///
    /// OUT is what `awmvs predict`, `fuse` or `reconstruct` wrote (depth/%08d.pfm,
    /// confidence/%08d.pfm, cams/%08d_cam.txt, images/%08d.png, points.ply, predict.toml,
    /// fusion.toml; a scene folder with only cams/ and images/ works too), or a folder of such
    /// folders as `awmvs demo` writes: network/ and plane_sweep/ are logged side by side under
    /// world/network/ and world/plane_sweep/ (the demo's scene/, its ground truth, is skipped).
    /// Missing parts (no points.ply yet, no images) are skipped with a warning.
    ///
    /// Entities: world/cams/<id> (camera pose, world from camera, and pinhole intrinsics),
    /// world/cams/<id>/image, world/cams/<id>/depth (depth image, 1 = one scene unit, shown in 3D
    /// too), world/cams/<id>/confidence (grey, 0..1), world/points (the fused cloud, coloured) and
    /// the configs under config/. Everything is static (no timeline).
    ///
    /// The recording goes to a temporary file next to FILE, renamed when complete. Open it with
    /// `rerun FILE.rrd`: the rerun viewer 0.36 is installed separately (`cargo install
    /// rerun-cli@0.36.3 --locked` or `pip install rerun-sdk==0.36.3`).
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
    let cli = Cli::parse();
    init_logging(cli.verbose, cli.quiet);
    let result = match cli.command {
        Command::Synth(args) => commands::synth::run(args),
        Command::Info(args) => commands::info::run(args),
        Command::ImportColmap(args) => commands::import_colmap::run(args),
        Command::Demo(args) => commands::demo::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Fuse(args) => commands::fuse::run(args),
        Command::Predict(args) => commands::predict::run(args),
        Command::Reconstruct(args) => commands::reconstruct::run(args),
        Command::Bench(args) => commands::bench::run(args),
        Command::Train(args) => commands::train::run(args),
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
