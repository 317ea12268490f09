//! Point-cloud metrics: analytic cases, thinning properties, mask/plane filtering, and the
//! golden numbers computed by scipy's cKDTree (tests/eval_agreement.py write-data).

use awmvs_eval::{ObsMask, PointEvalConfig, downsample, eval_points, read_plane};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/eval")
        .join(name)
}

fn cfg(max_dist: f64, tau: &[f64]) -> PointEvalConfig {
    PointEvalConfig {
        downsample: 0.0,
        max_dist,
        tau: tau.to_vec(),
        ..Default::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1e-12)
}

/// A planar grid of spacing 1 at z = 0.
fn grid(n: usize) -> Vec<[f32; 3]> {
    (0..n * n)
        .map(|i| [(i % n) as f32, (i / n) as f32, 0.0])
        .collect()
}

#[test]
fn shifted_copy_has_the_shift_as_accuracy_and_completeness() {
    let gt = grid(30);
    let shift = 0.25f32; // exact in f32; neighbours on the grid are ≥ 1 away
    let pred: Vec<[f32; 3]> = gt.iter().map(|p| [p[0], p[1], p[2] + shift]).collect();
    let r = eval_points(&pred, &gt, &cfg(20.0, &[0.2, 0.3]), None, None)
        .unwrap()
        .report;
    assert_eq!(r.accuracy, Some(0.25));
    assert_eq!(r.completeness, Some(0.25));
    assert_eq!(r.overall, Some(0.25));
    assert_eq!(r.accuracy_median, Some(0.25));
    // Below τ = 0.2 nothing, below 0.3 everything.
    assert_eq!(
        (
            r.scores[0].precision,
            r.scores[0].recall,
            r.scores[0].fscore
        ),
        (0.0, 0.0, 0.0)
    );
    assert_eq!(
        (
            r.scores[1].precision,
            r.scores[1].recall,
            r.scores[1].fscore
        ),
        (1.0, 1.0, 1.0)
    );
}

#[test]
fn a_subset_is_accurate_and_its_completeness_is_computable() {
    // GT on a line x = 0..99; prediction x = 0..59. GT point x ≥ 60 is x − 59 away.
    let gt: Vec<[f32; 3]> = (0..100).map(|x| [x as f32, 0.0, 0.0]).collect();
    let pred = gt[..60].to_vec();
    let r = eval_points(&pred, &gt, &cfg(1000.0, &[0.5]), None, None)
        .unwrap()
        .report;
    assert_eq!(r.accuracy, Some(0.0));
    // Σ_{j=1}^{40} j / 100 = 40·41/200.
    assert!(close(r.completeness.unwrap(), 8.2, 1e-12), "{r:?}");
    assert_eq!(r.scores[0].precision, 1.0);
    assert_eq!(r.scores[0].recall, 0.6);
    // With the outlier cut at 20, distances 20..40 leave the mean: 60 zeros and 1..19.
    let r = eval_points(&pred, &gt, &cfg(20.0, &[0.5]), None, None)
        .unwrap()
        .report;
    assert!(close(r.completeness.unwrap(), 190.0 / 79.0, 1e-12), "{r:?}");
    assert_eq!(r.counts.completeness_below_max_dist, 79);
    // …but they still count as misses for recall.
    assert_eq!(r.scores[0].recall, 0.6);
}

#[test]
fn fscore_on_a_constructed_case() {
    // GT on x = 0..9; prediction above each GT point at height 0.1 (6 points) or 0.9 (4),
    // plus 5 points 50 away (beyond max_dist).
    let gt: Vec<[f32; 3]> = (0..10).map(|x| [x as f32, 0.0, 0.0]).collect();
    let mut pred: Vec<[f32; 3]> = (0..10)
        .map(|x| [x as f32, if x < 6 { 0.125 } else { 0.875 }, 0.0])
        .collect();
    pred.extend((0..5).map(|x| [x as f32, 50.0, 0.0]));
    let r = eval_points(&pred, &gt, &cfg(20.0, &[0.5, 5.0]), None, None)
        .unwrap()
        .report;
    let s = r.scores[0];
    assert_eq!((s.precision, s.recall), (6.0 / 15.0, 0.6));
    assert!(close(s.fscore, 2.0 * 0.4 * 0.6 / 1.0, 1e-12));
    let s = r.scores[1];
    assert_eq!((s.precision, s.recall, s.fscore), (10.0 / 15.0, 1.0, 0.8));
    assert!(close(
        r.accuracy.unwrap(),
        (6.0 * 0.125 + 4.0 * 0.875) / 10.0,
        1e-12
    ));
    assert_eq!(r.counts.accuracy_below_max_dist, 10);
    // The JSON keys are the issue's, with τ as written.
    let j = r.to_json();
    for k in [
        "accuracy",
        "completeness",
        "overall",
        "precision@0.5",
        "recall@5",
        "fscore@5",
    ] {
        assert!(j.get(k).is_some(), "missing {k} in {j}");
    }
    assert_eq!(j["fscore@5"], 0.8);
}

