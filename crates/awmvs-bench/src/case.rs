//! One case measured in this process (what `awmvs bench net-case` runs in a child of its own,
//! so that its peak RSS is its own): [`CaseConfig`] in, [`CaseOutput`] (the child's JSON line)
//! out.

use crate::BenchError;
use crate::memory::{heap_peak_mb, peak_rss_mb};
use crate::report::Kind;
use crate::trace::Trace;
use awmvs_core::alloc::CountingAlloc;
use awmvs_core::{Camera, DMat3, DVec3};
use awmvs_net::burn::tensor::{Device, Tensor, TensorData};
use awmvs_net::loss::{LossConfig, loss};
use awmvs_net::{AwmvsNet, DeviceKind, HypothesisPlanes, MvsBatch, NetConfig, standardize};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Instant;

/// Ground-truth depth of the synthetic training sample (inside the 2–6 sweep, off the planes).
const GT_DEPTH: f32 = 3.3;
/// Seed of the weights and of the images.
const SEED: u64 = 0;

/// One (kind, H, W, V), run for each D given after one unreported warm-up pass at D = 2.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseConfig {
    /// What to run.
    pub kind: Kind,
    /// Image width (multiple of 4).
    pub width: usize,
    /// Image height (multiple of 4).
    pub height: usize,
    /// Views, reference included (≥ 2).
    pub views: usize,
    /// Depth hypothesis counts to time, ascending (the peak RSS is read after each).
    pub depths: Vec<usize>,
    /// Timed repetitions per D.
    pub reps: usize,
    /// Compute device.
    pub device: DeviceKind,
    /// Training: burn's balanced gradient checkpointing.
    pub checkpointing: bool,
    /// Inference: stop each pass after this many slices (times are then partial).
    pub max_slices: Option<usize>,
    /// Inference: write one TSV row per streaming step (seconds, live and peak heap, RSS) here.
    pub trace: Option<PathBuf>,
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

/// The PyTorch bench's rig: the reference at the origin looking down +z, `V − 1` sources on a
/// circle of radius 0.3 in its image plane, all with `f = 1.2·W` and the centre in the middle.
pub fn rig(views: usize, height: usize, width: usize) -> Result<Vec<Camera>, BenchError> {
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

fn sync(device: &Device) -> Result<(), BenchError> {
    device
        .sync()
        .map_err(|e| BenchError::Failed(format!("device sync failed: {e:?}")))
}

/// Runs the case in this process; `heap` is the process's global allocator (its peak is reset
/// at every D).
pub fn measure(cfg: &CaseConfig, heap: &CountingAlloc) -> Result<CaseOutput, BenchError> {
    if cfg.views < 2 {
        return Err(BenchError::Config(
            "--views must be at least 2 (a reference and a source)".into(),
        ));
    }
    if cfg.depths.iter().any(|&d| d < 2) {
        return Err(BenchError::Config("every D must be at least 2".into()));
    }
    if cfg.reps == 0 {
        return Err(BenchError::Config("--reps must be at least 1".into()));
    }
    let base = awmvs_net::device(cfg.device)?;
    let device = match (cfg.kind, cfg.checkpointing) {
        (Kind::Train, false) => base.autodiff(),
        (Kind::Train, true) => base.autodiff().gradient_checkpointing(),
        (Kind::Infer, _) => base,
    };
    device.seed(SEED);
    let net = AwmvsNet::new(NetConfig::default(), &device)?;
    // The paper's adaptive Wasserstein loss (W1 on the offset-moved planes + cross-entropy on
    // the nearest one), as the PyTorch bench computes it.
    let loss_cfg = LossConfig::default();
    let cameras = rig(cfg.views, cfg.height, cfg.width)?;
    let imgs = images(cfg.views, cfg.height, cfg.width, &device);
    sync(&device)?;
    let base_mb = peak_rss_mb();

    let mut trace = match &cfg.trace {
        Some(path) => Some(Trace::create(path)?),
        None => None,
    };
    let mut runs = Vec::new();
    // One D = 2 pass first warms up (allocator, thread pool) and is not reported.
    let plan = std::iter::once((2, 1)).chain(cfg.depths.iter().map(|&d| (d, cfg.reps)));
    for (d, reps) in plan {
        heap.reset_peak();
        let mut heap_peak = 0;
        let hyp = HypothesisPlanes::from_depths(&[linspace_depths(d)], &device)?;
        let batch = MvsBatch::new(imgs.clone(), vec![cameras.clone()], hyp)?;
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t = Instant::now();
            match cfg.kind {
                Kind::Train => {
                    let out = net.forward_train(&batch)?;
                    let gt: Tensor<3> = Tensor::full([1, cfg.height, cfg.width], GT_DEPTH, &device);
                    let total = loss(&loss_cfg, &out, gt)?.total;
                    drop(out);
                    let grads = total.backward();
                    sync(&device)?;
                    drop(grads);
                }
                Kind::Infer => {
                    let peak = infer(&net, &batch, d, cfg, heap, trace.as_mut())?;
                    heap_peak = heap_peak.max(peak);
                }
            }
            times.push(t.elapsed().as_secs_f64());
        }
        runs.push(DepthRun {
            d,
            times,
            rss_mb: peak_rss_mb(),
            heap_mb: heap_peak_mb(heap, heap_peak),
        });
    }
    runs.remove(0);
    Ok(CaseOutput {
        base_mb,
        runs,
        threads: rayon::current_num_threads(),
        checkpointing: cfg.checkpointing && cfg.kind == Kind::Train,
    })
}

