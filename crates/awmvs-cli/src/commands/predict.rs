//! `awmvs predict`: a depth and confidence map for every view of a scene.

use crate::commands::info::LayoutArgs;
use crate::progress;
use anyhow::{Context, Result};
use awmvs_core::DepthSampling;
use awmvs_net::DeviceKind;
use awmvs_net::predict::DepthMethod;
use awmvs_pipeline::{PipelineConfig, PredictRun, Progress, Weights};
use std::path::{Path, PathBuf};

/// Predict a depth and confidence map per view with the network (streaming over depth).
///
/// Predict a depth map per view: sources from pair.txt, images shrunk to fit --max-width x
/// --max-height and centre-cropped to multiples of 4 (K adjusted), one streaming pass over the
/// hypotheses (memory independent of --depth-num). The network uses the weights built into the
/// binary unless --weights says otherwise; `--method plane-sweep` runs the classical baseline
/// (ZNCC plane sweep over the same planes, no weights). Writes OUT/depth/%08d.pfm,
/// OUT/confidence/%08d.pfm, OUT/cams/ (the cameras actually used), OUT/images/, OUT/pair.txt,
/// PNG previews in OUT/previews/ and OUT/predict.toml; `awmvs fuse OUT` turns them into a cloud.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scene folder (MVSNet, DTU training or BlendedMVS layout).
    pub scene: PathBuf,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub layout: LayoutArgs,
    /// Network weights: a safetensors file written by `awmvs train`, or a D²HC-RMVSNet `.pth`
    /// state dict (without an offset head, the depth is the mode plane). Default: the weights
    /// built into awmvs (trained on synthetic scenes, see weights/PROVENANCE.md).
    #[arg(long, conflicts_with = "random_init")]
    pub weights: Option<PathBuf>,
    /// Run an untrained network (seeded random weights): a baseline, and for testing the
    /// pipeline.
    #[arg(long)]
    pub random_init: bool,
    /// Depth method: the network, or the classical plane-sweep baseline (per-pixel argmin of
    /// 1 − ZNCC over the same planes; settings in the config's `[predict.plane_sweep]`).
    #[arg(long, value_enum)]
    pub method: Option<MethodName>,
    /// TOML with `[predict]` and `[net]` tables (unknown fields are an error); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Views per sample, the reference included.
    #[arg(long)]
    pub views: Option<usize>,
    /// Depth hypotheses per view.
    #[arg(long)]
    pub depth_num: Option<usize>,
    /// Hypothesis spacing.
    #[arg(long, value_enum)]
    pub depth_sampling: Option<SamplingName>,
    /// Largest input width after shrinking.
    #[arg(long)]
    pub max_width: Option<usize>,
    /// Largest input height after shrinking.
    #[arg(long)]
    pub max_height: Option<usize>,
    /// Compute device: cpu (burn flex), wgpu or cuda (cargo features of the same names).
    #[arg(long, default_value = "cpu")]
    pub device: DeviceKind,
    /// Only these view ids (comma-separated); default all.
    #[arg(long, value_delimiter = ',')]
    pub only: Option<Vec<usize>>,
    /// Predict every view again. Without it a rerun into the same OUT (after a kill, or with
    /// more views) skips the views whose files are complete, when OUT/predict.toml equals this
    /// run's config and the view's camera and depth range are unchanged.
    #[arg(long)]
    pub overwrite: bool,
    /// Memory for DRENet features kept across reference views, MiB (0: none). Every view is a
    /// source of several references; with the cache its features are computed once per scene.
    /// The depth maps are identical either way. A 160x128 view takes 2.5 MiB, a 1600x1200 one
    /// 234 MiB.
    #[arg(long, default_value_t = awmvs_net::feature_cache::DEFAULT_FEATURE_CACHE_MB, value_name = "MIB")]
    pub feature_cache_mb: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodName {
    Network,
    PlaneSweep,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SamplingName {
    Uniform,
    InverseDepth,
}

impl Args {
    /// The effective config: defaults, then the TOML file, then the flags.
    pub fn effective(&self) -> Result<PipelineConfig> {
        let mut file = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                PipelineConfig::from_toml(&text)
                    .with_context(|| format!("in {}", path.display()))?
            }
            None => PipelineConfig::default(),
        };
        let p = &mut file.predict;
        if let Some(v) = self.views {
            p.views = v;
        }
        if let Some(v) = self.depth_num {
            p.depth_num = v;
        }
        if let Some(v) = self.depth_sampling {
            p.depth_sampling = match v {
                SamplingName::Uniform => DepthSampling::Uniform,
                SamplingName::InverseDepth => DepthSampling::InverseDepth,
            };
        }
        if let Some(v) = self.max_width {
            p.max_width = v;
        }
        if let Some(v) = self.max_height {
            p.max_height = v;
        }
        if let Some(v) = self.method {
            p.method = match v {
                MethodName::Network => DepthMethod::Network,
                MethodName::PlaneSweep => DepthMethod::PlaneSweep,
            };
        }
        p.validate()?;
        file.net.validate()?;
        let chosen = match (&self.weights, self.random_init) {
            (Some(w), _) => Some(Weights::File(w.clone())),
            (None, true) => Some(Weights::Random),
            (None, false) => None,
        };
        file.settle_weights(chosen)?;
        Ok(file)
    }

    /// How to run: device, views, resume.
    pub fn run_options(&self) -> PredictRun {
        PredictRun {
            device: self.device,
            only: self.only.clone(),
            expectation: false,
            overwrite: self.overwrite,
            feature_cache_mb: self.feature_cache_mb,
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let file = args.effective()?;
    let scene = super::info::load(&args.scene, &args.layout)?;
    predict_scene(&scene, &file, &args.out, &args.run_options())?;
    Ok(())
}

/// [`awmvs_pipeline::predict_scene`] with a progress bar (depth slices for the network, views
/// for the plane sweep) and, with `-v`, each view's time and peak heap.
pub fn predict_scene(
    scene: &awmvs_io::Scene,
    file: &PipelineConfig,
    out: &Path,
    run: &PredictRun,
) -> Result<usize> {
    let mut bars = progress::Bars::new();
    let n = awmvs_pipeline::predict_scene(scene, file, out, run, &mut |e| bars.predict(e));
    bars.finish();
    Ok(n?)
}
