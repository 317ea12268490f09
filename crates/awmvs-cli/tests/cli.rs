//! End-to-end tests of the `awmvs` binary: synth → info, readback, and clear failures.

mod common;
use common::{awmvs, text};

#[test]
fn synth_then_info_succeeds_and_reads_back_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "4", "--width", "64", "--height", "48", "--seed", "3",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = awmvs(
        &["info", "s", "--per-view", "--json", "info.json"],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("4 views"), "{out}");
    assert!(out.contains("64x48"), "{out}");
    assert!(out.contains("4 GT depth maps"), "{out}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("info.json")).unwrap())
            .unwrap();
    assert_eq!(json["num_views"], 4);
    assert_eq!(json["depth_ranges"].as_array().unwrap().len(), 4);

    // What was written is what the generator made, bit for bit.
    let cfg = awmvs_synth::SynthConfig::from_toml(
        &std::fs::read_to_string(tmp.path().join("s/synth.toml")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        (cfg.num_views, cfg.width, cfg.height, cfg.seed),
        (4, 64, 48, 3)
    );
    let scene = awmvs_synth::generate(&cfg).unwrap();
    let root = tmp.path().join("s");
    for v in 0..4 {
        let img = awmvs_io::read_rgb8(&awmvs_io::mvsnet_image_path(&root, v, "png")).unwrap();
        assert_eq!(img, scene.images[v]);
        let depth = awmvs_io::read_depth_pfm(&awmvs_io::mvsnet_depth_path(&root, v)).unwrap();
        assert_eq!(depth, scene.depths[v]);
        let cam = awmvs_io::read_cam(
            &awmvs_io::mvsnet_cam_path(&root, v),
            awmvs_io::CamFormat::Mvsnet,
        )
        .unwrap();
        assert_eq!(
            cam.camera.extrinsic_rows(),
            scene.cameras[v].extrinsic_rows()
        );
        assert_eq!(cam.camera.k_rows(), scene.cameras[v].k_rows());
        let range = cam.depth.range(cfg.depth_num).unwrap();
        assert!((range.min() - scene.depth_ranges[v].min()).abs() <= 1e-9 * range.min());
        assert!((range.max() - scene.depth_ranges[v].max()).abs() <= 1e-9 * range.max());
    }
    let pairs = awmvs_io::read_pair(&awmvs_io::mvsnet_pair_path(&root)).unwrap();
    for (v, entry) in pairs.entries.iter().enumerate() {
        assert_eq!(entry.ref_id, v);
        let ids: Vec<usize> = entry.sources.iter().map(|s| s.0).collect();
        let want: Vec<usize> = scene.pairs[v].iter().map(|s| s.0).collect();
        assert_eq!(ids, want);
    }
    let cloud = awmvs_io::read_ply(&root.join("gt_points.ply")).unwrap();
    assert_eq!(cloud.positions, scene.gt_points);
}

#[test]
fn info_names_the_broken_file() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "3", "--width", "32", "--height", "24",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    // A NaN in a camera: the error names the file and the line.
    let cam = tmp.path().join("s/cams/00000001_cam.txt");
    let content = std::fs::read_to_string(&cam).unwrap();
    let mut lines: Vec<String> = content.lines().map(String::from).collect();
    lines[8] = "nan 0 0".to_string();
    std::fs::write(&cam, lines.join("\n")).unwrap();
    let o = awmvs(&["info", "s"], tmp.path());
    assert!(!o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("00000001_cam.txt:9"), "{err}");

    // A pair.txt naming a view that does not exist.
    std::fs::write(&cam, content).unwrap();
    std::fs::write(
        tmp.path().join("s/pair.txt"),
        "3\n0\n1 7 1.0\n1\n1 0 1.0\n2\n1 0 1.0\n",
    )
    .unwrap();
    let o = awmvs(&["info", "s"], tmp.path());
    assert!(!o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("pair.txt"), "{err}");

    // Not a scene at all.
    let o = awmvs(&["info", "nowhere"], tmp.path());
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nowhere"));
}

