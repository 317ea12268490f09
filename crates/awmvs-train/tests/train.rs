//! Training on a tiny config (40x32 crops, D = 16, 3 views, synthetic scenes): the loss goes
//! down, resuming is exact, corrupt checkpoints are refused, a NaN stops cleanly, the stop flag
//! saves.

#[path = "common/synthetic.rs"]
mod synthetic;

use awmvs_train::checkpoint::{self, LATEST_FILE};
use awmvs_train::data::{SceneSource, ValSplit};
use awmvs_train::{
    Event, RunOutcome, Split, TrainConfig, TrainData, TrainError, Trainer, read_metrics,
};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The tiny config of the CI tests: 40x32 crops, D = 16, 3 views, batch 2, the paper's Adam.
fn tiny(steps_per_epoch: usize) -> TrainConfig {
    let mut cfg = TrainConfig::default();
    cfg.sample.views = 3;
    cfg.sample.crop_width = 40;
    cfg.sample.crop_height = 32;
    cfg.net.num_hypotheses_train = 16;
    cfg.epochs = 1;
    cfg.steps_per_epoch = steps_per_epoch;
    cfg.checkpoint_every = 0;
    cfg.curves = false;
    cfg
}

fn source(scenes: usize) -> Arc<dyn SceneSource> {
    synthetic::synthetic_source(scenes, 4, 40, 32, 7)
}

fn data(src: &Arc<dyn SceneSource>, cfg: &TrainConfig) -> TrainData {
    TrainData::from_source(src.clone(), ValSplit::Scenes { count: 1 }, cfg).unwrap()
}

fn no_stop() -> AtomicBool {
    AtomicBool::new(false)
}

fn finished(outcome: RunOutcome) -> PathBuf {
    match outcome {
        RunOutcome::Finished { checkpoint } => checkpoint,
        other => panic!("expected Finished, got {other:?}"),
    }
}

