//! [`adapt_scene`]: self-supervised fine-tuning of the network on one scene's own images,
//! without ground truth (`awmvs adapt`, `awmvs reconstruct --adapt`).
//!
//! Supervision by **pseudo-labels** (default): every view of the scene is predicted once by the label
//! source (the classical plane sweep, or the network with the starting weights); each depth
//! map is checked against its sources' with fusion's geometric round trip
//! ([`awmvs_fusion::check_consistency`]), and the pixels that at least
//! [`PseudoLabelConfig::min_sources`] sources confirm (within
//! [`PseudoLabelConfig::reproj_px`] pixels and [`PseudoLabelConfig::rel_depth`] relative depth)
//! become the training targets; every other pixel is left out of the loss. The network is then
//! fine-tuned on the scene with the training loop of `awmvs train` (the paper's adaptive
//! Wasserstein loss, checkpoints, exact resume, curves).
//!
//! Or by the **photometric** loss ([`awmvs_net::photometric`]: each source warped into the
//! reference through the predicted depth, SSIM + L1, per-pixel minimum over the sources, plus
//! edge-aware smoothness), alone or added to the pseudo-labels' loss (`supervision`).
//!
//! ```text
//! RUN/adapt.toml              the effective config (a pipeline config with its [adapt])
//! RUN/labels/predicted/       the label source's prediction folder (resumable)
//! RUN/labels/scene/           the pseudo-labelled scene: images/, cams/, pair.txt, depths/
//! RUN/train.toml, metrics.jsonl, curves.png, checkpoints/   the training run
//! RUN/model.safetensors       the adapted weights (written last)
//! ```
//! A rerun into the same `RUN` resumes: the label prediction keeps its finished views, and
//! training continues from the newest checkpoint.

use crate::{PipelineConfig, PipelineError, PredictEvent, PredictRun, Weights, predict_scene};
use awmvs_core::{Camera, DVec3, DepthMap, Grid, RgbImage};
use awmvs_fusion::{DepthView, FusionConfig, check_consistency, load_views};
use awmvs_io::layout::{mvsnet_cam_path, mvsnet_depth_path, mvsnet_image_path, mvsnet_pair_path};
use awmvs_io::prepare::{fit_input, prepare_view};
use awmvs_io::{
    IoError, MvsCam, PredictionFolder, Scene, write_atomic, write_cam, write_pfm, write_png_rgb8,
};
use awmvs_net::DeviceKind;
use awmvs_net::loss::LossKind;
use awmvs_net::photometric::PhotometricConfig;
use awmvs_net::predict::{DepthMethod, PredictConfig, expected_prediction_cam};
use awmvs_train::data::ValSplit;
use awmvs_train::{
    DataConfig, Event, FolderData, OptimConfig, RunOutcome, Schedule, TrainConfig, TrainData,
    Trainer, checkpoint,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// File name of the adapted weights in the run folder.
pub const ADAPTED_WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the effective config in the run folder.
pub const ADAPT_CONFIG_FILE: &str = "adapt.toml";

/// Where the pseudo-labels come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelSource {
    /// The classical ZNCC plane sweep (`[predict.plane_sweep]`): independent of the network,
    /// so its errors are not the network's own.
    #[default]
    PlaneSweep,
    /// The network with the starting weights (self-training).
    Network,
}

/// How pseudo-labels are made and filtered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PseudoLabelConfig {
    /// `plane_sweep` (default) or `network`.
    pub source: LabelSource,
    /// A source confirms a pixel when the round trip reference → source → reference lands
    /// within this many pixels (at the prediction's resolution) ...
    pub reproj_px: f64,
    /// ... and the returning depth is within this fraction of the reference depth.
    pub rel_depth: f64,
    /// A pixel becomes a label when at least this many sources confirm it.
    pub min_sources: usize,
    /// At most this many sources per view are checked: the first of its pair.txt line.
    pub max_sources: usize,
    /// The label source predicts at up to this many times the prediction's `max_width` and
    /// `max_height` (never above the images' own size), with this many times its
    /// `depth_num`; the confirmed depths are then brought down to the prediction's pixels
    /// (`min_share`). A plane sweep at twice the size sees texture that the prediction's size
    /// has averaged away (the Motorcycle pair, `docs/adapt.md`: 61% of the pixels labelled
    /// right at 1, 73% at 2). 1: the prediction's own size and planes.
    pub scale: f64,
    /// With `scale` above 1: a prediction pixel gets a label when at least this share of the
    /// label pixels whose centres lie in it carry one; the label is their median.
    pub min_share: f64,
}

