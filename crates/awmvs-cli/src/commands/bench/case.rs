//! The hidden `awmvs bench net-case`: one shape, run in a process of its own so that its peak
//! RSS is its own. Prints one JSON line ([`CaseOutput`]) on stdout.

use super::report::Kind;
use anyhow::{Context, Result, bail};
use awmvs_core::{Camera, DMat3, DVec3};
use awmvs_net::burn::tensor::{Device, Tensor, TensorData};
use awmvs_net::loss::{LossConfig, loss};
use awmvs_net::{AwmvsNet, DeviceKind, HypothesisPlanes, MvsBatch, NetConfig, standardize};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Ground-truth depth of the synthetic training sample (inside the 2–6 sweep, off the planes).
const GT_DEPTH: f32 = 3.3;
/// Seed of the weights and of the images.
const SEED: u64 = 0;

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

/// Times and peak RSS after one D.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthRun {
    pub d: usize,
    /// Seconds per repetition.
    pub times: Vec<f64>,
    /// Peak RSS of the process after this D's runs, MiB.
    pub rss_mb: Option<f64>,
    /// Peak live heap during this D's runs, MiB (the counting allocator; what the program
    /// holds, without the allocator's caches).
    #[serde(default)]
    pub heap_mb: Option<f64>,
}

/// What the child prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseOutput {
    /// Peak RSS once the network and the images exist, before any pass, MiB.
    pub base_mb: Option<f64>,
    /// One entry per requested D (the warm-up is left out).
    pub runs: Vec<DepthRun>,
    /// Compute threads (rayon's pool).
    pub threads: usize,
    pub checkpointing: bool,
}

/// The process's peak resident set size in MiB (`VmHWM` of /proc/self/status), `None` off Linux.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vmhwm(&status)
}

fn parse_vmhwm(status: &str) -> Option<f64> {
    parse_status_mib(status, "VmHWM:")
}

