//! The training configuration: one TOML file, every field with the paper's default (arXiv
//! 2404.05181 §4.3: Adam, lr 1e-3 ×0.9 per epoch, batch 2, 160x128, 7 views, 192 planes) or,
//! where the paper is silent, D²HC-RMVSNet's (`train.sh`: 10 epochs, no weight decay).

use crate::TrainError;
use crate::data::{SampleConfig, ValSplit};
use awmvs_net::device::DeviceKind;
use awmvs_net::loss::LossConfig;
use awmvs_net::model::NetConfig;
use awmvs_net::photometric::PhotometricConfig;
use awmvs_net::predict::RangeOptions;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Everything a training run needs; saved as `RUN/train.toml` and in every checkpoint.
///
/// Depth planes come from the `net` section: `net.num_hypotheses_train` planes (paper: 192),
/// spread by `net.depth_sampling`, and `net.train_reversed_sweep` adds every sample a second
/// time with the sweep order reversed (D²HC's `both`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Where the scenes come from and how validation is held out.
    pub data: DataConfig,
    /// Views, crop size and crop placement of a sample.
    pub sample: SampleConfig,
    /// The network (planes for training, sampling, sweep directions, offset range).
    pub net: NetConfig,
    /// The loss (default: the paper's adaptive Wasserstein loss).
    pub loss: LossConfig,
    /// Also the photometric loss of self-supervision (`[photometric]`; absent: none), added
    /// to `loss` on every training step (`awmvs adapt` with photometric supervision). Pixels
    /// without GT then still give a gradient; validation stays supervised.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub photometric: Option<PhotometricConfig>,
    /// Optimiser, learning-rate schedule, batch size and gradient clipping.
    pub optim: OptimConfig,
    /// Number of epochs (the paper does not say; D²HC trains 10).
    pub epochs: usize,
    /// Steps per epoch; 0 = one pass over the training samples (`⌊samples / batch⌋`, at least
    /// 1). Set it for synthetic data, whose size is a choice rather than a natural epoch.
    pub steps_per_epoch: usize,
    /// Write a checkpoint every this many steps (0: only at the end, on Ctrl-C and at epoch
    /// ends). A checkpoint is always written when a run stops.
    pub checkpoint_every: usize,
    /// Also checkpoint at the end of every epoch.
    pub checkpoint_each_epoch: bool,
    /// Checkpoints kept on disk, oldest removed first (at least 1).
    pub keep_checkpoints: usize,
    /// Validate every this many steps (0: only at epoch ends). Validation also runs at step 0
    /// of a fresh run, so that every curve has its starting point.
    pub val_every: usize,
    /// At most this many validation samples, spread evenly over the split (0: all).
    pub val_max_samples: usize,
    /// Seed of everything random: weight init, sample order, crops. The same seed and config
    /// give the same run on the CPU backend (see `docs/training.md`).
    pub seed: u64,
    /// Backend: `cpu` (default), `wgpu` or `cuda` (cargo features).
    pub device: DeviceKind,
    /// Recompute memory-bound activations in the backward pass instead of keeping them
    /// (burn's gradient checkpointing): less memory at D = 192, some more time.
    pub gradient_checkpointing: bool,
    /// Redraw `RUN/curves.png` at every epoch end and at the end of a run.
    pub curves: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            data: DataConfig::default(),
            sample: SampleConfig::default(),
            net: NetConfig::default(),
            loss: LossConfig::default(),
            photometric: None,
            optim: OptimConfig::default(),
            epochs: 10,
            steps_per_epoch: 0,
            checkpoint_every: 1000,
            checkpoint_each_epoch: true,
            keep_checkpoints: 3,
            val_every: 0,
            val_max_samples: 256,
            seed: 0,
            device: DeviceKind::Cpu,
            gradient_checkpointing: false,
            curves: true,
        }
    }
}