impl Default for PseudoLabelConfig {
    fn default() -> Self {
        Self {
            source: LabelSource::PlaneSweep,
            reproj_px: 1.0,
            rel_depth: 0.01,
            min_sources: 1,
            max_sources: 10,
            scale: 2.0,
            min_share: 0.5,
        }
    }
}

/// The fine-tuning run: a short, constant-rate run of the training loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptTrainConfig {
    /// Optimiser steps.
    pub steps: u64,
    /// Adam learning rate, constant (a tenth of the paper's from-scratch 1e-3).
    pub lr: f64,
    /// Views per training sample (reference + sources); capped at the scene's views.
    pub views: usize,
    /// Random crop width, a multiple of 4; capped at the prediction's image width.
    pub crop_width: usize,
    /// Random crop height, a multiple of 4; capped at the prediction's image height.
    pub crop_height: usize,
    /// Depth hypotheses per training sample, over each view's range. 0 (default): the
    /// prediction's `depth_num`, at most `max_depth_num`, so that the network is trained at the
    /// hypothesis spacing it will predict with (the Motorcycle pair, `docs/adapt.md`: at 32
    /// planes for a 96-plane prediction the adaptation stalled at the plane sweep's level).
    pub depth_num: usize,
    /// The cap on the default `depth_num` (a step's time grows with the planes).
    pub max_depth_num: usize,
    /// Samples per step.
    pub batch_size: usize,
    /// Clip the global gradient norm to this (0: off).
    pub grad_clip_norm: f64,
    /// Seed of the crops and sample order.
    pub seed: u64,
    /// Checkpoint every this many steps (a run also checkpoints when it stops).
    pub checkpoint_every: usize,
}

impl AdaptTrainConfig {
    /// The planes of a training sample for a prediction with `predict_depth_num` planes.
    pub fn planes(&self, predict_depth_num: usize) -> usize {
        match self.depth_num {
            0 => predict_depth_num.min(self.max_depth_num),
            n => n,
        }
    }
}

impl Default for AdaptTrainConfig {
    fn default() -> Self {
        Self {
            steps: 200,
            lr: 1e-4,
            views: 3,
            crop_width: 128,
            crop_height: 96,
            depth_num: 0,
            max_depth_num: 128,
            batch_size: 1,
            grad_clip_norm: 10.0,
            seed: 0,
            checkpoint_every: 25,
        }
    }
}

/// What supervises the fine-tuning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Supervision {
    /// Consistency-checked depths of the label source, with the paper's loss (default).
    #[default]
    PseudoLabels,
    /// The photometric loss alone (SSIM + L1 reprojection, minimum over the sources, plus
    /// edge-aware smoothness; [`awmvs_net::photometric`]). The label source's depths are not
    /// used (its pass still provides the resized images and cameras: use the fast plane sweep).
    Photometric,
    /// Both losses, summed.
    Both,
}

/// The `[adapt]` table: the supervision, pseudo-labels and the fine-tuning run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptConfig {
    /// `pseudo_labels` (default), `photometric` or `both`.
    pub supervision: Supervision,
    pub labels: PseudoLabelConfig,
    /// Weights of the photometric loss (`photometric` and `both`).
    pub photometric: PhotometricConfig,
    pub train: AdaptTrainConfig,
}

