//! Depth-map metrics on hand-built maps (every number worked out below), a missing prediction
//! file counted as a miss, size mismatches, the depth_est/ layout, and a synthetic scene.

use awmvs_core::{Camera, DMat3, DVec3, DepthMap, RgbImage};
use awmvs_eval::{DepthEvalConfig, eval_depth};
use awmvs_io::{CamFormat, DepthLine, MvsCam, PairEntry, PairList};
use std::path::Path;

fn write_scene(root: &Path, gts: &[DepthMap], lines: &[DepthLine]) -> awmvs_io::Scene {
    let k = DMat3::from_cols(
        DVec3::new(100.0, 0.0, 0.0),
        DVec3::new(0.0, 100.0, 0.0),
        DVec3::new(2.0, 1.5, 1.0),
    );
    let n = gts.len();
    for (i, (gt, line)) in gts.iter().zip(lines).enumerate() {
        let cam = MvsCam {
            camera: Camera::new(k, DMat3::IDENTITY, DVec3::new(i as f64, 0.0, 0.0)).unwrap(),
            depth: *line,
        };
        awmvs_io::write_cam(&awmvs_io::mvsnet_cam_path(root, i), &cam).unwrap();
        let img = RgbImage::filled(4, 3, [128, 128, 128]);
        awmvs_io::write_png_rgb8(&awmvs_io::mvsnet_image_path(root, i, "png"), &img).unwrap();
        awmvs_io::write_pfm(&awmvs_io::mvsnet_depth_path(root, i), gt).unwrap();
    }
    let pairs = PairList {
        entries: (0..n)
            .map(|r| PairEntry {
                ref_id: r,
                sources: (0..n).filter(|&s| s != r).map(|s| (s, 1.0)).collect(),
            })
            .collect(),
    };
    awmvs_io::write_pair(&awmvs_io::mvsnet_pair_path(root), &pairs).unwrap();
    let files = awmvs_io::locate(root, None).unwrap();
    awmvs_io::load_scene(&files, CamFormat::Mvsnet).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1.0)
}

/// View 0: 4x3, GT invalid at pixels 10 (0) and 11 (NaN); errors 0, .5, 1, 1.5, 2, 3, 4, 8
/// at pixels 0..8, no valid prediction at 8 (0) and 9 (NaN), a prediction where GT is invalid.
/// Interval (410 − 400)/(5 − 1) = 2.5.
/// View 1: 4x3 all valid, no prediction file (12 misses). Interval 2.0 (2-value line).
/// View 2: 2x2, predicted exactly. Interval (420 − 400)/4 = 5 (not the line's 1.0).
fn hand_built(root: &Path, pred_dir: &Path) -> awmvs_io::Scene {
    let mut gt0 = DepthMap::filled(4, 3, 500.0);
    gt0.data_mut()[10] = 0.0;
    gt0.data_mut()[11] = f32::NAN;
    let gt1 = DepthMap::filled(4, 3, 600.0);
    let gt2 = DepthMap::from_vec(2, 2, vec![450.0, 451.0, 452.0, 453.0]).unwrap();
    let lines = [
        DepthLine::Full {
            min: 400.0,
            interval: 2.5,
            num: 5,
            max: 410.0,
        },
        DepthLine::MinInterval {
            min: 400.0,
            interval: 2.0,
        },
        DepthLine::Full {
            min: 400.0,
            interval: 1.0,
            num: 5,
            max: 420.0,
        },
    ];
    let scene = write_scene(root, &[gt0.clone(), gt1, gt2.clone()], &lines);
    let errs = [0.0f32, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 8.0];
    let mut p0 = gt0.clone();
    for (i, e) in errs.iter().enumerate() {
        p0.data_mut()[i] = 500.0 + if i % 2 == 0 { *e } else { -*e };
    }
    p0.data_mut()[8] = 0.0;
    p0.data_mut()[9] = f32::NAN;
    p0.data_mut()[10] = 123.0;
    p0.data_mut()[11] = 321.0;
    awmvs_io::write_pfm(&pred_dir.join("00000000.pfm"), &p0).unwrap();
    awmvs_io::write_pfm(&pred_dir.join("00000002.pfm"), &gt2).unwrap();
    // No view 7 in the scene: ignored and listed.
    awmvs_io::write_pfm(&pred_dir.join("00000007.pfm"), &gt2).unwrap();
    scene
}

