//! `awmvs import-colmap` end to end: a COLMAP model of a synthetic scene → a scene that
//! `awmvs info` accepts and `awmvs reconstruct` runs on.

#[path = "../../awmvs-colmap/tests/support/mod.rs"]
mod support;

mod common;
use common::{awmvs, text};

#[test]
fn import_then_info_and_reconstruct() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = support::small_config(4, 40, 32);
    let scene = awmvs_synth::generate(&cfg).unwrap();
    let root = tmp.path().join("fötos 1");
    support::write_model(
        &scene,
        &cfg,
        &root.join("dense/sparse"),
        &root.join("dense/images"),
        false,
    );
    let o = awmvs(
        &[
            "import-colmap",
            "dense/sparse",
            "dense/images",
            "--out",
            "scene",
            "--depth-num",
            "auto",
            "--max-sources",
            "3",
        ],
        &root,
    );
    assert!(o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("skipping COLMAP image 7 ('zz lonely.png')"),
        "{err}"
    );
    assert!(err.contains("imported 4 views (1 skipped)"), "{err}");
    let saved = std::fs::read_to_string(root.join("scene/import.toml")).unwrap();
    assert!(saved.contains("depth_num = \"auto\""), "{saved}");
    assert!(saved.contains("max_sources = 3"), "{saved}");

    let o = awmvs(&["info", "scene", "--per-view"], &root);
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("4 views"), "{out}");
    assert!(out.contains("40x32"), "{out}");
    assert!(out.contains("max 3"), "{out}");

    // A second import into the same folder needs --overwrite.
    let o = awmvs(
        &[
            "import-colmap",
            "dense/sparse",
            "dense/images",
            "--out",
            "scene",
        ],
        &root,
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--overwrite"),
        "{}",
        text(&o)
    );

    std::fs::write(
        root.join("r.toml"),
        "[predict]\nviews = 3\ndepth_num = 6\n[fusion]\nconf_threshold = 0.0\n",
    )
    .unwrap();
    let o = awmvs(
        &[
            "reconstruct",
            "scene",
            "--out",
            "r",
            "--random-init",
            "--config",
            "r.toml",
        ],
        &root,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    // An untrained network: a tiny cloud or fusion's clear "nothing left"; never a crash.
    assert!(
        o.status.success() || err.contains("nothing left after filtering"),
        "{}",
        text(&o)
    );
    assert!(root.join("r/depth/00000003.pfm").exists(), "{}", text(&o));
}

#[test]
fn distorted_model_fails_naming_the_undistorter() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = support::small_config(3, 40, 32);
    let scene = awmvs_synth::generate(&cfg).unwrap();
    support::write_model(
        &scene,
        &cfg,
        &tmp.path().join("sp"),
        &tmp.path().join("im"),
        true,
    );
    // Turn the (zero-distortion) OPENCV camera of view 1 into a distorted one.
    let p = tmp.path().join("sp/cameras.bin");
    let mut d = std::fs::read(&p).unwrap();
    // Records: 8-byte count, then id, model, w, h and params; view 0 is PINHOLE (56 bytes).
    let k1 = 8 + 56 + 4 + 4 + 8 + 8 + 4 * 8;
    d[k1..k1 + 8].copy_from_slice(&0.02f64.to_le_bytes());
    std::fs::write(&p, d).unwrap();
    let o = awmvs(&["import-colmap", "sp", "im", "--out", "s"], tmp.path());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("camera 5 (OPENCV"), "{err}");
    assert!(err.contains("colmap image_undistorter"), "{err}");
    assert!(!tmp.path().join("s").exists());
}
