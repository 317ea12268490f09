//! Scene-level fusion: per-view filtering, mean (or visibility) fusion, back-projection with
//! colours, and the per-view report.

use crate::FusionError;
use crate::config::{DepthTolerance, PixelTolerance};
use crate::config::{FusionConfig, FusionMethod, MAX_SOURCES_LIMIT};
use crate::consistency::{DepthView, Sweep, check_consistency_with_sweep};
use crate::visibility::{PASSES, visibility_pass};
use awmvs_core::{Camera, DVec2, DepthMap, Grid, RgbImage};
use awmvs_io::PointCloud;
use rayon::prelude::*;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Mask bit: the pixel has a depth.
pub const MASK_VALID: u8 = 1;
/// Mask bit: the pixel passes the photometric (confidence) filter.
pub const MASK_PHOTO: u8 = 2;
/// Mask bit: the pixel passes the geometric filter.
pub const MASK_GEO: u8 = 4;
/// Mask bit: the pixel is fused (photometric and geometric).
pub const MASK_FINAL: u8 = 8;

/// Colour of points whose view has no image.
pub const NO_IMAGE_GREY: [u8; 3] = [128, 128, 128];

/// Name of the per-point scalar that holds how many views a point was fused from.
pub const NUM_VIEWS_PROPERTY: &str = "num_views";

/// One view as fusion needs it. Views may differ in size; everything of one view (camera,
/// depth, confidence) is at the resolution of its depth map.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionView {
    /// View id (the number in the file names and in `pair.txt`).
    pub id: usize,
    /// Camera of the depth map's resolution.
    pub camera: Camera,
    /// z-depth; 0 or non-finite means no depth.
    pub depth: DepthMap,
    /// Per-pixel confidence (the probability of the chosen depth), same size as `depth`;
    /// `None` skips the photometric filter for this view.
    pub confidence: Option<Grid<f32>>,
    /// Colours. A different size than `depth` is allowed (looked up by scaled coordinates,
    /// nearest pixel); `None` gives grey points.
    pub image: Option<RgbImage>,
    /// Candidate source view ids, best first (the `pair.txt` order).
    pub sources: Vec<usize>,
    /// Spacing of the depth hypotheses the depth map was swept over, scene units (the interval
    /// of its `cams/` depth line); what [`DepthTolerance::Spacing`] scales. `None`: unknown,
    /// the relative tolerance is used.
    ///
    /// [`DepthTolerance::Spacing`]: crate::DepthTolerance::Spacing
    pub depth_interval: Option<f64>,
    /// Number of hypotheses the depth map was swept over (its `cams/` depth line); what
    /// [`PixelTolerance::Spacing`] divides the width by. `None`: unknown, the fixed
    /// `reproj_px_per_level` is used.
    ///
    /// [`PixelTolerance::Spacing`]: crate::PixelTolerance::Spacing
    pub depth_planes: Option<usize>,
}

impl FusionView {
    fn depth_view(&self) -> DepthView<'_> {
        DepthView {
            camera: &self.camera,
            depth: &self.depth,
        }
    }

    fn color_at(&self, c: usize, r: usize) -> [u8; 3] {
        let Some(img) = &self.image else {
            return NO_IMAGE_GREY;
        };
        let (w, h) = self.depth.dims();
        let (iw, ih) = img.dims();
        if (iw, ih) == (w, h) {
            return *img.at(c, r);
        }
        if iw == 0 || ih == 0 {
            return NO_IMAGE_GREY;
        }
        // Pixel centres at integers: u' = (u + ½)·s − ½, rounded to the nearest pixel.
        let map = |u: usize, from: usize, to: usize| {
            let v = ((u as f64 + 0.5) * to as f64 / from as f64 - 0.5).round();
            (v.max(0.0) as usize).min(to - 1)
        };
        *img.at(map(c, w, iw), map(r, h, ih))
    }

    fn photo_ok(&self, c: usize, r: usize, threshold: f32) -> bool {
        self.confidence
            .as_ref()
            .is_none_or(|conf| *conf.at(c, r) >= threshold)
    }
}

