//! `awmvs fuse` end to end on a synthetic scene whose GT depth maps stand in for predictions.

mod common;
use common::text;

use std::path::Path;
use std::process::Output;

/// A synthetic scene laid out as `awmvs predict` output: its GT depths as `depth/`.
fn prediction_folder(dir: &Path) {
    let d = dir.to_str().unwrap();
    let o = awmvs(&[
        "synth", "--out", d, "--views", "4", "--width", "96", "--height", "80", "--seed", "3",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::rename(dir.join("depths"), dir.join("depth")).unwrap();
}

#[test]
fn fuse_writes_the_cloud_masks_and_config_and_prints_a_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    prediction_folder(dir);
    let o = awmvs(&["fuse", dir.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("total") && t.contains("wrote"), "{t}");
    assert!(
        t.contains("photometric filter"),
        "no-confidence note missing: {t}"
    );
    let ply = std::fs::read(dir.join("points.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    let head = String::from_utf8_lossy(&ply[..ply.len().min(400)]).into_owned();
    assert!(
        head.contains("property uchar red") && head.contains("property float num_views"),
        "{head}"
    );
    for kind in ["photo", "geo", "final"] {
        assert!(
            dir.join("masks")
                .join(format!("00000003_{kind}.png"))
                .is_file()
        );
    }
    let cfg = std::fs::read_to_string(dir.join("fusion.toml")).unwrap();
    assert!(
        cfg.contains("conf_threshold = 0.25") && cfg.contains("method = \"dynamic\""),
        "{cfg}"
    );

    // Flags override the config file; the written config says what was used.
    let o = awmvs(&[
        "fuse",
        dir.to_str().unwrap(),
        "--config",
        dir.join("fusion.toml").to_str().unwrap(),
        "--method",
        "visibility",
        "--min-source-views",
        "2",
        "--stride",
        "2",
        "--ascii",
        "--no-masks",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let cfg = std::fs::read_to_string(dir.join("fusion.toml")).unwrap();
    assert!(
        cfg.contains("method = \"visibility\"") && cfg.contains("stride = 2"),
        "{cfg}"
    );
    let ply = std::fs::read(dir.join("points.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat ascii 1.0\n"));
}

#[test]
fn fuse_errors_name_the_problem() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let o = awmvs(&["fuse", dir.to_str().unwrap()]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("depth") && t.contains("missing"), "{t}");

    prediction_folder(dir);
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "conf_treshold = 0.3\n").unwrap();
    let o = awmvs(&[
        "fuse",
        dir.to_str().unwrap(),
        "--config",
        bad.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert!(
        !o.status.success() && t.contains("bad.toml") && t.contains("conf_treshold"),
        "{t}"
    );

    let o = awmvs(&["fuse", dir.to_str().unwrap(), "--conf-threshold", "2"]);
    // No confidence maps: the threshold has nothing to filter, so this still succeeds.
    assert!(o.status.success(), "{}", text(&o));
    let o = awmvs(&["fuse", dir.to_str().unwrap(), "--stride", "0"]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("stride"), "{t}");
}

fn awmvs(args: &[&str]) -> Output {
    common::awmvs(args, Path::new("."))
}
