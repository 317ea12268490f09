//! Depth maps for the views of a scene: view selection from pair.txt, resize and centre-crop to
//! a multiple of 4 with K adjusted, streaming inference, and the files `awmvs fuse` reads.
//!
//! Output layout: a [`PredictionFolder`] (`depth/`, `confidence/` (P at the mode), `cams/` (the
//! cameras of the depth maps, with the hypothesis range on the depth line), `images/` (the
//! reference images at the depth maps' resolution, for colours), `pair.txt` and colour-mapped
//! `previews/`).

use crate::batch::{Sample, collate};
use crate::{AwmvsNet, FeatureCache, NetError};
use awmvs_core::colormap::{colorize_depth, colorize_unit};
use awmvs_core::{Camera, DepthHypotheses, DepthMap, DepthRange, DepthSampling, Grid, RgbImage};
use awmvs_io::prepare::{InputGeometry, fit_input, prepare_view};
use awmvs_io::{DepthLine, IoError, MvsCam, PairEntry, PairList, PredictionFolder, Scene};
use awmvs_sweep::{PlaneSweepConfig, plane_sweep};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

/// How depth is estimated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthMethod {
    /// The network (streaming inference).
    #[default]
    Network,
    /// Classical plane sweep with ZNCC over the same planes ([`awmvs_sweep`]): no weights.
    PlaneSweep,
}

/// Options of `awmvs predict`. Defaults are the paper's test settings (§4.2: N = 512, 7 views,
/// DTU at 800x600).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PredictConfig {
    /// `network` (default) or the `plane_sweep` baseline.
    pub method: DepthMethod,
    /// Views per sample, the reference included (sources are the best of pair.txt).
    pub views: usize,
    /// Depth hypotheses per reference view.
    pub depth_num: usize,
    /// Hypothesis spacing: `uniform` (DTU) or `inverse_depth` (large scenes).
    pub depth_sampling: DepthSampling,
    /// Images are shrunk (never enlarged) to fit within `max_width x max_height`, then
    /// centre-cropped to multiples of 4 (the regulariser pools twice).
    pub max_width: usize,
    /// See `max_width`.
    pub max_height: usize,
    /// Planes assumed for a 2-value `DEPTH_MIN DEPTH_INTERVAL` cam line.
    pub default_depth_num: usize,
    /// Factor on the interval of 2-value cam lines (D²HC evaluates DTU with 0.4 of 2.5 mm at
    /// N = 512, so that the range is 425–936 mm; 4-value lines carry their own maximum).
    pub interval_scale: f64,
    /// Settings of the `plane_sweep` method.
    pub plane_sweep: PlaneSweepConfig,
}

impl Default for PredictConfig {
    fn default() -> Self {
        Self {
            method: DepthMethod::Network,
            views: 7,
            depth_num: 512,
            depth_sampling: DepthSampling::Uniform,
            max_width: 800,
            max_height: 600,
            default_depth_num: awmvs_io::DEFAULT_DEPTH_NUM,
            interval_scale: 1.0,
            plane_sweep: PlaneSweepConfig::default(),
        }
    }
}

impl PredictConfig {
    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), NetError> {
        if self.views < 2 {
            return Err(NetError::Config(format!(
                "predict.views = {}: at least 2 (a reference and one source) are needed",
                self.views
            )));
        }
        if self.depth_num < 2 || self.default_depth_num < 2 {
            return Err(NetError::Config(
                "predict.depth_num and default_depth_num must be at least 2".into(),
            ));
        }
        if self.max_width < 4 || self.max_height < 4 {
            return Err(NetError::Config(format!(
                "predict.max_width/max_height ({}x{}) must be at least 4x4",
                self.max_width, self.max_height
            )));
        }
        if !(self.interval_scale.is_finite() && self.interval_scale > 0.0) {
            return Err(NetError::Config(format!(
                "predict.interval_scale = {} must be positive",
                self.interval_scale
            )));
        }
        self.plane_sweep.validate().map_err(NetError::Config)?;
        Ok(())
    }

    /// The depth range of a cam depth line under these options.
    pub fn range(&self, line: &DepthLine) -> Result<DepthRange, awmvs_core::GeometryError> {
        RangeOptions {
            depth_num: self.default_depth_num,
            interval_scale: self.interval_scale,
        }
        .range(line)
    }
}