/// What happened to one reference view.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ViewReport {
    pub id: usize,
    pub width: usize,
    pub height: usize,
    /// Source views used, best first.
    pub sources: Vec<usize>,
    /// Pixels with a depth.
    pub valid_px: usize,
    /// Pixels with a depth that pass the photometric filter.
    pub photo_px: usize,
    /// Pixels with a depth that pass the geometric filter.
    pub geo_px: usize,
    /// Pixels that pass both (fused).
    pub final_px: usize,
    /// Points emitted (`final_px` thinned by the stride).
    pub points: usize,
    /// Anything unusual about this view (no sources, no confidence, odd camera, …).
    pub notes: Vec<String>,
}

impl ViewReport {
    /// Fraction of the pixels with a depth that were fused.
    pub fn kept_fraction(&self) -> f64 {
        frac(self.final_px, self.valid_px)
    }
}

fn frac(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// The output of one reference view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFusion {
    pub report: ViewReport,
    /// Per pixel, the `MASK_*` bits.
    pub mask: Grid<u8>,
    pub points: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    /// Views each point was fused from (the reference plus its agreeing sources).
    pub num_views: Vec<f32>,
}

/// The fused scene.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionResult {
    /// Points of all views, view by view in input order, pixels in row-major order; colours
    /// when any view has an image; the scalar [`NUM_VIEWS_PROPERTY`].
    pub cloud: PointCloud,
    /// One report per input view, in input order.
    pub views: Vec<ViewReport>,
    /// One mask per input view (the `MASK_*` bits), in input order.
    pub masks: Vec<Grid<u8>>,
    /// Scene-level notes (e.g. no confidence maps).
    pub notes: Vec<String>,
}

impl FusionResult {
    /// A per-view table and totals, for printing.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:>8} {:>10} {:>8} {:>10} {:>7} {:>7} {:>7} {:>10}",
            "view", "size", "sources", "depth px", "photo", "geo", "final", "points"
        );
        let pct = |a, b| format!("{:.1}%", 100.0 * frac(a, b));
        let (mut valid, mut photo, mut geo, mut fin, mut pts) = (0, 0, 0, 0, 0);
        for v in &self.views {
            let _ = writeln!(
                s,
                "{:>8} {:>10} {:>8} {:>10} {:>7} {:>7} {:>7} {:>10}",
                v.id,
                format!("{}x{}", v.width, v.height),
                v.sources.len(),
                v.valid_px,
                pct(v.photo_px, v.valid_px),
                pct(v.geo_px, v.valid_px),
                pct(v.final_px, v.valid_px),
                v.points
            );
            valid += v.valid_px;
            photo += v.photo_px;
            geo += v.geo_px;
            fin += v.final_px;
            pts += v.points;
        }
        let _ = writeln!(
            s,
            "{:>8} {:>10} {:>8} {:>10} {:>7} {:>7} {:>7} {:>10}",
            "total",
            "",
            "",
            valid,
            pct(photo, valid),
            pct(geo, valid),
            pct(fin, valid),
            pts
        );
        for n in &self.notes {
            let _ = writeln!(s, "note: {n}");
        }
        for v in &self.views {
            for n in &v.notes {
                let _ = writeln!(s, "note: view {}: {n}", v.id);
            }
        }
        s
    }
}

/// How many progress steps [`fuse_scene`] reports for `num_views` views.
pub fn progress_steps(num_views: usize, cfg: &FusionConfig) -> usize {
    match cfg.method {
        FusionMethod::Dynamic => num_views,
        FusionMethod::Visibility => num_views * PASSES.len(),
    }
}

/// Emits the points of one view from a per-pixel decision.
struct Emitter<'a> {
    view: &'a FusionView,
    stride: usize,
    with_colors: bool,
    points: Vec<[f32; 3]>,
    colors: Vec<[u8; 3]>,
    num_views: Vec<f32>,
}

