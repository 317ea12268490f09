//! `awmvs train` end to end on the tiny config: the run folder's files, resume, Ctrl-C, and
//! clear failures.

mod common;
use common::{awmvs, text};

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn tiny_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/train_tiny.toml")
}

fn lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn train_steps(metrics: &[serde_json::Value]) -> Vec<u64> {
    metrics
        .iter()
        .filter(|r| r["split"] == "train")
        .map(|r| r["step"].as_u64().unwrap())
        .collect()
}

#[test]
fn train_writes_the_run_folder_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config();
    let o = awmvs(
        &[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "run",
            "--steps",
            "2",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let run = tmp.path().join("run");
    for f in [
        "train.toml",
        "metrics.jsonl",
        "curves.png",
        "checkpoints/LATEST",
    ] {
        assert!(run.join(f).is_file(), "{f} missing\n{}", text(&o));
    }
    assert!(
        run.join("checkpoints/step_00000002/model.safetensors")
            .is_file()
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("trained to step 2"), "{}", text(&o));

    // The effective config is complete: the generator's table is filled in.
    let saved: toml::Table =
        toml::from_str(&std::fs::read_to_string(run.join("train.toml")).unwrap()).unwrap();
    let synth = &saved["data"]["synth"];
    assert_eq!(synth["width"].as_integer(), Some(40));
    assert_eq!(synth["height"].as_integer(), Some(32));
    assert_eq!(synth["num_views"].as_integer(), Some(4));
    assert!(synth.get("render").is_some());
    assert_eq!(saved["optim"]["lr"].as_float(), Some(1e-3));

    let m = lines(&run.join("metrics.jsonl"));
    assert_eq!(train_steps(&m), vec![1, 2]);
    let val0 = m
        .iter()
        .find(|r| r["split"] == "val")
        .expect("a validation line");
    assert_eq!(val0["step"], 0);
    for key in [
        "loss",
        "mae",
        "mae_intervals",
        "within_1",
        "within_3",
        "wasserstein",
        "ce",
    ] {
        assert!(val0[key].is_number(), "{key} missing in {val0}");
    }
    assert!(m[1]["samples_per_s"].is_number(), "{}", m[1]);

    // Resume to step 3: one more step, nothing logged twice.
    let o = awmvs(&["train", "--resume", "run", "--steps", "3"], tmp.path());
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        train_steps(&lines(&run.join("metrics.jsonl"))),
        vec![1, 2, 3]
    );

    // A fresh run into the same folder is refused.
    let o = awmvs(
        &[
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "run",
            "--steps",
            "1",
        ],
        tmp.path(),
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("already holds"),
        "{}",
        text(&o)
    );

    // A truncated checkpoint is refused with the file named.
    let model = run.join("checkpoints/step_00000003/model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..100]).unwrap();
    let o = awmvs(&["train", "--resume", "run", "--steps", "4"], tmp.path());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("model.safetensors") && err.contains("truncated"),
        "{}",
        text(&o)
    );
}

#[test]
fn bad_configs_are_refused_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("bad.toml"),
        "[optim]\nlearning_rate = 0.1\n",
    )
    .unwrap();
    let o = awmvs(&["train", "--config", "bad.toml"], tmp.path());
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("learning_rate") && err.contains("bad.toml"),
        "{}",
        text(&o)
    );

    std::fs::write(tmp.path().join("crop.toml"), "[sample]\ncrop_width = 42\n").unwrap();
    let o = awmvs(&["train", "--config", "crop.toml"], tmp.path());
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("multiples of 4"),
        "{}",
        text(&o)
    );
}

#[test]
fn ctrl_c_saves_a_checkpoint_and_exits_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tiny_config();
    let child = Command::new(env!("CARGO_BIN_EXE_awmvs"))
        .args([
            "train",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            "run",
            "--steps",
            "1000",
        ])
        .current_dir(tmp.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let metrics = tmp.path().join("run/metrics.jsonl");
    let t = Instant::now();
    loop {
        let trained = std::fs::read_to_string(&metrics)
            .map(|s| s.contains("\"split\":\"train\""))
            .unwrap_or(false);
        if trained {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "no training step within 2 minutes"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("interrupted at step") && stdout.contains("--resume"),
        "{}",
        text(&o)
    );
    let latest = std::fs::read_to_string(tmp.path().join("run/checkpoints/LATEST")).unwrap();
    assert!(latest.starts_with("step_"), "{latest}");
}
