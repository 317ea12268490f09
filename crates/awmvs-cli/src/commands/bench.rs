//! `awmvs bench`: benchmarks. `awmvs bench net` times the network (training forward + backward
//! and streaming inference) on the shapes, each in a child process for a clean peak RSS,
//! and prints a table, with the ratios to a PyTorch baseline when one is given.

mod case;
mod gemm;
mod kernels;
mod report;

use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_net::DeviceKind;
use report::{Case, CaseResult, How, Kind, Report, Tape};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use case::CaseOutput;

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
    /// Each conv2d shape of the network, ours against burn-flex's, as a fraction of the peak.
    ///
    /// For every distinct conv2d of the network at --height x --width with --views views
    /// (DRENet on every view, the gate, the HU-LSTM cells at their scales, the depth logit),
    /// times the forward, the input gradient and the weight gradient through awmvs's own
    /// kernels and through burn-flex (its forward and burn's generic backward), the fastest of
    /// repeated calls, at each --threads count. GFLOP/s = 2·N·C_out·H_out·W_out·C_in·kh·kw /
    /// time, and "of peak" is against the GEMM peak (a 1024³ product through the same gemm
    /// crate) measured in the same run at the same thread count.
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

/// Where and at which D a (kind, V) is probed.
#[derive(Debug, Clone)]
struct ProbePlan {
    /// `(H, W)` probe sizes.
    sizes: Vec<(usize, usize)>,
    k1: usize,
    k2: usize,
}

fn probe_plan(kind: Kind, tiny: bool) -> ProbePlan {
    match (kind, tiny) {
        (Kind::Train, false) => ProbePlan {
            sizes: vec![(128, 160)],
            k1: 2,
            k2: 6,
        },
        (Kind::Infer, false) => ProbePlan {
            sizes: vec![(128, 160), (256, 320)],
            k1: 2,
            k2: 12,
        },
        (Kind::Train, true) => ProbePlan {
            sizes: vec![(32, 32)],
            k1: 2,
            k2: 3,
        },
        (Kind::Infer, true) => ProbePlan {
            sizes: vec![(32, 32), (64, 64)],
            k1: 2,
            k2: 3,
        },
    }
}

/// Time and RSS at one probe size: `t = t0 + t_per·D`, `rss = base + m0 + m_per·D`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    pixels: f64,
    t0: f64,
    t_per: f64,
    m0: Option<f64>,
    m_per: Option<f64>,
}

/// The fitted model of one (kind, V, tape), as benches/pytorch_net_bench.py's `Probe`.
#[derive(Debug, Clone, PartialEq)]
struct Probe {
    kind: Kind,
    k1: usize,
    k2: usize,
    base_mb: Option<f64>,
    fits: Vec<Fit>,
    /// `160x128 and 320x256`.
    at: String,
}

/// An estimate at a real shape.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Estimate {
    time_s: f64,
    per_slice_s: f64,
    rss_mb: Option<f64>,
}

/// The median (the mean of the middle two for an even count, as Python's statistics.median).
fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn min_time(run: &case::DepthRun) -> f64 {
    run.times.iter().copied().fold(f64::INFINITY, f64::min)
}

impl Probe {
    /// Fits `(k1 run, k2 run)` at each size: the faster repetition (the least disturbed by
    /// load); training memory grows with D, streaming memory does not (the larger peak is kept).
    fn fit(kind: Kind, plan: &ProbePlan, outputs: &[(CaseOutput, CaseOutput)]) -> Result<Probe> {
        let (k1, k2) = (plan.k1, plan.k2);
        let dk = (k2 - k1) as f64;
        let mut fits = Vec::new();
        let mut base_mb: Option<f64> = None;
        for (&(h, w), (a, b)) in plan.sizes.iter().zip(outputs) {
            let (Some(r1), Some(r2)) = (a.runs.first(), b.runs.first()) else {
                bail!("a probe returned no runs");
            };
            let (t1, t2) = (min_time(r1), min_time(r2));
            let t_per = ((t2 - t1) / dk).max(0.0);
            let base = match (a.base_mb, b.base_mb) {
                (Some(x), Some(y)) => Some(x.min(y)),
                _ => None,
            };
            base_mb = base;
            let (m0, m_per) = match (base, r1.rss_mb, r2.rss_mb) {
                (Some(base), Some(m1), Some(m2)) => {
                    if kind == Kind::Train {
                        let per = ((m2 - m1) / dk).max(0.0);
                        (Some((m1 - base - per * k1 as f64).max(0.0)), Some(per))
                    } else {
                        (Some((m2 - base).max(0.0)), Some(0.0))
                    }
                }
                _ => (None, None),
            };
            fits.push(Fit {
                pixels: (h * w) as f64,
                t0: (t1 - t_per * k1 as f64).max(0.0),
                t_per,
                m0,
                m_per,
            });
        }
        if fits.is_empty() {
            bail!("no probe sizes");
        }
        let at = plan
            .sizes
            .iter()
            .map(|(h, w)| format!("{w}x{h}"))
            .collect::<Vec<_>>()
            .join(" and ");
        Ok(Probe {
            kind,
            k1,
            k2,
            base_mb,
            fits,
            at,
        })
    }