#[test]
fn synth_rejects_unknown_config_fields() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("c.toml"), "num_views = 3\nbogus = 1\n").unwrap();
    let o = awmvs(&["synth", "--out", "s", "--config", "c.toml"], tmp.path());
    assert!(!o.status.success(), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("c.toml") && err.contains("bogus"), "{err}");
}

#[test]
fn help_lists_every_command_in_one_line_and_shows_each_commands_long_text() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(&["--help"], tmp.path());
    assert!(o.status.success());
    let list = String::from_utf8_lossy(&o.stdout).to_string();
    for (cmd, summary) in [
        ("predict", "Predict a depth and confidence map per view"),
        ("fuse", "Filter depth maps"),
        ("demo", "Synthesize a scene and run everything"),
    ] {
        let line = list
            .lines()
            .find(|l| l.trim_start().starts_with(cmd))
            .unwrap_or_else(|| panic!("{cmd} missing from\n{list}"));
        assert!(line.contains(summary), "{line}");
    }
    // `--help` of a command is its whole description, not only the one-line summary.
    for (cmd, detail) in [
        ("predict", "centre-cropped to multiples of 4"),
        ("fuse", "OUT/masks/%08d_{photo,geo,final}.png"),
        ("train", "Ctrl-C saves a checkpoint"),
    ] {
        let o = awmvs(&[cmd, "--help"], tmp.path());
        assert!(o.status.success());
        let help = String::from_utf8_lossy(&o.stdout).to_string();
        assert!(
            help.contains(detail),
            "{cmd} --help lacks {detail:?}:\n{help}"
        );
    }
}

#[test]
fn demo_metric_thresholds_come_from_toml_and_flags_and_bad_ones_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("m.toml"),
        "tau_intervals = [1.0, 3.0]\nmax_dist = 4.0\n",
    )
    .unwrap();
    let o = awmvs(
        &["demo", "--out", "d", "--metrics-config", "m.toml"],
        tmp.path(),
    );
    assert!(!o.status.success());
    let err = text(&o);
    assert!(err.contains("m.toml") && err.contains("max_dist"), "{err}");
    // A non-positive threshold is refused before any work (nothing is synthesized).
    let o = awmvs(
        &["demo", "--out", "d", "--tau-intervals", "1,-2"],
        tmp.path(),
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("tau"), "{}", text(&o));
    assert!(!tmp.path().join("d/scene").exists());
}

#[test]
fn demo_reconstructs_the_scene_onto_its_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    // The demo's own defaults (7 views, 160x128, 48 planes, built-in weights).
    let o = awmvs(&["demo", "--out", "d"], tmp.path());
    assert!(o.status.success(), "{}", text(&o));
    let d = tmp.path().join("d");
    for v in 0..7 {
        let p = d.join(format!("previews/gt_depth_{v:08}.png"));
        let img = awmvs_io::read_rgb8(&p).unwrap();
        assert_eq!(img.dims(), (160, 128));
        // Not a blank picture: the depth varies over the view.
        let first = img.data()[0];
        assert!(img.data().iter().any(|px| *px != first));
        assert!(
            d.join(format!("network/previews/depth_{v:08}.png"))
                .exists()
        );
    }
    let summary = std::fs::read_to_string(d.join("summary.txt")).unwrap();
    assert!(
        summary.contains("network") && summary.contains("plane_sweep"),
        "{summary}"
    );
    // The thresholds used are saved beside the outputs, in intervals.
    let metrics: toml::Table =
        toml::from_str(&std::fs::read_to_string(d.join("demo_metrics.toml")).unwrap()).unwrap();
    assert_eq!(metrics["max_dist_intervals"].as_float(), Some(20.0));
    assert!(summary.contains("F@2int"), "{summary}");
    // The fused cloud lies on the GT surface: DTU accuracy and completeness (mean distances)
    // within a few of the scene's depth intervals, against an interval of ≈0.025 and a scene
    // ≈5 units deep.
    let json = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join(name)).unwrap()).unwrap()
    };
    let points = json("network/eval_points.json");
    let depth = json("network/eval_depth.json");
    let unit = depth["views"][0]["depth_interval"].as_f64().unwrap();
    let acc = points["accuracy"].as_f64().unwrap() / unit;
    let comp = points["completeness"].as_f64().unwrap() / unit;
    assert!(
        acc < ACCURACY_INTERVALS,
        "accuracy {acc} intervals\n{summary}"
    );
    assert!(
        comp < COMPLETENESS_INTERVALS,
        "completeness {comp} intervals\n{summary}"
    );
    let cloud = awmvs_io::read_ply(&d.join("network/points.ply")).unwrap();
    assert!(cloud.len() > 5000, "{} points\n{summary}", cloud.len());
    // And better than the classical plane sweep through the same fusion.
    let sweep = json("plane_sweep/eval_points.json");
    let overall = |p: &serde_json::Value| p["overall"].as_f64().unwrap();
    assert!(overall(&points) < overall(&sweep), "{summary}");
}