/// How the learning rate changes from epoch to epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// `lr · gamma^epoch` (the paper: ×0.9 every epoch).
    #[default]
    Exponential,
    /// `min_lr + (lr − min_lr)·(1 + cos(π·epoch/epochs))/2`, per epoch (D²HC's
    /// `CosineAnnealingLR(T_max = epochs, eta_min = 4e-5)`).
    Cosine,
    /// `lr` throughout.
    Constant,
}

/// Adam and its schedule. Adam's betas and epsilon are PyTorch's defaults, which the paper
/// and D²HC use (burn's own epsilon default is 1e-5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimConfig {
    /// Initial learning rate (paper: 1e-3).
    pub lr: f64,
    /// Schedule: `exponential` (paper), `cosine` (D²HC) or `constant`.
    pub schedule: Schedule,
    /// Factor per epoch of the exponential schedule (paper: 0.9).
    pub gamma: f64,
    /// Final learning rate of the cosine schedule (D²HC: 4e-5).
    pub min_lr: f64,
    /// Samples per step (paper: 2, on two GPUs).
    pub batch_size: usize,
    /// Clip the global L2 norm of all gradients to this (0: no clipping, as the paper and D²HC).
    pub grad_clip_norm: f64,
    /// Adam β1 (0.9).
    pub beta1: f64,
    /// Adam β2 (0.999).
    pub beta2: f64,
    /// Adam ε (PyTorch's 1e-8).
    pub epsilon: f64,
    /// L2 weight decay added to the gradient (D²HC: 0).
    pub weight_decay: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            schedule: Schedule::Exponential,
            gamma: 0.9,
            min_lr: 4e-5,
            batch_size: 2,
            grad_clip_norm: 0.0,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl OptimConfig {
    /// The learning rate of epoch `epoch` (0-based) of `epochs`.
    pub fn lr_at(&self, epoch: u64, epochs: usize) -> f64 {
        match self.schedule {
            Schedule::Constant => self.lr,
            Schedule::Exponential => self.lr * self.gamma.powf(epoch as f64),
            Schedule::Cosine => {
                let t = (epoch as f64 / epochs.max(1) as f64).min(1.0);
                self.min_lr
                    + (self.lr - self.min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

/// Where training scenes come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum DataConfig {
    /// Procedural scenes from the awmvs-synth generator, made on first use and kept in memory.
    Synthetic(SyntheticData),
    /// Scene folders in the MVSNet layout (`images/`, `cams/`, `pair.txt`, `depths/`).
    Mvsnet(FolderData),
    /// The MVSNet-preprocessed DTU training set (`Cameras/`, `Depths/`, `Rectified/`).
    Dtu(DtuData),
    /// BlendedMVS scene folders (`blended_images/`, `cams/`, `rendered_depth_maps/`).
    Blendedmvs(FolderData),
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig::Synthetic(SyntheticData::default())
    }
}

impl DataConfig {
    /// How validation samples are held out.
    pub fn val_split(&self) -> ValSplit {
        match self {
            DataConfig::Synthetic(d) => d.val,
            DataConfig::Mvsnet(d) | DataConfig::Blendedmvs(d) => d.val,
            DataConfig::Dtu(d) => d.val,
        }
    }
}

/// Synthetic scenes: scene `k` is generated with the seed `scene_seed(seed, k)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticData {
    /// Number of scenes, validation scenes included.
    pub num_scenes: usize,
    /// Base seed of the scenes (independent of the training seed).
    pub seed: u64,
    /// Validation split (default: the last scene).
    pub val: ValSplit,
    /// Any fields of the generator's config (`awmvs synth --config`); the CLI fills in the
    /// rest (width/height default to the crop size, `num_views` to `sample.views`), and the
    /// effective table is what `RUN/train.toml` records.
    pub synth: toml::Table,
}

impl Default for SyntheticData {
    fn default() -> Self {
        Self {
            num_scenes: 32,
            seed: 0,
            val: ValSplit::Scenes { count: 2 },
            synth: toml::Table::new(),
        }
    }
}

/// A list of scene folders of one layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FolderData {
    /// Scene folders, or folders of scene folders (as `awmvs synth --scenes K` writes: every
    /// sub-folder with a `cams/` is a scene, in name order); relative paths are relative to the
    /// config file.
    pub scenes: Vec<PathBuf>,
    /// Validation split (default: the last scene of the list).
    pub val: ValSplit,
    /// Read 2-value cam.txt depth lines as `DEPTH_MIN DEPTH_MAX` (PatchmatchNet) instead of
    /// MVSNet's `DEPTH_MIN DEPTH_INTERVAL`.
    pub cam_min_max: bool,
    /// Planes assumed for 2-value `DEPTH_MIN DEPTH_INTERVAL` lines (MVSNet: 192).
    pub range_depth_num: usize,
    /// Factor on the interval of 2-value lines (1: as written).
    pub interval_scale: f64,
}

impl Default for FolderData {
    fn default() -> Self {
        Self {
            scenes: Vec::new(),
            val: ValSplit::Scenes { count: 1 },
            cam_min_max: false,
            range_depth_num: awmvs_io::DEFAULT_DEPTH_NUM,
            interval_scale: 1.0,
        }
    }
}

impl FolderData {
    /// How depth ranges are read.
    pub fn ranges(&self) -> RangeOptions {
        RangeOptions {
            depth_num: self.range_depth_num,
            interval_scale: self.interval_scale,
        }
    }
}

/// The DTU training set: one scene per (scan, light); 640x512 images are box-downscaled to
/// the 160x128 of the cams and depths.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DtuData {
    /// The folder holding `Cameras/`, `Depths/` and `Rectified/`; relative to the config file.
    pub root: PathBuf,
    /// Scan numbers to use (`Rectified/scan{N}_train`); empty: all present.
    pub scans: Vec<u32>,
    /// Light conditions (D²HC trains on all seven, 0–6).
    pub lights: Vec<u8>,
    /// Validation split; `scenes` counts scans (the last `count` scans, all their lights).
    pub val: ValSplit,
    /// Planes of the 2-value DTU depth lines (`425 2.5`): MVSNet 192.
    pub range_depth_num: usize,
    /// Factor on the DTU interval (D²HC: 1.06, so 192 planes span 425–931 mm).
    pub interval_scale: f64,
}

