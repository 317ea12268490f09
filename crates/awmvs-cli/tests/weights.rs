//! The built-in weights against the two baselines of issue 4 on a held-out synthetic scene:
//! they must beat the untrained network and the classical plane sweep over the same planes.
//! (The full comparison over several scenes is `benches/compare_depth_methods.sh`; its numbers
//! are in weights/PROVENANCE.md.)

mod common;
use common::{awmvs, check};

use std::path::Path;

/// `(MAE in scene intervals, share within 3 intervals)` of `method_args` on scene `s`.
fn score(dir: &Path, name: &str, method_args: &[&str]) -> (f64, f64) {
    let mut args = vec![
        "predict",
        "s",
        "--out",
        name,
        "--views",
        "3",
        "--depth-num",
        "48",
    ];
    args.extend_from_slice(method_args);
    check(&awmvs(&args, dir));
    let json = format!("{name}.json");
    check(&awmvs(&["eval", "depth", name, "s", "--json", &json], dir));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(&json)).unwrap()).unwrap();
    let overall = &report["overall"];
    let mae = overall["mean_abs_error_intervals"].as_f64().unwrap();
    let within_3 = overall["interval_thresholds"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["threshold"].as_f64() == Some(3.0))
        .unwrap()["share"]
        .as_f64()
        .unwrap();
    (mae, within_3)
}

#[test]
fn builtin_weights_beat_the_untrained_network_and_the_plane_sweep() {
    let tmp = tempfile::tempdir().unwrap();
    // Seed 9001 is not among the training scenes (configs/train_ship.toml: seeds from 2026).
    check(&awmvs(
        &[
            "synth", "--out", "s", "--views", "5", "--width", "160", "--height", "128", "--seed",
            "9001",
        ],
        tmp.path(),
    ));
    let trained = score(tmp.path(), "trained", &[]);
    let untrained = score(tmp.path(), "untrained", &["--random-init"]);
    let sweep = score(tmp.path(), "sweep", &["--method", "plane-sweep"]);
    let table = format!("trained {trained:?}, untrained {untrained:?}, plane sweep {sweep:?}");
    assert!(trained.0 < 0.5 * sweep.0, "MAE: {table}");
    assert!(trained.0 < 0.2 * untrained.0, "MAE: {table}");
    assert!(trained.1 > sweep.1, "within 3 intervals: {table}");
    assert!(trained.1 > untrained.1, "within 3 intervals: {table}");
}
