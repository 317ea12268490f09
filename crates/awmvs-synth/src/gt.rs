//! Ground truth derived from the rendered depth maps: depth ranges, surface samples with
//! their visibility (for view selection) and the GT point cloud.

use crate::SynthError;
use crate::config::SynthConfig;
use awmvs_core::view_selection::select_sources;
use awmvs_core::{Camera, DVec2, DVec3, DepthMap, DepthRange, RgbImage};
use rayon::prelude::*;

/// `[min·(1 − margin), max·(1 + margin)]` over the valid GT depths of a view.
pub fn depth_range(depth: &DepthMap, margin: f64, view: usize) -> Result<DepthRange, SynthError> {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &d in depth.data() {
        if DepthMap::is_valid_depth(d) {
            lo = lo.min(f64::from(d));
            hi = hi.max(f64::from(d));
        }
    }
    if !(lo.is_finite() && hi > 0.0) {
        return Err(SynthError::NoDepth { view });
    }
    // A flat view of one plane could have lo == hi; the margin still separates them.
    let range = DepthRange::new(lo * (1.0 - margin), hi * (1.0 + margin).max(1.0 + 1e-6))?;
    Ok(range)
}

/// Whether view `cam` with GT `depth` sees world point `p` unoccluded: its GT depth at the
/// projection matches the point's z within `tol` (relative). Bilinear where all four
/// neighbours have depth, else the nearest pixel (so points next to holes are not lost).
pub fn sees(cam: &Camera, depth: &DepthMap, p: DVec3, tol: f64) -> bool {
    let Some((px, z)) = cam.project(p) else {
        return false;
    };
    let (c, r) = (px.x.round(), px.y.round());
    if c < 0.0 || r < 0.0 {
        return false;
    }
    match depth.get(c as usize, r as usize) {
        Some(&d) if DepthMap::is_valid_depth(d) => {
            let dz = depth.sample_bilinear(px.x, px.y).unwrap_or(f64::from(d));
            (dz - z).abs() <= tol * z
        }
        _ => false,
    }
}

/// Surface samples on a pixel grid of every view (every `stride`-th pixel, offset to the cell
/// centre), with the sorted ids of the samples each view sees.
pub fn visible_samples(
    cameras: &[Camera],
    depths: &[DepthMap],
    stride: usize,
    tol: f64,
) -> (Vec<DVec3>, Vec<Vec<u32>>) {
    let per_view: Vec<Vec<(DVec3, Vec<bool>)>> = (0..cameras.len())
        .into_par_iter()
        .map(|v| {
            let (w, h) = depths[v].dims();
            let mut out = Vec::new();
            for r in (stride / 2..h).step_by(stride) {
                for c in (stride / 2..w).step_by(stride) {
                    let d = *depths[v].at(c, r);
                    if !DepthMap::is_valid_depth(d) {
                        continue;
                    }
                    let p = cameras[v].back_project(DVec2::new(c as f64, r as f64), f64::from(d));
                    let seen = (0..cameras.len())
                        .map(|o| o == v || sees(&cameras[o], &depths[o], p, tol))
                        .collect();
                    out.push((p, seen));
                }
            }
            out
        })
        .collect();
    let mut points = Vec::new();
    let mut visible = vec![Vec::new(); cameras.len()];
    // Ids grow in view-then-pixel order, so every list is sorted as it is built.
    for samples in per_view {
        for (p, seen) in samples {
            let id = points.len() as u32;
            points.push(p);
            for (o, s) in seen.into_iter().enumerate() {
                if s {
                    visible[o].push(id);
                }
            }
        }
    }
    (points, visible)
}

/// Source views per reference view from the pair score over visible surface samples.
pub fn pairs(cameras: &[Camera], depths: &[DepthMap], cfg: &SynthConfig) -> Vec<Vec<(usize, f64)>> {
    let (points, visible) = visible_samples(
        cameras,
        depths,
        cfg.pair_point_stride,
        cfg.visibility_tolerance,
    );
    let centers: Vec<DVec3> = cameras.iter().map(Camera::center).collect();
    select_sources(&centers, &visible, &points, &cfg.view_selection)
}

/// The GT point cloud: back-projected GT depth of every `stride`-th pixel of each view, kept
/// only if no earlier view already sees that point (so overlapping views do not stack
/// duplicates), with the colour of the view's image.
pub fn gt_cloud(
    cameras: &[Camera],
    depths: &[DepthMap],
    images: &[RgbImage],
    stride: usize,
    tol: f64,
) -> (Vec<[f32; 3]>, Vec<[u8; 3]>) {
    let per_view: Vec<Vec<([f32; 3], [u8; 3])>> = (0..cameras.len())
        .into_par_iter()
        .map(|v| {
            let (w, h) = depths[v].dims();
            let mut out = Vec::new();
            for r in (stride / 2..h).step_by(stride) {
                for c in (stride / 2..w).step_by(stride) {
                    let d = *depths[v].at(c, r);
                    if !DepthMap::is_valid_depth(d) {
                        continue;
                    }
                    let p = cameras[v].back_project(DVec2::new(c as f64, r as f64), f64::from(d));
                    if (0..v).any(|o| sees(&cameras[o], &depths[o], p, tol)) {
                        continue;
                    }
                    out.push((p.as_vec3().to_array(), *images[v].at(c, r)));
                }
            }
            out
        })
        .collect();
    per_view.into_iter().flatten().unzip()
}
