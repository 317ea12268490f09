//! `awmvs ablate` end to end on the smoke config (2 variants × 2 seeds, 3 steps each): the
//! report's rows agree with every run's eval.json, the chart is a PNG, a second invocation
//! skips finished runs and a run without eval.json is evaluated again, results kept with
//! `--results` carry the ablation to a fresh output folder (another machine) without training,
//! and `--shard K/N` runs only its share of the runs.

mod common;
use common::{awmvs, text};

use std::path::{Path, PathBuf};

fn smoke_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ablate_smoke.toml")
}

/// The cells of the row of `variant` in the "All variants" table.
fn row(report: &str, variant: &str) -> Vec<String> {
    let table = report
        .split("## All variants")
        .nth(1)
        .expect("an All variants section");
    let line = table
        .lines()
        .find(|l| l.starts_with(&format!("| {variant} |")))
        .unwrap_or_else(|| panic!("no row for {variant} in\n{table}"));
    line.trim_matches('|')
        .split('|')
        .map(|c| c.trim().to_string())
        .collect()
}

/// The leading number of a cell, and the std after `±` if any; `None` for `–`.
fn parse_cell(cell: &str) -> Option<(f64, Option<f64>)> {
    if cell.starts_with('–') {
        return None;
    }
    let mut parts = cell.split('±');
    let mean = parts.next()?.trim().split(' ').next()?.parse().ok()?;
    let std = parts
        .next()
        .and_then(|s| s.trim().split(' ').next()?.parse().ok());
    Some((mean, std))
}

