//! Depth-map metrics against a scene's ground-truth depth maps (mvs-notes §4.4).
//!
//! Predictions are matched to views by id: `PRED_DIR/NNNNNNNN.pfm` (any number of digits),
//! or, when PRED_DIR itself holds none, `PRED_DIR/depth/NNNNNNNN.pfm` (`awmvs predict`'s output)
//! or `PRED_DIR/depth_est/NNNNNNNN.pfm` (the MVSNet output layout). Every GT pixel with a valid depth (finite, > 0) counts: a pixel whose prediction is
//! invalid, or whose view has no prediction file at all, is a miss in every threshold share
//! and lowers coverage, so a method cannot improve its numbers by predicting less. Errors
//! (mean, median) are over the covered pixels only, which is why coverage is reported beside
//! them.
//!
//! A prediction of the GT's size and camera is compared pixel by pixel. A prediction at another
//! resolution or crop (`awmvs predict --max-width`, MVSNet's ×4 maps) is scored on its own
//! pixels: its camera (`cams/%08d_cam.txt` beside its depth folder, as `awmvs predict` and MVSNet
//! write them) must have the scene camera's pose, and each pixel centre `(u, v)` maps to the GT
//! pixel `K_gt · K_pred⁻¹ · (u, v, 1)` (for a ×4 map, `(4u + 1.5, 4v + 1.5)`), where the GT is
//! sampled bilinearly; where the GT pixels around it are a depth edge or a hole
//! ([`DepthEvalConfig::resample_edge_rel`]) the pixel is not counted. The prediction is never
//! resampled: interpolating a prediction would invent depths across its own edges. GT pixels
//! outside the prediction's crop are not counted either.

use crate::histogram::Histogram;
use crate::points::median;
use crate::{DepthEvalConfig, EvalError};
use awmvs_core::{Camera, DMat3, DVec3, DepthMap};
use awmvs_io::{CamFormat, DepthLine, Scene, read_cam, read_depth_pfm};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The share of GT-valid pixels within one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThresholdShare {
    /// Scene units for absolute thresholds, depth intervals for interval multiples.
    pub threshold: f64,
    /// In 0..=1; misses (no valid prediction) count in the denominator.
    pub share: f64,
}

/// Metrics over a set of pixels (one view, or all views pooled).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthStats {
    /// GT pixels with a valid depth.
    pub gt_valid: usize,
    /// Of those, pixels with a valid prediction.
    pub covered: usize,
    /// `covered / gt_valid` (0 when there are no GT-valid pixels).
    pub coverage: f64,
    /// Mean |pred − GT| over covered pixels (scene units); `None` when nothing is covered.
    pub mean_abs_error: Option<f64>,
    pub median_abs_error: Option<f64>,
    /// Mean |pred − GT| / depth interval (MVSNet's validation MAE).
    pub mean_abs_error_intervals: Option<f64>,
    /// `|err| ≤ t`, t in scene units, one per `abs_thresholds`.
    pub abs_thresholds: Vec<ThresholdShare>,
    /// `|err| ≤ k·interval`, one per `interval_multiples`.
    pub interval_thresholds: Vec<ThresholdShare>,
}

/// One view's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewDepthReport {
    pub view: usize,
    /// The prediction file; `None` when the view has none (every GT pixel is a miss).
    pub prediction: Option<PathBuf>,
    pub ground_truth: PathBuf,
    /// The grid scored: the GT's, or the prediction's when it was mapped onto the GT.
    pub width: usize,
    pub height: usize,
    /// Whether the GT was sampled at the prediction's pixels (another size or crop).
    pub resampled_gt: bool,
    /// From the view's cam.txt (scene units): `(max − min)/(num − 1)` for a 4-value line,
    /// the interval of a 2-value MVSNet line, `(max − min)/(depth_num − 1)` for min/max.
    pub depth_interval: f64,
    #[serde(flatten)]
    pub stats: DepthStats,
}

/// The result of [`eval_depth`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthReport {
    /// Views with a GT depth map, in id order.
    pub views: Vec<ViewDepthReport>,
    /// All evaluated pixels pooled (each pixel weighs the same, whatever its view).
    pub overall: DepthStats,
    /// Views without a prediction file.
    pub missing_predictions: Vec<usize>,
    /// Prediction files whose id is not a view with GT depth (ignored).
    pub unmatched_predictions: Vec<PathBuf>,
    /// Views skipped because they have no GT depth file.
    pub views_without_gt: Vec<usize>,
    /// Absolute errors of all covered pixels.
    pub histogram: Histogram,
    pub config: DepthEvalConfig,
}

