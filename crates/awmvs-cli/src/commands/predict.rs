//! `awmvs predict`: a depth and confidence map for every view of a scene.

use crate::commands::info::LayoutArgs;
use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_core::DepthSampling;
use awmvs_net::predict::{
    DepthMethod, PredictConfig, expected_prediction_cam, plane_sweep_view, predict_view_with,
    prediction_is_complete, view_sources, write_pairs, write_prediction,
};
use awmvs_net::{AwmvsNet, DeviceKind, LoadOptions, NetConfig};
use serde::{Deserialize, Serialize};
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

/// What `predict.toml` holds: everything needed to reproduce the run. The same file configures
/// `awmvs reconstruct` (its `[fusion]` table is used there and ignored by `predict`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictFile {
    pub predict: PredictConfig,
    pub net: NetConfig,
    pub fusion: awmvs_fusion::FusionConfig,
    /// The weights used: a path, `random` (--random-init), `builtin:awmvs_synthetic` (the
    /// default) or `none` (plane sweep).
    pub weights: String,
}

impl Args {
    /// The effective config: defaults, then the TOML file, then the flags.
    pub fn effective(&self) -> Result<PredictFile> {
        let mut file = match &self.config {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                toml::from_str::<PredictFile>(&text)
                    .with_context(|| format!("in {}", path.display()))?
            }
            None => PredictFile::default(),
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
        file.weights = match (p.method, &self.weights, self.random_init) {
            (DepthMethod::PlaneSweep, None, false) => "none".into(),
            (DepthMethod::PlaneSweep, _, _) => {
                bail!("--method plane-sweep uses no network: drop --weights/--random-init")
            }
            (_, Some(w), _) => w.display().to_string(),
            (_, None, true) => "random".into(),
            // A config file may name weights; otherwise the built-in ones.
            (_, None, false) if !file.weights.is_empty() && file.weights != "none" => {
                file.weights.clone()
            }
            (_, None, false) => crate::weights::BUILTIN.into(),
        };
        Ok(file)
    }
}

/// Builds the network and loads `weights` ("random" keeps the seeded initialisation).
pub fn load_net(
    net_cfg: &NetConfig,
    weights: &str,
    device: &awmvs_net::burn::tensor::Device,
) -> Result<AwmvsNet> {
    let mut net = AwmvsNet::new(net_cfg.clone(), device)?;
    let opts = LoadOptions {
        allow_missing_offset_head: !net_cfg.use_offset,
        ..LoadOptions::default()
    };
    if weights == crate::weights::BUILTIN {
        let report = net
            .load_safetensors_bytes(crate::weights::BYTES, Path::new(weights), &opts)
            .context("loading the built-in weights")?;
        tracing::info!(
            "loaded {} tensors of the built-in weights (weights/PROVENANCE.md)",
            report.applied.len()
        );
    } else if weights != "random" {
        let path = Path::new(weights);
        let report = net
            .load_checkpoint(path, &opts)
            .with_context(|| format!("loading weights {}", path.display()))?;
        tracing::info!(
            "loaded {} tensors from {}",
            report.applied.len(),
            path.display()
        );
    } else {
        tracing::warn!("untrained network (--random-init): depth maps are not meaningful");
    }
    Ok(net)
}

pub fn run(args: Args) -> Result<()> {
    let file = args.effective()?;
    let scene = super::info::load(&args.scene, &args.layout)?;
    predict_scene(
        &scene,
        &file,
        &args.out,
        args.device,
        args.only.as_deref(),
        args.overwrite,
    )?;
    Ok(())
}

/// Runs the network over the views of `scene` and writes everything under `out`.
/// Views that cannot be predicted (no sources, bad range) are skipped with a warning; it is an
/// error only when none could be. Resumes an earlier run into `out` unless `overwrite`
/// (see [`prepare_out`]).
pub fn predict_scene(
    scene: &awmvs_io::Scene,
    file: &PredictFile,
    out: &Path,
    device_kind: DeviceKind,
    only: Option<&[usize]>,
    overwrite: bool,
) -> Result<usize> {
    predict_scene_as(scene, file, out, device_kind, only, false, overwrite)
}

/// The files of a prediction folder that its views are made of.
const VIEW_DIRS: [&str; 5] = ["depth", "confidence", "cams", "images", "previews"];

/// Makes `out` ready for a run with the config text `config`; returns whether earlier views
/// may be kept. Removes the temp files a killed run left. When `out/predict.toml` is another
/// config's (or `overwrite`), the depth maps it holds are deleted first, so no view of another
/// config can pass for this one's; then this run's `predict.toml` is written, before any view.
fn prepare_out(out: &Path, config: &str, overwrite: bool) -> Result<bool> {
    let mut stale = awmvs_io::remove_stale_temps(out)?;
    for d in VIEW_DIRS {
        stale += awmvs_io::remove_stale_temps(&out.join(d))?;
    }
    if stale > 0 {
        tracing::info!(
            "removed {stale} partial files an interrupted run left in {}",
            out.display()
        );
    }
    let toml_path = out.join("predict.toml");
    let previous = std::fs::read_to_string(&toml_path).ok();
    let resume = !overwrite && previous.as_deref() == Some(config);
    if !resume && previous.is_some() {
        let depth_dir = out.join("depth");
        let mut removed = 0;
        if depth_dir.is_dir() {
            for (_, path) in awmvs_io::numbered_files(&depth_dir, ".pfm")? {
                std::fs::remove_file(&path)
                    .with_context(|| format!("removing {}", path.display()))?;
                removed += 1;
            }
        }
        tracing::info!(
            "{}: {}; predicting every view again ({removed} earlier depth maps removed)",
            toml_path.display(),
            if overwrite {
                "--overwrite"
            } else {
                "another config than this run's"
            }
        );
    }
    awmvs_io::write_atomic(&toml_path, |w| w.write_all(config.as_bytes()))?;
    Ok(resume)
}