    /// One coefficient at `pixels`: proportional to the pixel count with one probe size,
    /// linear through the first and last sizes otherwise (never negative).
    fn at_pixels(&self, pixels: f64, get: impl Fn(&Fit) -> Option<f64>) -> Option<f64> {
        let first = self.fits.first()?;
        let last = self.fits.last()?;
        if self.fits.len() == 1 {
            return Some(get(first)? * pixels / first.pixels);
        }
        let (a, b) = (get(first)?, get(last)?);
        Some((b + (b - a) * (pixels - last.pixels) / (last.pixels - first.pixels)).max(0.0))
    }

    fn estimate(&self, case: &Case) -> Estimate {
        let p = (case.width * case.height) as f64;
        let d = case.depths as f64;
        let t0 = self.at_pixels(p, |f| Some(f.t0)).unwrap_or(0.0);
        let per = self.at_pixels(p, |f| Some(f.t_per)).unwrap_or(0.0);
        let rss = match (
            self.base_mb,
            self.at_pixels(p, |f| f.m0),
            self.at_pixels(p, |f| f.m_per),
        ) {
            (Some(base), Some(m0), Some(mp)) => Some(base + m0 + mp * d),
            _ => None,
        };
        Estimate {
            time_s: t0 + per * d,
            per_slice_s: per,
            rss_mb: rss,
        }
    }

    fn describe(&self) -> String {
        format!("est from D={},{} at {}", self.k1, self.k2, self.at)
    }
}

/// Runs the hidden `bench net-case` in a child process.
struct Runner {
    exe: PathBuf,
    device: DeviceKind,
    threads: usize,
}

