//! The adaptive (hypothesis-spacing) depth tolerance against the paper's relative one, on a
//! low-resolution hand-built case with a closed-form answer (as `hand_built.rs`): three
//! cameras with identity rotation and focal length `F`, centres on the x axis, looking at the
//! plane `z = 5`; views 0 and 1 see it exactly, view 2's depth is off by `k` hypothesis
//! spacings of a 48-plane sweep over 3–8 units (interval 5/47 = 0.106).
//!
//! Reference 0 against sources 1 and 2 at pixel x: source 1 agrees exactly; source 2's round
//! trip lands `F·|b|·|1/d_2 − 1/d_0|` px off with a depth error of `k·interval`. The paper
//! (1/1300 of 5 = 0.0038 = 0.036 spacings per level) accepts it only at loose levels that need
//! more sources than the two there are; the spacing rule (0.54 spacings per level) accepts it
//! at level 2 when `k < 1.08`.

mod common;

use awmvs_core::{Camera, DepthMap, Grid};
use awmvs_fusion::{
    DepthTolerance, DepthView, FusionConfig, FusionView, MASK_FINAL, MASK_GEO, Sweep,
    check_consistency, check_consistency_with_sweep, fuse_view,
};

const F: f64 = 150.0;
const W: usize = 160;
const H: usize = 16;
const Z: f64 = 5.0;
const INTERVAL: f64 = 5.0 / 47.0;
const CENTERS: [f64; 3] = [0.0, 0.5, -1.0];
/// The views' sweep: 48 planes at `INTERVAL` (pixel tolerance `0.08·160/48 = 0.27` px per
/// level with the adaptive preset).
const SWEEP: Sweep = Sweep {
    depth_interval: Some(INTERVAL),
    planes: Some(48),
};

fn camera(center_x: f64) -> Camera {
    common::sideways_camera(F, W, H, center_x)
}

/// The three views, view 2 off by `k` spacings, with the sweep's interval.
fn views(k: f64) -> Vec<FusionView> {
    let d = [Z, Z, Z + k * INTERVAL];
    (0..3)
        .map(|i| FusionView {
            id: i,
            camera: camera(CENTERS[i]),
            depth: DepthMap::filled(W, H, d[i] as f32),
            confidence: Some(Grid::filled(W, H, 0.9)),
            image: None,
            sources: (0..3).filter(|&s| s != i).collect(),
            depth_interval: Some(INTERVAL),
            depth_planes: Some(48),
        })
        .collect()
}

/// Pixel x = 100 of reference 0: source 1 at u = 85, source 2 at u = 130 (both inside).
const X: usize = 100;

fn dv(v: &FusionView) -> DepthView<'_> {
    DepthView {
        camera: &v.camera,
        depth: &v.depth,
    }
}
const Y: usize = 8;

fn counts(vs: &[FusionView], cfg: &FusionConfig, sweep: Sweep) -> Vec<u8> {
    let cons =
        check_consistency_with_sweep(dv(&vs[0]), &[dv(&vs[1]), dv(&vs[2])], cfg, sweep).unwrap();
    cons.counts(X, Y).to_vec()
}

#[test]
fn a_third_of_a_spacing_passes_the_spacing_rule_and_fails_the_paper() {
    let vs = views(0.3);
    // Round trip of source 2: 150 · 1 · |1/5.0319 − 1/5| = 0.19 px, depth error 0.0319 = 0.64 %.
    // Paper: 0.64 % < i/1300 from level 9 on -> counts 1 up to level 8, 2 at 9 and 10; a pixel
    // needs i sources at level i, so with two sources it fails.
    let paper = FusionConfig::paper();
    assert_eq!(counts(&vs, &paper, SWEEP), [1, 1, 1, 1, 1, 1, 1, 2, 2]);
    // Spacing: 0.3 spacings < 2 · 0.54 -> both sources agree from level 2 on: kept.
    let adaptive = FusionConfig::adaptive();
    assert_eq!(adaptive.depth_tolerance, DepthTolerance::Spacing);
    assert_eq!(counts(&vs, &adaptive, SWEEP), [2; 9]);

    let refs: Vec<&FusionView> = vs[1..].iter().collect();
    let p = fuse_view(&vs[0], &refs, &paper, false).unwrap();
    let a = fuse_view(&vs[0], &refs, &adaptive, false).unwrap();
    assert_eq!(p.mask.at(X, Y) & MASK_FINAL, 0);
    assert_ne!(a.mask.at(X, Y) & MASK_FINAL, 0);
    assert!(a.report.notes.is_empty(), "{:?}", a.report.notes);
    // Every pixel where both sources are in view: about 160 − 16 − 31 columns.
    assert!(a.report.final_px > 100 * (H - 2), "{}", a.report.final_px);
    assert_eq!(p.report.final_px, 0);
}

#[test]
fn the_spacing_rule_still_rejects_errors_of_several_spacings() {
    // 1.15 spacings: above level 2's 1.08 -> source 2 agrees from level 3 (1.62 spacings;
    // its round trip is 0.72 px, below level 3's 0.8), which needs three sources: rejected,
    // as the paper rejects it.
    let vs = views(1.15);
    let c = counts(&vs, &FusionConfig::adaptive(), SWEEP);
    assert_eq!(c, [1, 2, 2, 2, 2, 2, 2, 2, 2]);
    let refs: Vec<&FusionView> = vs[1..].iter().collect();
    let a = fuse_view(&vs[0], &refs, &FusionConfig::adaptive(), false).unwrap();
    assert_eq!(a.mask.at(X, Y) & MASK_GEO, 0);
}

#[test]
fn the_paper_preset_ignores_the_interval() {
    // Bit-identical counts, masks and points whatever the interval (or none).
    let paper = FusionConfig::paper();
    for k in [0.0, 0.05, 0.3, 1.0] {
        let mut vs = views(k);
        let plain = check_consistency(dv(&vs[0]), &[dv(&vs[1]), dv(&vs[2])], &paper).unwrap();
        let with =
            check_consistency_with_sweep(dv(&vs[0]), &[dv(&vs[1]), dv(&vs[2])], &paper, SWEEP)
                .unwrap();
        assert_eq!(plain, with, "k = {k}");
        let a = {
            let refs: Vec<&FusionView> = vs[1..].iter().collect();
            fuse_view(&vs[0], &refs, &paper, true).unwrap()
        };
        vs[0].depth_interval = None;
        vs[0].depth_planes = None;
        let refs: Vec<&FusionView> = vs[1..].iter().collect();
        let b = fuse_view(&vs[0], &refs, &paper, true).unwrap();
        assert_eq!(a, b, "k = {k}");
    }
}

#[test]
fn without_an_interval_the_spacing_rule_falls_back_to_the_relative_one() {
    let mut vs = views(0.3);
    vs[0].depth_interval = None;
    vs[0].depth_planes = None;
    let adaptive = FusionConfig::adaptive();
    assert_eq!(
        counts(&vs, &adaptive, Sweep::default()),
        counts(&vs, &FusionConfig::paper(), Sweep::default())
    );
    let refs: Vec<&FusionView> = vs[1..].iter().collect();
    let a = fuse_view(&vs[0], &refs, &adaptive, false).unwrap();
    assert_eq!(a.report.final_px, 0);
    assert!(
        a.report
            .notes
            .iter()
            .any(|n| n.contains("no usable depth interval"))
            && a.report.notes.iter().any(|n| n.contains("no plane count")),
        "{:?}",
        a.report.notes
    );
}