fn random_cloud(n: usize, seed: u64, extent: [f32; 3]) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            [
                f64::from(rng.random::<f32>() * extent[0]),
                f64::from(rng.random::<f32>() * extent[1]),
                f64::from(rng.random::<f32>() * extent[2]),
            ]
        })
        .collect()
}

fn d2(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

#[test]
fn thinning_spacing_maximality_and_determinism() {
    let pts = random_cloud(6000, 1, [2.0, 2.0, 0.3]);
    let s = 0.2;
    let kept = downsample(&pts, s, 42);
    assert!(kept.len() > 100 && kept.len() < pts.len(), "{}", kept.len());
    assert!(
        kept.windows(2).all(|w| w[0] < w[1]),
        "ascending, no duplicates"
    );
    // No two kept points within s.
    for (a, &i) in kept.iter().enumerate() {
        for &j in &kept[a + 1..] {
            assert!(d2(&pts[i], &pts[j]) > s * s, "{i} and {j} closer than {s}");
        }
    }
    // Every dropped point has a kept point within s (greedy maximality).
    let set: std::collections::HashSet<usize> = kept.iter().copied().collect();
    for i in (0..pts.len()).filter(|i| !set.contains(i)) {
        assert!(
            kept.iter().any(|&k| d2(&pts[i], &pts[k]) <= s * s),
            "{i} dropped alone"
        );
    }
    assert_eq!(downsample(&pts, s, 42), kept, "same seed, same points");
    assert_ne!(
        downsample(&pts, s, 43),
        kept,
        "the seed orders the greedy pass"
    );
    assert_eq!(
        downsample(&pts, 0.0, 42).len(),
        pts.len(),
        "0 disables thinning"
    );
}

#[test]
fn thinning_inside_eval_and_thread_count_independence() {
    let pred: Vec<[f32; 3]> = random_cloud(20000, 5, [10.0, 10.0, 1.0])
        .iter()
        .map(|p| p.map(|v| v as f32))
        .collect();
    let gt: Vec<[f32; 3]> = random_cloud(15000, 6, [10.0, 10.0, 1.0])
        .iter()
        .map(|p| p.map(|v| v as f32))
        .collect();
    let c = PointEvalConfig {
        downsample: 0.2,
        seed: 9,
        tau: vec![0.1, 0.3],
        ..Default::default()
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| eval_points(&pred, &gt, &c, None, None).unwrap())
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.report, b.report);
    assert_eq!(a.downsampled, b.downsampled);
    assert!(a.report.counts.pred_downsampled < pred.len());
    assert_eq!(a.report.counts.pred_downsampled, a.downsampled.len());
    // The thinned indices are those of `downsample` on the same points.
    let f: Vec<[f64; 3]> = pred.iter().map(|p| p.map(f64::from)).collect();
    assert_eq!(a.downsampled, downsample(&f, 0.2, 9));
}

