//! The depth-range policy on an SfM-like sparse model: a synthetic scene with exact GT depth,
//! whose "3-D points" are a sparse sample of its surfaces biased, as feature matching is, to
//! textured pixels and to the near surfaces of the view that found them. The default policy must
//! contain ≥ 99% of every view's GT depths; colmap2mvsnet's rule (observed points, 1st–99th
//! percentile) is measured beside it and must fall short, or the case would not test anything.

mod support;

use awmvs_colmap::ImportConfig;
use awmvs_colmap::import::depth_range_of;
use awmvs_colmap::{RangePoints, range_depths};
use awmvs_core::{Camera, DVec2, DVec3, DepthMap, RgbImage};
use awmvs_synth::SynthConfig;
use awmvs_synth::gt::sees;

/// A deterministic uniform number in [0, 1) from two integers (splitmix64).
fn uniform(a: u64, b: u64) -> f64 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b)
        .wrapping_add(0x2545_F491_4F6C_DD1D);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// Gradient magnitude of the grey image at a pixel (central differences), 0..~1.
fn texture(img: &RgbImage, c: usize, r: usize) -> f64 {
    let (w, h) = img.dims();
    let grey = |c: usize, r: usize| {
        let p = img.at(c.min(w - 1), r.min(h - 1));
        (f64::from(p[0]) + f64::from(p[1]) + f64::from(p[2])) / (3.0 * 255.0)
    };
    let gx = grey(c + 1, r) - grey(c.saturating_sub(1), r);
    let gy = grey(c, r + 1) - grey(c, r.saturating_sub(1));
    (gx * gx + gy * gy).sqrt()
}

struct SparseCase {
    cameras: Vec<Camera>,
    depths: Vec<DepthMap>,
    size: (u64, u64),
    positions: Vec<DVec3>,
    /// Per view: the sorted indices of the points it observes.
    visible: Vec<Vec<u32>>,
}

/// Every 2nd pixel of every view is a candidate feature; it becomes a 3-D point with
/// probability `t · n`, with `t = min(1, gradient / 0.15)` (flat regions give no features) and
/// `n = (1 − s)³`, `s` the pixel's place between the nearest and farthest GT depth of the view
/// that found it (far surfaces give few). A point is observed by every view that sees it.
/// `outliers` per thousand more are gross triangulation errors.
fn sparse_case(seed: u64, outliers: usize) -> SparseCase {
    let cfg = SynthConfig {
        seed,
        num_views: 8,
        width: 160,
        height: 128,
        ..support::small_config(8, 160, 128)
    };
    let scene = awmvs_synth::generate(&cfg).unwrap();
    let mut positions = Vec::new();
    for (v, (cam, depth)) in scene.cameras.iter().zip(&scene.depths).enumerate() {
        let valid: Vec<f32> = depth
            .data()
            .iter()
            .copied()
            .filter(|&d| DepthMap::is_valid_depth(d))
            .collect();
        let lo = f64::from(valid.iter().copied().fold(f32::INFINITY, f32::min));
        let hi = f64::from(valid.iter().copied().fold(0.0, f32::max));
        for r in (1..cfg.height).step_by(2) {
            for c in (1..cfg.width).step_by(2) {
                let d = f64::from(*depth.at(c, r));
                if !(d > 0.0 && d.is_finite()) {
                    continue;
                }
                let t = (texture(&scene.images[v], c, r) / 0.15).min(1.0);
                let s = ((d - lo) / (hi - lo)).clamp(0.0, 1.0);
                let keep = t * (1.0 - s).powi(3);
                if uniform(seed * 1000 + v as u64, (r * cfg.width + c) as u64) < keep {
                    positions.push(cam.back_project(DVec2::new(c as f64, r as f64), d));
                }
            }
        }
    }
    let mut visible: Vec<Vec<u32>> = (0..cfg.num_views)
        .map(|v| {
            (0..positions.len() as u32)
                .filter(|&i| {
                    sees(
                        &scene.cameras[v],
                        &scene.depths[v],
                        positions[i as usize],
                        0.01,
                    )
                })
                .collect()
        })
        .collect();
    // Low-parallax mistakes: 0.3% of the points, triangulated 3–10x too far along a pixel's
    // ray of view v and kept in the tracks of v and v + 1.
    let n = cfg.num_views;
    for k in 0..outliers * positions.len() / 1000 {
        let v = k % n;
        let (c, r) = (
            (uniform(7, k as u64) * cfg.width as f64) as usize,
            (uniform(8, k as u64) * cfg.height as f64) as usize,
        );
        let d = f64::from(*scene.depths[v].at(c, r)).max(1.0) * (3.0 + 7.0 * uniform(9, k as u64));
        let i = positions.len() as u32;
        positions.push(scene.cameras[v].back_project(DVec2::new(c as f64, r as f64), d));
        visible[v].push(i);
        visible[(v + 1) % n].push(i);
    }
    SparseCase {
        cameras: scene.cameras,
        depths: scene.depths,
        size: (cfg.width as u64, cfg.height as u64),
        positions,
        visible,
    }
}

