//! Fusion of exact ground-truth depth maps of synthetic scenes: the cloud must lie on the GT
//! surface, corrupted depth maps must be rejected, and the result must not depend on threads.

mod common;

use awmvs_core::{DepthMap, Grid};
use awmvs_fusion::{
    DepthView, FusionConfig, FusionMethod, FusionResult, FusionView, MASK_GEO, MASK_VALID,
    PairGeometry, check_consistency, fuse_scene,
};
use common::*;

fn fuse(views: &[FusionView], cfg: &FusionConfig) -> FusionResult {
    fuse_scene(views, cfg, &|_| {}).unwrap()
}

fn kept_fraction(r: &FusionResult) -> f64 {
    let fin: usize = r.views.iter().map(|v| v.final_px).sum();
    let valid: usize = r.views.iter().map(|v| v.valid_px).sum();
    fin as f64 / valid as f64
}

/// Mean pixel footprint `depth / f` over the fused points (scene units per pixel).
fn mean_footprint(r: &FusionResult, views: &[FusionView]) -> f64 {
    let px = point_pixels(r);
    let s: f64 = px
        .iter()
        .map(|&(v, c, rr)| f64::from(*views[v].depth.at(c, rr)) / views[v].camera.k().x_axis.x)
        .sum();
    s / px.len() as f64
}

/// GT depths in, GT surface out. With exact depths the reference depth is exact, so a fused
/// point's error is the mean error of the reprojected source depths it was averaged with:
/// bilinear interpolation of the source depth (second order; large only where the surface is
/// seen at a grazing angle, since depth is not linear in pixel coordinates) and the up to
/// 2.5 px offset of the round trip the loosest level allows. By construction each averaged
/// depth is within 10/1300 = 0.77 % of the reference depth. Stated tolerance: every point within
/// 0.5 % of its depth and within one pixel footprint (its depth / f) of the GT surface point on
/// the same ray; median relative error below 1e-4 (measured: median 1.2e-5, p99 1.2e-3,
/// max 2.9e-3; 75 % of the depth pixels kept). Against the dense GT cloud (whose own spacing is
/// about a footprint, more on grazing surfaces) the median nearest-neighbour distance is below
/// one footprint and every point has a GT point within five.
#[test]
fn gt_depths_fuse_onto_the_gt_surface() {
    let s = scene(3, 6, 160, 128);
    let views = gt_views(&s);
    let cfg = FusionConfig::paper();
    let r = fuse(&views, &cfg);
    let kept = kept_fraction(&r);
    let mut errs = ray_errors(&r, &s.cameras, &s.depths);
    let mut dist: Vec<f64> = errs.iter().map(|e| e.0).collect();
    let mut rel: Vec<f64> = errs.drain(..).map(|e| e.1).collect();
    let foot = mean_footprint(&r, &views);
    let mut nn = nn_distances(&r.cloud.positions, &s.gt_points, 5.0 * foot);
    let (rel_med, rel_99, rel_max) = (
        median(&mut rel),
        quantile(&mut rel, 0.99),
        quantile(&mut rel, 1.0),
    );
    let (nn_med, nn_max) = (median(&mut nn), quantile(&mut nn, 1.0));
    println!(
        "GT fusion (dynamic): {} points, kept {:.1}% of depth pixels; ray distance median {:.2e} max {:.2e}; \
         relative depth error median {rel_med:.2e} p99 {rel_99:.2e} max {rel_max:.2e}; \
         NN to GT cloud median {nn_med:.2e} max {nn_max:.2e} (footprint {foot:.2e})\n{}",
        r.cloud.len(),
        100.0 * kept,
        median(&mut dist),
        quantile(&mut dist, 1.0),
        r.summary()
    );
    assert!(kept > 0.7, "kept only {kept}");
    assert!(rel_med < 1e-4, "median relative depth error {rel_med}");
    assert!(rel_99 < 2e-3, "p99 relative depth error {rel_99}");
    assert!(rel_max < 0.005, "max relative depth error {rel_max}");
    for (&(v, c, rr), &(d, _)) in point_pixels(&r)
        .iter()
        .zip(&ray_errors(&r, &s.cameras, &s.depths))
    {
        let foot_i = f64::from(*views[v].depth.at(c, rr)) / views[v].camera.k().x_axis.x;
        assert!(
            d < foot_i,
            "view {v} pixel ({c}, {rr}): {d} from the GT surface, footprint {foot_i}"
        );
    }
    assert!(
        nn_med < foot,
        "median NN distance {nn_med} vs footprint {foot}"
    );
    assert!(
        nn_max.is_finite(),
        "a point has no GT point within 5 footprints"
    );
    // Colours and the view count are written per point.
    assert_eq!(r.cloud.colors.as_ref().map(Vec::len), Some(r.cloud.len()));
    let (name, nv) = &r.cloud.scalars[0];
    assert_eq!(name, "num_views");
    assert!(
        nv.iter().all(|&n| (3.0..=6.0).contains(&n)),
        "a kept pixel has ≥ 2 sources"
    );
}