impl Emitter<'_> {
    fn push(&mut self, c: usize, r: usize, depth: f64, views: f32) {
        if !c.is_multiple_of(self.stride) || !r.is_multiple_of(self.stride) {
            return;
        }
        let p = self
            .view
            .camera
            .back_project(DVec2::new(c as f64, r as f64), depth);
        self.points.push(p.as_vec3().to_array());
        if self.with_colors {
            self.colors.push(self.view.color_at(c, r));
        }
        self.num_views.push(views);
    }
}

impl<'a> Emitter<'a> {
    fn new(view: &'a FusionView, stride: usize, with_colors: bool) -> Self {
        Self {
            view,
            stride,
            with_colors,
            points: Vec::new(),
            colors: Vec::new(),
            num_views: Vec::new(),
        }
    }

    fn append(&mut self, mut other: Self) {
        self.points.append(&mut other.points);
        self.colors.append(&mut other.colors);
        self.num_views.append(&mut other.num_views);
    }
}

/// Runs `decide(c, r) -> (mask bits, Some((depth, views)) for a point)` over every pixel,
/// rows in parallel, and collects the mask and the points in row-major order.
fn emit<'a>(
    view: &'a FusionView,
    stride: usize,
    with_colors: bool,
    decide: impl Fn(usize, usize) -> (u8, Option<(f64, f32)>) + Sync,
) -> (Vec<u8>, Emitter<'a>) {
    let (w, h) = view.depth.dims();
    let rows: Vec<(Vec<u8>, Emitter<'a>)> = (0..h)
        .into_par_iter()
        .map(|r| {
            let mut mask = vec![0u8; w];
            let mut e = Emitter::new(view, stride, with_colors);
            for (c, m) in mask.iter_mut().enumerate() {
                let (bits, point) = decide(c, r);
                *m = bits;
                if let Some((depth, views)) = point {
                    e.push(c, r, depth, views);
                }
            }
            (mask, e)
        })
        .collect();
    let mut mask = Vec::with_capacity(w * h);
    let mut all = Emitter::new(view, stride, with_colors);
    for (m, e) in rows {
        mask.extend_from_slice(&m);
        all.append(e);
    }
    (mask, all)
}

fn finish(
    view: &FusionView,
    sources: &[&FusionView],
    mask: Vec<u8>,
    e: Emitter<'_>,
    notes: Vec<String>,
) -> ViewFusion {
    let (w, h) = view.depth.dims();
    let count = |bit: u8| mask.iter().filter(|&&m| m & bit != 0).count();
    let report = ViewReport {
        id: view.id,
        width: w,
        height: h,
        sources: sources.iter().map(|s| s.id).collect(),
        valid_px: count(MASK_VALID),
        photo_px: count(MASK_PHOTO),
        geo_px: count(MASK_GEO),
        final_px: count(MASK_FINAL),
        points: e.points.len(),
        notes,
    };
    ViewFusion {
        report,
        mask: Grid::from_vec(w, h, mask).unwrap_or_else(|| Grid::filled(w, h, 0)),
        points: e.points,
        colors: e.colors,
        num_views: e.num_views,
    }
}

fn check_view(view: &FusionView) -> Result<(), FusionError> {
    let (w, h) = view.depth.dims();
    if let Some(conf) = &view.confidence
        && conf.dims() != (w, h)
    {
        return Err(FusionError::SizeMismatch {
            id: view.id,
            what: "the confidence map",
            found_w: conf.width(),
            found_h: conf.height(),
            w,
            h,
            path: None,
        });
    }
    Ok(())
}

/// Filters and fuses one reference view with the dynamic check (D²HC): photometric mask,
/// dynamic geometric mask against `sources`, mean of the consistent depths, back-projection.
/// `with_colors` adds a colour per point (grey without an image).
pub fn fuse_view(
    view: &FusionView,
    sources: &[&FusionView],
    cfg: &FusionConfig,
    with_colors: bool,
) -> Result<ViewFusion, FusionError> {
    check_view(view)?;
    if sources.len() > MAX_SOURCES_LIMIT {
        return Err(FusionError::TooManySources {
            id: Some(view.id),
            count: sources.len(),
            max: MAX_SOURCES_LIMIT,
        });
    }
    let src: Vec<DepthView<'_>> = sources.iter().map(|s| s.depth_view()).collect();
    let usable_interval = view.depth_interval.filter(|iv| iv.is_finite() && *iv > 0.0);
    let mut notes = Vec::new();
    if cfg.depth_tolerance == DepthTolerance::Spacing && usable_interval.is_none() {
        notes.push(format!(
            "no usable depth interval (its cam.txt depth line gives none): the relative depth tolerance rel_depth_per_level = {} is used instead of {} spacings",
            cfg.rel_depth_per_level, cfg.spacing_per_level
        ));
    }
    let planes = view.depth_planes.filter(|&n| n > 0);
    if cfg.pixel_tolerance == PixelTolerance::Spacing && planes.is_none() {
        notes.push(format!(
            "no plane count (its cam.txt depth line gives none): the fixed reproj_px_per_level = {} px is used",
            cfg.reproj_px_per_level
        ));
    }
    let sweep = Sweep {
        depth_interval: usable_interval,
        planes,
    };
    let cons = check_consistency_with_sweep(view.depth_view(), &src, cfg, sweep)?;
    let (mask, e) = emit(view, cfg.stride, with_colors, |c, r| {
        let d = *view.depth.at(c, r);
        if !DepthMap::is_valid_depth(d) {
            return (0, None);
        }
        let photo = view.photo_ok(c, r, cfg.conf_threshold);
        let geo = cons.passes(c, r);
        let m = MASK_VALID | if photo { MASK_PHOTO } else { 0 } | if geo { MASK_GEO } else { 0 };
        if photo && geo {
            let fused = cons.fused_depth(c, r, f64::from(d));
            let views = f32::from(cons.loosest_count(c, r)) + 1.0;
            (m | MASK_FINAL, Some((fused, views)))
        } else {
            (m, None)
        }
    });
    Ok(finish(view, sources, mask, e, notes))
}

/// Per view: the source views used, and notes about what was skipped.
type ResolvedSources<'a> = (Vec<Vec<&'a FusionView>>, Vec<Vec<String>>);