impl AdaptConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<(), PipelineError> {
        let bad = |what: &str| Err(PipelineError::Config(format!("adapt.{what}")));
        let l = &self.labels;
        if !(l.reproj_px.is_finite() && l.reproj_px > 0.0) {
            return bad(&format!("labels.reproj_px = {} must be > 0", l.reproj_px));
        }
        if !(l.rel_depth.is_finite() && l.rel_depth > 0.0) {
            return bad(&format!("labels.rel_depth = {} must be > 0", l.rel_depth));
        }
        if l.min_sources == 0 || l.min_sources > l.max_sources {
            return bad(&format!(
                "labels.min_sources = {} must be in 1..=max_sources ({})",
                l.min_sources, l.max_sources
            ));
        }
        if !(l.scale.is_finite() && l.scale >= 1.0) {
            return bad(&format!("labels.scale = {} must be >= 1", l.scale));
        }
        if !(l.min_share > 0.0 && l.min_share <= 1.0) {
            return bad(&format!(
                "labels.min_share = {} must be in (0, 1]",
                l.min_share
            ));
        }
        self.photometric.validate()?;
        let t = &self.train;
        if t.steps == 0 {
            return bad("train.steps must be at least 1");
        }
        if t.views < 2 {
            return bad(&format!(
                "train.views = {}: a sample needs a source",
                t.views
            ));
        }
        if t.depth_num == 1 {
            return bad("train.depth_num = 1 must be 0 (the prediction's) or >= 2");
        }
        if t.max_depth_num < 2 {
            return bad(&format!(
                "train.max_depth_num = {} must be >= 2",
                t.max_depth_num
            ));
        }
        Ok(())
    }
}

/// How to run [`adapt_scene`] (nothing here changes the result).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct AdaptRun {
    /// Compute device of the network (label prediction and training).
    pub device: DeviceKind,
    /// See [`PredictRun::feature_cache_mb`].
    pub feature_cache_mb: Option<usize>,
}

/// What [`adapt_scene`] reports as it goes.
#[derive(Debug)]
pub enum AdaptEvent<'a> {
    /// The label source's prediction.
    Labels(PredictEvent),
    /// The pseudo-labels are written: per view id, the share of its pixels kept.
    LabelsDone { kept: &'a [(usize, f64)] },
    /// The training run is set up: it is at `start` of `steps`.
    TrainPlanned { start: u64, steps: u64 },
    /// The training loop.
    Train(Event<'a>),
}

/// What [`adapt_scene`] produced.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptResult {
    /// The adapted weights (`RUN/model.safetensors`), or `None` when the run was stopped.
    pub weights: Option<PathBuf>,
    /// The checkpoint the run ended with.
    pub checkpoint: PathBuf,
    /// Steps done.
    pub step: u64,
    /// Per view id, the share of its pixels that became labels.
    pub kept: Vec<(usize, f64)>,
}

fn scene_error(root: &Path, message: String) -> PipelineError {
    PipelineError::Scene {
        scene: root.to_path_buf(),
        message,
    }
}

/// The consistency check of the labels as a fusion config: one level, `min_sources` sources
/// within `reproj_px` and `rel_depth`.
fn label_check(cfg: &PseudoLabelConfig) -> FusionConfig {
    let n = cfg.min_sources as u32;
    FusionConfig {
        min_level: n,
        max_level: n,
        reproj_px_per_level: cfg.reproj_px / f64::from(n),
        rel_depth_per_level: cfg.rel_depth / f64::from(n),
        max_sources: cfg.max_sources,
        // Exactly `min_sources` confirmations, also for a view with fewer sources.
        min_level_per_view: false,
        ..FusionConfig::default()
    }
}

/// The depth of `depth` where `keep` holds, 0 (no label) elsewhere.
fn masked(depth: &DepthMap, keep: &Grid<bool>) -> DepthMap {
    let (w, h) = depth.dims();
    DepthMap::from_fn(
        w,
        h,
        |c, r| {
            if *keep.at(c, r) { *depth.at(c, r) } else { 0.0 }
        },
    )
}

fn copy_atomic(from: &Path, to: &Path) -> Result<(), PipelineError> {
    let bytes = std::fs::read(from).map_err(|e| IoError::io(from, e))?;
    write_atomic(to, |w| w.write_all(&bytes))?;
    Ok(())
}