#[test]
fn visibility_fusion_of_gt_depths_lies_on_the_gt_surface() {
    let s = scene(3, 6, 160, 128);
    let views = gt_views(&s);
    let cfg = FusionConfig {
        method: FusionMethod::Visibility,
        ..FusionConfig::paper()
    };
    let r = fuse(&views, &cfg);
    let kept = kept_fraction(&r);
    let mut rel: Vec<f64> = ray_errors(&r, &s.cameras, &s.depths)
        .into_iter()
        .map(|e| e.1)
        .collect();
    let foot = mean_footprint(&r, &views);
    let mut nn = nn_distances(&r.cloud.positions, &s.gt_points, 5.0 * foot);
    let (rel_med, rel_99) = (median(&mut rel), quantile(&mut rel, 0.99));
    let nn_max = quantile(&mut nn, 1.0);
    println!(
        "GT fusion (visibility): {} points, kept {:.1}%; relative depth error median {rel_med:.2e} p99 {rel_99:.2e}; NN max {nn_max:.2e} (footprint {foot:.2e})",
        r.cloud.len(),
        100.0 * kept
    );
    assert!(kept > 0.4, "kept only {kept}");
    assert!(rel_med < 1e-4, "median relative depth error {rel_med}");
    assert!(rel_99 < 3e-3, "p99 relative depth error {rel_99}");
    assert!(
        nn_max.is_finite(),
        "a point has no GT point within 5 footprints"
    );
    assert!(r.cloud.scalars[0].1.iter().all(|&n| n >= 4.0));
}

fn geo_fraction(r: &FusionResult, view: usize) -> f64 {
    let m = &r.masks[view];
    let valid = m.data().iter().filter(|&&b| b & MASK_VALID != 0).count();
    let geo = m.data().iter().filter(|&&b| b & MASK_GEO != 0).count();
    geo as f64 / valid as f64
}

/// One view's depths scaled by 1.05 (a 5 % error, far beyond the loosest 0.77 %): its pixels
/// must fail the check, and the other views must not suffer much.
#[test]
fn a_scaled_depth_map_is_rejected() {
    let s = scene(3, 6, 160, 128);
    let mut views = gt_views(&s);
    let cfg = FusionConfig::paper();
    let clean = fuse(&views, &cfg);
    let bad = 2;
    views[bad].depth = views[bad].depth.map(|&d| d * 1.05);
    let r = fuse(&views, &cfg);
    let f_bad = geo_fraction(&r, bad);
    println!(
        "scaled view {bad}: geo {:.2}% (clean {:.2}%); other views {:?}",
        100.0 * f_bad,
        100.0 * geo_fraction(&clean, bad),
        (0..6)
            .map(|v| format!(
                "{:.1}->{:.1}",
                100.0 * geo_fraction(&clean, v),
                100.0 * geo_fraction(&r, v)
            ))
            .collect::<Vec<_>>()
    );
    assert!(geo_fraction(&clean, bad) > 0.5);
    assert!(f_bad < 0.005, "corrupted view kept {f_bad}");
    for v in (0..6).filter(|&v| v != bad) {
        assert!(
            geo_fraction(&r, v) > 0.75 * geo_fraction(&clean, v),
            "view {v} lost too much"
        );
    }
}