/// Every tensor of a safetensors file as f32, by name.
fn weights(path: &Path) -> Vec<(String, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<f32>)> = st
        .tensors()
        .into_iter()
        .map(|(name, t)| {
            let v = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            (name, v)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// 50 steps of the paper's recipe (Adam 1e-3, adaptive Wasserstein loss) on 4 training scenes
/// lower the validation depth error (2 held-out scenes) well below that of the random init.
/// Measured: mean absolute error 6.40 → 2.06 intervals (×0.32), within-1 0.10 → 0.47.
#[test]
fn fifty_steps_lower_the_validation_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny(50);
    cfg.val_every = 50;
    cfg.curves = true;
    let src = synthetic::synthetic_source(6, 4, 40, 32, 7);
    let data = TrainData::from_source(src, ValSplit::Scenes { count: 2 }, &cfg).unwrap();
    let mut trainer = Trainer::new(cfg, dir.path(), data, None).unwrap();
    let t = std::time::Instant::now();
    finished(trainer.run(50, &no_stop(), &mut |_| {}).unwrap());
    let secs = t.elapsed().as_secs_f64();
    let val: Vec<_> = trainer
        .history()
        .iter()
        .filter(|r| r.split == Split::Val)
        .collect();
    let (first, last) = (val[0], val[val.len() - 1]);
    assert_eq!((first.step, last.step), (0, 50));
    let factor = last.mae_intervals / first.mae_intervals;
    println!(
        "validation MAE {:.3} -> {:.3} intervals (x{factor:.2}), within 1: {:.3} -> {:.3}; {:.2} steps/s",
        first.mae_intervals,
        last.mae_intervals,
        first.within_1,
        last.within_1,
        50.0 / secs
    );
    assert!(factor <= 0.7, "validation error only fell by x{factor:.2}");
    assert!(last.within_1 > first.within_1);
    // The run directory holds what a user looks at.
    for f in ["train.toml", "metrics.jsonl", "curves.png"] {
        assert!(dir.path().join(f).is_file(), "{f} missing");
    }
    let lines = read_metrics(&dir.path().join("metrics.jsonl")).unwrap();
    assert_eq!(lines.iter().filter(|r| r.split == Split::Train).count(), 50);
    assert_eq!(
        lines
            .iter()
            .filter(|r| r.split == Split::TrainEpoch)
            .count(),
        1
    );
    assert!(
        lines
            .iter()
            .all(|r| r.split != Split::Train || r.samples_per_s.is_some())
    );
}

/// 2N steps in one go equal N steps, a resume from the checkpoint, and N more steps: weights
/// (within 1e-6; in practice bit for bit) and the logged losses of the last steps.
#[test]
fn resume_continues_exactly() {
    const N: u64 = 3;
    let src = source(3);
    let cfg = tiny(4); // 2N = 6 steps cross an epoch boundary (sample order reshuffled).
    let whole = tempfile::tempdir().unwrap();
    let mut a = Trainer::new(cfg.clone(), whole.path(), data(&src, &cfg), None).unwrap();
    let end_a = finished(a.run(2 * N, &no_stop(), &mut |_| {}).unwrap());

    let split = tempfile::tempdir().unwrap();
    let mut b = Trainer::new(cfg.clone(), split.path(), data(&src, &cfg), None).unwrap();
    finished(b.run(N, &no_stop(), &mut |_| {}).unwrap());
    drop(b);
    let saved = Trainer::saved_config(split.path()).unwrap();
    assert_eq!(saved, cfg);
    let mut b = Trainer::resume(saved, split.path(), data(&src, &cfg)).unwrap();
    assert_eq!(b.step(), N);
    let end_b = finished(b.run(2 * N, &no_stop(), &mut |_| {}).unwrap());

    let (wa, wb) = (
        weights(&end_a.join("model.safetensors")),
        weights(&end_b.join("model.safetensors")),
    );
    assert_eq!(wa.len(), wb.len());
    let mut max_diff = 0f32;
    for ((na, va), (nb, vb)) in wa.iter().zip(&wb) {
        assert_eq!(na, nb);
        for (x, y) in va.iter().zip(vb) {
            max_diff = max_diff.max((x - y).abs());
        }
    }
    println!("max |w_2N − w_N+N| = {max_diff:e}");
    assert!(max_diff <= 1e-6, "resumed weights differ by {max_diff}");
    let losses = |p: &Path| -> Vec<(u64, f64)> {
        read_metrics(&p.join("metrics.jsonl"))
            .unwrap()
            .into_iter()
            .filter(|r| r.split == Split::Train)
            .map(|r| (r.step, r.loss))
            .collect()
    };
    let (la, lb) = (losses(whole.path()), losses(split.path()));
    assert_eq!(la.len(), 2 * N as usize, "{la:?}");
    assert_eq!(la, lb, "per-step losses differ after the resume");
}

fn one_step_run(dir: &Path) -> (TrainConfig, Arc<dyn SceneSource>, PathBuf) {
    let src = source(2);
    let cfg = tiny(2);
    let mut t = Trainer::new(cfg.clone(), dir, data(&src, &cfg), None).unwrap();
    let ckpt = finished(t.run(1, &no_stop(), &mut |_| {}).unwrap());
    (cfg, src, ckpt)
}

fn resume_err(cfg: &TrainConfig, src: &Arc<dyn SceneSource>, dir: &Path) -> String {
    match Trainer::resume(cfg.clone(), dir, data(src, cfg)) {
        Ok(_) => panic!("a damaged checkpoint was accepted"),
        Err(e) => e.to_string(),
    }
}

/// A truncated weights file, an edited state file, a missing manifest and a config that
/// changed are refused with an error naming the culprit.
#[test]
fn damaged_checkpoints_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, src, ckpt) = one_step_run(dir.path());
    let copy = |from: &Path, to: &Path| {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    };
    let backup = dir.path().join("backup");
    copy(&ckpt, &backup);
    let restore = || {
        std::fs::remove_dir_all(&ckpt).unwrap();
        copy(&backup, &ckpt);
    };

    // Truncated weights.
    let model = ckpt.join("model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let msg = resume_err(&cfg, &src, dir.path());
    assert!(
        msg.contains("model.safetensors") && msg.contains("truncated"),
        "{msg}"
    );
    restore();

    // Edited state (same length, different content).
    let state = ckpt.join("state.json");
    let text = std::fs::read_to_string(&state).unwrap();
    std::fs::write(&state, text.replace("\"step\": 1", "\"step\": 7")).unwrap();
    let msg = resume_err(&cfg, &src, dir.path());
    assert!(
        msg.contains("state.json") && msg.contains("SHA-256"),
        "{msg}"
    );
    restore();

    // Flipped byte inside the optimiser state.
    let opt = ckpt.join("optimizer.bpk");
    let mut bytes = std::fs::read(&opt).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&opt, &bytes).unwrap();
    let msg = resume_err(&cfg, &src, dir.path());
    assert!(
        msg.contains("optimizer.bpk") && msg.contains("corrupt"),
        "{msg}"
    );
    restore();

    // No manifest: an incomplete checkpoint.
    std::fs::remove_file(ckpt.join("manifest.json")).unwrap();
    let msg = resume_err(&cfg, &src, dir.path());
    assert!(msg.contains("manifest"), "{msg}");
    restore();

    // LATEST naming something that is not a checkpoint.
    let latest = dir.path().join("checkpoints").join(LATEST_FILE);
    std::fs::write(&latest, "../../etc\n").unwrap();
    let msg = resume_err(&cfg, &src, dir.path());
    assert!(msg.contains("LATEST"), "{msg}");
    std::fs::write(&latest, "step_00000001\n").unwrap();

    // A different network or loss cannot continue the run exactly.
    let mut other = cfg.clone();
    other.optim.lr = 5e-4;
    let msg = resume_err(&other, &src, dir.path());
    assert!(msg.contains("optim"), "{msg}");

    // Restored, it resumes.
    let t = Trainer::resume(cfg.clone(), dir.path(), data(&src, &cfg)).unwrap();
    assert_eq!(t.step(), 1);
    // And a fresh run never overwrites a run with checkpoints.
    let err = Trainer::new(cfg.clone(), dir.path(), data(&src, &cfg), None).unwrap_err();
    assert!(err.to_string().contains("already holds"), "{err}");
}