/// [`measure`] on a thread of its own rayon pool (same size as the global one), so that with
/// one thread every op runs inline on the thread that called it and a sampling profiler sees
/// whole stacks, from the training step down to the kernel (`benches/profile_step.sh`).
pub fn measure_in_pool(cfg: &CaseConfig, heap: &CountingAlloc) -> Result<CaseOutput, BenchError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .build()
        .map_err(BenchError::Pool)?;
    pool.install(|| measure(cfg, heap))
}

/// One streaming pass (or its first `max_slices` slices), traced step by step if asked;
/// returns the pass's peak live heap in bytes (tracing resets the peak window at every step, so
/// that each row has its own step's peak).
pub(crate) fn infer(
    net: &AwmvsNet,
    batch: &MvsBatch,
    d: usize,
    cfg: &CaseConfig,
    heap: &CountingAlloc,
    mut trace: Option<&mut Trace>,
) -> Result<usize, BenchError> {
    heap.reset_peak();
    let mut peak = 0;
    let mut s = net.streaming(batch)?;
    let limit = cfg.max_slices.unwrap_or(usize::MAX);
    while s.slices_done() < limit && s.step() {
        if let Some(t) = trace.as_deref_mut() {
            t.row(heap, d, &s.steps_done())?;
            peak = peak.max(heap.reset_peak());
        }
    }
    if s.is_done() {
        let depth = s.finish()?.depth.into_data();
        if depth.num_elements() != cfg.height * cfg.width {
            return Err(BenchError::Failed(format!(
                "inference returned {} depths",
                depth.num_elements()
            )));
        }
        if let Some(t) = trace {
            t.row(heap, d, &"end")?;
        }
    }
    Ok(peak.max(heap.peak_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TEST_HEAP;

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
            let out = measure(
                &CaseConfig {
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
                },
                &TEST_HEAP,
            )
            .unwrap();
            assert_eq!(out.runs.len(), 1);
            assert_eq!(out.runs[0].d, 3);
            assert_eq!(out.runs[0].times.len(), 1);
            // The crate's unit tests install the counting allocator as the global one; the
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
            measure(
                &CaseConfig {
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
                },
                &TEST_HEAP,
            )
            .unwrap();
            let text = std::fs::read_to_string(&path).unwrap();
            let mut lines = text.lines();
            assert_eq!(lines.next(), Some(crate::trace::Trace::HEADER));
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