/// Resolves each view's sources (the first `max_sources` candidates that exist) and collects
/// notes about what was skipped.
fn resolve_sources<'a>(
    views: &'a [FusionView],
    cfg: &FusionConfig,
) -> Result<ResolvedSources<'a>, FusionError> {
    let mut index = HashMap::with_capacity(views.len());
    for (i, v) in views.iter().enumerate() {
        if index.insert(v.id, i).is_some() {
            return Err(FusionError::DuplicateView { id: v.id });
        }
    }
    let needed = cfg.min_sources_needed();
    let mut all = Vec::with_capacity(views.len());
    let mut notes = Vec::with_capacity(views.len());
    for v in views {
        let mut used = Vec::new();
        let mut missing = Vec::new();
        let mut n = Vec::new();
        for &s in &v.sources {
            if s == v.id {
                n.push("lists itself as a source; ignored".to_string());
                continue;
            }
            match index.get(&s) {
                Some(&i) if used.len() < cfg.max_sources => used.push(&views[i]),
                Some(_) => {}
                None => missing.push(s.to_string()),
            }
        }
        if !missing.is_empty() {
            n.push(format!(
                "source view(s) {} have no depth map; skipped",
                missing.join(", ")
            ));
        }
        if used.is_empty() {
            n.push(
                "has no source view, so none of its pixels can be checked: it contributes no points"
                    .into(),
            );
        } else if used.len() < needed {
            n.push(format!(
                "has only {} source view(s); a pixel needs at least {needed} agreeing sources, so it contributes no points",
                used.len()
            ));
        } else if cfg.method == FusionMethod::Dynamic
            && cfg.min_level_for(used.len()) < cfg.min_level
        {
            n.push(format!(
                "has only {} source view(s); its pixels are checked from level {} (min_level_per_view), each confirmed by all of them",
                used.len(),
                cfg.min_level_for(used.len())
            ));
        }
        let (w, h) = v.depth.dims();
        let k = v.camera.k();
        let (cx, cy) = (k.z_axis.x, k.z_axis.y);
        if !(0.0..=w as f64).contains(&cx) || !(0.0..=h as f64).contains(&cy) {
            n.push(format!(
                "its principal point ({cx:.1}, {cy:.1}) lies outside its {w}x{h} depth map: are its cameras those of the depth maps' resolution?"
            ));
        }
        if let Some(img) = &v.image
            && img.dims() != (w, h)
        {
            n.push(format!(
                "its image is {}x{} but its depth map is {w}x{h}: colours are looked up by scaled coordinates",
                img.width(),
                img.height()
            ));
        }
        all.push(used);
        notes.push(n);
    }
    if all.iter().all(|s| s.len() < needed) {
        return Err(FusionError::NoSources {
            needed,
            max_sources: cfg.max_sources,
        });
    }
    Ok((all, notes))
}