/// [`predict_scene`], writing the soft-argmin expectation as the depth map when `expectation`
/// is set (what a network trained with the L1 loss is trained to get right).
pub fn predict_scene_as(
    scene: &awmvs_io::Scene,
    file: &PredictFile,
    out: &Path,
    device_kind: DeviceKind,
    only: Option<&[usize]>,
    expectation: bool,
    overwrite: bool,
) -> Result<usize> {
    let config = toml::to_string_pretty(file)?;
    let resume = prepare_out(out, &config, overwrite)?;
    let device = awmvs_net::device(device_kind)?;
    let net = match file.predict.method {
        DepthMethod::Network => Some(load_net(&file.net, &file.weights, &device)?),
        DepthMethod::PlaneSweep => None,
    };
    let chosen: Vec<usize> = (0..scene.files.views.len())
        .filter(|&i| only.is_none_or(|ids| ids.contains(&scene.files.views[i].id)))
        .collect();
    if chosen.is_empty() {
        bail!("no views selected in {}", scene.files.root.display());
    }
    let mut done = Vec::new();
    let chosen: Vec<usize> = if resume {
        let mut todo = Vec::new();
        for &i in &chosen {
            let id = scene.files.views[i].id;
            let current = expected_prediction_cam(scene, i, &file.predict)
                .is_ok_and(|cam| prediction_is_complete(out, id, &cam));
            if current {
                done.push((id, view_sources(scene, i, &file.predict)?));
            } else {
                todo.push(i);
            }
        }
        if !done.is_empty() {
            tracing::info!(
                "{} of {} views are already predicted in {} with this config: skipped (--overwrite redoes them)",
                done.len(),
                chosen.len(),
                out.display()
            );
        }
        todo
    } else {
        chosen
    };
    // The network's bar counts depth slices (a big view takes minutes to hours), the plane
    // sweep's views.
    let per_view = match file.predict.method {
        DepthMethod::Network => file.predict.depth_num as u64,
        DepthMethod::PlaneSweep => 1,
    };
    let pb = progress::bar(chosen.len() as u64 * per_view, "predict");
    let mut skipped = Vec::new();
    for (n, &i) in chosen.iter().enumerate() {
        let id = scene.files.views[i].id;
        pb.set_message(format!("view {id} ({}/{})", n + 1, chosen.len()));
        let start = n as u64 * per_view;
        let clock = std::time::Instant::now();
        crate::HEAP.reset_peak();
        let predicted = match &net {
            Some(net) => predict_view_with(net, scene, i, &file.predict, &device, |k, _| {
                pb.set_position(start + k as u64)
            }),
            None => plane_sweep_view(scene, i, &file.predict),
        };
        match predicted {
            Ok(mut p) => {
                if expectation {
                    p.depth = p.expectation.clone();
                }
                pb.suspend(|| {
                    tracing::debug!(
                        "view {id}: {:.1} s, peak heap {:.0} MiB",
                        clock.elapsed().as_secs_f64(),
                        crate::HEAP.peak_bytes() as f64 / (1024.0 * 1024.0)
                    )
                });
                write_prediction(out, &p)?;
                done.push((id, p.sources.clone()));
            }
            Err(e) => {
                pb.suspend(|| tracing::warn!("skipping: {e}"));
                skipped.push(id);
            }
        }
        pb.set_position(start + per_view);
    }
    pb.finish_and_clear();
    if done.is_empty() {
        bail!(
            "no view of {} could be predicted ({} skipped; see the warnings above)",
            scene.files.root.display(),
            skipped.len()
        );
    }
    // Fusion checks each view against all its pair.txt sources (D²HC uses 10), not only the
    // few the network saw: keep the scene's list, restricted to views that have a depth map in
    // `out` (this run's, or an earlier run's into the same folder, e.g. with --only). pair.txt
    // lists every view id 0..N; views without a depth map get no sources.
    let have = |id: usize| awmvs_net::predict::prediction_paths(out, id)[0].is_file();
    let used: std::collections::HashMap<usize, &Vec<(usize, f64)>> =
        done.iter().map(|(id, sources)| (*id, sources)).collect();
    let total = scene
        .files
        .views
        .iter()
        .map(|v| v.id + 1)
        .chain(scene.pairs.entries.iter().map(|e| e.ref_id + 1))
        .max()
        .unwrap_or(0);
    let pairs: Vec<(usize, Vec<(usize, f64)>)> = (0..total)
        .map(|id| {
            let all = match (scene.pairs.get(id), used.get(&id)) {
                (Some(e), _) => e.sources.clone(),
                (None, Some(u)) => (*u).clone(),
                (None, None) => Vec::new(),
            };
            let sources = if have(id) {
                all.into_iter().filter(|(s, _)| have(*s)).collect()
            } else {
                Vec::new()
            };
            (id, sources)
        })
        .collect();
    write_pairs(out, &pairs)?;
    tracing::info!(
        "predicted {} views ({} skipped) into {}",
        done.len(),
        skipped.len(),
        out.display()
    );
    Ok(done.len())
}
