//! Training checkpoints: one directory per checkpoint, written atomically, verified on load.
//!
//! ```text
//! RUN/checkpoints/step_00001000/
//!   model.safetensors   weights, D²HC/PyTorch key names (awmvs_net::checkpoint)
//!   optimizer.bpk       Adam state (burn's burnpack record), keyed by canonical parameter ids
//!   state.json          step, epoch, seed and the running epoch statistics
//!   train.toml          the config of the run
//!   manifest.json       byte length and SHA-256 of each file above
//! RUN/checkpoints/LATEST  name of the newest complete checkpoint
//! ```
//! The directory is assembled under a temporary name and renamed into place only when every
//! file is written and synced, and `LATEST` is replaced atomically after that: a crash at any
//! moment leaves the previous checkpoint intact and `LATEST` naming a complete one. On load
//! every file is checked against the manifest, so a truncated or edited file is refused with
//! an error naming it rather than resuming from garbage.
//!
//! The RNG needs no state of its own: every random draw is a function of the seed and the
//! step (see `crate::data`), so `step` and `seed` restore it exactly.

use crate::TrainError;
use crate::config::TrainConfig;
use crate::metrics::EpochAccumulator;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Version of the checkpoint layout written by this build.
pub const FORMAT_VERSION: u32 = 1;
/// File names inside a checkpoint directory.
pub const MODEL_FILE: &str = "model.safetensors";
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
pub const STATE_FILE: &str = "state.json";
pub const CONFIG_FILE: &str = "train.toml";
pub const MANIFEST_FILE: &str = "manifest.json";
/// The file in `RUN/checkpoints/` naming the newest checkpoint.
pub const LATEST_FILE: &str = "LATEST";

/// How the random streams derive from the seed (recorded for the reader of `state.json`).
pub const RNG_SCHEME: &str = "ChaCha8 seeded by mix_seed(seed, stream, epoch | step, slot): stateless, restored by (seed, step)";

/// Everything but the tensors that a run needs to continue exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// Checkpoint layout version ([`FORMAT_VERSION`]).
    pub format: u32,
    /// Optimiser steps done.
    pub step: u64,
    /// Epoch of the next step (`step / steps_per_epoch`).
    pub epoch: u64,
    /// Steps per epoch the run uses (resolved from the config and the data).
    pub steps_per_epoch: u64,
    /// The training seed.
    pub seed: u64,
    /// [`RNG_SCHEME`].
    pub rng: String,
    /// Learning rate of the last step.
    pub lr: f64,
    /// Statistics of the current epoch so far.
    pub epoch_acc: EpochAccumulator,
}

/// One manifest entry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestEntry {
    name: String,
    bytes: u64,
    sha256: String,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    format: u32,
    files: Vec<ManifestEntry>,
}

/// A verified checkpoint on disk.
#[derive(Debug, Clone)]
pub struct CheckpointFiles {
    /// The checkpoint directory.
    pub dir: PathBuf,
    pub state: TrainState,
    pub config: TrainConfig,
}

impl CheckpointFiles {
    pub fn model(&self) -> PathBuf {
        self.dir.join(MODEL_FILE)
    }

    pub fn optimizer(&self) -> PathBuf {
        self.dir.join(OPTIMIZER_FILE)
    }
}

/// `RUN/checkpoints`.
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

/// The directory name of the checkpoint at `step`.
pub fn checkpoint_name(step: u64) -> String {
    format!("step_{step:08}")
}

fn sha256_file(path: &Path) -> Result<(u64, String), TrainError> {
    let bytes = fs::read(path).map_err(|e| TrainError::io(path, e))?;
    let digest = Sha256::digest(&bytes);
    let hex = digest.iter().map(|b| format!("{b:02x}")).collect();
    Ok((bytes.len() as u64, hex))
}

fn sync_file(path: &Path) -> Result<(), TrainError> {
    fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| TrainError::io(path, e))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    let mut f = fs::File::create(path).map_err(|e| TrainError::io(path, e))?;
    f.write_all(bytes)
        .and_then(|()| f.sync_all())
        .map_err(|e| TrainError::io(path, e))
}

