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
}

/// Times and peak RSS after one D.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthRun {
    pub d: usize,
    /// Seconds per repetition.
    pub times: Vec<f64>,
    /// Peak RSS of the process after this D's runs, MiB.
    pub rss_mb: Option<f64>,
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
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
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

    let mut runs = Vec::new();
    // One D = 2 pass first warms up (allocator, thread pool) and is not reported.
    let plan = std::iter::once((2, 1)).chain(args.depths.iter().map(|&d| (d, args.reps)));
    for (d, reps) in plan {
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
                    let out = net.infer_streaming(&batch)?;
                    let depth = out.depth.into_data();
                    if depth.num_elements() != args.height * args.width {
                        bail!("inference returned {} depths", depth.num_elements());
                    }
                }
            }
            times.push(t.elapsed().as_secs_f64());
        }
        runs.push(DepthRun {
            d,
            times,
            rss_mb: peak_rss_mb(),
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

/// `awmvs bench net-case`: measure and print one JSON line.
pub fn run(args: CaseArgs) -> Result<()> {
    let out = measure(&args).with_context(|| format!("bench case {args:?}"))?;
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
            })
            .unwrap();
            assert_eq!(out.runs.len(), 1);
            assert_eq!(out.runs[0].d, 3);
            assert_eq!(out.runs[0].times.len(), 1);
        }
    }
}