impl Runner {
    /// `None` when it ran past `timeout` (it is killed).
    fn run(
        &self,
        case: (Kind, usize, usize, usize),
        depths: &[usize],
        reps: usize,
        checkpointing: bool,
        timeout: Duration,
    ) -> Result<Option<CaseOutput>> {
        let (kind, height, width, views) = case;
        let ds: Vec<String> = depths.iter().map(usize::to_string).collect();
        let mut cmd = Command::new(&self.exe);
        cmd.args(["--quiet", "bench", "net-case", "--kind", kind.name()])
            .args([
                "--width",
                &width.to_string(),
                "--height",
                &height.to_string(),
            ])
            .args(["--views", &views.to_string(), "--depths", &ds.join(",")])
            .args(["--reps", &reps.to_string(), "--device", self.device.name()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if checkpointing {
            cmd.arg("--checkpointing");
        }
        if self.threads > 0 {
            cmd.env("RAYON_NUM_THREADS", self.threads.to_string());
        }
        let what = format!(
            "{kind} {width}x{height} V={views} D={}{}",
            ds.join(","),
            if checkpointing { " (ckpt)" } else { "" }
        );
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting {}", self.exe.display()))?;
        let drain = |pipe: Option<Box<dyn Read + Send>>| {
            std::thread::spawn(move || {
                let mut s = String::new();
                if let Some(mut p) = pipe {
                    let _ = p.read_to_string(&mut s);
                }
                s
            })
        };
        let out = drain(
            child
                .stdout
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        );
        let err = drain(
            child
                .stderr
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        );
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait()? {
                break Some(status);
            }
            if start.elapsed() > timeout {
                child.kill().ok();
                child.wait().ok();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let stdout = out.join().unwrap_or_default();
        let stderr = err.join().unwrap_or_default();
        let Some(status) = status else {
            return Ok(None);
        };
        if !status.success() {
            let tail: String = {
                let chars: Vec<char> = stderr.trim().chars().collect();
                chars[chars.len().saturating_sub(2000)..].iter().collect()
            };
            bail!("{what}: the child failed ({status}):\n{tail}");
        }
        let line = stdout
            .lines()
            .last()
            .with_context(|| format!("{what}: the child printed nothing"))?;
        let parsed = serde_json::from_str(line)
            .with_context(|| format!("{what}: unreadable child output {line:?}"))?;
        Ok(Some(parsed))
    }
}

/// The one-minute load average (Linux).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Probes (kind, V, tape) once and keeps the fit.
struct Prober<'a> {
    runner: &'a Runner,
    tiny: bool,
    /// Timed runs per probe (the fastest is kept).
    reps: usize,
    timeout: Duration,
    fits: BTreeMap<(Kind, usize, bool), Probe>,
}

impl Prober<'_> {
    fn get(
        &mut self,
        kind: Kind,
        views: usize,
        checkpointing: bool,
        say: &dyn Fn(&str),
    ) -> Result<&Probe> {
        let key = (kind, views, checkpointing);
        if !self.fits.contains_key(&key) {
            let plan = probe_plan(kind, self.tiny);
            let mut outputs = Vec::new();
            for &(h, w) in &plan.sizes {
                let mut pair = Vec::new();
                for k in [plan.k1, plan.k2] {
                    say(&format!(
                        "probing {kind} {w}x{h} V={views} D={k}{}",
                        if checkpointing { " ckpt" } else { "" }
                    ));
                    // One process per D, so that each peak RSS is that D's alone.
                    let out = self
                        .runner
                        .run(
                            (kind, h, w, views),
                            &[k],
                            self.reps,
                            checkpointing,
                            self.timeout,
                        )?
                        .with_context(|| {
                            format!(
                                "probe {kind} {w}x{h} V={views} D={k} ran past {:.0} s",
                                self.timeout.as_secs_f64()
                            )
                        })?;
                    pair.push(out);
                }
                let b = pair.pop().context("probe pair")?;
                let a = pair.pop().context("probe pair")?;
                outputs.push((a, b));
            }
            let probe = Probe::fit(kind, &plan, &outputs)?;
            self.fits.insert(key, probe);
        }
        self.fits.get(&key).context("probe cache")
    }
}

fn net(args: NetArgs) -> Result<()> {
    if args.views_infer < 2 {
        bail!("--views-infer must be at least 2");
    }
    if !(args.max_case_s > 0.0 && args.max_rss_gb > 0.0) {
        bail!("--max-case-s and --max-rss-gb must be positive");
    }
    // Fails early, saying which cargo feature a GPU backend needs.
    awmvs_net::device(args.device)?;
    let baseline = args.baseline.as_deref().map(Report::read).transpose()?;
    let cases = report::cases(args.views_infer);
    if let Some(Err(e)) = baseline.as_ref().map(|b| report::check_complete(b, &cases)) {
        println!("warning: the baseline has {e} (their columns say \"absent\")");
    }
    let runner = Runner {
        exe: std::env::current_exe().context("locating the awmvs binary")?,
        device: args.device,
        threads: args.threads,
    };
    let max_rss_mb = args.max_rss_gb * 1024.0;
    let limit = Duration::from_secs_f64(args.max_case_s);
    let mode = if args.quick { "quick" } else { "full" };
    let load_start = load_average();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = if args.threads > 0 {
        args.threads
    } else {
        cores
    };
    println!(
        "awmvs {} bench net: {mode} mode{}, device {}, {threads} threads, {cores} cores, load average {}",
        env!("CARGO_PKG_VERSION"),
        if args.quick { " (estimates only)" } else { "" },
        args.device,
        load_start.map_or("n/a".into(), |l| format!("{l:.2}")),
    );
    if load_start.is_some_and(|l| l > 0.5 * cores as f64) {
        println!("warning: the machine is busy; timings may be slow and noisy");
    }

    let wall = Instant::now();
    let mut prober = Prober {
        runner: &runner,
        tiny: args.tiny_probes,
        reps: if args.quick { 1 } else { 2 },
        timeout: limit,
        fits: BTreeMap::new(),
    };
    let pb = progress::bar(cases.len() as u64, "bench net");
    let mut results = BTreeMap::new();
    for case in &cases {
        let say = |m: &str| pb.set_message(m.to_string());
        let result = measure_case(case, &args, &mut prober, max_rss_mb, limit, &say)?;
        pb.suspend(|| {
            eprintln!(
                "  {:<26} {:>10}  {}",
                case.key(),
                report::fmt_time(result.ms),
                if result.how == How::Run {
                    format!("run x{}", result.reps.unwrap_or(1))
                } else {
                    result.note.clone()
                }
            );
        });
        results.insert(case.key(), result);
        pb.inc(1);
    }
    pb.finish_and_clear();
    let load_end = load_average();
    let ours = Report {
        tool: "awmvs".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        mode: mode.into(),
        device: args.device.name().into(),
        threads,
        load_avg_start: load_start,
        load_avg_end: load_end,
        cases: results,
    };
    println!();
    if let Some(base) = &baseline {
        println!(
            "baseline: {} {} ({} mode, {} threads, load average {} -> {}); ratios are awmvs / {}, \
             ~ where either side is an estimate",
            base.tool,
            base.version,
            base.mode,
            base.threads,
            base.load_avg_start
                .map_or("n/a".into(), |l| format!("{l:.2}")),
            base.load_avg_end
                .map_or("n/a".into(), |l| format!("{l:.2}")),
            base.tool,
        );
    }
    print!("{}", report::table(&cases, &ours, baseline.as_ref()));
    println!(
        "\ntime: train = forward + backward per sample, infer = one streaming pass; peak RSS of \
         each case's own process{}; tape: plain, or ckpt (burn gradient checkpointing)",
        if args.device == DeviceKind::Cpu {
            ""
        } else {
            " (host memory only)"
        }
    );
    println!(
        "bench wall time {:.0} s, load average {} -> {}",
        wall.elapsed().as_secs_f64(),
        load_start.map_or("n/a".into(), |l| format!("{l:.2}")),
        load_end.map_or("n/a".into(), |l| format!("{l:.2}")),
    );
    if let Some(path) = &args.json {
        ours.write(path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// Estimates a case and, in full mode, runs it when the estimate fits the limits.
fn measure_case(
    case: &Case,
    args: &NetArgs,
    prober: &mut Prober<'_>,
    max_rss_mb: f64,
    limit: Duration,
    say: &dyn Fn(&str),
) -> Result<CaseResult> {
    let mut probe = prober.get(case.kind, case.views, false, say)?.clone();
    let mut est = probe.estimate(case);
    let mut tape = (case.kind == Kind::Train).then_some(Tape::Plain);
    let mut tape_note = String::new();
    if case.kind == Kind::Train
        && let Some(plain_mb) = est.rss_mb.filter(|&m| m > max_rss_mb)
    {
        let ckpt = prober.get(case.kind, case.views, true, say)?.clone();
        let ckpt_est = ckpt.estimate(case);
        match ckpt_est.rss_mb {
            // Checkpointing is used only where it lowers the peak.
            Some(m) if m < plain_mb => {
                tape_note = format!("plain tape est {:.1} GiB; ", plain_mb / 1024.0);
                (probe, est, tape) = (ckpt, ckpt_est, Some(Tape::Checkpointed));
            }
            Some(m) => {
                tape_note = format!(
                    "ckpt tape est {:.1} GiB, no lower: plain kept; ",
                    m / 1024.0
                );
            }
            None => {}
        }
    }
    let mut result = CaseResult {
        kind: case.kind,
        width: case.width,
        height: case.height,
        d: case.depths,
        v: case.views,
        ms: est.time_s * 1e3,
        rss_mb: est.rss_mb,
        heap_mb: None,
        how: How::Est,
        reps: None,
        note: format!("{tape_note}{}", probe.describe()),
        per_slice_ms: Some(est.per_slice_s * 1e3),
        tape,
    };
    if args.quick {
        return Ok(result);
    }
    let limit_s = limit.as_secs_f64();
    if est.time_s > limit_s {
        result.note = format!(
            "not run: est {:.0} s > {limit_s:.0} s; {}",
            est.time_s, result.note
        );
        return Ok(result);
    }
    if let Some(m) = est.rss_mb.filter(|&m| m > max_rss_mb) {
        result.note = format!(
            "not run: est peak RSS {:.1} GiB > {} GiB; {}",
            m / 1024.0,
            args.max_rss_gb,
            result.note
        );
        return Ok(result);
    }
    // As the PyTorch bench: up to 3 timed runs within about two minutes, plus the warm-up.
    let reps = (120.0 / est.time_s.max(1e-3)).floor().clamp(1.0, 3.0) as usize;
    say(&format!("running {} x{reps}", case.key()));
    let out = prober.runner.run(
        (case.kind, case.height, case.width, case.views),
        &[case.depths],
        reps,
        tape == Some(Tape::Checkpointed),
        2 * limit,
    )?;
    match out.as_ref().and_then(|o| o.runs.first()) {
        None => {
            result.note = format!("timed out after {:.0} s; {}", 2.0 * limit_s, result.note);
        }
        Some(run) => {
            let times = run.times.clone();
            result.ms = median(&times) * 1e3;
            result.rss_mb = run.rss_mb;
            result.heap_mb = run.heap_mb;
            result.how = How::Run;
            result.reps = Some(times.len());
            result.note = format!(
                "{tape_note}median of {}; estimate was {}",
                times.len(),
                report::fmt_time(est.time_s * 1e3)
            );
        }
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use case::DepthRun;

    fn out(base: f64, d: usize, t: f64, rss: f64) -> CaseOutput {
        CaseOutput {
            base_mb: Some(base),
            runs: vec![DepthRun {
                d,
                times: vec![t * 1.5, t],
                rss_mb: Some(rss),
                heap_mb: None,
            }],
            threads: 2,
            checkpointing: false,
        }
    }

    fn case(kind: Kind, width: usize, height: usize, depths: usize) -> Case {
        Case {
            kind,
            width,
            height,
            depths,
            views: 3,
        }
    }

    #[test]
    fn training_fit_is_linear_in_d_and_exact_on_linear_data() {
        // t = 0.1 + 0.05·D, rss = 100 + 20 + 30·D.
        let plan = probe_plan(Kind::Train, false);
        let p = Probe::fit(
            Kind::Train,
            &plan,
            &[(out(100.0, 2, 0.2, 180.0), out(101.0, 6, 0.4, 300.0))],
        )
        .unwrap();
        let e = p.estimate(&case(Kind::Train, 160, 128, 48));
        assert!((e.time_s - (0.1 + 0.05 * 48.0)).abs() < 1e-9, "{e:?}");
        assert!((e.per_slice_s - 0.05).abs() < 1e-12);
        assert!(
            (e.rss_mb.unwrap() - (120.0 + 30.0 * 48.0)).abs() < 1e-9,
            "{e:?}"
        );
        assert_eq!(p.describe(), "est from D=2,6 at 160x128");
        // One probe size: proportional to the pixel count.
        let e4 = p.estimate(&case(Kind::Train, 320, 256, 48));
        assert!((e4.time_s - 4.0 * e.time_s).abs() < 1e-9);
    }

    #[test]
    fn inference_fit_extrapolates_in_pixels_and_keeps_memory_flat_in_d() {
        let plan = probe_plan(Kind::Infer, false);
        let p0 = (128 * 160) as f64;
        // t = P·(1e-6 + 1e-7·D) (zero intercept), rss = 50 + P·1e-3.
        let at = |scale: f64| {
            let p = p0 * scale;
            (
                out(50.0, 2, p * (1e-6 + 2e-7), 50.0 + p * 1e-3),
                out(50.0, 12, p * (1e-6 + 12e-7), 50.0 + p * 1e-3),
            )
        };
        let p = Probe::fit(Kind::Infer, &plan, &[at(1.0), at(4.0)]).unwrap();
        let big = case(Kind::Infer, 1600, 1200, 512);
        let e = p.estimate(&big);
        let px = 1600.0 * 1200.0;
        assert!((e.time_s - px * (1e-6 + 512e-7)).abs() < 1e-6, "{e:?}");
        assert!(
            (e.rss_mb.unwrap() - (50.0 + px * 1e-3)).abs() < 1e-6,
            "{e:?}"
        );
        let e128 = p.estimate(&case(Kind::Infer, 1600, 1200, 128));
        assert_eq!(e.rss_mb, e128.rss_mb);
        assert_eq!(p.describe(), "est from D=2,12 at 160x128 and 320x256");
    }

    #[test]
    fn median_matches_python() {
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[4.0, 2.0]), 3.0);
        assert_eq!(median(&[5.0, 1.0, 2.0]), 2.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn noisy_probes_never_give_negative_estimates() {
        let plan = probe_plan(Kind::Train, true);
        // The larger D ran faster and used less memory (noise).
        let p = Probe::fit(
            Kind::Train,
            &plan,
            &[(out(100.0, 2, 0.5, 200.0), out(100.0, 3, 0.4, 150.0))],
        )
        .unwrap();
        let e = p.estimate(&case(Kind::Train, 160, 128, 192));
        assert!(e.time_s >= 0.0 && e.per_slice_s == 0.0);
        assert!(e.rss_mb.unwrap() >= 100.0);
    }
}