/// Writes a checkpoint of `step` under `run/checkpoints/`, atomically, and points `LATEST`
/// at it. `write_tensors(dir)` writes [`MODEL_FILE`] and [`OPTIMIZER_FILE`] into `dir`.
/// Then removes the oldest checkpoints so that `keep` remain.
pub fn save(
    run: &Path,
    state: &TrainState,
    config: &TrainConfig,
    keep: usize,
    write_tensors: impl FnOnce(&Path) -> Result<(), TrainError>,
) -> Result<PathBuf, TrainError> {
    let root = checkpoints_dir(run);
    fs::create_dir_all(&root).map_err(|e| TrainError::io(&root, e))?;
    let name = checkpoint_name(state.step);
    let final_dir = root.join(&name);
    let tmp = root.join(format!(".tmp-{name}-{}", std::process::id()));
    if tmp.exists() {
        fs::remove_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    }
    fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    let result: Result<(), TrainError> = (|| {
        write_tensors(&tmp)?;
        for f in [MODEL_FILE, OPTIMIZER_FILE] {
            sync_file(&tmp.join(f))?;
        }
        let state_json = serde_json::to_string_pretty(state)
            .map_err(|e| TrainError::io(tmp.join(STATE_FILE), e))?;
        write_file(&tmp.join(STATE_FILE), state_json.as_bytes())?;
        write_file(&tmp.join(CONFIG_FILE), config.to_toml()?.as_bytes())?;
        let mut files = Vec::new();
        for f in [MODEL_FILE, OPTIMIZER_FILE, STATE_FILE, CONFIG_FILE] {
            let (bytes, sha256) = sha256_file(&tmp.join(f))?;
            files.push(ManifestEntry {
                name: f.to_string(),
                bytes,
                sha256,
            });
        }
        let manifest = Manifest {
            format: FORMAT_VERSION,
            files,
        };
        let text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| TrainError::io(tmp.join(MANIFEST_FILE), e))?;
        write_file(&tmp.join(MANIFEST_FILE), text.as_bytes())?;
        // A checkpoint of the same step (a re-run after a crash) is moved aside first and
        // removed only once the new one is in place.
        let old = root.join(format!(".old-{name}-{}", std::process::id()));
        let replaced = final_dir.exists();
        if replaced {
            fs::rename(&final_dir, &old).map_err(|e| TrainError::io(&final_dir, e))?;
        }
        fs::rename(&tmp, &final_dir).map_err(|e| TrainError::io(&final_dir, e))?;
        if replaced {
            fs::remove_dir_all(&old).map_err(|e| TrainError::io(&old, e))?;
        }
        if let Ok(d) = fs::File::open(&root) {
            // Best effort: persist the rename on file systems that need a directory sync.
            let _ = d.sync_all();
        }
        awmvs_io::write_atomic(&root.join(LATEST_FILE), |w| writeln!(w, "{name}"))
            .map_err(|e| TrainError::io(root.join(LATEST_FILE), e))?;
        Ok(())
    })();
    if result.is_err() {
        // Best effort: the partial directory is garbage; the original error matters more.
        let _ = fs::remove_dir_all(&tmp);
    }
    result?;
    prune(&root, keep, &name)?;
    Ok(final_dir)
}

/// Checkpoint directories under `root`, oldest first.
fn list(root: &Path) -> Result<Vec<(u64, PathBuf)>, TrainError> {
    let mut out = Vec::new();
    let entries = match fs::read_dir(root) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(TrainError::io(root, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| TrainError::io(root, e))?;
        let name = entry.file_name();
        if let Some(step) = name
            .to_str()
            .and_then(|n| n.strip_prefix("step_"))
            .and_then(|n| n.parse::<u64>().ok())
            && entry.path().is_dir()
        {
            out.push((step, entry.path()));
        }
    }
    out.sort();
    Ok(out)
}

fn prune(root: &Path, keep: usize, latest: &str) -> Result<(), TrainError> {
    let all = list(root)?;
    let excess = all.len().saturating_sub(keep.max(1));
    for (_, dir) in all.into_iter().take(excess) {
        if dir.file_name().and_then(|n| n.to_str()) != Some(latest) {
            fs::remove_dir_all(&dir).map_err(|e| TrainError::io(&dir, e))?;
        }
    }
    Ok(())
}

/// The newest checkpoint of a run (from `LATEST`), or `None` if the run has none.
pub fn latest(run: &Path) -> Result<Option<PathBuf>, TrainError> {
    let root = checkpoints_dir(run);
    let latest = root.join(LATEST_FILE);
    match fs::read_to_string(&latest) {
        Ok(text) => {
            let name = text.trim();
            if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
                return Err(TrainError::checkpoint(
                    &latest,
                    format!(
                        "names `{name}`, expected a checkpoint directory such as step_00001000"
                    ),
                ));
            }
            Ok(Some(root.join(name)))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(TrainError::io(&latest, e)),
    }
}