/// Prediction files by view id: `NNNN.pfm` in `dir`, else in `dir/depth` (awmvs predict), else
/// in `dir/depth_est` (MVSNet).
pub fn prediction_files(dir: &Path) -> Result<BTreeMap<usize, PathBuf>, EvalError> {
    if !dir.is_dir() {
        return Err(awmvs_io::IoError::invalid(
            dir,
            "expected a directory of predicted depth maps, found none",
        )
        .into());
    }
    for sub in [dir.to_path_buf(), dir.join("depth"), dir.join("depth_est")] {
        if sub.is_dir() {
            let found = numbered_pfms(&sub)?;
            if !found.is_empty() {
                return Ok(found);
            }
        }
    }
    Err(awmvs_io::IoError::invalid(
        dir,
        "expected predicted depth maps named NNNNNNNN.pfm (the view id) here, in depth/ or in depth_est/, found none",
    )
    .into())
}

fn numbered_pfms(dir: &Path) -> Result<BTreeMap<usize, PathBuf>, EvalError> {
    let mut out = BTreeMap::new();
    for (id, path) in awmvs_io::numbered_files(dir, ".pfm")? {
        let Some(id) = id else {
            continue;
        };
        if let Some(other) = out.insert(id, path.clone()) {
            return Err(awmvs_io::IoError::invalid(
                &path,
                format!(
                    "view {id} has two prediction files (also {})",
                    other.display()
                ),
            )
            .into());
        }
    }
    Ok(out)
}

/// The depth interval of a cam.txt depth line (see [`ViewDepthReport::depth_interval`]).
pub fn depth_interval(line: &DepthLine, depth_num: usize) -> f64 {
    match *line {
        DepthLine::Full {
            min,
            max,
            num,
            interval,
        } => {
            if num > 1 {
                (max - min) / (num - 1) as f64
            } else {
                interval
            }
        }
        DepthLine::MinInterval { interval, .. } => interval,
        DepthLine::MinMax { min, max } => (max - min) / (depth_num.max(2) - 1) as f64,
    }
}

/// Per-view accumulation before the pooled summary.
struct ViewPass {
    report: ViewDepthReport,
    /// |err| of covered pixels (f32 halves the memory of a pooled median over many views).
    errors: Vec<f32>,
    sum_err: f64,
    sum_err_intervals: f64,
    abs_hits: Vec<usize>,
    interval_hits: Vec<usize>,
}

fn shares(hits: &[usize], thresholds: &[f64], total: usize) -> Vec<ThresholdShare> {
    thresholds
        .iter()
        .zip(hits)
        .map(|(&threshold, &h)| ThresholdShare {
            threshold,
            share: if total == 0 {
                0.0
            } else {
                h as f64 / total as f64
            },
        })
        .collect()
}

/// The camera of a prediction file `DIR/NNNNNNNN.pfm`: `DIR/cams/NNNNNNNN_cam.txt`, else
/// `DIR/../cams/NNNNNNNN_cam.txt` (awmvs predict's and MVSNet's layouts), if one exists.
pub fn prediction_camera_file(pred: &Path, id: usize) -> Option<PathBuf> {
    let dir = pred.parent()?;
    let name = format!("{id:08}_cam.txt");
    [Some(dir.join("cams")), dir.parent().map(|p| p.join("cams"))]
        .into_iter()
        .flatten()
        .map(|d| d.join(&name))
        .find(|p| p.is_file())
}

/// One view's GT with its camera, and where the scene camera came from.
struct GtView<'a> {
    path: &'a Path,
    camera: &'a Camera,
    cam_file: &'a Path,
}

