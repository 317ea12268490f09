//! Shared helpers: synthetic scenes as fusion input, and distances to the ground truth.

#![allow(dead_code)]

use awmvs_core::{Camera, DVec2, DVec3, DepthMap, Grid};
use awmvs_fusion::{FusionResult, FusionView, MASK_FINAL};
use awmvs_synth::{SynthConfig, SynthScene, generate};
use std::collections::HashMap;

/// A small scene with a dense GT cloud (one point per pixel of each view).
pub fn scene(seed: u64, views: usize, w: usize, h: usize) -> SynthScene {
    let mut cfg = SynthConfig {
        seed,
        num_views: views,
        width: w,
        height: h,
        gt_point_stride: 1,
        ..SynthConfig::default()
    };
    cfg.render.samples_per_pixel = 1;
    generate(&cfg).unwrap()
}

/// The scene's GT depth maps, cameras, images and pairs as fusion input, confidence 1.
pub fn gt_views(s: &SynthScene) -> Vec<FusionView> {
    (0..s.cameras.len())
        .map(|i| {
            let (w, h) = s.depths[i].dims();
            FusionView {
                id: i,
                camera: s.cameras[i],
                depth: s.depths[i].clone(),
                confidence: Some(Grid::filled(w, h, 1.0)),
                image: Some(s.images[i].clone()),
                sources: s.pairs[i].iter().map(|&(j, _)| j).collect(),
                depth_interval: None,
                depth_planes: None,
            }
        })
        .collect()
}

/// For every fused point, the reference pixel it came from (points are emitted view by view,
/// pixels row-major, stride 1) — so its error can be measured against the exact GT depth.
pub fn point_pixels(result: &FusionResult) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    for (vi, m) in result.masks.iter().enumerate() {
        for r in 0..m.height() {
            for c in 0..m.width() {
                if m.at(c, r) & MASK_FINAL != 0 {
                    out.push((vi, c, r));
                }
            }
        }
    }
    out
}

/// Distance of each fused point to the GT surface point on the same reference ray (the
/// back-projection of the exact GT depth at that pixel), and the relative depth error.
pub fn ray_errors(
    result: &FusionResult,
    cameras: &[Camera],
    gt_depths: &[DepthMap],
) -> Vec<(f64, f64)> {
    let px = point_pixels(result);
    assert_eq!(px.len(), result.cloud.len());
    px.iter()
        .zip(&result.cloud.positions)
        .map(|(&(v, c, r), p)| {
            let d = f64::from(*gt_depths[v].at(c, r));
            let g = cameras[v].back_project(DVec2::new(c as f64, r as f64), d);
            let p = DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            let (_, dp) = cameras[v].project(p).unwrap();
            ((p - g).length(), (dp - d).abs() / d)
        })
        .collect()
}

/// Nearest-neighbour distances from `query` to `cloud`, up to `max_dist` (farther ones are
/// reported as `f64::INFINITY`): a uniform grid with cells of `max_dist`.
pub fn nn_distances(query: &[[f32; 3]], cloud: &[[f32; 3]], max_dist: f64) -> Vec<f64> {
    let key = |p: &[f32; 3]| {
        [
            (f64::from(p[0]) / max_dist).floor() as i64,
            (f64::from(p[1]) / max_dist).floor() as i64,
            (f64::from(p[2]) / max_dist).floor() as i64,
        ]
    };
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in cloud.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    query
        .iter()
        .map(|q| {
            let k = key(q);
            let mut best = f64::INFINITY;
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        if let Some(ids) = grid.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                            for &i in ids {
                                let p = cloud[i];
                                let d = (0..3)
                                    .map(|a| (f64::from(p[a]) - f64::from(q[a])).powi(2))
                                    .sum::<f64>()
                                    .sqrt();
                                best = best.min(d);
                            }
                        }
                    }
                }
            }
            if best <= max_dist {
                best
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A camera looking down +z with focal length `f` px, the principal point at the centre of a
/// `w`x`h` image, its centre at `(center_x, 0, 0)` (a sideways rig).
pub fn sideways_camera(f: f64, w: usize, h: usize, center_x: f64) -> Camera {
    let k = awmvs_core::camera::mat3_from_rows([
        [f, 0.0, (w as f64 - 1.0) / 2.0],
        [0.0, f, (h as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]);
    Camera::new(
        k,
        awmvs_core::DMat3::IDENTITY,
        DVec3::new(-center_x, 0.0, 0.0),
    )
    .expect("a valid camera")
}