/// Bounds of the demo test. Measured with the built-in weights and the adaptive fusion default
/// (weights/PROVENANCE.md): accuracy 2.23 and completeness 3.81 intervals (the plane sweep: 2.29
/// and 4.25; with `--preset paper` 1.96 and 4.65, plane sweep 2.19 and 5.74). Everything is seeded,
/// so the margin is for deliberate changes that keep the result as good, not for noise.
const ACCURACY_INTERVALS: f64 = 2.5;
const COMPLETENESS_INTERVALS: f64 = 5.5;

#[test]
fn predict_writes_depth_confidence_cams_and_previews() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "3", "--width", "42", "--height", "34",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    // The plane sweep uses no network: naming weights for it is one clear error.
    let o = awmvs(
        &[
            "predict",
            "s",
            "--out",
            "p",
            "--method",
            "plane-sweep",
            "--random-init",
        ],
        tmp.path(),
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("uses no network"));
    assert!(!tmp.path().join("p").exists());
    let o = awmvs(
        &[
            "predict",
            "s",
            "--out",
            "ps",
            "--method",
            "plane-sweep",
            "--views",
            "3",
            "--depth-num",
            "8",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let saved: toml::Value =
        toml::from_str(&std::fs::read_to_string(tmp.path().join("ps/predict.toml")).unwrap())
            .unwrap();
    assert_eq!(saved["predict"]["method"].as_str(), Some("plane_sweep"));
    assert_eq!(saved["weights"].as_str(), Some("none"));
    for v in 0..3 {
        // Every scored depth is one of the 8 planes of the view's range.
        let d = awmvs_io::read_depth_pfm(&tmp.path().join(format!("ps/depth/{v:08}.pfm"))).unwrap();
        let cam = awmvs_io::read_cam(
            &tmp.path().join(format!("ps/cams/{v:08}_cam.txt")),
            awmvs_io::CamFormat::Mvsnet,
        )
        .unwrap();
        let awmvs_io::DepthLine::Full { min, interval, .. } = cam.depth else {
            panic!("{:?}", cam.depth)
        };
        let scored: Vec<f32> = d.data().iter().copied().filter(|&x| x > 0.0).collect();
        assert!(scored.len() > d.data().len() / 2, "{} scored", scored.len());
        for x in scored {
            let k = (f64::from(x) - min) / interval;
            assert!(
                (k - k.round()).abs() < 1e-3 && (-0.01..7.01).contains(&k),
                "{x}"
            );
        }
    }
    let o = awmvs(
        &[
            "predict",
            "s",
            "--out",
            "p",
            "--random-init",
            "--views",
            "3",
            "--depth-num",
            "6",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let p = tmp.path().join("p");
    for v in 0..3 {
        let d = awmvs_io::read_depth_pfm(&p.join(format!("depth/{v:08}.pfm"))).unwrap();
        assert_eq!(d.dims(), (40, 32));
        let c = awmvs_io::read_depth_pfm(&p.join(format!("confidence/{v:08}.pfm"))).unwrap();
        assert!(c.data().iter().all(|&x| x > 0.0 && x <= 1.0 + 1e-6));
        let cam = awmvs_io::read_cam(
            &p.join(format!("cams/{v:08}_cam.txt")),
            awmvs_io::CamFormat::Mvsnet,
        )
        .unwrap();
        // The principal point moved with the 1-pixel centre crop of 42x34 → 40x32.
        let src = awmvs_io::read_cam(
            &awmvs_io::mvsnet_cam_path(&tmp.path().join("s"), v),
            awmvs_io::CamFormat::Mvsnet,
        )
        .unwrap();
        assert!((cam.camera.k_rows()[0][2] - (src.camera.k_rows()[0][2] - 1.0)).abs() < 1e-9);
        assert!(p.join(format!("previews/depth_{v:08}.png")).exists());
    }
    let pairs = awmvs_io::read_pair(&p.join("pair.txt")).unwrap();
    assert_eq!(pairs.entries.len(), 3);
    // A subset (--only) still writes a valid pair.txt over all view ids; a second run into the
    // same folder links the views both runs predicted.
    for only in ["1", "0"] {
        let o = awmvs(
            &[
                "predict",
                "s",
                "--out",
                "q",
                "--random-init",
                "--views",
                "3",
                "--depth-num",
                "6",
                "--only",
                only,
            ],
            tmp.path(),
        );
        assert!(o.status.success(), "{}", text(&o));
        let pairs = awmvs_io::read_pair(&tmp.path().join("q/pair.txt")).unwrap();
        assert_eq!(pairs.entries.len(), 3);
        let ids = |v: usize| -> Vec<usize> {
            pairs.get(v).unwrap().sources.iter().map(|s| s.0).collect()
        };
        if only == "1" {
            assert!(ids(0).is_empty() && ids(1).is_empty() && ids(2).is_empty());
        } else {
            assert_eq!((ids(0), ids(1), ids(2)), (vec![1], vec![0], vec![]));
        }
    }
    let saved: toml::Value =
        toml::from_str(&std::fs::read_to_string(p.join("predict.toml")).unwrap()).unwrap();
    assert_eq!(saved["predict"]["depth_num"].as_integer(), Some(6));
}

#[test]
fn reconstruct_runs_predict_then_fuse_with_one_config() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "synth", "--out", "s", "--views", "4", "--width", "40", "--height", "32",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    // One file configures both stages; an untrained network agrees with itself nowhere, so the
    // fusion rejects (almost) everything and says so in its table.
    std::fs::write(
        tmp.path().join("r.toml"),
        "[predict]\nviews = 3\ndepth_num = 6\n[fusion]\nconf_threshold = 0.0\n",
    )
    .unwrap();
    let o = awmvs(
        &[
            "reconstruct",
            "s",
            "--out",
            "r",
            "--random-init",
            "--config",
            "r.toml",
        ],
        tmp.path(),
    );
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    // Either a (tiny) cloud or the fusion's clear "nothing left" error; never a crash.
    assert!(
        o.status.success() || err.contains("nothing left after filtering"),
        "{}",
        text(&o)
    );
    assert!(tmp.path().join("r/depth/00000003.pfm").exists());
    // Fusion sees all the scene's sources, not only the 2 the network used.
    let pairs = awmvs_io::read_pair(&tmp.path().join("r/pair.txt")).unwrap();
    assert!(pairs.entries.iter().all(|e| e.sources.len() == 3), "{out}");
    let saved = std::fs::read_to_string(tmp.path().join("r/predict.toml")).unwrap();
    assert!(saved.contains("[fusion]"), "{saved}");
}