/// How the depth range of a view is read from its `cam.txt` depth line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeOptions {
    /// Planes assumed for a 2-value `DEPTH_MIN DEPTH_INTERVAL` line
    /// (`max = min + interval·interval_scale·(num − 1)`); MVSNet/D²HC: 192.
    pub depth_num: usize,
    /// Factor on the interval of 2-value lines (D²HC trains DTU with 1.06, so that 192 planes
    /// of 2.5 mm span 425–931 mm; the paper quotes 425–935 mm). 4-value and min/max lines
    /// carry their own maximum and ignore it.
    pub interval_scale: f64,
}

impl Default for RangeOptions {
    fn default() -> Self {
        Self {
            depth_num: awmvs_io::DEFAULT_DEPTH_NUM,
            interval_scale: 1.0,
        }
    }
}

impl RangeOptions {
    /// The range of a depth line.
    pub fn range(&self, line: &DepthLine) -> Result<DepthRange, awmvs_core::GeometryError> {
        match *line {
            DepthLine::MinInterval { min, interval } => {
                DepthRange::from_min_interval(min, interval * self.interval_scale, self.depth_num)
            }
            other => other.range(self.depth_num),
        }
    }
}

/// The network's result for one reference view, at its input resolution.
#[derive(Debug, Clone)]
pub struct ViewPrediction {
    /// View id (as in the scene's file names).
    pub id: usize,
    /// `d_mode + offset` per pixel.
    pub depth: DepthMap,
    /// P at the mode.
    pub confidence: Grid<f32>,
    /// Soft-argmin expectation (the L1 baseline's depth).
    pub expectation: DepthMap,
    /// The reference image at the depth map's resolution.
    pub image: RgbImage,
    /// The camera of the depth map.
    pub camera: Camera,
    /// The hypotheses swept.
    pub hypotheses: DepthHypotheses,
    /// Source view ids used, best first, with their pair scores.
    pub sources: Vec<(usize, f64)>,
}

/// Why a view could not be predicted (a clear message for the degenerate cases).
fn view_error(scene: &Scene, i: usize, message: String) -> NetError {
    NetError::Invalid(format!(
        "{} view {}: {message}",
        scene.files.root.display(),
        scene.files.views[i].id
    ))
}

fn io_err(e: IoError) -> NetError {
    NetError::Invalid(e.to_string())
}

/// The inputs of one reference view, ready for either depth method.
#[derive(Debug, Clone)]
pub struct PreparedView {
    /// View id (as in the scene's file names).
    pub id: usize,
    /// Reference first, at the input size; GT is empty (zeros).
    pub sample: Sample,
    /// Source view ids used, best first, with their pair scores.
    pub sources: Vec<(usize, f64)>,
}

/// The source views view index `i` of `scene` uses: the first `cfg.views − 1` of its pair.txt
/// entry that have files, best first, with their pair scores.
pub fn view_sources(
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
) -> Result<Vec<(usize, f64)>, NetError> {
    let view = &scene.files.views[i];
    let entry = scene
        .pairs
        .get(view.id)
        .ok_or_else(|| view_error(scene, i, "has no entry in pair.txt".into()))?;
    let mut sources: Vec<(usize, f64)> = Vec::new();
    for &(id, score) in &entry.sources {
        if sources.len() + 1 >= cfg.views {
            break;
        }
        if scene.view_index(id).is_some() {
            sources.push((id, score));
        }
    }
    if sources.is_empty() {
        return Err(view_error(
            scene,
            i,
            "has no source views in pair.txt: depth cannot be estimated from one view".into(),
        ));
    }
    Ok(sources)
}

/// The input geometry and depth hypotheses of view index `i` for an image of `size`.
fn view_plan(
    scene: &Scene,
    i: usize,
    size: (usize, usize),
    cfg: &PredictConfig,
) -> Result<(InputGeometry, DepthHypotheses), NetError> {
    let geometry = fit_input(size, (cfg.max_width, cfg.max_height))?;
    let range = cfg.range(&scene.cams[i].depth).map_err(|e| {
        view_error(
            scene,
            i,
            format!("{e} (from {})", scene.files.views[i].cam.display()),
        )
    })?;
    let hypotheses = DepthHypotheses::new(range, cfg.depth_num, cfg.depth_sampling, false)
        .map_err(|e| view_error(scene, i, e.to_string()))?;
    Ok((geometry, hypotheses))
}

