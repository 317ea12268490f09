//! `awmvs bench`: benchmarks. `awmvs bench net` times the network (training forward + backward
//! and streaming inference) on the shapes, each in a child process for a clean peak RSS,
//! and prints a table, with the ratios to a PyTorch baseline when one is given.

mod case;
mod gemm;
mod kernels;

use crate::progress;
use anyhow::{Context, Result};
use awmvs_bench::{NetBenchConfig, NetEvent};
use awmvs_net::DeviceKind;
use std::path::PathBuf;

/// Benchmarks: `bench net` times the network (training and streaming inference, peak RSS and
/// peak heap).
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(Debug, clap::Subcommand)]
enum BenchCommand {
    /// Time the network: training forward + backward and streaming inference, with peak memory.
    ///
    /// Cases (batch 1, synthetic rig and random standardised images, fixed seed):
    ///   train  one forward + backward (loss: cross-entropy on the nearest hypothesis plus
    ///          Wasserstein-1 on the offset-corrected depths) at 160x128, D = 48 and 192,
    ///          V = 3 and 7;
    ///   infer  streaming inference at 640x512 and 1600x1200, D = 128 and 512,
    ///          V = --views-infer.
    ///
    /// Every run is a child process of this binary, so its peak RSS (VmHWM) is its own. Each
    /// (kind, V) is first probed at two small D (train: 2 and 6 at 160x128; infer: 2 and 12 at
    /// 160x128 and 320x256), each D in a process of its own after a warm-up pass at D = 2, the
    /// faster of two runs (one in --quick); time and memory are fitted as a + b·D and, for
    /// inference, extrapolated linearly in the pixel count, as
    /// benches/pytorch_net_bench.py does. --quick reports these estimates ("est", about a
    /// minute). The full mode then runs every case whose estimate fits --max-case-s and
    /// --max-rss-gb for real (median of up to 3, "run") and lists the others as "est" with the
    /// reason. Training uses burn's gradient checkpointing ("ckpt") when the plain tape is
    /// estimated above --max-rss-gb and checkpointing is estimated to lower the peak (it is
    /// probed then; the note says what each tape was estimated at).
    ///
    /// Timings are wall-clock on a possibly shared machine: the load average is printed; compare
    /// only against a baseline run on the same machine at the same time
    /// (benches/compare_net.sh runs both).
    #[command(verbatim_doc_comment)]
    Net(NetArgs),
    /// One case in this process (used by `bench net`; prints a JSON line).
    #[command(hide = true)]
    NetCase(case::CaseArgs),
    /// The GEMM peak of this CPU through the gemm crate burn's CPU backend uses.
    ///
    /// Times f32 products C = A·B (row-major) through the same `gemm` code burn's flex backend
    /// runs matmuls and convolutions on: a large square product (the peak) and the network's
    /// 3x3 and 1x1 convolutions at 160x128 as im2col products (k = 9 · input channels; output
    /// channels x pixels and pixels x output channels), each at every --threads count, the
    /// fastest of repeated calls. GFLOP/s = 2·m·n·k / time. The conv kernels of `bench net` are measured against
    /// the square's number at the same thread count.
    #[command(verbatim_doc_comment)]
    Gemm(gemm::GemmArgs),
    /// Each conv2d shape of the network, ours against burn-flex's, the GEMM peak and its memory floor.
    ///
    /// For every distinct conv2d of the network at --height x --width with --views views
    /// (DRENet on every view, the gate, the HU-LSTM cells at their scales, the depth logit),
    /// times the forward, the input gradient and the weight gradient through awmvs's own
    /// kernels and through burn-flex (its forward and burn's generic backward), the fastest of
    /// repeated calls, at each --threads count. GFLOP/s = 2·N·C_out·H_out·W_out·C_in·kh·kw /
    /// time, and "ours %" is against the GEMM peak (a 1024³ product through the same gemm
    /// crate) measured in the same run at the same thread count. "floor ms" is the pass's
    /// data-movement floor: reading its two operands once and writing its result once, at the
    /// same sizes and threads; no kernel can beat it. "of bound" is the better of the two
    /// limits, max(GFLOP/s / peak, floor / time): a pass with little arithmetic per byte (a
    /// 1x1 conv to one channel) is bound by memory, not by the peak. "kernel" says which of ours
    /// ran: the im2col GEMM, Winograd F(2x2, 3x3) (3x3 undilated, >= 32 input and >= 16
    /// output channels), the narrow direct kernel (<= 8 output channels; weight gradients
    /// <= 4) or "chlast", the weight gradient's GEMMs per tap on channel-last rows (>= 16
    /// channels on a side). Where it is not im2col, "vs im2col" is the im2col kernel's time
    /// over its own;
    /// Winograd's GFLOP/s still count the direct convolution's multiplies, so they can exceed
    /// the peak. AWMVS_WINOGRAD=0 and AWMVS_NARROW=0 switch those kernels off; AWMVS_NARROW_512=0
    /// keeps the narrow kernel on 8 lanes where the CPU has AVX-512.
    #[command(verbatim_doc_comment)]
    Kernels(kernels::KernelsArgs),
}

