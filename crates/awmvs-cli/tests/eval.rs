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

/// Images a few pixels apart in size (as COLMAP's undistorter writes them): `info` accepts the
/// scene, predict → fuse → eval run on it, and predictions at half the size are scored against
/// the full-size GT through the cameras.
#[test]
fn images_of_different_sizes_run_through_info_predict_fuse_and_eval() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "4", "--width", "64", "--height", "48",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    // Views 1 and 2 lose their last columns and rows: K is unchanged by such a crop.
    for (v, (w, h)) in [(1usize, (63usize, 47usize)), (2, (61, 46))] {
        let img_path = d.join(format!("s/images/{v:08}.png"));
        let img = awmvs_io::read_rgb8(&img_path).unwrap();
        let small = awmvs_core::Grid::from_fn(w, h, |c, r| *img.at(c, r));
        awmvs_io::write_png_rgb8(&img_path, &small).unwrap();
        let gt_path = d.join(format!("s/depths/{v:08}.pfm"));
        let gt = awmvs_io::read_depth_pfm(&gt_path).unwrap();
        let small = awmvs_core::Grid::from_fn(w, h, |c, r| *gt.at(c, r));
        awmvs_io::write_pfm(&gt_path, &small).unwrap();
    }
    let o = awmvs(&["info", "s"], d);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("3 sizes: 61x46 (1), 63x47 (1), 64x48 (2)"),
        "{out}"
    );
    let o = awmvs(
        &[
            "reconstruct",
            "s",
            "--out",
            "r",
            "--method",
            "plane-sweep",
            "--depth-num",
            "16",
            "--max-width",
            "32",
            "--max-height",
            "24",
        ],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(d.join("r/points.ply").is_file());
    let o = awmvs(&["eval", "depth", "r", "s", "--json", "e.json"], d);
    assert!(o.status.success(), "{}", text(&o));
    let j = json(&d.join("e.json"));
    // About half size (each view fitted into 32x24 on its own, multiples of 4), GT sampled
    // through the two cameras. The plane sweep (16 planes at 32x24) is coarse: most pixels
    // within 4 units (it gets 84% at this size, 93% at full size).
    for v in 0..4 {
        let r = &j["views"][v];
        let (w, h) = (r["width"].as_u64().unwrap(), r["height"].as_u64().unwrap());
        assert!(
            w <= 32 && h <= 24 && w % 4 == 0 && h % 4 == 0 && w >= 28,
            "{w}x{h}"
        );
        assert_eq!(r["resampled_gt"], true);
        assert!(r["coverage"].as_f64().unwrap() > 0.9, "view {v}: {r}");
    }
    let within_4 = j["overall"]["abs_thresholds"][2]["share"].as_f64().unwrap();
    assert!(within_4 > 0.6, "{within_4}");
}