/// The `cams/` file a prediction of view index `i` gets under `cfg` (its camera at the input
/// size and the swept range), from the image header alone: what lets a rerun tell whether an
/// earlier run's files are this run's.
pub fn expected_prediction_cam(
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
) -> Result<MvsCam, NetError> {
    let size = awmvs_io::image_dims(&scene.files.views[i].image).map_err(io_err)?;
    let (geometry, hypotheses) = view_plan(scene, i, size, cfg)?;
    let camera = scene.cams[i]
        .camera
        .resized(size, geometry.resized)
        .map_err(|e| NetError::Invalid(e.to_string()))?
        .cropped(geometry.crop_origin.0 as f64, geometry.crop_origin.1 as f64);
    Ok(prediction_cam(camera, &hypotheses))
}

/// A prediction's camera file: its camera and the swept range as a 4-value depth line.
pub fn prediction_cam(camera: Camera, hypotheses: &DepthHypotheses) -> MvsCam {
    let d = hypotheses.depths();
    let (lo, hi) = swept_range(hypotheses);
    MvsCam {
        camera,
        depth: DepthLine::Full {
            min: lo,
            interval: (hi - lo) / (d.len() - 1) as f64,
            num: d.len(),
            max: hi,
        },
    }
}

/// The nearest and farthest hypothesis depth.
fn swept_range(hypotheses: &DepthHypotheses) -> (f64, f64) {
    let d = hypotheses.depths();
    (d[0].min(d[d.len() - 1]), d[0].max(d[d.len() - 1]))
}

/// Whether every file of view `id` exists under `out` and its camera file is exactly `expected`
/// (the depth map is written last, so a killed run leaves no view that passes this half done).
pub fn prediction_is_complete(out: &PredictionFolder, id: usize, expected: &MvsCam) -> bool {
    out.view_files(id).iter().all(|p| p.is_file())
        && std::fs::read_to_string(out.cam(id)).is_ok_and(|t| t == awmvs_io::format_cam(expected))
}

/// Reads and prepares view index `i` of `scene`: sources from its pair entry, images fitted to
/// the input size, hypotheses from its depth range.
///
/// Sources whose images differ in size from the reference are resized to the reference's
/// input size with their own K adjusted, so scenes with mixed sizes work view by view.
pub fn prepare_input(
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
) -> Result<PreparedView, NetError> {
    let view = &scene.files.views[i];
    let sources = view_sources(scene, i, cfg)?;
    let ref_image = awmvs_io::read_rgb8(&view.image).map_err(io_err)?;
    let (geometry, hypotheses) = view_plan(scene, i, ref_image.dims(), cfg)?;
    let cam = &scene.cams[i];
    let (image, camera) = prepare_view(&ref_image, &cam.camera, &geometry)?;
    let mut images = vec![image];
    let mut cameras = vec![camera];
    for &(id, _) in &sources {
        let j = scene
            .view_index(id)
            .ok_or_else(|| view_error(scene, i, format!("source view {id} has no files")))?;
        let src = awmvs_io::read_rgb8(&scene.files.views[j].image).map_err(io_err)?;
        // Same input size as the reference, whatever the source's own size.
        let (iw, ih) = geometry.input;
        let g = InputGeometry {
            resized: (iw, ih),
            crop_origin: (0, 0),
            input: (iw, ih),
        };
        let (img, cam) = prepare_view(&src, &scene.cams[j].camera, &g)?;
        images.push(img);
        cameras.push(cam);
    }
    let (w, h) = geometry.input;
    Ok(PreparedView {
        id: view.id,
        sample: Sample {
            images,
            cameras,
            hypotheses,
            gt: DepthMap::filled(w, h, 0.0),
        },
        sources,
    })
}

/// Predicts the depth map of view index `i` of `scene` with the network.
pub fn predict_view(
    net: &AwmvsNet,
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
    device: &Device,
) -> Result<ViewPrediction, NetError> {
    predict_view_with(net, scene, i, cfg, device, None, |_, _| {})
}