/// Random relative noise of ±2–5 % in a rectangle of one view: the rectangle is rejected, the
/// rest of the view is not.
#[test]
fn a_noisy_region_is_rejected() {
    let s = scene(3, 6, 160, 128);
    let mut views = gt_views(&s);
    let cfg = FusionConfig::paper();
    let bad = 3;
    let (x0, x1, y0, y1) = (40, 120, 30, 90);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        // xorshift64*: deterministic, no dependency.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    };
    let (w, h) = views[bad].depth.dims();
    let noisy = Grid::from_fn(w, h, |c, r| {
        let d = *views[bad].depth.at(c, r);
        if (x0..x1).contains(&c) && (y0..y1).contains(&r) {
            let mag = 0.02 + 0.03 * next();
            let sign = if next() < 0.5 { -1.0 } else { 1.0 };
            (f64::from(d) * (1.0 + sign * mag)) as f32
        } else {
            d
        }
    });
    views[bad].depth = noisy;
    let r = fuse(&views, &cfg);
    let m = &r.masks[bad];
    let (mut inside, mut inside_geo, mut outside, mut outside_geo) = (0, 0, 0, 0);
    for rr in 0..h {
        for c in 0..w {
            let b = *m.at(c, rr);
            if b & MASK_VALID == 0 {
                continue;
            }
            let geo = usize::from(b & MASK_GEO != 0);
            // Pixels next to the rectangle's border sample noisy neighbours; leave them out.
            let near = (x0.saturating_sub(2)..x1 + 2).contains(&c)
                && (y0.saturating_sub(2)..y1 + 2).contains(&rr);
            if (x0..x1).contains(&c) && (y0..y1).contains(&rr) {
                inside += 1;
                inside_geo += geo;
            } else if !near {
                outside += 1;
                outside_geo += geo;
            }
        }
    }
    let fin = inside_geo as f64 / inside as f64;
    let fout = outside_geo as f64 / outside as f64;
    println!(
        "noisy region: geo inside {:.2}%, outside {:.1}%",
        100.0 * fin,
        100.0 * fout
    );
    assert!(inside > 1000);
    assert!(fin < 0.01, "noisy region kept {fin}");
    assert!(fout > 0.5, "rest of the view kept only {fout}");
}

#[test]
fn result_does_not_depend_on_the_thread_count() {
    let s = scene(5, 4, 96, 80);
    let views = gt_views(&s);
    for method in [FusionMethod::Dynamic, FusionMethod::Visibility] {
        let cfg = FusionConfig {
            method,
            visibility: awmvs_fusion::VisibilityConfig {
                min_source_views: 2,
                ..Default::default()
            },
            ..FusionConfig::paper()
        };
        let a = fuse(&views, &cfg);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| fuse(&views, &cfg));
        assert_eq!(a, b, "{method}");
        assert!(!a.cloud.is_empty());
    }
}