fn nothing_left(views: &[FusionView], reports: &[ViewReport], cfg: &FusionConfig) -> FusionError {
    let sum = |f: fn(&ViewReport) -> usize| reports.iter().map(f).sum::<usize>();
    let (valid, photo, geo) = (sum(|r| r.valid_px), sum(|r| r.photo_px), sum(|r| r.geo_px));
    let stats = format!(
        "{valid} pixels with a depth in {} views; photometric filter kept {photo}, geometric filter kept {geo}",
        views.len()
    );
    let hint = if valid == 0 {
        "the depth maps have no valid depth (all 0 or non-finite)".to_string()
    } else if photo == 0 {
        let max_conf = views
            .iter()
            .filter_map(|v| v.confidence.as_ref())
            .flat_map(|c| c.data().iter().copied())
            .filter(|c| c.is_finite())
            .fold(f32::NEG_INFINITY, f32::max);
        format!(
            "no confidence reaches conf_threshold {} (the highest is {max_conf}): lower conf_threshold",
            cfg.conf_threshold
        )
    } else if geo == 0 {
        "no pixel is consistent across views: check that the cameras (cams/) are those of the depth maps' resolution and that pair.txt lists overlapping views".to_string()
    } else {
        "the photometric and geometric masks do not overlap (or the stride skipped every kept pixel)".to_string()
    };
    FusionError::NothingLeft(format!("{stats}; {hint}"))
}

