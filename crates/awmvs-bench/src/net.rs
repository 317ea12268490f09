//! `bench net`: every case of the issue estimated from probes and, in full mode, run for real
//! where the estimate fits the limits; the report, and the text printed after the run.

use crate::BenchError;
use crate::load::{fmt_load, load_average};
use crate::probe::median;
use crate::report::{self, Case, CaseResult, How, Kind, Report, Tape};
use crate::runner::{Prober, Runner};
use crate::table::{fmt_time, table};
use awmvs_net::DeviceKind;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The options of `awmvs bench net` (see its help).
#[derive(Debug, Clone, PartialEq)]
pub struct NetBenchConfig {
    /// Estimates only, from small probes.
    pub quick: bool,
    pub device: DeviceKind,
    /// A report of `benches/pytorch_net_bench.py --json` to compare with.
    pub baseline: Option<PathBuf>,
    /// Cases estimated above this are not run; a real run is killed after twice this.
    pub max_case_s: f64,
    /// Peak RSS limit, GiB: training switches to checkpointing above it, cases still
    /// estimated above it are not run.
    pub max_rss_gb: f64,
    /// Views of the inference cases.
    pub views_infer: usize,
    /// Compute threads of each child; 0: one per core.
    pub threads: usize,
    /// Probe at tiny shapes (tests only).
    pub tiny_probes: bool,
}

/// What the run reports while it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum NetEvent {
    /// A line for the report's reader (the header, warnings), in order.
    Line(String),
    /// The cases start: this many.
    Start(usize),
    /// What runs now (a probe, a case).
    Progress(String),
    /// A case is done: its one-line summary.
    CaseDone(String),
}

/// The results of a run: ours, the baseline's, and what the summary prints.
#[derive(Debug, Clone)]
pub struct NetBench {
    pub cases: Vec<Case>,
    pub report: Report,
    pub baseline: Option<Report>,
    pub device: DeviceKind,
    /// Seconds from the first probe to the last case.
    pub wall_s: f64,
}

/// Runs `bench net`; `exe` is the `awmvs` binary whose hidden `bench net-case` runs each
/// probe and case in a child process.
pub fn run_net(
    cfg: &NetBenchConfig,
    exe: PathBuf,
    on: &mut dyn FnMut(NetEvent),
) -> Result<NetBench, BenchError> {
    if cfg.views_infer < 2 {
        return Err(BenchError::Config(
            "--views-infer must be at least 2".into(),
        ));
    }
    if !(cfg.max_case_s > 0.0 && cfg.max_rss_gb > 0.0) {
        return Err(BenchError::Config(
            "--max-case-s and --max-rss-gb must be positive".into(),
        ));
    }
    // Fails early, saying which cargo feature a GPU backend needs.
    awmvs_net::device(cfg.device)?;
    let baseline = cfg.baseline.as_deref().map(Report::read).transpose()?;
    let cases = report::cases(cfg.views_infer);
    if let Some(Err(e)) = baseline.as_ref().map(|b| report::check_complete(b, &cases)) {
        on(NetEvent::Line(format!(
            "warning: the baseline has {e} (their columns say \"absent\")"
        )));
    }
    let runner = Runner {
        exe,
        device: cfg.device,
        threads: cfg.threads,
    };
    let limit = Duration::from_secs_f64(cfg.max_case_s);
    let mode = if cfg.quick { "quick" } else { "full" };
    let load_start = load_average();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = if cfg.threads > 0 { cfg.threads } else { cores };
    on(NetEvent::Line(format!(
        "awmvs {} bench net: {mode} mode{}, device {}, {threads} threads, {cores} cores, load average {}",
        env!("CARGO_PKG_VERSION"),
        if cfg.quick { " (estimates only)" } else { "" },
        cfg.device,
        fmt_load(load_start),
    )));
    if load_start.is_some_and(|l| l > 0.5 * cores as f64) {
        on(NetEvent::Line(
            "warning: the machine is busy; timings may be slow and noisy".into(),
        ));
    }

    let wall = Instant::now();
    let mut prober = Prober {
        runner: &runner,
        tiny: cfg.tiny_probes,
        reps: if cfg.quick { 1 } else { 2 },
        timeout: limit,
        fits: BTreeMap::new(),
    };
    on(NetEvent::Start(cases.len()));
    let mut results = BTreeMap::new();
    for case in &cases {
        let mut say = |m: String| on(NetEvent::Progress(m));
        let result = measure_case(case, cfg, &mut prober, &mut say)?;
        on(NetEvent::CaseDone(format!(
            "  {:<26} {:>10}  {}",
            case.key(),
            fmt_time(result.ms),
            if result.how == How::Run {
                format!("run x{}", result.reps.unwrap_or(1))
            } else {
                result.note.clone()
            }
        )));
        results.insert(case.key(), result);
    }
    let report = Report {
        tool: "awmvs".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        mode: mode.into(),
        device: cfg.device.name().into(),
        threads,
        load_avg_start: load_start,
        load_avg_end: load_average(),
        cases: results,
    };
    Ok(NetBench {
        cases,
        report,
        baseline,
        device: cfg.device,
        wall_s: wall.elapsed().as_secs_f64(),
    })
}

impl NetBench {
    /// What is printed after the run: the baseline's line, the table, what the columns mean,
    /// the wall time and the load.
    pub fn summary(&self) -> String {
        let mut out = String::from("\n");
        if let Some(base) = &self.baseline {
            out += &format!(
                "baseline: {} {} ({} mode, {} threads, load average {} -> {}); ratios are awmvs / {}, \
                 ~ where either side is an estimate\n",
                base.tool,
                base.version,
                base.mode,
                base.threads,
                fmt_load(base.load_avg_start),
                fmt_load(base.load_avg_end),
                base.tool,
            );
        }
        out += &table(&self.cases, &self.report, self.baseline.as_ref());
        out += &format!(
            "\ntime: train = forward + backward per sample, infer = one streaming pass; peak RSS of \
             each case's own process{}; tape: plain, or ckpt (burn gradient checkpointing)\n",
            if self.device == DeviceKind::Cpu {
                ""
            } else {
                " (host memory only)"
            }
        );
        out += &format!(
            "bench wall time {:.0} s, load average {} -> {}\n",
            self.wall_s,
            fmt_load(self.report.load_avg_start),
            fmt_load(self.report.load_avg_end),
        );
        out
    }
}

/// Estimates a case and, in full mode, runs it when the estimate fits the limits.
fn measure_case(
    case: &Case,
    cfg: &NetBenchConfig,
    prober: &mut Prober<'_>,
    say: &mut dyn FnMut(String),
) -> Result<CaseResult, BenchError> {
    let max_rss_mb = cfg.max_rss_gb * 1024.0;
    let limit = Duration::from_secs_f64(cfg.max_case_s);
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
    if cfg.quick {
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
            cfg.max_rss_gb,
            result.note
        );
        return Ok(result);
    }
    // As the PyTorch bench: up to 3 timed runs within about two minutes, plus the warm-up.
    let reps = (120.0 / est.time_s.max(1e-3)).floor().clamp(1.0, 3.0) as usize;
    say(format!("running {} x{reps}", case.key()));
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
                fmt_time(est.time_s * 1e3)
            );
        }
    }
    Ok(result)
}