/// Views of different sizes in one scene: odd views are cropped (exactly: the crop shifts the
/// principal point), so each view has its own resolution and the fusion must still be exact.
#[test]
fn views_of_different_sizes_are_handled_per_view() {
    let s = scene(3, 6, 160, 128);
    let mut views = gt_views(&s);
    let mut depths = s.depths.clone();
    let mut cams = s.cameras.clone();
    for v in (1..6).step_by(2) {
        let (x0, y0, w, h) = (20 + v, 10, 120 - 2 * v, 100);
        depths[v] = DepthMap::from_fn(w, h, |c, r| *s.depths[v].at(c + x0, r + y0));
        cams[v] = s.cameras[v].cropped(x0 as f64, y0 as f64);
        views[v].depth = depths[v].clone();
        views[v].camera = cams[v];
        views[v].confidence = Some(Grid::filled(w, h, 1.0));
        // Keep the full-size image: colours are looked up by scaled coordinates (and noted).
    }
    let r = fuse(&views, &FusionConfig::paper());
    let mut rel: Vec<f64> = ray_errors(&r, &cams, &depths)
        .into_iter()
        .map(|e| e.1)
        .collect();
    let p99 = quantile(&mut rel, 0.99);
    println!(
        "mixed sizes: {} points, kept {:.1}%, p99 rel {p99:.2e}",
        r.cloud.len(),
        100.0 * kept_fraction(&r)
    );
    assert_eq!((r.views[1].width, r.views[1].height), (118, 100));
    assert_eq!((r.views[0].width, r.views[0].height), (160, 128));
    assert!(kept_fraction(&r) > 0.4);
    assert!(p99 < 2e-3, "p99 relative depth error {p99}");
    assert!(
        r.views[1]
            .notes
            .iter()
            .any(|n| n.contains("scaled coordinates")),
        "{:?}",
        r.views[1].notes
    );
}

/// The row kernel of `check_consistency` (batched, branch-free, squared distances, no
/// divisions) against the textbook per-pixel loop over `PairGeometry::round_trip` with
/// `‖Δp‖ < i/4` and `|Δd|/d < i/1300`, on noisy depths with outliers and holes: identical
/// counts at every level and the same depth sums.
#[test]
fn batched_kernel_matches_the_textbook_check() {
    let s = scene(9, 5, 120, 96);
    let mut state = 7u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let depths: Vec<DepthMap> = s
        .depths
        .iter()
        .map(|d| {
            d.map(|&z| {
                let x = next();
                if x < 0.03 {
                    0.0
                } else if x < 0.08 {
                    z * (0.8 + 0.4 * next() as f32)
                } else {
                    z * (1.0 + 0.004 * (next() as f32 - 0.5))
                }
            })
        })
        .collect();
    let cfg = FusionConfig::paper();
    for reference in 0..5 {
        let srcs: Vec<usize> = (0..5).filter(|&v| v != reference).collect();
        let dv = |v: usize| DepthView {
            camera: &s.cameras[v],
            depth: &depths[v],
        };
        let sv: Vec<DepthView<'_>> = srcs.iter().map(|&v| dv(v)).collect();
        let cons = check_consistency(dv(reference), &sv, &cfg).unwrap();
        let geo: Vec<PairGeometry> = srcs
            .iter()
            .map(|&v| PairGeometry::new(&s.cameras[reference], &s.cameras[v]))
            .collect();
        let (w, h) = depths[reference].dims();
        let mut agreeing = 0usize;
        for r in 0..h {
            for c in 0..w {
                let d = *depths[reference].at(c, r);
                let mut want = [0u8; 9];
                let mut sum = 0.0;
                if DepthMap::is_valid_depth(d) {
                    let d = f64::from(d);
                    let x = s.cameras[reference]
                        .back_project_camera(awmvs_core::DVec2::new(c as f64, r as f64), d);
                    for (g, &v) in geo.iter().zip(&srcs) {
                        let Some(rt) = g.round_trip(x, &depths[v]) else {
                            continue;
                        };
                        let dist = (rt.pixel - awmvs_core::DVec2::new(c as f64, r as f64)).length();
                        let rel = (rt.depth - d).abs() / d;
                        for (k, n) in want.iter_mut().enumerate() {
                            let i = (k + 2) as f64;
                            if dist < i / 4.0 && rel < i / 1300.0 {
                                *n += 1;
                            }
                        }
                        if dist < 2.5 && rel < 10.0 / 1300.0 {
                            sum += rt.depth;
                            agreeing += 1;
                        }
                    }
                }
                assert_eq!(
                    cons.counts(c, r),
                    want.as_slice(),
                    "view {reference} ({c}, {r})"
                );
                assert!((cons.depth_sum(c, r) - sum).abs() <= 1e-12 * sum.max(1.0));
            }
        }
        assert!(
            agreeing > 1000,
            "view {reference}: only {agreeing} agreeing pairs"
        );
    }
}