fn sample_std(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn ablate_writes_a_report_consistent_with_the_runs_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = smoke_config();
    let args = ["ablate", "--config", cfg.to_str().unwrap(), "--out", "abl"];
    let o = awmvs(&args, tmp.path());
    assert!(o.status.success(), "{}", text(&o));
    let out = tmp.path().join("abl");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "Table 3 analogue",
        "Table 4 analogue",
        "1 epochs × 3 steps = 3 steps",
        "training seeds (weight init, sample order, crops): [0, 1]",
        "ablate --config",
    ] {
        assert!(report.contains(needle), "`{needle}` missing in\n{report}");
    }
    assert!(out.join("ablate.toml").is_file());
    assert!(out.join("eval_scenes/scene_0000/gt_points.ply").is_file());

    // Every row is the mean ± sample std over the seeds of its runs' eval.json means.
    let columns = [
        (4, "accuracy", 1.0),
        (5, "completeness", 1.0),
        (6, "overall", 1.0),
        (7, "mae_intervals", 1.0),
        (8, "within_1", 100.0),
        (9, "within_3", 100.0),
    ];
    let mut depth_checked = 0;
    for variant in ["ce", "adaptive_wasserstein"] {
        let cells = row(&report, variant);
        assert_eq!(cells[3], "2", "runs of {variant}: {cells:?}");
        let evals: Vec<serde_json::Value> = [0, 1]
            .iter()
            .map(|s| {
                let run = out.join(format!("runs/{variant}_s{s}"));
                for f in ["train.toml", "metrics.jsonl", "curves.png"] {
                    assert!(run.join(f).is_file(), "{variant}_s{s}/{f} missing");
                }
                assert!(
                    run.join("checkpoints/step_00000003/model.safetensors")
                        .is_file()
                );
                let e: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap())
                        .unwrap();
                assert_eq!(e["final_step"], 3);
                assert_eq!(e["seed"], *s);
                e
            })
            .collect();
        for (col, key, scale) in columns {
            let values: Vec<f64> = evals
                .iter()
                .filter_map(|e| e["mean"][key].as_f64())
                .map(|v| v * scale)
                .collect();
            let cell = &cells[col];
            match parse_cell(cell) {
                None => assert!(values.is_empty(), "{variant} {key}: `{cell}` vs {values:?}"),
                Some((mean, std)) => {
                    let want = values.iter().sum::<f64>() / values.len() as f64;
                    assert!(
                        (mean - want).abs() < 6e-5,
                        "{variant} {key}: `{cell}` vs mean {want} of {values:?}"
                    );
                    if values.len() == 2 {
                        let sd = std.expect("two seeds give a std");
                        assert!(
                            (sd - sample_std(&values)).abs() < 6e-5,
                            "{variant} {key}: `{cell}` vs std of {values:?}"
                        );
                        if key == "mae_intervals" {
                            depth_checked += 1;
                        }
                    } else {
                        assert!(cell.contains("(n=1 of 2)"), "{cell}");
                    }
                }
            }
        }
    }
    // The network predicts every pixel, so depth metrics exist for every run.
    assert_eq!(depth_checked, 2);

    let png = std::fs::read(out.join("ablation.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let (w, h) = (
        u32::from_be_bytes(png[16..20].try_into().unwrap()),
        u32::from_be_bytes(png[20..24].try_into().unwrap()),
    );
    assert!(w >= 1000 && h >= 200, "{w}x{h}");

    // Again: everything is finished; without its eval.json a run is evaluated again (from
    // its final checkpoint, no training) with the same numbers.
    let before = std::fs::read_to_string(out.join("runs/ce_s1/eval.json")).unwrap();
    std::fs::remove_file(out.join("runs/ce_s1/eval.json")).unwrap();
    let o = awmvs(&args, tmp.path());
    assert!(o.status.success(), "{}", text(&o));
    let log = String::from_utf8_lossy(&o.stderr);
    assert_eq!(log.matches("finished earlier, skipped").count(), 3, "{log}");
    let after: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs/ce_s1/eval.json")).unwrap())
            .unwrap();
    let before: serde_json::Value = serde_json::from_str(&before).unwrap();
    assert_eq!(after["mean"], before["mean"]);
    assert!(before["train_seconds"].as_f64().unwrap() > 0.0);
    // The training time was recorded in the eval.json removed; nothing was trained now.
    assert_eq!(after["train_seconds"], 0.0);
    let metrics = std::fs::read_to_string(out.join("runs/ce_s1/metrics.jsonl")).unwrap();
    let train_lines = metrics
        .lines()
        .filter(|l| l.contains("\"split\":\"train\""))
        .count();
    assert_eq!(train_lines, 3, "no step may be trained twice:\n{metrics}");

    // `--results`: the finished runs' results are kept there; a fresh output folder (as on
    // another machine, without the run folders) then trains nothing and reports the same rows.
    let with_results = |out: &str| {
        let mut a: Vec<&str> = vec!["ablate", "--config", cfg.to_str().unwrap()];
        a.extend(["--out", out, "--results", "kept"]);
        let o = awmvs(&a, tmp.path());
        assert!(o.status.success(), "{}", text(&o));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let log = with_results("abl");
    assert_eq!(log.matches("finished earlier, skipped").count(), 4, "{log}");
    for run in [
        "ce_s0",
        "ce_s1",
        "adaptive_wasserstein_s0",
        "adaptive_wasserstein_s1",
    ] {
        let kept: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(tmp.path().join(format!("kept/{run}.json"))).unwrap(),
        )
        .unwrap();
        let local: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join(format!("runs/{run}/eval.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(kept["mean"], local["mean"], "{run}");
        assert!(
            kept["train_toml"]
                .as_str()
                .unwrap()
                .contains("steps_per_epoch = 3")
        );
    }
    let log = with_results("abl_elsewhere");
    assert_eq!(
        log.matches("carried from --results, skipped").count(),
        4,
        "{log}"
    );
    let elsewhere = tmp.path().join("abl_elsewhere");
    assert!(!elsewhere.join("runs").exists(), "nothing may be trained");
    let report2 = std::fs::read_to_string(elsewhere.join("report.md")).unwrap();
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for variant in ["ce", "adaptive_wasserstein"] {
        assert_eq!(row(&report2, variant), row(&report, variant), "{variant}");
    }

    // A kept result of another config is not taken: that run is trained again.
    let path = tmp.path().join("kept/ce_s0.json");
    let mut kept: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    kept["train_toml"] = serde_json::Value::String("epochs = 7".into());
    std::fs::write(&path, kept.to_string()).unwrap();
    let log = with_results("abl_elsewhere");
    assert_eq!(
        log.matches("carried from --results, skipped").count(),
        3,
        "{log}"
    );
    assert!(log.contains("a result of another config"), "{log}");
    assert!(elsewhere.join("runs/ce_s0/eval.json").is_file());

    // `--shard 2/2`: only the second and the fourth run (config order), the same results as
    // the unsharded runs, and no report.
    let mut a: Vec<&str> = vec!["ablate", "--config", cfg.to_str().unwrap()];
    a.extend([
        "--out",
        "abl_shard",
        "--results",
        "kept_shard",
        "--shard",
        "2/2",
    ]);
    let o = awmvs(&a, tmp.path());
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("2 runs of this shard evaluated (of 4)"),
        "{}",
        text(&o)
    );
    let mut names: Vec<String> = std::fs::read_dir(tmp.path().join("kept_shard"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["adaptive_wasserstein_s1.json", "ce_s1.json"]);
    for name in &names {
        let read = |dir: &str| -> serde_json::Value {
            let path = tmp.path().join(dir).join(name);
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
        };
        assert_eq!(read("kept_shard")["mean"], read("kept")["mean"], "{name}");
    }
    assert!(!tmp.path().join("abl_shard/report.md").exists());
    let o = awmvs(
        &[&a[..a.len() - 2], &["--shard", "3/2"]].concat(),
        tmp.path(),
    );
    assert!(
        !o.status.success() && text(&o).contains("expected K/N"),
        "{}",
        text(&o)
    );
}

#[test]
fn ablate_refuses_held_out_scenes_that_are_training_scenes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("bad.toml");
    std::fs::write(
        &cfg,
        "[train.data]\nkind = \"synthetic\"\nseed = 5\n[eval]\nseed = 5\n",
    )
    .unwrap();
    let o = awmvs(
        &["ablate", "--config", cfg.to_str().unwrap(), "--out", "x"],
        tmp.path(),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("eval.seed = 5 equals train.data.seed"),
        "{err}"
    );
}