#[test]
fn mask_inbound_box_and_plane_on_a_hand_written_mask() {
    // Voxels x = 0, 1, 2 (Res 1, BB from 0); only 0 and 2 observed.
    let mask = ObsMask::new(
        [3, 1, 1],
        vec![true, false, true],
        [0.0; 3],
        [2.0, 0.0, 0.0],
        1.0,
    )
    .unwrap();
    let plane = [0.0, 0.0, 1.0, 1.0]; // z > −1
    let pred: Vec<[f32; 3]> = vec![
        [0.0, 0.0, 0.125],
        [1.0, 0.0, 0.5],
        [2.0, 0.0, 0.25],
        [1000.0, 0.0, 0.0], // outside the inbound box [−60, 2 + 120)
    ];
    let gt: Vec<[f32; 3]> = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [1.0, 0.0, -5.0],     // below the plane: not scored for completeness
        [1000.0, 0.0, 0.375], // near the dropped far point: must not find it
    ];
    let c = PointEvalConfig {
        downsample: 0.0,
        tau: vec![0.3],
        ..Default::default()
    };
    let e = eval_points(&pred, &gt, &c, Some(&mask), Some(plane)).unwrap();
    let r = &e.report;
    assert_eq!(r.counts.pred_inbound, 3);
    assert_eq!(r.counts.pred_in_mask, 2);
    assert_eq!(r.counts.gt_above_plane, 4);
    assert_eq!(e.pred_to_gt, vec![0.125, 0.25]);
    assert_eq!(r.accuracy, Some(0.1875));
    // GT → inbound prediction: 0.125, 0.5 (the unobserved point still counts), 0.25, ~998.
    assert_eq!(&e.gt_to_pred[..3], &[0.125, 0.5, 0.25]);
    assert!(e.gt_to_pred[3] > 900.0);
    assert!(close(r.completeness.unwrap(), 0.875 / 3.0, 1e-12));
    assert_eq!(r.scores[0].recall, 0.5);
    assert_eq!(r.scores[0].precision, 1.0);
    // Without mask and plane every point counts.
    let r = eval_points(&pred, &gt, &c, None, None).unwrap().report;
    assert_eq!((r.counts.pred_in_mask, r.counts.gt_above_plane), (4, 5));
}

#[test]
fn non_finite_points_are_dropped_and_empty_inputs_handled() {
    let gt = grid(5);
    let mut pred = gt.clone();
    pred.push([f32::NAN, 0.0, 0.0]);
    pred.push([0.0, f32::INFINITY, 0.0]);
    let r = eval_points(&pred, &gt, &cfg(20.0, &[0.5]), None, None)
        .unwrap()
        .report;
    assert_eq!(r.counts.pred_nonfinite, 2);
    assert_eq!(r.accuracy, Some(0.0));
    // An empty prediction: no accuracy, no completeness, zero scores, no panic.
    let r = eval_points(&[], &gt, &cfg(20.0, &[0.5]), None, None)
        .unwrap()
        .report;
    assert_eq!((r.accuracy, r.completeness, r.overall), (None, None, None));
    assert_eq!(r.scores[0].fscore, 0.0);
    assert!(r.to_json()["accuracy"].is_null());
    // An empty GT is an error.
    let e = eval_points(&gt, &[], &cfg(20.0, &[0.5]), None, None).unwrap_err();
    assert!(e.to_string().contains("ground-truth"), "{e}");
}

#[test]
fn golden_numbers_from_scipy() {
    let golden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("golden.json")).unwrap()).unwrap();
    let gt = awmvs_io::read_ply(&data("golden_gt.ply"))
        .unwrap()
        .positions;
    let pred = awmvs_io::read_ply(&data("golden_pred.ply"))
        .unwrap()
        .positions;
    let plane = read_plane(&data("golden_plane.mat")).unwrap();
    let c = PointEvalConfig {
        downsample: 0.0,
        max_dist: golden["config"]["max_dist"].as_f64().unwrap(),
        tau: golden["config"]["tau"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect(),
        inbound_margin: golden["config"]["inbound_margin"].as_f64().unwrap(),
        ..Default::default()
    };
    for mask_file in ["golden_obsmask.mat", "golden_obsmask_plain.mat"] {
        let mask = ObsMask::read(&data(mask_file)).unwrap();
        let dims: Vec<usize> = mask.dims().to_vec();
        assert_eq!(serde_json::json!(dims), golden["mask_dims"]);
        assert_eq!(
            mask.count_observed() as u64,
            golden["mask_observed"].as_u64().unwrap()
        );
        for (case, m, p) in [
            ("masked", Some(&mask), Some(plane)),
            ("unmasked", None, None),
        ] {
            let ours = eval_points(&pred, &gt, &c, m, p).unwrap().report.to_json();
            let want = golden[case].as_object().unwrap();
            for (k, v) in want {
                if k == "counts" {
                    for (ck, cv) in v.as_object().unwrap() {
                        assert_eq!(&ours["counts"][ck], cv, "{case} count {ck}");
                    }
                    continue;
                }
                let (a, b) = (ours[k].as_f64().unwrap(), v.as_f64().unwrap());
                assert!(close(a, b, 1e-9), "{case} {k}: ours {a}, scipy {b}");
            }
        }
    }
}