/// The labels of `fine` (a depth map of one view, 0 = no label) on the pixels of `coarse_cam`,
/// the same view (same pose) at a lower resolution: a coarse pixel gets the median of the
/// labels whose pixel centres lie in its footprint, when at least `min_share` of those
/// centres carry one; 0 otherwise. At equal cameras it is `fine` itself.
///
/// # Shapes
/// `fine`: W_f x H_f, the pixels of `fine_cam`; returns `dims` = W_c x H_c.
fn footprint_labels(
    fine: &DepthMap,
    fine_cam: &Camera,
    coarse_cam: &Camera,
    dims: (usize, usize),
    min_share: f64,
) -> DepthMap {
    // Coarse pixel → fine pixel (both cameras see through the same pose).
    let to_fine = fine_cam.k() * coarse_cam.k_inv();
    let map = |x: f64, y: f64| {
        let p = to_fine * DVec3::new(x, y, 1.0);
        (p.x / p.z, p.y / p.z)
    };
    let (fw, fh) = fine.dims();
    // The fine centres u with a <= u < b (footprints tile without overlap).
    let centres = |a: f64, b: f64, n: usize| {
        let first = a.ceil().max(0.0) as usize;
        let end = (b.ceil().max(0.0) as usize).min(n);
        first..end.max(first)
    };
    let mut labels = Vec::new();
    DepthMap::from_fn(dims.0, dims.1, |c, r| {
        let (x0, y0) = map(c as f64 - 0.5, r as f64 - 0.5);
        let (x1, y1) = map(c as f64 + 0.5, r as f64 + 0.5);
        let (cols, rows) = (
            centres(x0.min(x1), x0.max(x1), fw),
            centres(y0.min(y1), y0.max(y1), fh),
        );
        let total = cols.len() * rows.len();
        labels.clear();
        for y in rows {
            labels.extend(fine.row(y)[cols.clone()].iter().filter(|d| **d > 0.0));
        }
        if labels.is_empty() || (labels.len() as f64) < min_share * total as f64 {
            return 0.0;
        }
        labels.sort_by(f32::total_cmp);
        let m = labels.len() / 2;
        if labels.len() % 2 == 1 {
            labels[m]
        } else {
            0.5 * (labels[m - 1] + labels[m])
        }
    })
}

/// The geometry a labelled scene is written at when it is not the label prediction's own:
/// the input that `predict` gives the views of `scene` (`awmvs predict`'s resize and crop).
#[derive(Debug, Clone, Copy)]
pub struct LabelTarget<'a> {
    pub scene: &'a Scene,
    pub predict: &'a PredictConfig,
}

/// View `id` of `target.scene` as the prediction sees it: its image and cam file.
fn target_view(target: &LabelTarget<'_>, id: usize) -> Result<(RgbImage, MvsCam), PipelineError> {
    let scene = target.scene;
    let i = scene.view_index(id).ok_or_else(|| {
        scene_error(
            &scene.files.root,
            format!("the label prediction has view {id}, the scene has not"),
        )
    })?;
    let cam = expected_prediction_cam(scene, i, target.predict)?;
    let image = awmvs_io::read_rgb8(&scene.files.views[i].image)?;
    let max = (target.predict.max_width, target.predict.max_height);
    let geometry =
        fit_input(image.dims(), max).map_err(|e| scene_error(&scene.files.root, e.to_string()))?;
    let (image, _) = prepare_view(&image, &scene.cams[i].camera, &geometry)
        .map_err(|e| scene_error(&scene.files.root, e.to_string()))?;
    Ok((image, cam))
}

