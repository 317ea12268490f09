//! The dynamic check on a hand-built 3-view case with a closed-form answer.
//!
//! Three cameras with the same orientation (identity rotation) and focal length `f`, centres
//! on the x axis at `cx_0 = 0`, `cx_1 = +0.5`, `cx_2 = −2`, looking at the fronto-parallel plane
//! `z = 5`. Every depth map is constant: views 0 and 1 see the plane exactly (depth 5), view 2's
//! depth is off by a chosen relative amount `e` (depth `5(1 + e)`).
//!
//! For a reference with constant depth `d_r` and a source at baseline `b = c_s − c_r` with
//! constant depth `d_s`, the round trip has a closed form: the source pixel is
//! `u_s = x − f·b/d_r`, and the returning point lands at `x_r = x + f·b·(1/d_s − 1/d_r)`, `y_r = y`,
//! with depth `d_s`. So `reproj_error_px = f·|b|·|1/d_s − 1/d_r|` and
//! `rel_depth_error = |d_s − d_r|/d_r`, and level `i` accepts the source iff both are below
//! `i/4` and `i/1300`. The expected counts below come from this formula only.

mod common;

use awmvs_core::{Camera, DVec3, DepthMap, Grid};
use awmvs_fusion::{DepthView, FusionConfig, FusionView, MASK_FINAL, check_consistency, fuse_view};

const F: f64 = 1000.0;
const W: usize = 640;
const H: usize = 16;
const Z: f64 = 5.0;
const CENTERS: [f64; 3] = [0.0, 0.5, -2.0];

fn camera(center_x: f64) -> Camera {
    common::sideways_camera(F, W, H, center_x)
}

fn depths(e: f64) -> [f64; 3] {
    [Z, Z, Z * (1.0 + e)]
}

/// Expected consistency of `src` seen from `reference` at `level`, or `None` where the source
/// pixel is within a pixel of the source image border (rounding decides there; not asserted).
fn expected(reference: usize, src: usize, x: usize, e: f64, level: u32) -> Option<bool> {
    let d = depths(e);
    let b = CENTERS[src] - CENTERS[reference];
    let u_s = x as f64 - F * b / d[reference];
    if !(1.0..=(W as f64 - 2.0)).contains(&u_s) {
        return if u_s < -1.0 || u_s > W as f64 {
            Some(false)
        } else {
            None
        };
    }
    let dist = F * b.abs() * (1.0 / d[src] - 1.0 / d[reference]).abs();
    let rel = (d[src] - d[reference]).abs() / d[reference];
    let i = f64::from(level);
    Some(dist < i / 4.0 && rel < i / 1300.0)
}

fn views(e: f64) -> Vec<(Camera, DepthMap)> {
    let d = depths(e);
    (0..3)
        .map(|v| (camera(CENTERS[v]), DepthMap::filled(W, H, d[v] as f32)))
        .collect()
}

/// Checks every pixel's counts per level against the closed form; returns how many pixels
/// were compared and how many of them pass the count rule.
fn check_counts(e: f64, cfg: &FusionConfig, reference: usize) -> (usize, usize) {
    let vs = views(e);
    let srcs: Vec<usize> = (0..3).filter(|&s| s != reference).collect();
    let dv = |i: usize| DepthView {
        camera: &vs[i].0,
        depth: &vs[i].1,
    };
    let src_views: Vec<DepthView<'_>> = srcs.iter().map(|&s| dv(s)).collect();
    let cons = check_consistency(dv(reference), &src_views, cfg).unwrap();
    assert_eq!(cons.levels(), cfg.min_level..=cfg.max_level);
    let (mut compared, mut passing) = (0, 0);
    // Rows 1..H-1 only: on the first and last row a rounding of v_s can step outside.
    for r in 1..H - 1 {
        'px: for x in 0..W {
            let mut want = Vec::new();
            for level in cfg.min_level..=cfg.max_level {
                let mut n = 0u8;
                for &s in &srcs {
                    match expected(reference, s, x, e, level) {
                        Some(true) => n += 1,
                        Some(false) => {}
                        None => continue 'px,
                    }
                }
                want.push(n);
            }
            assert_eq!(
                cons.counts(x, r),
                want.as_slice(),
                "e = {e}, reference {reference}, pixel ({x}, {r})"
            );
            let rule = want
                .iter()
                .zip(cfg.min_level..)
                .any(|(&n, i)| u32::from(n) >= i);
            assert_eq!(cons.passes(x, r), rule);
            compared += 1;
            passing += usize::from(rule);
        }
    }
    (compared, passing)
}

#[test]
fn counts_per_level_match_the_closed_form() {
    let cfg = FusionConfig::paper();
    // e = 0.0005: view 2 agrees with view 0 at every level (0.2 px, 0.05 %).
    // e = 0.002: 0.80 px and 0.2 % -> accepted from level 4 (1.0 px; 4/1300 = 0.31 %), the
    //            pixel distance being the binding limit; rejected at levels 2 and 3.
    // e = 0.004: 1.59 px and 0.4 % -> accepted from level 7 (1.75 px), rejected at 2..=6.
    // e = 0.02:  2 % > 10/1300 -> rejected at every level.
    for e in [0.0005, 0.002, 0.004, 0.02] {
        for reference in 0..3 {
            let (compared, _) = check_counts(e, &cfg, reference);
            assert!(
                compared > 100 * (H - 2),
                "e = {e}: compared only {compared}"
            );
        }
    }
}