#[test]
fn hand_built_maps_with_a_missing_prediction() {
    let dir = tempfile::tempdir().unwrap();
    let (root, pred) = (dir.path().join("scene"), dir.path().join("pred"));
    std::fs::create_dir_all(&pred).unwrap();
    let scene = hand_built(&root, &pred);
    let r = eval_depth(&pred, &scene, &DepthEvalConfig::default()).unwrap();
    assert_eq!(r.views.len(), 3);
    assert_eq!(r.missing_predictions, vec![1]);
    assert_eq!(r.unmatched_predictions, vec![pred.join("00000007.pfm")]);

    let v0 = &r.views[0];
    assert_eq!(v0.depth_interval, 2.5);
    let s = &v0.stats;
    assert_eq!((s.gt_valid, s.covered), (10, 8));
    assert_eq!(s.coverage, 0.8);
    assert_eq!(s.mean_abs_error, Some(2.5));
    assert_eq!(s.median_abs_error, Some(1.75));
    assert_eq!(s.mean_abs_error_intervals, Some(1.0));
    let shares: Vec<f64> = s.abs_thresholds.iter().map(|t| t.share).collect();
    assert_eq!(shares, vec![0.3, 0.5, 0.7]); // ≤ 1, 2, 4 (of 10: misses count)
    let shares: Vec<f64> = s.interval_thresholds.iter().map(|t| t.share).collect();
    assert_eq!(shares, vec![0.5, 0.7]); // ≤ 2.5, 7.5

    let v1 = &r.views[1];
    assert_eq!(v1.prediction, None);
    assert_eq!(v1.depth_interval, 2.0);
    assert_eq!(
        (v1.stats.gt_valid, v1.stats.covered, v1.stats.coverage),
        (12, 0, 0.0)
    );
    assert_eq!(v1.stats.mean_abs_error, None);
    assert!(v1.stats.abs_thresholds.iter().all(|t| t.share == 0.0));

    let v2 = &r.views[2];
    assert_eq!(v2.depth_interval, 5.0);
    assert_eq!(v2.stats.mean_abs_error, Some(0.0));
    assert!(v2.stats.interval_thresholds.iter().all(|t| t.share == 1.0));

    // Pooled: 26 GT-valid pixels, 12 covered.
    let o = &r.overall;
    assert_eq!((o.gt_valid, o.covered), (26, 12));
    assert!(close(o.coverage, 12.0 / 26.0));
    assert!(close(o.mean_abs_error.unwrap(), 20.0 / 12.0));
    assert_eq!(o.median_abs_error, Some(0.75));
    assert!(close(o.mean_abs_error_intervals.unwrap(), 8.0 / 12.0));
    assert!(close(o.abs_thresholds[0].share, 7.0 / 26.0));
    assert!(close(o.interval_thresholds[0].share, 9.0 / 26.0));
    // Histogram over [0, 8): 12 covered pixels, the error of 8 in the overflow bar.
    assert_eq!(r.histogram.total(), 12);
    assert_eq!(r.histogram.overflow, 1);
    assert_eq!(r.histogram.upper, 8.0);
    // JSON round trip and table.
    let j = serde_json::to_value(&r).unwrap();
    assert_eq!(j["views"][0]["coverage"], 0.8);
    assert!(j["views"][1]["mean_abs_error"].is_null());
    let t = r.table();
    assert!(t.contains("1*") && t.contains("all"), "{t}");
}

#[test]
fn size_mismatch_names_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let (root, pred) = (dir.path().join("scene"), dir.path().join("pred"));
    std::fs::create_dir_all(&pred).unwrap();
    let scene = hand_built(&root, &pred);
    awmvs_io::write_pfm(&pred.join("00000001.pfm"), &DepthMap::filled(2, 3, 1.0)).unwrap();
    let e = eval_depth(&pred, &scene, &DepthEvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("00000001.pfm") && e.contains("2x3") && e.contains("4x3") && e.contains("cams/"),
        "{e}"
    );
}