/// An absurd learning rate blows the weights up: the run stops at the first non-finite loss
/// with an error naming the step, and the last checkpoint (of the last finite step) stays
/// loadable.
#[test]
fn non_finite_loss_stops_and_keeps_the_last_good_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let src = source(2);
    let mut cfg = tiny(10);
    cfg.optim.lr = 1e30;
    cfg.checkpoint_every = 1;
    let mut t = Trainer::new(cfg.clone(), dir.path(), data(&src, &cfg), None).unwrap();
    let err = t.run(10, &no_stop(), &mut |_| {}).unwrap_err();
    let msg = err.to_string();
    println!("{msg}");
    let TrainError::NonFinite {
        step, last_good, ..
    } = err
    else {
        panic!("expected NonFinite, got {msg}");
    };
    assert!(step >= 2, "step {step}");
    assert!(msg.contains(&format!("step {step}")), "{msg}");
    let last_good = last_good.expect("a checkpoint was written before the NaN");
    assert_eq!(
        last_good.file_name().unwrap().to_str().unwrap(),
        checkpoint::checkpoint_name(step - 1)
    );
    assert_eq!(
        checkpoint::latest(dir.path()).unwrap(),
        Some(last_good.clone())
    );
    let files = checkpoint::open(&last_good).unwrap();
    assert_eq!(files.state.step, step - 1);
}

/// Raising the stop flag (what Ctrl-C does) saves a checkpoint of the step reached and returns;
/// a checkpoint just written for that step is not written twice.
#[test]
fn stop_flag_saves_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let src = source(2);
    let mut cfg = tiny(10);
    cfg.checkpoint_every = 2;
    let mut t = Trainer::new(cfg.clone(), dir.path(), data(&src, &cfg), None).unwrap();
    let stop = AtomicBool::new(false);
    let mut saves = 0;
    let outcome = t
        .run(10, &stop, &mut |e| match e {
            Event::Step(r) if r.step == 2 => stop.store(true, Ordering::SeqCst),
            Event::Checkpoint(_) => saves += 1,
            _ => {}
        })
        .unwrap();
    assert_eq!(saves, 1);
    let RunOutcome::Stopped { step, checkpoint } = outcome else {
        panic!("expected Stopped, got {outcome:?}");
    };
    assert_eq!(step, 2);
    assert_eq!(checkpoint::open(&checkpoint).unwrap().state.step, 2);
}

/// `average_models` writes the mean of the files (of one file twice: that file's weights) and
/// names the files it cannot average.
#[test]
fn average_models_writes_the_mean_and_names_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _, ckpt) = one_step_run(dir.path());
    let model = ckpt.join(checkpoint::MODEL_FILE);
    let out = dir.path().join("mean.safetensors");
    checkpoint::average_models(&[model.clone(), model.clone()], &out).unwrap();
    assert_eq!(weights(&out), weights(&model));
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a safetensors file").unwrap();
    let err = checkpoint::average_models(&[model, junk.clone()], &out)
        .unwrap_err()
        .to_string();
    assert!(err.contains(&junk.display().to_string()), "{err}");
}