/// The same numbers spelled out for reference view 0 on its pixel x = 150, where both
/// sources are inside (source 1 at u = 50, source 2 at u = 550).
#[test]
fn spelled_out_counts_for_one_pixel() {
    let cfg = FusionConfig::paper();
    let table: [(f64, [u8; 9], bool); 4] = [
        (0.0005, [2, 2, 2, 2, 2, 2, 2, 2, 2], true),
        (0.002, [1, 1, 2, 2, 2, 2, 2, 2, 2], false),
        (0.004, [1, 1, 1, 1, 1, 2, 2, 2, 2], false),
        (0.02, [1, 1, 1, 1, 1, 1, 1, 1, 1], false),
    ];
    for (e, counts, keep) in table {
        let vs = views(e);
        let dv = |i: usize| DepthView {
            camera: &vs[i].0,
            depth: &vs[i].1,
        };
        let cons = check_consistency(dv(0), &[dv(1), dv(2)], &cfg).unwrap();
        assert_eq!(cons.counts(150, 8), counts.as_slice(), "e = {e}");
        assert_eq!(cons.passes(150, 8), keep, "e = {e}");
        assert_eq!(cons.count(150, 8, 7), Some(counts[5]));
        assert_eq!(cons.count(150, 8, 11), None);
    }
}

/// With two sources only level 2 can keep a pixel (level i needs i agreeing sources); a
/// looser rule (min_level = 1) keeps the pixels where one source agrees within 0.25 px.
#[test]
fn the_count_rule_follows_the_levels() {
    let loose = FusionConfig {
        min_level: 1,
        ..FusionConfig::paper()
    };
    for reference in 0..3 {
        let (compared, passing) = check_counts(0.002, &loose, reference);
        // Views 0 and 1 agree with each other within 0.25 px; view 2 (0.2 % off) agrees with
        // no one at level 1 (1/1300 = 0.077 %).
        if reference == 2 {
            assert_eq!(passing, 0);
        } else {
            assert!(passing > 100 && passing <= compared);
        }
    }
    // Reference 0, x = 150 (both sources in view): level 1 accepts source 1 only -> kept.
    let vs = views(0.002);
    let dv = |i: usize| DepthView {
        camera: &vs[i].0,
        depth: &vs[i].1,
    };
    let cons = check_consistency(dv(0), &[dv(1), dv(2)], &loose).unwrap();
    assert_eq!(cons.counts(150, 8)[0], 1);
    assert!(cons.passes(150, 8));
}

/// Mean fusion: with e = 0.0005 every pixel seen by both sources is kept, at the mean of the
/// reference depth and the two reprojected depths `(5 + 5 + 5(1 + e)) / 3`, and counts 3 views.
#[test]
fn mean_fusion_averages_the_consistent_depths() {
    let e = 0.0005;
    let vs = views(e);
    let fv: Vec<FusionView> = vs
        .iter()
        .enumerate()
        .map(|(i, (cam, d))| FusionView {
            id: i,
            camera: *cam,
            depth: d.clone(),
            confidence: Some(Grid::filled(W, H, 0.9)),
            image: None,
            sources: (0..3).filter(|&s| s != i).collect(),
            depth_interval: None,
            depth_planes: None,
        })
        .collect();
    let out = fuse_view(&fv[0], &[&fv[1], &fv[2]], &FusionConfig::paper(), false).unwrap();
    let want = (Z + Z + Z * (1.0 + e)) / 3.0;
    let kept: Vec<(usize, usize)> = (0..H)
        .flat_map(|r| (0..W).map(move |c| (c, r)))
        .filter(|&(c, r)| out.mask.at(c, r) & MASK_FINAL != 0)
        .collect();
    // Source 1 covers x >= 100, source 2 x <= 239 (the border pixels are rounding-dependent).
    assert!(kept.iter().all(|&(c, _)| (99..=240).contains(&c)));
    assert!(kept.len() >= 138 * (H - 2));
    assert_eq!(out.points.len(), kept.len());
    for (p, &(c, r)) in out.points.iter().zip(&kept) {
        let (px, d) = fv[0]
            .camera
            .project(DVec3::new(
                f64::from(p[0]),
                f64::from(p[1]),
                f64::from(p[2]),
            ))
            .unwrap();
        assert!((d - want).abs() < 1e-5, "depth {d} want {want}");
        assert!((px.x - c as f64).abs() < 1e-3 && (px.y - r as f64).abs() < 1e-3);
    }
    assert!(out.num_views.iter().all(|&n| n == 3.0));
    assert!(out.colors.is_empty());
    assert_eq!(out.report.final_px, kept.len());
}

/// A stereo pair (one source): with `min_level_per_view` the view is checked from level 1, so
/// a pixel is kept exactly when its single source agrees at level 1 (the closed form); the
/// paper's rule (levels 2..=10, i agreeing sources at level i) keeps none.
#[test]
fn a_view_with_one_source_is_checked_from_level_one_unless_the_paper_rule_is_asked_for() {
    let vs = views(0.0005);
    let dv = |i: usize| DepthView {
        camera: &vs[i].0,
        depth: &vs[i].1,
    };
    let per_view = FusionConfig {
        min_level_per_view: true,
        ..FusionConfig::paper()
    };
    let cons = check_consistency(dv(0), &[dv(1)], &per_view).unwrap();
    assert_eq!(cons.levels(), 1..=10);
    let strict = check_consistency(dv(0), &[dv(1)], &FusionConfig::paper()).unwrap();
    assert_eq!(strict.levels(), 2..=10);
    let (mut compared, mut kept) = (0, 0);
    for r in 1..H - 1 {
        for x in 0..W {
            let Some(agrees) = expected(0, 1, x, 0.0005, 1) else {
                continue;
            };
            compared += 1;
            assert_eq!(cons.passes(x, r), agrees, "x = {x}");
            kept += usize::from(agrees);
            assert!(!strict.passes(x, r), "x = {x}");
        }
    }
    assert!(kept > 100 && kept < compared, "{kept} of {compared}");
}