/// Reads and verifies a checkpoint directory: the manifest, every file's length and SHA-256,
/// the state and the config. The tensors are read later by the trainer.
pub fn open(dir: &Path) -> Result<CheckpointFiles, TrainError> {
    if !dir.is_dir() {
        return Err(TrainError::checkpoint(dir, "no such checkpoint directory"));
    }
    let manifest_path = dir.join(MANIFEST_FILE);
    let text = fs::read_to_string(&manifest_path).map_err(|e| {
        TrainError::checkpoint(
            &manifest_path,
            format!("cannot read the manifest ({e}): the checkpoint is incomplete"),
        )
    })?;
    let manifest: Manifest = serde_json::from_str(&text)
        .map_err(|e| TrainError::checkpoint(&manifest_path, format!("corrupt manifest: {e}")))?;
    if manifest.format != FORMAT_VERSION {
        return Err(TrainError::checkpoint(
            &manifest_path,
            format!(
                "checkpoint format {} but this build reads format {FORMAT_VERSION}",
                manifest.format
            ),
        ));
    }
    for required in [MODEL_FILE, OPTIMIZER_FILE, STATE_FILE, CONFIG_FILE] {
        if !manifest.files.iter().any(|f| f.name == required) {
            return Err(TrainError::checkpoint(
                &manifest_path,
                format!("the manifest does not list {required}"),
            ));
        }
    }
    for entry in &manifest.files {
        let path = dir.join(&entry.name);
        if entry.name.contains(['/', '\\']) {
            return Err(TrainError::checkpoint(
                &manifest_path,
                format!("bad file name `{}`", entry.name),
            ));
        }
        let len = fs::metadata(&path)
            .map_err(|e| TrainError::checkpoint(&path, format!("missing ({e})")))?
            .len();
        if len != entry.bytes {
            return Err(TrainError::checkpoint(
                &path,
                format!(
                    "truncated or overwritten: {len} bytes, the manifest says {}",
                    entry.bytes
                ),
            ));
        }
        let (_, sha) = sha256_file(&path)?;
        if sha != entry.sha256 {
            return Err(TrainError::checkpoint(
                &path,
                "corrupt: its SHA-256 does not match the manifest (the file was modified after it was written)",
            ));
        }
    }
    let state_path = dir.join(STATE_FILE);
    let state_text = fs::read_to_string(&state_path).map_err(|e| TrainError::io(&state_path, e))?;
    let state: TrainState = serde_json::from_str(&state_text)
        .map_err(|e| TrainError::checkpoint(&state_path, format!("corrupt state: {e}")))?;
    if state.format != FORMAT_VERSION {
        return Err(TrainError::checkpoint(
            &state_path,
            format!(
                "state format {} but this build reads {FORMAT_VERSION}",
                state.format
            ),
        ));
    }
    let config_path = dir.join(CONFIG_FILE);
    let config_text =
        fs::read_to_string(&config_path).map_err(|e| TrainError::io(&config_path, e))?;
    let config = TrainConfig::from_toml(&config_text)
        .map_err(|e| TrainError::checkpoint(&config_path, e.to_string()))?;
    Ok(CheckpointFiles {
        dir: dir.to_path_buf(),
        state,
        config,
    })
}

/// The last `n` checkpoints of a run, oldest first, each verified with [`open`]. Fewer than
/// `n` (or none) is an error naming how many the run has.
pub fn last_checkpoints(run: &Path, n: usize) -> Result<Vec<CheckpointFiles>, TrainError> {
    let root = checkpoints_dir(run);
    let all = list(&root)?;
    if n == 0 || all.len() < n {
        return Err(TrainError::checkpoint(
            &root,
            format!(
                "asked for the last {n} checkpoints, the run has {} (keep_checkpoints in \
                 train.toml sets how many a run keeps)",
                all.len()
            ),
        ));
    }
    all[all.len() - n..]
        .iter()
        .map(|(_, dir)| open(dir))
        .collect()
}

/// Writes the element-wise mean of the weight files `models` (safetensors files of the same
/// network, e.g. [`CheckpointFiles::model`] of [`last_checkpoints`]) to `out`, atomically.
/// See [`awmvs_net::checkpoint::average_safetensors`].
pub fn average_models(models: &[PathBuf], out: &Path) -> Result<(), TrainError> {
    let bytes = models
        .iter()
        .map(|p| fs::read(p).map_err(|e| TrainError::io(p, e)))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
    let mean = awmvs_net::checkpoint::average_safetensors(&refs).map_err(|message| {
        let names: Vec<String> = models.iter().map(|p| p.display().to_string()).collect();
        TrainError::checkpoint(out, format!("averaging {}: {message}", names.join(", ")))
    })?;
    awmvs_io::write_atomic(out, |w| w.write_all(&mean)).map_err(|e| TrainError::io(out, e))
}
