//! Evaluation settings. Both configs read from TOML/JSON with unknown fields refused (a typo
//! must not silently fall back to a default and change a published number).
//!
//! All lengths are in scene units: millimetres on DTU, metres on Tanks and Temples and
//! BlendedMVS (whatever unit the cameras' translations use).

use crate::EvalError;
use serde::{Deserialize, Serialize};

/// Settings of [`crate::eval_depth`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthEvalConfig {
    /// Absolute error thresholds (scene units; DTU papers report < 1, 2, 4 mm). Each yields
    /// the fraction of GT-valid pixels whose prediction is within it (`|err| ≤ t`); a pixel
    /// without a prediction counts as a miss.
    pub abs_thresholds: Vec<f64>,
    /// Thresholds in multiples of each view's depth interval (MVSNet's "less_one" and
    /// "less_three"): `|err| ≤ k·interval`, misses as above.
    pub interval_multiples: Vec<f64>,
    /// Planes assumed for a PatchmatchNet `DEPTH_MIN DEPTH_MAX` line, which has no interval:
    /// `interval = (max − min)/(depth_num − 1)`. The MVSNet lines carry their own.
    pub depth_num: usize,
    /// Bins of the absolute-error histogram.
    pub histogram_bins: usize,
    /// Upper edge of the histogram (scene units); errors above land in its last bin.
    /// `None`: twice the largest absolute threshold.
    pub histogram_max: Option<f64>,
    /// A prediction at another resolution (or crop) than its GT is scored on its own pixels:
    /// each pixel centre is mapped through the two cameras onto the GT (`K_gt · K_pred⁻¹`, ×4
    /// MVSNet maps give `(4u + 1.5, 4v + 1.5)`) and the GT sampled there bilinearly. Where the
    /// GT pixels around that point differ by more than this fraction of the smallest (a depth
    /// edge, whose depth at that point is undefined) or one is invalid, the pixel is not counted.
    pub resample_edge_rel: f64,
}

impl Default for DepthEvalConfig {
    fn default() -> Self {
        Self {
            abs_thresholds: vec![1.0, 2.0, 4.0],
            interval_multiples: vec![1.0, 3.0],
            depth_num: awmvs_io::DEFAULT_DEPTH_NUM,
            histogram_bins: 64,
            histogram_max: None,
            resample_edge_rel: 0.01,
        }
    }
}

impl DepthEvalConfig {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), EvalError> {
        positive_list("abs_thresholds", &self.abs_thresholds, false)?;
        positive_list("interval_multiples", &self.interval_multiples, false)?;
        if self.depth_num < 2 {
            return Err(EvalError::Config(format!(
                "depth_num must be at least 2, found {}",
                self.depth_num
            )));
        }
        if self.histogram_bins == 0 {
            return Err(EvalError::Config(
                "histogram_bins must be at least 1".into(),
            ));
        }
        if let Some(m) = self.histogram_max {
            positive("histogram_max", m)?;
        }
        if !(self.resample_edge_rel.is_finite() && self.resample_edge_rel >= 0.0) {
            return Err(EvalError::Config(format!(
                "resample_edge_rel must be finite and ≥ 0, found {}",
                self.resample_edge_rel
            )));
        }
        Ok(())
    }

    /// The histogram's upper edge: `histogram_max`, else twice the largest absolute threshold.
    pub fn histogram_upper(&self) -> f64 {
        self.histogram_max.unwrap_or_else(|| {
            2.0 * self
                .abs_thresholds
                .iter()
                .copied()
                .fold(0.0, f64::max)
                .max(f64::MIN_POSITIVE)
        })
    }
}

/// Settings of [`crate::eval_points`] (the DTU protocol plus Tanks-and-Temples F-scores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointEvalConfig {
    /// Minimum spacing the prediction is thinned to before scoring (scene units; DTU: 0.2 mm,
    /// the density of its ground truth). Dense predictions would otherwise weigh regions by
    /// how many points a method happens to emit there. 0 disables thinning.
    pub downsample: f64,
    /// Outlier cut (scene units; DTU: 20 mm): distances at or above it are left out of the
    /// accuracy and completeness means (not out of precision and recall).
    pub max_dist: f64,
    /// F-score thresholds τ (scene units). Tanks and Temples uses per-scene τ (e.g. 0.01 m for
    /// Barn); for DTU in mm, 1, 2 and 5 are common choices.
    pub tau: Vec<f64>,
    /// Seed of the shuffle that orders the greedy thinning; same seed, same result.
    pub seed: u64,
    /// DTUeval-python's `patch_size` (scene units, 60 mm): with a mask, prediction points
    /// outside `[BB_min − margin, BB_max + 2·margin)` are dropped before both directions.
    pub inbound_margin: f64,
    /// Bins of each distance histogram (prediction→GT and GT→prediction, 0..max_dist).
    pub histogram_bins: usize,
}

impl Default for PointEvalConfig {
    fn default() -> Self {
        Self {
            downsample: 0.2,
            max_dist: 20.0,
            tau: vec![1.0, 2.0, 5.0],
            seed: 0,
            inbound_margin: 60.0,
            histogram_bins: 64,
        }
    }
}

impl PointEvalConfig {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), EvalError> {
        if !(self.downsample.is_finite() && self.downsample >= 0.0) {
            return Err(EvalError::Config(format!(
                "downsample must be finite and ≥ 0 (0 disables thinning), found {}",
                self.downsample
            )));
        }
        positive("max_dist", self.max_dist)?;
        positive_list("tau", &self.tau, true)?;
        if !(self.inbound_margin.is_finite() && self.inbound_margin >= 0.0) {
            return Err(EvalError::Config(format!(
                "inbound_margin must be finite and ≥ 0, found {}",
                self.inbound_margin
            )));
        }
        if self.histogram_bins == 0 {
            return Err(EvalError::Config(
                "histogram_bins must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

fn positive(name: &str, v: f64) -> Result<(), EvalError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(EvalError::Config(format!(
            "{name} must be finite and > 0, found {v}"
        )))
    }
}

fn positive_list(name: &str, v: &[f64], non_empty: bool) -> Result<(), EvalError> {
    if non_empty && v.is_empty() {
        return Err(EvalError::Config(format!(
            "{name} must hold at least one value"
        )));
    }
    for &x in v {
        positive(name, x)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_documented_values() {
        let d = DepthEvalConfig::default();
        d.validate().unwrap();
        assert_eq!(d.abs_thresholds, [1.0, 2.0, 4.0]);
        assert_eq!(d.interval_multiples, [1.0, 3.0]);
        assert_eq!(d.histogram_upper(), 8.0);
        let p = PointEvalConfig::default();
        p.validate().unwrap();
        assert_eq!((p.downsample, p.max_dist, p.seed), (0.2, 20.0, 0));
    }

    #[test]
    fn bad_values_name_the_field() {
        let p = PointEvalConfig {
            tau: vec![],
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("tau"));
        let p = PointEvalConfig {
            max_dist: 0.0,
            ..Default::default()
        };
        assert!(p.validate().unwrap_err().to_string().contains("max_dist"));
        let d = DepthEvalConfig {
            abs_thresholds: vec![1.0, f64::NAN],
            ..Default::default()
        };
        assert!(
            d.validate()
                .unwrap_err()
                .to_string()
                .contains("abs_thresholds")
        );
    }
}
