//! `awmvs demo`: the whole pipeline on a built-in synthetic scene, everything under one folder
//! ([`awmvs_pipeline::demo`]).

use crate::progress::Bars;
use anyhow::Result;
use awmvs_net::DeviceKind;
use awmvs_pipeline::demo::{DemoConfig, DemoMetrics, run_demo};
use std::path::PathBuf;

/// Synthesize a scene and run everything awmvs can do on it; writes under one folder.
///
/// Synthesize a scene, reconstruct it with the built-in weights and with the plane-sweep
/// baseline, score both against the ground truth, write pictures and print a summary.
///
/// Writes OUT/scene (the synthetic scene, MVSNet layout, GT depth and GT cloud), OUT/network and
/// OUT/plane_sweep (depth/confidence maps, previews, masks, points.ply, eval JSON and
/// histograms), OUT/previews (GT depth pictures) and OUT/summary.txt.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder for everything the demo writes (created; existing files are replaced).
    #[arg(long, default_value = "awmvs-demo")]
    pub out: PathBuf,
    /// Number of views of the synthetic scene.
    #[arg(long, default_value_t = 7)]
    pub views: usize,
    /// Image width in pixels (the built-in weights were trained on 160x128 scenes).
    #[arg(long, default_value_t = 160)]
    pub width: usize,
    /// Image height in pixels.
    #[arg(long, default_value_t = 128)]
    pub height: usize,
    /// Seed of the synthetic scene (the built-in weights never saw seed 7's scene).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Depth hypotheses per view.
    #[arg(long, default_value_t = 48)]
    pub depth_num: usize,
    /// Views per network sample, the reference included.
    #[arg(long, default_value_t = 3)]
    pub views_per_sample: usize,
    /// Network weights instead of the built-in ones.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Skip the plane-sweep baseline.
    #[arg(long)]
    pub no_baseline: bool,
    /// Compute device: cpu, wgpu or cuda.
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    /// TOML with the metric thresholds ([`DemoMetrics`]' fields); the flags below override it.
    /// The effective table is written to OUT/demo_metrics.toml.
    #[arg(long)]
    pub metrics_config: Option<PathBuf>,
    /// Voxel size of the clouds before `eval points`, in depth intervals [default: 0.25].
    #[arg(long)]
    pub downsample_intervals: Option<f64>,
    /// Distances beyond this are outliers in `eval points`, in depth intervals [default: 20].
    #[arg(long)]
    pub max_dist_intervals: Option<f64>,
    /// F-score thresholds of `eval points`, in depth intervals [default: 1,2,5].
    #[arg(long, value_delimiter = ',')]
    pub tau_intervals: Option<Vec<f64>>,
    /// Absolute depth-error thresholds of `eval depth`, in depth intervals [default: 1,2,4].
    #[arg(long, value_delimiter = ',')]
    pub depth_thresholds_intervals: Option<Vec<f64>>,
}

impl Args {
    /// The metric thresholds: the file's values (or the defaults), with the flags on top.
    fn metrics(&self) -> Result<DemoMetrics> {
        let mut m: DemoMetrics = super::eval::load_toml(self.metrics_config.as_deref())?;
        if let Some(v) = self.downsample_intervals {
            m.downsample_intervals = v;
        }
        if let Some(v) = self.max_dist_intervals {
            m.max_dist_intervals = v;
        }
        if let Some(v) = &self.tau_intervals {
            m.tau_intervals = v.clone();
        }
        if let Some(v) = &self.depth_thresholds_intervals {
            m.depth_thresholds_intervals = v.clone();
        }
        Ok(m)
    }
}

pub fn run(args: Args) -> Result<()> {
    let cfg = DemoConfig {
        metrics: args.metrics()?,
        out: args.out,
        views: args.views,
        width: args.width,
        height: args.height,
        seed: args.seed,
        depth_num: args.depth_num,
        views_per_sample: args.views_per_sample,
        weights: args.weights,
        baseline: !args.no_baseline,
        device: args.device,
    };
    let mut bars = Bars::new();
    let result = run_demo(&cfg, &mut bars);
    bars.finish();
    let result = result?;
    print!("{}", result.summary);
    if let Some(e) = result.network_no_cloud {
        anyhow::bail!("the network's depth maps left no fused points: {e}");
    }
    Ok(())
}