/// The GT depth at continuous GT pixel `(x, y)`: bilinear, or `None` at a hole, outside the map
/// or where the neighbours that carry weight differ by more than `edge_rel` of the smallest.
fn sample_gt(gt: &DepthMap, x: f64, y: f64, edge_rel: f64) -> Option<f64> {
    if !(x.is_finite() && y.is_finite()) || x < 0.0 || y < 0.0 {
        return None;
    }
    let (c0, r0) = (x.floor() as usize, y.floor() as usize);
    let (fu, fv) = (x - c0 as f64, y - r0 as f64);
    let (mut acc, mut lo, mut hi) = (0.0, f64::INFINITY, 0.0f64);
    for (dc, dr, w) in [
        (0, 0, (1.0 - fu) * (1.0 - fv)),
        (1, 0, fu * (1.0 - fv)),
        (0, 1, (1.0 - fu) * fv),
        (1, 1, fu * fv),
    ] {
        if w == 0.0 {
            continue;
        }
        let d = *gt.get(c0 + dc, r0 + dr)?;
        if !DepthMap::is_valid_depth(d) {
            return None;
        }
        let d = f64::from(d);
        acc += w * d;
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (hi - lo <= edge_rel * lo).then_some(acc)
}

/// Relative agreement under which two cameras' entries (K, R, t) count as the same: what a
/// cam.txt round trip keeps, far below any real change of camera.
const CAMERA_REL_TOL: f64 = 1e-6;

/// Whether two cameras' entries agree within [`CAMERA_REL_TOL`] (relative, absolute below 1).
fn close(a: &[f64], b: &[f64]) -> bool {
    a.iter()
        .zip(b)
        .all(|(x, y)| (x - y).abs() <= CAMERA_REL_TOL * y.abs().max(1.0))
}

/// The depths to score on one grid.
struct Paired {
    /// `(GT depth, prediction if valid)` for every pixel where the GT is defined.
    pairs: Vec<(f32, Option<f32>)>,
    /// The grid's size.
    dims: (usize, usize),
    /// Whether the GT was sampled at the prediction's pixels.
    resampled: bool,
}

/// The depths to score: pixel by pixel when the prediction has the GT's size and no camera
/// that says otherwise, else the GT sampled at each predicted pixel (module docs).
fn paired_depths(
    id: usize,
    gt_view: &GtView,
    gt: &DepthMap,
    pred: Option<(&Path, DepthMap)>,
    cfg: &DepthEvalConfig,
) -> Result<Paired, EvalError> {
    let Some((pred_path, pred)) = pred else {
        let pairs = gt.data().iter().map(|&g| (g, None)).collect();
        return Ok(Paired {
            pairs,
            dims: gt.dims(),
            resampled: false,
        });
    };
    let valid = |p: f32| DepthMap::is_valid_depth(p).then_some(p);
    let cam_file = prediction_camera_file(pred_path, id);
    let pred_cam = match &cam_file {
        Some(f) => Some(read_cam(f, CamFormat::Mvsnet)?.camera),
        None => None,
    };
    let same_k = |c: &Camera| close(&c.k().to_cols_array(), &gt_view.camera.k().to_cols_array());
    let direct = pred.dims() == gt.dims() && pred_cam.as_ref().is_none_or(same_k);
    if direct {
        let pairs = gt
            .data()
            .iter()
            .zip(pred.data())
            .map(|(&g, &p)| (g, valid(p)))
            .collect();
        return Ok(Paired {
            pairs,
            dims: gt.dims(),
            resampled: false,
        });
    }
    let (Some(pred_cam), Some(cam_file)) = (pred_cam, cam_file) else {
        return Err(EvalError::SizeMismatch {
            view: id,
            pred: pred_path.to_path_buf(),
            gt: gt_view.path.to_path_buf(),
            pred_size: pred.dims(),
            gt_size: gt.dims(),
        });
    };
    if !close(
        &pred_cam.rotation().to_cols_array(),
        &gt_view.camera.rotation().to_cols_array(),
    ) || !close(
        &pred_cam.translation().to_array(),
        &gt_view.camera.translation().to_array(),
    ) {
        return Err(EvalError::PoseMismatch {
            view: id,
            pred_cam: cam_file,
            scene_cam: gt_view.cam_file.to_path_buf(),
        });
    }
    let gt_from_pred: DMat3 = gt_view.camera.k() * pred_cam.k_inv();
    let (w, h) = pred.dims();
    let mut pairs = Vec::with_capacity(w * h);
    for r in 0..h {
        for (c, &p) in pred.row(r).iter().enumerate() {
            let g = gt_from_pred * DVec3::new(c as f64, r as f64, 1.0);
            if let Some(d) = sample_gt(gt, g.x / g.z, g.y / g.z, cfg.resample_edge_rel) {
                pairs.push((d as f32, valid(p)));
            }
        }
    }
    Ok(Paired {
        pairs,
        dims: (w, h),
        resampled: true,
    })
}

fn eval_view(
    id: usize,
    gt_view: &GtView,
    pred_path: Option<&Path>,
    interval: f64,
    cfg: &DepthEvalConfig,
) -> Result<ViewPass, EvalError> {
    let gt_path = gt_view.path;
    let gt = read_depth_pfm(gt_path)?;
    let pred = match pred_path {
        Some(p) => Some((p, read_depth_pfm(p)?)),
        None => None,
    };
    let Paired {
        pairs,
        dims: (width, height),
        resampled: resampled_gt,
    } = paired_depths(id, gt_view, &gt, pred, cfg)?;
    let mut gt_valid = 0usize;
    let mut errors = Vec::new();
    let mut sum_err = 0.0f64;
    let mut abs_hits = vec![0usize; cfg.abs_thresholds.len()];
    let mut interval_hits = vec![0usize; cfg.interval_multiples.len()];
    let interval_limits: Vec<f64> = cfg
        .interval_multiples
        .iter()
        .map(|k| k * interval)
        .collect();
    for &(g, p) in &pairs {
        if !DepthMap::is_valid_depth(g) {
            continue;
        }
        gt_valid += 1;
        let Some(p) = p else {
            continue;
        };
        let e = (f64::from(p) - f64::from(g)).abs();
        sum_err += e;
        errors.push(e as f32);
        for (h, &t) in abs_hits.iter_mut().zip(&cfg.abs_thresholds) {
            *h += usize::from(e <= t);
        }
        for (h, &t) in interval_hits.iter_mut().zip(&interval_limits) {
            *h += usize::from(e <= t);
        }
    }
    let covered = errors.len();
    let mean = (covered > 0).then(|| sum_err / covered as f64);
    let mut tmp: Vec<f64> = errors.iter().map(|&e| f64::from(e)).collect();
    let stats = DepthStats {
        gt_valid,
        covered,
        coverage: if gt_valid == 0 {
            0.0
        } else {
            covered as f64 / gt_valid as f64
        },
        mean_abs_error: mean,
        median_abs_error: median(&mut tmp),
        mean_abs_error_intervals: mean.map(|m| m / interval),
        abs_thresholds: shares(&abs_hits, &cfg.abs_thresholds, gt_valid),
        interval_thresholds: shares(&interval_hits, &cfg.interval_multiples, gt_valid),
    };
    Ok(ViewPass {
        report: ViewDepthReport {
            view: id,
            prediction: pred_path.map(Path::to_path_buf),
            ground_truth: gt_path.to_path_buf(),
            width,
            height,
            resampled_gt,
            depth_interval: interval,
            stats,
        },
        errors,
        sum_err,
        sum_err_intervals: sum_err / interval,
        abs_hits,
        interval_hits,
    })
}

/// Evaluates the predicted depth maps in `pred_dir` against the GT depth maps of `scene`
/// (see the module docs for matching, misses and sizes). Views are read in parallel; pooled
/// sums run in view order, so the report is deterministic.
pub fn eval_depth(
    pred_dir: &Path,
    scene: &Scene,
    cfg: &DepthEvalConfig,
) -> Result<DepthReport, EvalError> {
    cfg.validate()?;
    let preds = prediction_files(pred_dir)?;
    let mut jobs = Vec::new();
    let mut views_without_gt = Vec::new();
    for (i, v) in scene.files.views.iter().enumerate() {
        match v.depth.as_ref().filter(|p| p.is_file()) {
            Some(gt) => {
                let cam = &scene.cams[i];
                let interval = depth_interval(&cam.depth, cfg.depth_num);
                if !(interval.is_finite() && interval > 0.0) {
                    return Err(awmvs_io::IoError::invalid(
                        &v.cam,
                        format!(
                            "expected a positive depth interval for view {}, found {interval}",
                            v.id
                        ),
                    )
                    .into());
                }
                jobs.push((i, gt.clone(), preds.get(&v.id).cloned(), interval));
            }
            None => views_without_gt.push(v.id),
        }
    }
    if jobs.is_empty() {
        return Err(EvalError::Empty(format!(
            "the scene at {} has no ground-truth depth maps",
            scene.files.root.display()
        )));
    }
    let passes = jobs
        .par_iter()
        .map(|(i, gt, pred, interval)| {
            let gt_view = GtView {
                path: gt,
                camera: &scene.cams[*i].camera,
                cam_file: &scene.files.views[*i].cam,
            };
            eval_view(
                scene.files.views[*i].id,
                &gt_view,
                pred.as_deref(),
                *interval,
                cfg,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;

    let with_gt: std::collections::BTreeSet<usize> =
        jobs.iter().map(|j| scene.files.views[j.0].id).collect();
    let unmatched_predictions = preds
        .iter()
        .filter(|(id, _)| !with_gt.contains(id))
        .map(|(_, p)| p.clone())
        .collect();
    let missing_predictions = jobs
        .iter()
        .filter(|j| j.2.is_none())
        .map(|j| scene.files.views[j.0].id)
        .collect();

    let gt_valid: usize = passes.iter().map(|p| p.report.stats.gt_valid).sum();
    let covered: usize = passes.iter().map(|p| p.errors.len()).sum();
    let sum_err: f64 = passes.iter().map(|p| p.sum_err).sum();
    let sum_int: f64 = passes.iter().map(|p| p.sum_err_intervals).sum();
    let add = |f: fn(&ViewPass) -> &Vec<usize>, n: usize| -> Vec<usize> {
        (0..n)
            .map(|k| passes.iter().map(|p| f(p)[k]).sum())
            .collect()
    };
    let abs_hits = add(|p| &p.abs_hits, cfg.abs_thresholds.len());
    let int_hits = add(|p| &p.interval_hits, cfg.interval_multiples.len());
    let mut histogram = Histogram::new(
        "absolute depth error (scene units)",
        cfg.histogram_upper(),
        cfg.histogram_bins,
        cfg.abs_thresholds.clone(),
    );
    let mut all: Vec<f64> = Vec::with_capacity(covered);
    for p in &passes {
        for &e in &p.errors {
            histogram.add(f64::from(e));
            all.push(f64::from(e));
        }
    }
    let mean = (covered > 0).then(|| sum_err / covered as f64);
    let overall = DepthStats {
        gt_valid,
        covered,
        coverage: if gt_valid == 0 {
            0.0
        } else {
            covered as f64 / gt_valid as f64
        },
        mean_abs_error: mean,
        median_abs_error: median(&mut all),
        mean_abs_error_intervals: (covered > 0).then(|| sum_int / covered as f64),
        abs_thresholds: shares(&abs_hits, &cfg.abs_thresholds, gt_valid),
        interval_thresholds: shares(&int_hits, &cfg.interval_multiples, gt_valid),
    };
    Ok(DepthReport {
        views: passes.into_iter().map(|p| p.report).collect(),
        overall,
        missing_predictions,
        unmatched_predictions,
        views_without_gt,
        histogram,
        config: cfg.clone(),
    })
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.4}"))
}

fn stats_row(label: &str, s: &DepthStats, interval: Option<f64>) -> String {
    let mut row = format!(
        "{label:>8} {:>9.2}% {:>10} {:>10} {:>9}",
        100.0 * s.coverage,
        opt(s.mean_abs_error),
        opt(s.median_abs_error),
        interval.map_or_else(|| "-".into(), |i| format!("{i:.4}")),
    );
    for t in s.abs_thresholds.iter().chain(&s.interval_thresholds) {
        let _ = write!(row, " {:>7.2}%", 100.0 * t.share);
    }
    row
}

impl DepthReport {
    /// A plain-text table: one row per view and an `all` row (shares in percent).
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:>8} {:>10} {:>10} {:>10} {:>9}",
            "view", "coverage", "mean|e|", "median|e|", "interval"
        );
        for t in &self.config.abs_thresholds {
            let _ = write!(out, " {:>8}", format!("<={t}"));
        }
        for k in &self.config.interval_multiples {
            let _ = write!(out, " {:>8}", format!("<={k}int"));
        }
        out.push('\n');
        for v in &self.views {
            let label = if v.prediction.is_some() {
                v.view.to_string()
            } else {
                format!("{}*", v.view)
            };
            out.push_str(&stats_row(&label, &v.stats, Some(v.depth_interval)));
            out.push('\n');
        }
        out.push_str(&stats_row("all", &self.overall, None));
        out.push('\n');
        if !self.missing_predictions.is_empty() {
            let _ = writeln!(
                out,
                "* no prediction file: views {:?} (every GT pixel counted as a miss)",
                self.missing_predictions
            );
        }
        let resampled: Vec<usize> = self
            .views
            .iter()
            .filter(|v| v.resampled_gt)
            .map(|v| v.view)
            .collect();
        if !resampled.is_empty() {
            let _ = writeln!(
                out,
                "scored on the prediction's pixels, GT sampled through the two cameras: views {resampled:?}"
            );
        }
        if !self.views_without_gt.is_empty() {
            let _ = writeln!(
                out,
                "skipped (no GT depth): views {:?}",
                self.views_without_gt
            );
        }
        if !self.unmatched_predictions.is_empty() {
            let _ = writeln!(
                out,
                "ignored {} prediction files without a GT view (first: {})",
                self.unmatched_predictions.len(),
                self.unmatched_predictions[0].display()
            );
        }
        let h = &self.histogram;
        let _ = writeln!(
            out,
            "histogram: {} bins of {:.4} over [0, {}), {} above; red lines at {:?}",
            h.counts.len(),
            h.bin_width,
            h.upper,
            h.overflow,
            h.marks
        );
        out
    }
}