/// Fuses a scene: filters every view against its sources and merges the consistent depths
/// into one cloud. Views run in parallel; the output order is the input order, so the result
/// is the same for any thread count. `progress` receives the number of steps done (out of
/// [`progress_steps`]).
///
/// Errors: fewer than two views, duplicate ids, a confidence map of the wrong size, no view
/// with enough sources, or no point left (with the per-stage counts and a hint).
pub fn fuse_scene(
    views: &[FusionView],
    cfg: &FusionConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<FusionResult, FusionError> {
    cfg.validate()?;
    if views.len() < 2 {
        return Err(FusionError::TooFewViews {
            found: views.len(),
            dir: None,
        });
    }
    views.iter().try_for_each(check_view)?;
    let (sources, mut view_notes) = resolve_sources(views, cfg)?;
    let with_colors = views.iter().any(|v| v.image.is_some());
    let mut notes = Vec::new();
    if views.iter().all(|v| v.confidence.is_none()) {
        notes.push("no confidence maps: the photometric filter was skipped".to_string());
    } else if let Some(v) = views.iter().find(|v| v.confidence.is_none()) {
        notes.push(format!(
            "view {} (and maybe others) has no confidence map: its photometric filter was skipped",
            v.id
        ));
    }
    let done = AtomicUsize::new(0);
    let step = || progress(done.fetch_add(1, Ordering::Relaxed) + 1);
    let fused: Vec<ViewFusion> = match cfg.method {
        FusionMethod::Dynamic => views
            .par_iter()
            .zip(&sources)
            .map(|(v, s)| {
                let out = fuse_view(v, s, cfg, with_colors);
                step();
                out
            })
            .collect::<Result<_, _>>()?,
        FusionMethod::Visibility => fuse_visibility(views, &sources, cfg, with_colors, &step),
    };
    let mut cloud = PointCloud::default();
    let mut colors = Vec::new();
    let mut num_views = Vec::new();
    let mut reports = Vec::with_capacity(views.len());
    let mut masks = Vec::with_capacity(views.len());
    for (mut f, n) in fused.into_iter().zip(view_notes.iter_mut()) {
        cloud.positions.append(&mut f.points);
        colors.append(&mut f.colors);
        num_views.append(&mut f.num_views);
        f.report.notes.splice(0..0, std::mem::take(n));
        reports.push(f.report);
        masks.push(f.mask);
    }
    if cloud.positions.is_empty() {
        return Err(nothing_left(views, &reports, cfg));
    }
    if with_colors {
        cloud.colors = Some(colors);
    }
    cloud
        .scalars
        .push((NUM_VIEWS_PROPERTY.to_string(), num_views));
    Ok(FusionResult {
        cloud,
        views: reports,
        masks,
        notes,
    })
}

/// The visibility method (see [`crate::visibility`]): photometric filter, three passes over
/// all views, then emission from the last pass.
fn fuse_visibility(
    views: &[FusionView],
    sources: &[Vec<&FusionView>],
    cfg: &FusionConfig,
    with_colors: bool,
    step: &(dyn Fn() + Sync),
) -> Vec<ViewFusion> {
    let index: HashMap<usize, usize> = views.iter().enumerate().map(|(i, v)| (v.id, i)).collect();
    let src_idx: Vec<Vec<usize>> = sources
        .iter()
        .map(|s| s.iter().filter_map(|v| index.get(&v.id).copied()).collect())
        .collect();
    let photo: Vec<DepthMap> = views
        .par_iter()
        .map(|v| {
            let (w, h) = v.depth.dims();
            Grid::from_fn(w, h, |c, r| {
                let d = *v.depth.at(c, r);
                if DepthMap::is_valid_depth(d) && v.photo_ok(c, r, cfg.conf_threshold) {
                    d
                } else {
                    0.0
                }
            })
        })
        .collect();
    let mut current = photo.clone();
    let mut agreeing: Vec<Grid<u8>> = Vec::new();
    for update in PASSES {
        let out: Vec<_> = views
            .par_iter()
            .enumerate()
            .map(|(i, v)| {
                let reference = DepthView {
                    camera: &v.camera,
                    depth: &current[i],
                };
                let src: Vec<DepthView<'_>> = src_idx[i]
                    .iter()
                    .map(|&j| DepthView {
                        camera: &views[j].camera,
                        depth: &current[j],
                    })
                    .collect();
                let o = visibility_pass(reference, &src, &cfg.visibility, update);
                step();
                o
            })
            .collect();
        let (d, a): (Vec<_>, Vec<_>) = out.into_iter().map(|o| (o.depth, o.agreeing)).unzip();
        current = d;
        agreeing = a;
    }
    views
        .par_iter()
        .enumerate()
        .map(|(i, v)| {
            let (mask, e) = emit(v, cfg.stride, with_colors, |c, r| {
                if !DepthMap::is_valid_depth(*v.depth.at(c, r)) {
                    return (0, None);
                }
                let mut m = MASK_VALID;
                if DepthMap::is_valid_depth(*photo[i].at(c, r)) {
                    m |= MASK_PHOTO;
                }
                let d = *current[i].at(c, r);
                if DepthMap::is_valid_depth(d) {
                    let n = agreeing.get(i).map_or(0.0, |a| f32::from(*a.at(c, r)));
                    (m | MASK_GEO | MASK_FINAL, Some((f64::from(d), n + 1.0)))
                } else {
                    (m, None)
                }
            });
            finish(v, &sources[i], mask, e, Vec::new())
        })
        .collect()
}