/// [`predict_view`], calling `on_slice(done, D)` after each depth slice (for progress bars:
/// one view at 1600x1200 and D = 512 takes hours on a CPU), and taking the views' features from
/// `cache` where it has them (a scene's views recur as sources of many references; the numbers
/// are the same with or without it).
pub fn predict_view_with(
    net: &AwmvsNet,
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
    device: &Device,
    cache: Option<&mut FeatureCache>,
    on_slice: impl FnMut(usize, usize),
) -> Result<ViewPrediction, NetError> {
    let prepared = prepare_input(scene, i, cfg)?;
    let (w, h) = prepared.sample.gt.dims();
    let (batch, _) = collate(std::slice::from_ref(&prepared.sample), device)?;
    let streaming = match cache {
        Some(c) => net.streaming_cached(&batch, c)?,
        None => net.streaming(&batch)?,
    };
    let out = streaming.finish_with(on_slice)?;
    let to_grid = |t: burn::tensor::Tensor<3>| -> Result<Grid<f32>, NetError> {
        let v = t
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| NetError::Readback(format!("{e:?}")))?;
        Grid::from_vec(w, h, v).ok_or_else(|| NetError::Invalid("output size mismatch".into()))
    };
    let PreparedView {
        id,
        sample,
        sources,
    } = prepared;
    Ok(ViewPrediction {
        id,
        depth: to_grid(out.depth)?,
        confidence: to_grid(out.confidence)?,
        expectation: to_grid(out.expectation)?,
        image: sample
            .images
            .into_iter()
            .next()
            .ok_or_else(|| NetError::Invalid("no reference image".into()))?,
        camera: batch.cameras[0][0],
        hypotheses: sample.hypotheses,
        sources,
    })
}

/// The plane-sweep baseline's depth map of view index `i` (`cfg.plane_sweep` settings); the
/// confidence is the matching score (mean ZNCC at the chosen plane), the expectation the depth.
pub fn plane_sweep_view(
    scene: &Scene,
    i: usize,
    cfg: &PredictConfig,
) -> Result<ViewPrediction, NetError> {
    let prepared = prepare_input(scene, i, cfg)?;
    let PreparedView {
        id,
        sample,
        sources,
    } = prepared;
    let out = plane_sweep(
        &sample.images,
        &sample.cameras,
        &sample.hypotheses,
        &cfg.plane_sweep,
    )
    .map_err(|e| view_error(scene, i, e))?;
    Ok(ViewPrediction {
        id,
        expectation: out.depth.clone(),
        depth: out.depth,
        confidence: out.score,
        camera: sample.cameras[0],
        image: sample
            .images
            .into_iter()
            .next()
            .ok_or_else(|| NetError::Invalid("no reference image".into()))?,
        hypotheses: sample.hypotheses,
        sources,
    })
}

/// Writes one view's files (see the module doc); every file is written atomically, the depth
/// map last, so that a view with a depth map is complete ([`prediction_is_complete`]).
pub fn write_prediction(out: &PredictionFolder, p: &ViewPrediction) -> Result<(), IoError> {
    let id = p.id;
    awmvs_io::write_pfm(&out.confidence(id), &p.confidence)?;
    awmvs_io::write_cam(&out.cam(id), &prediction_cam(p.camera, &p.hypotheses))?;
    awmvs_io::write_png_rgb8(&out.image(id), &p.image)?;
    let (lo, hi) = swept_range(&p.hypotheses);
    awmvs_io::write_png_rgb8(
        &out.depth_preview(id),
        &colorize_depth(&p.depth, Some((lo as f32, hi as f32))),
    )?;
    awmvs_io::write_png_rgb8(&out.confidence_preview(id), &colorize_unit(&p.confidence))?;
    awmvs_io::write_pfm(&out.depth(id), &p.depth)?;
    Ok(())
}

/// Writes `out/pair.txt` listing, for every predicted view, the sources it used.
pub fn write_pairs(
    out: &PredictionFolder,
    predictions: &[(usize, Vec<(usize, f64)>)],
) -> Result<(), IoError> {
    let list = PairList {
        entries: predictions
            .iter()
            .map(|(id, sources)| PairEntry {
                ref_id: *id,
                sources: sources.clone(),
            })
            .collect(),
    };
    awmvs_io::write_pair(&out.pair(), &list)
}
