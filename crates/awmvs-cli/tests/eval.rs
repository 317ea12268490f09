//! End-to-end tests of `awmvs eval`: synth a scene, score its GT against itself (perfect
//! numbers), a missing prediction, and the points JSON keys and files.

mod common;
use common::{awmvs, text};

use std::path::Path;

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn eval_depth_and_points_on_a_synthetic_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "3", "--width", "48", "--height", "36",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    // Predictions = GT for views 0 and 1; view 2 has none (all misses).
    std::fs::create_dir_all(d.join("pred")).unwrap();
    for v in 0..2 {
        let name = format!("{v:08}.pfm");
        std::fs::copy(d.join("s/depths").join(&name), d.join("pred").join(&name)).unwrap();
    }
    let o = awmvs(
        &[
            "eval",
            "depth",
            "pred",
            "s",
            "--json",
            "depth.json",
            "--abs-thresholds",
            "0.01,0.1",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("2*") && out.contains("all"), "{out}");
    let j = json(&d.join("depth.json"));
    assert_eq!(j["views"][0]["coverage"], 1.0);
    assert_eq!(j["views"][0]["mean_abs_error"], 0.0);
    assert_eq!(j["views"][2]["coverage"], 0.0);
    assert_eq!(j["missing_predictions"], serde_json::json!([2]));
    assert!(j["overall"]["coverage"].as_f64().unwrap() < 1.0);
    assert!(d.join("depth_histogram.png").is_file());

    // The GT cloud against itself: perfect at every τ.
    let o = awmvs(
        &[
            "eval",
            "points",
            "s/gt_points.ply",
            "s/gt_points.ply",
            "--tau",
            "0.01,5",
            "--downsample",
            "0",
            "--json",
            "points.json",
            "--save-downsampled",
            "thin.ply",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    let j = json(&d.join("points.json"));
    for k in ["accuracy", "completeness", "overall"] {
        assert_eq!(j[k], 0.0, "{k} in {j}");
    }
    assert_eq!(j["fscore@5"], 1.0);
    assert_eq!(j["precision@0.01"], 1.0);
    assert!(d.join("points_histogram.png").is_file());
    assert!(d.join("thin.ply").is_file());
}

#[test]
fn eval_errors_name_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(&["eval", "points", "nope.ply", "gt.ply"], tmp.path());
    assert!(!o.status.success());
    assert!(text(&o).contains("nope.ply"), "{}", text(&o));
    let o = awmvs(
        &["eval", "points", "a.ply", "b.ply", "--tau", "0"],
        tmp.path(),
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("tau"), "{}", text(&o));
}