/// Turns the prediction folder `predicted` into the pseudo-labelled MVSNet scene `out`
/// (images, cameras and pair list of the prediction; depth maps masked to the pixels the
/// consistency check confirms; all 0 unless `use_depths`, for photometric supervision alone).
/// With a `target`, the scene gets the target's images and cameras, and the confirmed depths
/// are brought down to its pixels ([`PseudoLabelConfig::min_share`]).
/// Returns the kept share per view id.
pub fn write_pseudo_labels(
    predicted: &Path,
    out: &Path,
    cfg: &PseudoLabelConfig,
    use_depths: bool,
    target: Option<LabelTarget<'_>>,
) -> Result<Vec<(usize, f64)>, PipelineError> {
    let loaded = load_views(predicted)?;
    let views = &loaded.views;
    let check = label_check(cfg);
    let folder = PredictionFolder::new(predicted);
    let mut kept = Vec::with_capacity(views.len());
    for v in views {
        let sources: Vec<DepthView<'_>> = v
            .sources
            .iter()
            .filter_map(|id| views.iter().find(|s| s.id == *id))
            .take(cfg.max_sources)
            .map(|s| DepthView {
                camera: &s.camera,
                depth: &s.depth,
            })
            .collect();
        let (w, h) = v.depth.dims();
        let label = if !use_depths || sources.len() < cfg.min_sources {
            masked(&v.depth, &Grid::filled(w, h, false))
        } else {
            let c = check_consistency(
                DepthView {
                    camera: &v.camera,
                    depth: &v.depth,
                },
                &sources,
                &check,
            )?;
            masked(&v.depth, &c.geo_mask())
        };
        let label = match &target {
            Some(t) => {
                let (image, cam) = target_view(t, v.id)?;
                let label =
                    footprint_labels(&label, &v.camera, &cam.camera, image.dims(), cfg.min_share);
                write_png_rgb8(&mvsnet_image_path(out, v.id, "png"), &image)?;
                write_cam(&mvsnet_cam_path(out, v.id), &cam)?;
                label
            }
            None => {
                // The image file the prediction wrote (`.png`, else `.jpg`).
                let image = folder
                    .image_candidates(v.id)
                    .into_iter()
                    .find(|p| p.is_file())
                    .unwrap_or_else(|| folder.image(v.id));
                let ext = image.extension().and_then(|e| e.to_str()).unwrap_or("png");
                copy_atomic(&image, &mvsnet_image_path(out, v.id, ext))?;
                copy_atomic(&folder.cam(v.id), &mvsnet_cam_path(out, v.id))?;
                label
            }
        };
        let (w, h) = label.dims();
        let n = label.data().iter().filter(|d| **d > 0.0).count();
        kept.push((v.id, n as f64 / (w * h).max(1) as f64));
        write_pfm(&mvsnet_depth_path(out, v.id), &label)?;
    }
    copy_atomic(&folder.pair(), &mvsnet_pair_path(out))?;
    Ok(kept)
}

/// The training config of the fine-tuning run on the labelled scene `labels`.
fn train_config(
    pipeline: &PipelineConfig,
    adapt: &AdaptConfig,
    labels: &Path,
    num_views: usize,
    image_dims: (usize, usize),
    device: DeviceKind,
) -> TrainConfig {
    let t = &adapt.train;
    let mut net = pipeline.net.clone();
    net.num_hypotheses_train = t.planes(pipeline.predict.depth_num);
    let fit = |want: usize, have: usize| (want.min(have) / 4 * 4).max(4);
    let mut cfg = TrainConfig {
        data: DataConfig::Mvsnet(FolderData {
            scenes: vec![labels.to_path_buf()],
            val: ValSplit::None,
            ..FolderData::default()
        }),
        net,
        optim: OptimConfig {
            lr: t.lr,
            schedule: Schedule::Constant,
            batch_size: t.batch_size,
            grad_clip_norm: t.grad_clip_norm,
            ..OptimConfig::default()
        },
        epochs: 1,
        steps_per_epoch: t.steps as usize,
        checkpoint_every: t.checkpoint_every,
        val_every: 0,
        seed: t.seed,
        device,
        ..TrainConfig::default()
    };
    cfg.loss.kind = LossKind::AdaptiveWasserstein;
    if adapt.supervision != Supervision::PseudoLabels {
        cfg.photometric = Some(adapt.photometric.clone());
    }
    cfg.sample.views = t.views.min(num_views);
    cfg.sample.crop_width = fit(t.crop_width, image_dims.0);
    cfg.sample.crop_height = fit(t.crop_height, image_dims.1);
    cfg.sample.random_crop = true;
    cfg
}