#[test]
fn depth_est_subfolder_and_no_predictions() {
    let dir = tempfile::tempdir().unwrap();
    let (root, out) = (dir.path().join("scene"), dir.path().join("out"));
    let sub = out.join("depth_est");
    std::fs::create_dir_all(&sub).unwrap();
    let scene = hand_built(&root, &sub);
    let r = eval_depth(&out, &scene, &DepthEvalConfig::default()).unwrap();
    assert_eq!(r.overall.covered, 12);
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = eval_depth(&empty, &scene, &DepthEvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("NNNNNNNN.pfm"), "{e}");
}

#[test]
fn synthetic_scene_gt_as_prediction_is_perfect() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = awmvs_synth::SynthConfig {
        num_views: 3,
        width: 48,
        height: 36,
        ..Default::default()
    };
    let synth = awmvs_synth::generate(&cfg).unwrap();
    let root = dir.path().join("scene");
    awmvs_synth::write_scene(&synth, &root, &cfg).unwrap();
    let pred = dir.path().join("pred");
    for (i, d) in synth.depths.iter().enumerate() {
        // The GT itself: every pixel covered, every error exactly 0.
        awmvs_io::write_pfm(&pred.join(format!("{i:08}.pfm")), d).unwrap();
    }
    let files = awmvs_io::locate(&root, None).unwrap();
    let scene = awmvs_io::load_scene(&files, CamFormat::Mvsnet).unwrap();
    let c = DepthEvalConfig {
        abs_thresholds: vec![1e-6],
        ..Default::default()
    };
    let r = eval_depth(&pred, &scene, &c).unwrap();
    assert_eq!(r.views.len(), 3);
    assert!(r.overall.gt_valid > 0);
    assert_eq!(r.overall.coverage, 1.0);
    assert_eq!(r.overall.mean_abs_error, Some(0.0));
    assert_eq!(r.overall.abs_thresholds[0].share, 1.0);
    for v in &r.views {
        // Synth writes 4-value lines: interval = (max − min)/(num − 1).
        let DepthLine::Full { min, max, num, .. } = scene.cams[v.view].depth else {
            panic!("expected a 4-value depth line");
        };
        assert!(close(v.depth_interval, (max - min) / (num - 1) as f64));
    }
}