/// Options of `awmvs bench net`.
#[derive(Debug, clap::Args)]
pub struct NetArgs {
    /// Estimates only, from small probes (about a minute on 2 cores).
    #[arg(long)]
    pub quick: bool,
    /// Compute device: cpu (burn flex), wgpu or cuda (cargo features of the same names).
    /// Peak RSS is host memory only.
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    /// Also write the results as JSON (case keys as benches/pytorch_net_bench.py --json).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// A JSON written by benches/pytorch_net_bench.py --json: adds its time, RSS and the
    /// ratios awmvs / PyTorch to the table.
    #[arg(long, value_name = "FILE")]
    pub baseline: Option<PathBuf>,
    /// Full mode: cases estimated above this many seconds are not run (their estimate is
    /// listed); a real run is killed after twice this.
    #[arg(long, default_value_t = 600.0, value_name = "S")]
    pub max_case_s: f64,
    /// Peak RSS limit in GiB: training switches to gradient checkpointing above it, and cases
    /// still estimated above it are not run.
    #[arg(long, default_value_t = 16.0, value_name = "GB")]
    pub max_rss_gb: f64,
    /// Views of the inference cases.
    #[arg(long, default_value_t = 3, value_name = "V")]
    pub views_infer: usize,
    /// Compute threads of each child (RAYON_NUM_THREADS); 0: one per core.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Probe at tiny shapes (32x32, 64x64; D = 2, 3): for tests only, the estimates are poor.
    #[arg(long, hide = true)]
    pub tiny_probes: bool,
}

/// `awmvs bench ...`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        BenchCommand::Net(a) => net(a),
        BenchCommand::NetCase(a) => case::run(a),
        BenchCommand::Gemm(a) => gemm::run(a),
        BenchCommand::Kernels(a) => kernels::run(a),
    }
}

/// `awmvs bench net`: the options, [`awmvs_bench::run_net`] with a progress bar, the summary.
fn net(args: NetArgs) -> Result<()> {
    let cfg = NetBenchConfig {
        quick: args.quick,
        device: args.device,
        baseline: args.baseline.clone(),
        max_case_s: args.max_case_s,
        max_rss_gb: args.max_rss_gb,
        views_infer: args.views_infer,
        threads: args.threads,
        tiny_probes: args.tiny_probes,
    };
    let mut pb = None;
    let exe = std::env::current_exe().context("locating the awmvs binary")?;
    let bench = awmvs_bench::run_net(&cfg, exe, &mut |event| match event {
        NetEvent::Line(line) => println!("{line}"),
        NetEvent::Start(cases) => pb = Some(progress::bar(cases as u64, "bench net")),
        NetEvent::Progress(m) => {
            if let Some(pb) = &pb {
                pb.set_message(m);
            }
        }
        NetEvent::CaseDone(line) => match &pb {
            Some(pb) => {
                pb.suspend(|| eprintln!("{line}"));
                pb.inc(1);
            }
            None => eprintln!("{line}"),
        },
    })?;
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    print!("{}", bench.summary());
    if let Some(path) = &args.json {
        bench.report.write(path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