/// Writes the starting weights as a file the trainer can load (`None`: the seeded random
/// initialisation).
fn init_weights(weights: &Weights, run: &Path) -> Result<Option<PathBuf>, PipelineError> {
    match weights {
        Weights::Builtin => {
            let path = run.join("init.safetensors");
            write_atomic(&path, |w| w.write_all(crate::BUILTIN_BYTES))?;
            Ok(Some(path))
        }
        Weights::File(p) => Ok(Some(p.clone())),
        Weights::Random => Ok(None),
        Weights::None => Err(PipelineError::Config(
            "adaptation fine-tunes a network: weights = \"none\" names none".into(),
        )),
    }
}

/// Adapts the network of `pipeline` (its `[net]` and weights) to `scene` without ground
/// truth, in the run folder `run_dir` (see the module docs); resumes a run found there.
/// `stop` (Ctrl-C) ends training after the current step with a checkpoint.
pub fn adapt_scene(
    scene: &Scene,
    pipeline: &PipelineConfig,
    adapt: &AdaptConfig,
    run_dir: &Path,
    run: &AdaptRun,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(AdaptEvent<'_>),
) -> Result<AdaptResult, PipelineError> {
    adapt.validate()?;
    let root = scene.files.root.clone();
    std::fs::create_dir_all(run_dir).map_err(|e| IoError::io(run_dir, e))?;
    let record = PipelineConfig {
        adapt: Some(adapt.clone()),
        ..pipeline.clone()
    };
    let text = record.to_toml()?;
    write_atomic(&run_dir.join(ADAPT_CONFIG_FILE), |w| {
        w.write_all(text.as_bytes())
    })?;

    // 1. The label source predicts every view.
    let mut label_cfg = PipelineConfig {
        adapt: None,
        ..pipeline.clone()
    };
    label_cfg.predict.method = match adapt.labels.source {
        LabelSource::PlaneSweep => DepthMethod::PlaneSweep,
        LabelSource::Network => DepthMethod::Network,
    };
    // The photometric loss alone uses the label pass for its images and cameras only.
    let scale = match adapt.supervision {
        Supervision::Photometric => 1.0,
        _ => adapt.labels.scale,
    };
    if scale > 1.0 {
        let p = &mut label_cfg.predict;
        let times = |n: usize| (n as f64 * scale).round() as usize;
        (p.max_width, p.max_height) = (times(p.max_width), times(p.max_height));
        p.depth_num = times(p.depth_num);
    }
    label_cfg.settle_weights(match adapt.labels.source {
        LabelSource::PlaneSweep => None,
        LabelSource::Network => Some(pipeline.weights()),
    })?;
    let predicted = run_dir.join("labels").join("predicted");
    let predict_run = PredictRun {
        device: run.device,
        feature_cache_mb: run
            .feature_cache_mb
            .unwrap_or(PredictRun::default().feature_cache_mb),
        ..PredictRun::default()
    };
    predict_scene(scene, &label_cfg, &predicted, &predict_run, &mut |e| {
        on_event(AdaptEvent::Labels(e))
    })?;

    // 2. Pseudo-labels: the confirmed pixels.
    let labels = run_dir.join("labels").join("scene");
    let kept = write_pseudo_labels(
        &predicted,
        &labels,
        &adapt.labels,
        adapt.supervision != Supervision::Photometric,
        (scale > 1.0).then_some(LabelTarget {
            scene,
            predict: &pipeline.predict,
        }),
    )?;
    on_event(AdaptEvent::LabelsDone { kept: &kept });
    if adapt.supervision != Supervision::Photometric && kept.iter().all(|(_, k)| *k == 0.0) {
        return Err(scene_error(
            &root,
            "no pixel of any view passed the pseudo-label check: nothing to train on (loosen [adapt.labels] reproj_px/rel_depth)".into(),
        ));
    }

    // 3. Fine-tune on the labelled scene.
    let folder = PredictionFolder::new(&predicted);
    let dims = folder
        .ids()?
        .first()
        .map(|&id| awmvs_io::pfm_dims(&folder.depth(id)))
        .transpose()?
        .ok_or_else(|| scene_error(&root, "the label prediction wrote no depth map".into()))?;
    let cfg = train_config(pipeline, adapt, &labels, kept.len(), dims, run.device);
    let (source, split) = TrainData::folder_source(&cfg.data)?;
    let data = TrainData::from_source(source, split, &cfg)?;
    let resume = checkpoint::latest(run_dir)?.is_some();
    let mut trainer = if resume {
        Trainer::resume(cfg, run_dir, data)?
    } else {
        let init = init_weights(&pipeline.weights(), run_dir)?;
        Trainer::new(cfg, run_dir, data, init.as_deref())?
    };
    on_event(AdaptEvent::TrainPlanned {
        start: trainer.step(),
        steps: adapt.train.steps,
    });
    let outcome = trainer.run(adapt.train.steps, stop, &mut |e| {
        on_event(AdaptEvent::Train(e))
    })?;
    let (checkpoint, finished) = match outcome {
        RunOutcome::Finished { checkpoint } => (checkpoint, true),
        RunOutcome::Stopped { checkpoint, .. } => (checkpoint, false),
    };
    let weights = if finished {
        let files = checkpoint::open(&checkpoint)?;
        let path = run_dir.join(ADAPTED_WEIGHTS_FILE);
        copy_atomic(&files.model(), &path)?;
        Some(path)
    } else {
        None
    };
    Ok(AdaptResult {
        weights,
        checkpoint,
        step: trainer.step(),
        kept,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_core::DMat3;
    use awmvs_core::camera::mat3_from_rows;

    fn camera() -> Camera {
        let k = mat3_from_rows([[20.0, 0.0, 8.0], [0.0, 20.0, 6.0], [0.0, 0.0, 1.0]]);
        Camera::new(k, DMat3::IDENTITY, DVec3::new(0.1, 0.0, 0.0)).unwrap()
    }

    /// The median of the non-zero values of a 2x2 block without sorting (1: it; 2: their mean;
    /// 3: the sum less the extremes; 4: half that), 0 when fewer than `min_share` of 4 are.
    fn block_median(values: &[f32], min_share: f64) -> f32 {
        let v: Vec<f32> = values.iter().copied().filter(|d| *d > 0.0).collect();
        if v.is_empty() || (v.len() as f64) < min_share * 4.0 {
            return 0.0;
        }
        let sum: f32 = v.iter().sum();
        let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = v.iter().copied().fold(0.0, f32::max);
        match v.len() {
            1 => v[0],
            2 => 0.5 * sum,
            3 => sum - lo - hi,
            _ => 0.5 * (sum - lo - hi),
        }
    }

    #[test]
    fn footprint_labels_take_the_median_of_each_block_and_need_min_share() {
        let coarse = camera();
        // Twice the pixels: coarse pixel (c, r) covers fine pixels 2c..2c+1, 2r..2r+1.
        let fine_cam = coarse.resized((16, 12), (32, 24)).unwrap();
        // Distinct depths, with holes: one of four in some blocks, three of four in others.
        let fine = DepthMap::from_fn(32, 24, |c, r| {
            let hole = (c + 3 * r) % 7 == 0 || (c / 2 + r / 2) % 5 == 0 && c % 2 + r % 2 > 0;
            if hole {
                0.0
            } else {
                1.0 + (c * 31 + r * 17) as f32 % 13.0 / 10.0
            }
        });
        for min_share in [0.25, 0.5, 1.0] {
            let got = footprint_labels(&fine, &fine_cam, &coarse, (16, 12), min_share);
            let (mut empty, mut full) = (0, 0);
            for r in 0..12 {
                for c in 0..16 {
                    let block: Vec<f32> = (0..4)
                        .map(|k| *fine.at(2 * c + k % 2, 2 * r + k / 2))
                        .collect();
                    let want = block_median(&block, min_share);
                    assert!(
                        (*got.at(c, r) - want).abs() <= 1e-6 * want,
                        "({c}, {r}) at {min_share}: {block:?}"
                    );
                    empty += usize::from(want == 0.0);
                    full += usize::from(want > 0.0);
                }
            }
            // The pattern leaves both kinds at every share.
            assert!(
                empty > 0 && full > 0,
                "{min_share}: {empty} empty, {full} labelled"
            );
        }
        // The same camera: the labels themselves.
        let same = footprint_labels(&fine, &fine_cam, &fine_cam, (32, 24), 0.5);
        assert_eq!(same.data(), fine.data());
    }
}
