//! Training metrics: one JSON object per line in `RUN/metrics.jsonl`, for every step, every
//! validation and every epoch.
//!
//! ```json
//! {"step":50,"epoch":0,"split":"train","lr":0.001,"loss":3.1,"wasserstein":1.2,"ce":1.9,
//!  "mae":0.021,"mae_intervals":1.4,"within_1":0.52,"within_3":0.88,"num_valid":2450,
//!  "samples_per_s":11.8,"grad_norm":4.2}
//! ```
//! `split` is `train` (one step), `train_epoch` (mean over an epoch's steps) or `val` (the
//! validation set after `step` steps). The loss parts (named as in [`awmvs_net::loss`]) are
//! top-level keys. `mae` is in scene units, `mae_intervals` in units of the local hypothesis
//! spacing at the GT, `within_k` the fraction of valid pixels within `k` spacings.

use crate::TrainError;
use awmvs_net::loss::{DepthMetrics, LossOutput};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Which kind of line a record is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// One training step.
    Train,
    /// The mean over the steps of an epoch.
    TrainEpoch,
    /// The validation set.
    Val,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRecord {
    /// Optimiser steps done when the record was taken.
    pub step: u64,
    /// Epoch the step belongs to (0-based).
    pub epoch: u64,
    pub split: Split,
    /// Learning rate of the step (train) or of the epoch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr: Option<f64>,
    /// The total loss.
    #[serde(deserialize_with = "nan_null::scalar")]
    pub loss: f64,
    /// Unweighted loss terms by name.
    #[serde(flatten, deserialize_with = "nan_null::map")]
    pub parts: BTreeMap<String, f64>,
    /// Mean absolute depth error, scene units.
    #[serde(deserialize_with = "nan_null::scalar")]
    pub mae: f64,
    /// Mean absolute depth error in hypothesis intervals.
    #[serde(deserialize_with = "nan_null::scalar")]
    pub mae_intervals: f64,
    /// Fraction of valid pixels within 1 interval.
    #[serde(deserialize_with = "nan_null::scalar")]
    pub within_1: f64,
    /// Fraction of valid pixels within 3 intervals.
    #[serde(deserialize_with = "nan_null::scalar")]
    pub within_3: f64,
    /// Valid GT pixels the numbers are over.
    pub num_valid: u64,
    /// Throughput of the step or epoch (absent for validation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples_per_s: Option<f64>,
    /// Global L2 norm of the gradient before clipping (train only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grad_norm: Option<f64>,
}

/// Loss and metrics of some images, as weighted sums, so batches and steps can be merged
/// into the per-image mean the losses use.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochAccumulator {
    /// Images with valid pixels (the weight of every mean below).
    pub images: f64,
    pub loss: f64,
    pub parts: BTreeMap<String, f64>,
    pub mae: f64,
    pub mae_intervals: f64,
    pub within_1: f64,
    pub within_3: f64,
    pub num_valid: u64,
    /// Steps and samples counted, and the seconds they took (for the throughput).
    pub steps: u64,
    pub samples: u64,
    pub seconds: f64,
}

impl EpochAccumulator {
    /// Adds a batch: its loss and metrics are means over `loss.num_valid_images` images.
    pub fn add(&mut self, loss_value: f64, loss: &LossOutput, m: &DepthMetrics) {
        let w = loss.num_valid_images as f64;
        if w > 0.0 {
            self.images += w;
            self.loss += w * loss_value;
            for (name, v) in &loss.parts {
                *self.parts.entry((*name).to_string()).or_default() += w * v;
            }
            self.mae += w * m.mean_abs_err;
            self.mae_intervals += w * m.mean_abs_err_intervals;
            self.within_1 += w * m.frac_within_1;
            self.within_3 += w * m.frac_within_3;
            self.num_valid += m.num_valid as u64;
        }
    }

    /// The means as a record (NaN where no image had valid pixels).
    pub fn record(&self, step: u64, epoch: u64, split: Split, lr: Option<f64>) -> MetricsRecord {
        let n = self.images;
        let mean = |x: f64| if n > 0.0 { x / n } else { f64::NAN };
        MetricsRecord {
            step,
            epoch,
            split,
            lr,
            loss: mean(self.loss),
            parts: self
                .parts
                .iter()
                .map(|(k, v)| (k.clone(), mean(*v)))
                .collect(),
            mae: mean(self.mae),
            mae_intervals: mean(self.mae_intervals),
            within_1: mean(self.within_1),
            within_3: mean(self.within_3),
            num_valid: self.num_valid,
            samples_per_s: (self.seconds > 0.0).then(|| self.samples as f64 / self.seconds),
            grad_norm: None,
        }
    }
}

/// `RUN/metrics.jsonl`, appended to line by line.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
}

impl MetricsLog {
    /// The log of `run`; on resume, lines of steps after `keep_up_to` (written after the
    /// checkpoint, by the run that stopped) are dropped so that each step appears once.
    pub fn open(
        run: &Path,
        keep_up_to: Option<u64>,
    ) -> Result<(Self, Vec<MetricsRecord>), TrainError> {
        let path = run.join("metrics.jsonl");
        let mut history = Vec::new();
        if let Some(limit) = keep_up_to
            && path.is_file()
        {
            let text = fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))?;
            let mut kept = String::new();
            for line in text.lines() {
                // A half-written last line (a crash mid-write) is dropped silently.
                let Ok(rec) = serde_json::from_str::<MetricsRecord>(line) else {
                    continue;
                };
                if rec.step <= limit {
                    kept.push_str(line);
                    kept.push('\n');
                    history.push(rec);
                }
            }
            awmvs_io::write_atomic(&path, |w| w.write_all(kept.as_bytes()))
                .map_err(|e| TrainError::io(&path, e))?;
        } else if keep_up_to.is_none() {
            fs::write(&path, "").map_err(|e| TrainError::io(&path, e))?;
        }
        Ok((Self { path }, history))
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one line.
    pub fn append(&self, rec: &MetricsRecord) -> Result<(), TrainError> {
        let line = serde_json::to_string(rec).map_err(|e| TrainError::io(&self.path, e))?;
        let mut f = fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.path)
            .map_err(|e| TrainError::io(&self.path, e))?;
        writeln!(f, "{line}").map_err(|e| TrainError::io(&self.path, e))
    }
}

/// Reads a whole `metrics.jsonl` (skipping unreadable lines).
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRecord>, TrainError> {
    let text = fs::read_to_string(path).map_err(|e| TrainError::io(path, e))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect())
}

/// JSON has no NaN: serde_json writes it as `null`; read `null` back as NaN.
mod nan_null {
    use serde::{Deserialize, Deserializer};
    use std::collections::BTreeMap;

    pub fn scalar<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub fn map<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
        let m = BTreeMap::<String, Option<f64>>::deserialize(d)?;
        Ok(m.into_iter()
            .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
            .collect())
    }
}