/// A 16x12 prediction (×4 smaller, `awmvs predict`'s layout with `cams/`) against a 64x48 GT
/// plane `z = 500 + x + 2y` with a step of +100 from GT column 30 and a hole at GT (10, 10).
/// Every expected number is worked out from MVSNet's ×4 rule — prediction pixel (u, v) sits at
/// GT (4u + 1.5, 4v + 1.5) — without the cameras.
#[test]
fn lower_resolution_prediction_is_scored_at_its_pixels_through_the_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("scene");
    let plane = |x: f64, y: f64| 500.0 + x + 2.0 * y + if x >= 30.0 { 100.0 } else { 0.0 };
    let mut gt = DepthMap::from_fn(64, 48, |c, r| plane(c as f64, r as f64) as f32);
    *gt.at_mut(10, 10) = 0.0;
    let k = DMat3::from_cols(
        DVec3::new(60.0, 0.0, 0.0),
        DVec3::new(0.0, 60.0, 0.0),
        DVec3::new(31.5, 23.5, 1.0),
    );
    let scene_cam = Camera::new(k, DMat3::IDENTITY, DVec3::new(0.5, 0.0, 0.0)).unwrap();
    let line = DepthLine::Full {
        min: 400.0,
        interval: 2.0,
        num: 151,
        max: 700.0,
    };
    for i in 0..2 {
        let cam = MvsCam {
            camera: scene_cam,
            depth: line,
        };
        awmvs_io::write_cam(&awmvs_io::mvsnet_cam_path(&root, i), &cam).unwrap();
        let img = RgbImage::filled(64, 48, [128, 128, 128]);
        awmvs_io::write_png_rgb8(&awmvs_io::mvsnet_image_path(&root, i, "png"), &img).unwrap();
        awmvs_io::write_pfm(&awmvs_io::mvsnet_depth_path(&root, i), &gt).unwrap();
    }
    let pairs = PairList {
        entries: vec![
            PairEntry {
                ref_id: 0,
                sources: vec![(1, 1.0)],
            },
            PairEntry {
                ref_id: 1,
                sources: vec![(0, 1.0)],
            },
        ],
    };
    awmvs_io::write_pair(&awmvs_io::mvsnet_pair_path(&root), &pairs).unwrap();
    let scene =
        awmvs_io::load_scene(&awmvs_io::locate(&root, None).unwrap(), CamFormat::Mvsnet).unwrap();

    // The prediction: the plane at the mapped point plus 0.5·(u mod 5), nothing at (0, 0).
    let out = dir.path().join("out");
    let small = scene_cam.resized((64, 48), (16, 12)).unwrap();
    let err = |u: usize| 0.5 * (u % 5) as f64;
    let at = |u: usize, v: usize| (4.0 * u as f64 + 1.5, 4.0 * v as f64 + 1.5);
    let mut pred = DepthMap::from_fn(16, 12, |u, v| {
        let (x, y) = at(u, v);
        (plane(x, y) + err(u)) as f32
    });
    *pred.at_mut(0, 0) = 0.0;
    awmvs_io::write_pfm(&out.join("depth/00000000.pfm"), &pred).unwrap();
    let cam = MvsCam {
        camera: small,
        depth: line,
    };
    awmvs_io::write_cam(&out.join("cams/00000000_cam.txt"), &cam).unwrap();

    // Independently: GT is undefined where its 2x2 neighbourhood straddles the step (GT
    // columns 29|30, i.e. u = 7) or holds the hole (GT 9..10 x 9..10, i.e. (2, 2)).
    let (mut gt_valid, mut errors) = (0usize, Vec::new());
    for v in 0..12 {
        for u in 0..16 {
            let (x, y) = at(u, v);
            let straddles = x.floor() < 30.0 && x.ceil() >= 30.0;
            let hole =
                (x.floor()..=x.ceil()).contains(&10.0) && (y.floor()..=y.ceil()).contains(&10.0);
            if straddles || hole {
                continue;
            }
            gt_valid += 1;
            if (u, v) != (0, 0) {
                errors.push(err(u));
            }
        }
    }
    assert_eq!(gt_valid, 16 * 12 - 12 - 1);
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let within_1 = errors.iter().filter(|&&e| e <= 1.0).count() as f64 / gt_valid as f64;

    // Passing OUT or OUT/depth finds the same cameras.
    for pred_dir in [out.clone(), out.join("depth")] {
        let r = eval_depth(&pred_dir, &scene, &DepthEvalConfig::default()).unwrap();
        let v0 = &r.views[0];
        assert!(v0.resampled_gt);
        assert_eq!((v0.width, v0.height), (16, 12));
        assert_eq!(v0.stats.gt_valid, gt_valid);
        assert_eq!(v0.stats.covered, errors.len());
        // The GT is f32 and the bilinear sample of a plane exact up to f32 rounding.
        let m = v0.stats.mean_abs_error.unwrap();
        assert!((m - mean).abs() < 1e-3, "{m} vs {mean}");
        assert!(
            (v0.stats.abs_thresholds[0].share - within_1).abs() < 1e-12,
            "{:?}",
            v0.stats.abs_thresholds
        );
        assert_eq!(r.missing_predictions, vec![1]);
        assert!(r.table().contains("views [0]"), "{}", r.table());
    }

    // Without the cameras the sizes cannot be related; with another pose neither.
    std::fs::remove_file(out.join("cams/00000000_cam.txt")).unwrap();
    let e = eval_depth(&out, &scene, &DepthEvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("16x12") && e.contains("64x48") && e.contains("cams/"),
        "{e}"
    );
    let moved = Camera::new(small.k(), DMat3::IDENTITY, DVec3::new(0.6, 0.0, 0.0)).unwrap();
    let cam = MvsCam {
        camera: moved,
        depth: line,
    };
    awmvs_io::write_cam(&out.join("cams/00000000_cam.txt"), &cam).unwrap();
    let e = eval_depth(&out, &scene, &DepthEvalConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("another pose"), "{e}");
}