/// Per view: the share of its valid GT depths inside the range `cfg` gives, and the range's
/// far end over the farthest GT depth.
fn coverage(case: &SparseCase, cfg: &ImportConfig) -> Vec<(f64, f64)> {
    (0..case.cameras.len())
        .map(|v| {
            let z = range_depths(
                &case.cameras[v],
                case.size,
                &case.visible[v],
                &case.positions,
                cfg.depth_range_points,
            );
            let (lo, hi) = depth_range_of(&z, cfg).unwrap();
            let valid: Vec<f64> = case.depths[v]
                .data()
                .iter()
                .filter(|&&d| DepthMap::is_valid_depth(d))
                .map(|&d| f64::from(d))
                .collect();
            let inside = valid.iter().filter(|&&d| lo <= d && d <= hi).count();
            let far = valid.iter().copied().fold(0.0, f64::max);
            (inside as f64 / valid.len() as f64, hi / far)
        })
        .collect()
}

fn policy(points: RangePoints, pct: [f64; 2], gap: f64, margin: f64) -> ImportConfig {
    ImportConfig {
        depth_range_points: points,
        depth_percentiles_pct: pct,
        depth_outlier_gap: gap,
        depth_margin: margin,
        ..ImportConfig::default()
    }
}

#[test]
fn default_range_contains_the_gt_depths_of_every_view() {
    use RangePoints::{Frustum, Observed};
    let candidates = [
        ("colmap2mvsnet", ImportConfig::colmap2mvsnet()),
        (
            "observed 1-99 +5%",
            policy(Observed, [1.0, 99.0], 0.0, 0.05),
        ),
        (
            "observed 0-100 gap +10%",
            policy(Observed, [0.0, 100.0], 0.5, 0.1),
        ),
        ("frustum 1-99 +10%", policy(Frustum, [1.0, 99.0], 0.0, 0.1)),
        (
            "frustum 0-100 +10%",
            policy(Frustum, [0.0, 100.0], 0.0, 0.1),
        ),
        (
            "frustum 0-100 gap +0%",
            policy(Frustum, [0.0, 100.0], 0.5, 0.0),
        ),
        (
            "frustum 0-100 gap +5%",
            policy(Frustum, [0.0, 100.0], 0.5, 0.05),
        ),
        ("default", ImportConfig::default()),
    ];
    let mut worst = std::collections::BTreeMap::new();
    for (seed, outliers) in [(3u64, 0usize), (21, 0), (3, 3), (21, 3)] {
        let case = sparse_case(seed, outliers);
        let per_view: Vec<usize> = case.visible.iter().map(Vec::len).collect();
        eprintln!(
            "seed {seed}, {outliers}‰ outliers: {} points, observed per view {per_view:?}",
            case.positions.len()
        );
        for (name, cfg) in &candidates {
            let cov = coverage(&case, cfg);
            let min = cov.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
            let mean = cov.iter().map(|c| c.0).sum::<f64>() / cov.len() as f64;
            let far = cov.iter().map(|c| c.1).fold(0.0, f64::max);
            eprintln!(
                "  {name:>24}: GT inside: worst view {min:.4}, mean {mean:.4}; far end / GT's at most {far:.2}"
            );
            let w = worst
                .entry((*name, outliers > 0))
                .or_insert((1.0f64, 0.0f64));
            *w = (w.0.min(min), w.1.max(far));
        }
    }
    let (cov, far) = worst[&("default", false)];
    assert!(
        cov >= 0.99,
        "the default range holds only {cov} of some view's GT depths"
    );
    assert!(
        far < 1.3,
        "the default range reaches {far}x the farthest GT depth"
    );
    let (cov, far) = worst[&("default", true)];
    assert!(cov >= 0.99, "with outliers, the default holds only {cov}");
    assert!(
        far < 1.3,
        "with outliers, the default reaches {far}x the farthest GT depth"
    );
    // Without the gap rule the outliers stretch the range; colmap2mvsnet's rule falls short.
    assert!(worst[&("frustum 0-100 +10%", true)].1 > 2.0);
    let (cov, _) = worst[&("colmap2mvsnet", false)];
    assert!(
        cov < 0.97,
        "colmap2mvsnet's range holds {cov}: the case tests nothing"
    );
}