/// A `kB` field of /proc/self/status in MiB.
fn parse_status_mib(status: &str, field: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The PyTorch bench's rig: the reference at the origin looking down +z, `V − 1` sources on a
/// circle of radius 0.3 in its image plane, all with `f = 1.2·W` and the centre in the middle.
pub fn rig(views: usize, height: usize, width: usize) -> Result<Vec<Camera>> {
    let f = 1.2 * width as f64;
    let k = awmvs_core::camera::mat3_from_rows([
        [f, 0.0, (width as f64 - 1.0) / 2.0],
        [0.0, f, (height as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    (0..views)
        .map(|i| {
            let a = 2.0 * std::f64::consts::PI * i as f64 / (views.max(2) - 1) as f64;
            let centre = if i == 0 {
                DVec3::ZERO
            } else {
                DVec3::new(0.3 * a.cos(), 0.3 * a.sin(), 0.0)
            };
            Ok(Camera::new(k, DMat3::IDENTITY, -centre)?)
        })
        .collect()
}

/// `D` planes evenly from 2 to 6 (the PyTorch bench's `linspace(2, 6, D)`).
pub fn linspace_depths(d: usize) -> Vec<f64> {
    (0..d)
        .map(|i| 2.0 + 4.0 * i as f64 / (d - 1) as f64)
        .collect()
}

/// Uniform `[0, 255)` images, standardised, from a fixed seed; one batch item.
fn images(views: usize, height: usize, width: usize, device: &Device) -> Tensor<5> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SEED);
    let n = views * 3 * height * width;
    let data: Vec<f32> = (0..n).map(|_| rng.random::<f32>() * 255.0).collect();
    standardize(Tensor::from_data(
        TensorData::new(data, [1, views, 3, height, width]),
        device,
    ))
}

fn sync(device: &Device) -> Result<()> {
    device
        .sync()
        .map_err(|e| anyhow::anyhow!("device sync failed: {e:?}"))
}

/// Runs the case and returns what the child prints.
pub fn measure(args: &CaseArgs) -> Result<CaseOutput> {
    if args.views < 2 {
        bail!("--views must be at least 2 (a reference and a source)");
    }
    if args.depths.iter().any(|&d| d < 2) {
        bail!("every D must be at least 2");
    }
    if args.reps == 0 {
        bail!("--reps must be at least 1");
    }
    let base = awmvs_net::device(args.device)?;
    let device = match (args.kind, args.checkpointing) {
        (Kind::Train, false) => base.autodiff(),
        (Kind::Train, true) => base.autodiff().gradient_checkpointing(),
        (Kind::Infer, _) => base,
    };
    device.seed(SEED);
    let net = AwmvsNet::new(NetConfig::default(), &device)?;
    // The paper's adaptive Wasserstein loss (W1 on the offset-moved planes + cross-entropy on
    // the nearest one), as the PyTorch bench computes it.
    let loss_cfg = LossConfig::default();
    let cameras = rig(args.views, args.height, args.width)?;
    let imgs = images(args.views, args.height, args.width, &device);
    sync(&device)?;
    let base_mb = peak_rss_mb();

    let mut trace = match &args.trace {
        Some(path) => Some(Trace::create(path)?),
        None => None,
    };
    let mut runs = Vec::new();
    // One D = 2 pass first warms up (allocator, thread pool) and is not reported.
    let plan = std::iter::once((2, 1)).chain(args.depths.iter().map(|&d| (d, args.reps)));
    for (d, reps) in plan {
        crate::HEAP.reset_peak();
        let mut heap_peak = 0;
        let hyp = HypothesisPlanes::from_depths(&[linspace_depths(d)], &device)?;
        let batch = MvsBatch::new(imgs.clone(), vec![cameras.clone()], hyp)?;
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t = Instant::now();
            match args.kind {
                Kind::Train => {
                    let out = net.forward_train(&batch)?;
                    let gt: Tensor<3> =
                        Tensor::full([1, args.height, args.width], GT_DEPTH, &device);
                    let total = loss(&loss_cfg, &out, gt)?.total;
                    drop(out);
                    let grads = total.backward();
                    sync(&device)?;
                    drop(grads);
                }
                Kind::Infer => {
                    heap_peak = heap_peak.max(infer(&net, &batch, d, args, trace.as_mut())?);
                }
            }
            times.push(t.elapsed().as_secs_f64());
        }
        runs.push(DepthRun {
            d,
            times,
            rss_mb: peak_rss_mb(),
            heap_mb: heap_peak_mb(heap_peak),
        });
    }
    runs.remove(0);
    Ok(CaseOutput {
        base_mb,
        runs,
        threads: rayon::current_num_threads(),
        checkpointing: args.checkpointing && args.kind == Kind::Train,
    })
}

/// Peak live heap of one D's runs, MiB: `infer_peak` for inference, the allocator's window
/// (reset at the start of the D) for training; `None` when the counting allocator is not the
/// global one (unit tests).
fn heap_peak_mb(infer_peak: usize) -> Option<f64> {
    crate::HEAP
        .is_installed()
        .then(|| mib(infer_peak.max(crate::HEAP.peak_bytes())))
}

fn mib(bytes: usize) -> f64 {
    bytes as f64 / (1024.0 * 1024.0)
}

/// The process's current resident set (`VmRSS`), MiB.
fn rss_now_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_status_mib(&status, "VmRSS:")
}

/// One TSV row per streaming step (`step` 1..=D, then 2 ring flushes with the offset head, then
/// `end` after the outputs are read back): how memory evolves over the slices of one pass.
struct Trace {
    out: std::io::BufWriter<std::fs::File>,
    start: Instant,
}

impl Trace {
    const HEADER: &str = "d\tstep\tseconds\tlive_heap_mib\tstep_peak_heap_mib\trss_mib\thwm_mib";

    fn create(path: &std::path::Path) -> Result<Self> {
        use std::io::Write;
        let file = std::fs::File::create(path)
            .with_context(|| format!("creating the trace {}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        writeln!(out, "{}", Self::HEADER)?;
        Ok(Self {
            out,
            start: Instant::now(),
        })
    }

    /// Writes the row of the step that just ended (the caller starts the next peak window).
    fn row(&mut self, d: usize, step: &dyn std::fmt::Display) -> Result<()> {
        use std::io::Write;
        let opt = |v: Option<f64>| v.map_or_else(|| "nan".to_string(), |m| format!("{m:.3}"));
        writeln!(
            self.out,
            "{d}\t{step}\t{:.3}\t{:.3}\t{:.3}\t{}\t{}",
            self.start.elapsed().as_secs_f64(),
            mib(crate::HEAP.live_bytes()),
            mib(crate::HEAP.peak_bytes()),
            opt(rss_now_mb()),
            opt(peak_rss_mb()),
        )?;
        self.out.flush()?;
        Ok(())
    }
}

/// One streaming pass (or its first `--max-slices` slices), traced step by step if asked;
/// returns the pass's peak live heap in bytes (tracing resets the peak window at every step, so
/// that each row has its own step's peak).
fn infer(
    net: &AwmvsNet,
    batch: &MvsBatch,
    d: usize,
    args: &CaseArgs,
    mut trace: Option<&mut Trace>,
) -> Result<usize> {
    crate::HEAP.reset_peak();
    let mut peak = 0;
    let mut s = net.streaming(batch)?;
    let limit = args.max_slices.unwrap_or(usize::MAX);
    while s.slices_done() < limit && s.step() {
        if let Some(t) = trace.as_deref_mut() {
            t.row(d, &s.steps_done())?;
            peak = peak.max(crate::HEAP.reset_peak());
        }
    }
    if s.is_done() {
        let depth = s.finish()?.depth.into_data();
        if depth.num_elements() != args.height * args.width {
            bail!("inference returned {} depths", depth.num_elements());
        }
        if let Some(t) = trace {
            t.row(d, &"end")?;
        }
    }
    Ok(peak.max(crate::HEAP.peak_bytes()))
}

/// `awmvs bench net-case`: measure and print one JSON line.
///
/// The case runs on a thread of its own rayon pool (same size as the global one), so that with
/// one thread every op runs inline on the thread that called it and a sampling profiler sees
/// whole stacks, from the training step down to the kernel (`benches/profile_step.sh`).
pub fn run(args: CaseArgs) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .context("building the thread pool")?;
    let out = pool
        .install(|| measure(&args))
        .with_context(|| format!("bench case {args:?}"))?;
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vmhwm_is_read_in_mib() {
        let status = "Name:\tawmvs\nVmPeak:\t  999 kB\nVmHWM:\t    2048 kB\nVmRSS:\t 1024 kB\n";
        assert_eq!(parse_vmhwm(status), Some(2.0));
        assert_eq!(parse_vmhwm("Name: x\n"), None);
        if cfg!(target_os = "linux") {
            assert!(peak_rss_mb().unwrap() > 0.0);
        }
    }

    #[test]
    fn rig_and_planes_match_the_pytorch_bench() {
        let cams = rig(3, 128, 160).unwrap();
        assert_eq!(cams.len(), 3);
        assert_eq!(cams[0].center(), DVec3::ZERO);
        assert!((cams[1].center() - DVec3::new(-0.3, 0.0, 0.0)).length() < 1e-12);
        assert!((cams[0].k_rows()[0][0] - 192.0).abs() < 1e-12);
        let d = linspace_depths(5);
        assert_eq!(d, vec![2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn a_tiny_case_runs_and_reports_each_depth() {
        for kind in [Kind::Train, Kind::Infer] {
            let out = measure(&CaseArgs {
                kind,
                width: 16,
                height: 16,
                views: 2,
                depths: vec![3],
                reps: 1,
                device: DeviceKind::Cpu,
                checkpointing: kind == Kind::Train,
                max_slices: None,
                trace: None,
            })
            .unwrap();
            assert_eq!(out.runs.len(), 1);
            assert_eq!(out.runs[0].d, 3);
            assert_eq!(out.runs[0].times.len(), 1);
            // The binary's counting allocator is the global one in its unit tests too; the
            // pass must at least have held the two views' 32-channel features.
            let heap = out.runs[0].heap_mb.unwrap();
            assert!(
                heap > 2.0 * 32.0 * 256.0 * 4.0 / (1024.0 * 1024.0),
                "{heap}"
            );
        }
    }

    #[test]
    fn the_trace_has_one_row_per_step_and_stops_at_max_slices() {
        let dir = tempfile::tempdir().unwrap();
        let rows = |max_slices: Option<usize>| {
            let path = dir.path().join("trace.tsv");
            measure(&CaseArgs {
                kind: Kind::Infer,
                width: 16,
                height: 16,
                views: 2,
                depths: vec![6],
                reps: 1,
                device: DeviceKind::Cpu,
                checkpointing: false,
                max_slices,
                trace: Some(path.clone()),
            })
            .unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            let mut lines = text.lines();
            assert_eq!(lines.next(), Some(Trace::HEADER));
            lines
                .map(|l| l.split('\t').map(str::to_string).collect::<Vec<_>>())
                .collect::<Vec<_>>()
        };
        // The D = 2 warm-up (2 slices, 2 ring flushes, the finish row), then D = 6 alike.
        let full = rows(None);
        let steps: Vec<(&str, &str)> = full
            .iter()
            .map(|r| (r[0].as_str(), r[1].as_str()))
            .collect();
        let mut expected = vec![("2", "1"), ("2", "2"), ("2", "3"), ("2", "4"), ("2", "end")];
        let names = ["1", "2", "3", "4", "5", "6", "7", "8"];
        expected.extend(names.iter().map(|k| ("6", *k)));
        expected.push(("6", "end"));
        assert_eq!(steps, expected);
        for r in &full {
            assert_eq!(r.len(), 7);
            let live: f64 = r[3].parse().unwrap();
            let peak: f64 = r[4].parse().unwrap();
            assert!(live > 0.0 && peak >= live, "{r:?}");
        }
        let cut = rows(Some(3));
        assert_eq!(
            cut.len(),
            5 + 3,
            "warm-up rows, then 3 slices and no finish row"
        );
        assert!(cut[5..].iter().all(|r| r[0] == "6"));
        assert_eq!(cut[7][1], "3");
    }
}