impl Default for DtuData {
    fn default() -> Self {
        Self {
            root: PathBuf::new(),
            scans: Vec::new(),
            lights: (0..=6).collect(),
            val: ValSplit::Scenes { count: 1 },
            range_depth_num: awmvs_io::DEFAULT_DEPTH_NUM,
            interval_scale: 1.06,
        }
    }
}

impl DtuData {
    /// How depth ranges are read.
    pub fn ranges(&self) -> RangeOptions {
        RangeOptions {
            depth_num: self.range_depth_num,
            interval_scale: self.interval_scale,
        }
    }
}

fn bad(field: &str, why: impl std::fmt::Display) -> TrainError {
    TrainError::Config(format!("{field}: {why}"))
}

impl TrainConfig {
    /// Parses TOML; missing fields take their defaults, unknown fields are errors.
    pub fn from_toml(text: &str) -> Result<Self, TrainError> {
        toml::from_str(text).map_err(|e| TrainError::Config(e.to_string()))
    }

    /// Serialises to TOML (what `RUN/train.toml` holds).
    pub fn to_toml(&self) -> Result<String, TrainError> {
        toml::to_string(self).map_err(|e| TrainError::Config(e.to_string()))
    }

    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        self.net.validate().map_err(|e| bad("net", e))?;
        self.loss.validate().map_err(|e| bad("loss", e))?;
        if let Some(p) = &self.photometric {
            p.validate().map_err(|e| bad("photometric", e))?;
        }
        self.sample.validate().map_err(|e| bad("sample", e))?;
        let o = &self.optim;
        if !(o.lr.is_finite() && o.lr > 0.0) {
            return Err(bad("optim.lr", format!("{} must be finite and > 0", o.lr)));
        }
        if !(o.gamma.is_finite() && o.gamma > 0.0 && o.gamma <= 1.0) {
            return Err(bad("optim.gamma", format!("{} must be in (0, 1]", o.gamma)));
        }
        if !(o.min_lr.is_finite() && o.min_lr >= 0.0 && o.min_lr <= o.lr) {
            return Err(bad(
                "optim.min_lr",
                format!("{} must be in [0, optim.lr]", o.min_lr),
            ));
        }
        if o.batch_size == 0 {
            return Err(bad("optim.batch_size", "must be at least 1"));
        }
        if !(o.grad_clip_norm.is_finite() && o.grad_clip_norm >= 0.0) {
            return Err(bad(
                "optim.grad_clip_norm",
                format!("{} must be finite and >= 0 (0 = off)", o.grad_clip_norm),
            ));
        }
        for (f, v) in [("optim.beta1", o.beta1), ("optim.beta2", o.beta2)] {
            if !(0.0..1.0).contains(&v) {
                return Err(bad(f, format!("{v} must be in [0, 1)")));
            }
        }
        if !(o.epsilon.is_finite() && o.epsilon > 0.0) {
            return Err(bad("optim.epsilon", "must be finite and > 0"));
        }
        if !(o.weight_decay.is_finite() && o.weight_decay >= 0.0) {
            return Err(bad("optim.weight_decay", "must be finite and >= 0"));
        }
        if self.epochs == 0 {
            return Err(bad("epochs", "must be at least 1"));
        }
        if self.keep_checkpoints == 0 {
            return Err(bad(
                "keep_checkpoints",
                "must be at least 1 (resuming needs one)",
            ));
        }
        match &self.data {
            DataConfig::Synthetic(d) => {
                if d.num_scenes == 0 {
                    return Err(bad("data.num_scenes", "must be at least 1"));
                }
            }
            DataConfig::Mvsnet(d) | DataConfig::Blendedmvs(d) => {
                if d.scenes.is_empty() {
                    return Err(bad("data.scenes", "list at least one scene folder"));
                }
                check_ranges(d.range_depth_num, d.interval_scale)?;
            }
            DataConfig::Dtu(d) => {
                if d.lights.is_empty() || d.lights.iter().any(|l| *l > 6) {
                    return Err(bad("data.lights", "list light conditions in 0..=6"));
                }
                check_ranges(d.range_depth_num, d.interval_scale)?;
            }
        }
        Ok(())
    }

    /// Makes relative data paths relative to `base` (the config file's folder).
    pub fn resolve_paths(&mut self, base: &std::path::Path) {
        let fix = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        match &mut self.data {
            DataConfig::Synthetic(_) => {}
            DataConfig::Mvsnet(d) | DataConfig::Blendedmvs(d) => d.scenes.iter_mut().for_each(fix),
            DataConfig::Dtu(d) => fix(&mut d.root),
        }
    }

    /// Fields that must not change when a run is resumed (so that it continues exactly);
    /// returns the names of the sections that differ.
    pub fn resume_conflicts(&self, saved: &TrainConfig) -> Vec<&'static str> {
        let mut out = Vec::new();
        if self.data != saved.data {
            out.push("data");
        }
        if self.sample != saved.sample {
            out.push("sample");
        }
        if self.net != saved.net {
            out.push("net");
        }
        if self.loss != saved.loss {
            out.push("loss");
        }
        if self.optim != saved.optim {
            out.push("optim");
        }
        if self.seed != saved.seed {
            out.push("seed");
        }
        if self.steps_per_epoch != saved.steps_per_epoch {
            out.push("steps_per_epoch");
        }
        out
    }
}

fn check_ranges(depth_num: usize, interval_scale: f64) -> Result<(), TrainError> {
    if depth_num < 2 {
        return Err(bad("data.range_depth_num", "must be at least 2"));
    }
    if !(interval_scale.is_finite() && interval_scale > 0.0) {
        return Err(bad("data.interval_scale", "must be finite and > 0"));
    }
    Ok(())
}
