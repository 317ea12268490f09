//! Training losses (paper §3.2–3.5): L1 on the soft-argmin, cross entropy, CE with offsets,
//! the Wasserstein-p distance with offsets, and the paper's adaptive Wasserstein loss
//! (`loss_ada_was = loss_was + loss_cla`), plus depth-map metrics for training logs.
//!
//! # Conventions (see also `docs/network.md`, "Losses")
//!
//! * **Valid pixels**: the GT depth is finite, `> 0` and inside the hypothesis range
//!   `[min_d depths, max_d depths]` of its sample (inclusive; either sweep order). Everything else
//!   (0 = no GT, NaN, ±inf, outside the range) is ignored: it changes neither the loss nor its
//!   gradient (invalid GT values are replaced by a finite depth before any arithmetic, and the
//!   per-pixel loss is masked, so no NaN can leak into the gradient).
//! * **Nearest hypothesis**: `k = argmin_d |depths[d] − gt|` (distance in depth, not in index or
//!   inverse depth, as D²HC's `mvsnet_cls_loss_ori`; so inverse-depth planes work). Ties keep the
//!   first plane in sweep order.
//! * **Unit**: every depth difference is divided by `s_gt = spacing[k]`, the local hypothesis
//!   spacing at the GT's nearest plane. The losses are in "intervals": they do not depend on the
//!   scene's unit (mm or m), and with inverse-depth sampling a pixel's error is measured against
//!   the resolution the planes have at its depth. The offset is already in these units: plane d
//!   moves to `d + u_d·s_d`.
//! * **Averaging**: a masked mean over the valid pixels of each image, then the mean over the
//!   images that have at least one valid pixel (an image with none contributes nothing). A batch
//!   without any valid pixel gives a total of exactly 0 (still on the tape, with zero gradient),
//!   never NaN; [`LossOutput::num_valid`] says so.
//!
//! # Losses (per valid pixel, `Δ_d = (d + u_d·s_d − gt) / s_gt`)
//!
//! * `l1`: `|Σ_d P(d)·d − gt| / s_gt` (soft-argmin, MVSNet).
//! * `ce`: `−log P(k)`, from `log_softmax(logits)` (not `log(prob)`).
//! * `ce_offset`: `ce + offset_l1_weight · |d_k + u_k·s_k − gt| / s_gt` (the offset at the GT's
//!   plane regressed by L1: the paper's "CE with offsets").
//! * `wasserstein`: `(Σ_d P(d)·|Δ_d|^p)^(1/p)` (eq. Wasserstein_distance4); p = 2 is computed as
//!   `sqrt(Σ_d P(d)·Δ_d² + eps) − sqrt(eps)` (finite gradient at a perfect prediction, and still
//!   exactly 0 there). `use_offset = false` drops the offsets (`Δ_d = (d − gt)/s_gt`, the paper's
//!   "W without offsets").
//! * `adaptive_wasserstein` (default): `wasserstein + ce_weight · ce` (eq. loss_all).

use crate::NetError;
use crate::batch::HypothesisPlanes;
use crate::model::TrainOutput;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bool, Int, Tensor};
use serde::{Deserialize, Serialize};

/// Which training loss to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    /// `|soft-argmin − gt|` (regression, MVSNet).
    L1,
    /// Cross entropy against the nearest hypothesis (classification, R-MVSNet / D²HC).
    Ce,
    /// `ce` plus the L1 of the offset at the GT's plane (the paper's "CE with offsets").
    CeOffset,
    /// The Wasserstein-p distance between the offset-moved distribution and the GT Dirac.
    Wasserstein,
    /// `wasserstein + ce_weight · ce` (the paper's loss, default).
    #[default]
    AdaptiveWasserstein,
}

impl LossKind {
    /// The config name (`l1`, `ce`, `ce_offset`, `wasserstein`, `adaptive_wasserstein`).
    pub fn name(self) -> &'static str {
        match self {
            LossKind::L1 => "l1",
            LossKind::Ce => "ce",
            LossKind::CeOffset => "ce_offset",
            LossKind::Wasserstein => "wasserstein",
            LossKind::AdaptiveWasserstein => "adaptive_wasserstein",
        }
    }
}

/// Loss options. Defaults are the paper's: adaptive Wasserstein, W1 with offsets, weight 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossConfig {
    /// Which loss: `l1`, `ce`, `ce_offset`, `wasserstein` or `adaptive_wasserstein` (default).
    pub kind: LossKind,
    /// The order p of the Wasserstein distance, 1 (default) or 2 (`wasserstein`,
    /// `adaptive_wasserstein`).
    pub p: u32,
    /// Whether the Wasserstein term moves each plane by its offset (`d + u_d·s_d`, default).
    /// `false` is the "W without offsets" ablation: `Δ = d − gt`.
    pub use_offset: bool,
    /// Weight of the CE term in `adaptive_wasserstein` (paper: 1, `loss_was + loss_cla`).
    pub ce_weight: f64,
    /// Weight of the offset L1 term in `ce_offset` (1).
    pub offset_l1_weight: f64,
    /// Added under the root of W2 (in squared spacing units, 1e-6), so that its gradient is
    /// finite at `Δ = 0`; `sqrt(eps)` is subtracted again, so a perfect prediction costs 0.
    pub eps: f64,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            kind: LossKind::AdaptiveWasserstein,
            p: 1,
            use_offset: true,
            ce_weight: 1.0,
            offset_l1_weight: 1.0,
            eps: 1e-6,
        }
    }
}

impl LossConfig {
    /// A config of `kind` with the other options at their defaults.
    pub fn of(kind: LossKind) -> Self {
        Self {
            kind,
            ..Self::default()
        }
    }

    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), NetError> {
        if self.p != 1 && self.p != 2 {
            return Err(NetError::Config(format!(
                "loss p = {}: the Wasserstein order must be 1 or 2",
                self.p
            )));
        }
        for (name, w) in [
            ("ce_weight", self.ce_weight),
            ("offset_l1_weight", self.offset_l1_weight),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(NetError::Config(format!(
                    "loss {name} = {w}: must be finite and non-negative"
                )));
            }
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return Err(NetError::Config(format!(
                "loss eps = {}: must be finite and positive",
                self.eps
            )));
        }
        Ok(())
    }
}

/// The loss of a batch.
#[derive(Debug, Clone)]
pub struct LossOutput {
    /// `[1]` the loss to back-propagate (0, with zero gradient, if no pixel is valid).
    pub total: Tensor<1>,
    /// The unweighted terms, averaged as the total (`total = Σ weight · part`), read back for
    /// logging: `l1`; `ce`; `ce` and `offset_l1`; `wasserstein`; `wasserstein` and `ce`.
    pub parts: Vec<(&'static str, f64)>,
    /// Valid pixels over the batch (counted per image in f32: exact below 2^24 pixels an image).
    pub num_valid: usize,
    /// Images with at least one valid pixel (the batch mean is over these).
    pub num_valid_images: usize,
}

impl LossOutput {
    /// Whether any pixel was valid (otherwise `total` is 0).
    pub fn has_valid(&self) -> bool {
        self.num_valid > 0
    }

    /// The value of part `name`, if this loss has it.
    pub fn part(&self, name: &str) -> Option<f64> {
        self.parts.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }
}

/// What the losses need of the GT, per pixel.
#[derive(Debug, Clone)]
pub struct GtTarget {
    /// `[B, H, W]` valid pixels (finite, `> 0`, inside the sample's hypothesis range).
    pub valid: Tensor<3, Bool>,
    /// `[B, H, W]` the GT where valid, the sample's first plane elsewhere (finite everywhere).
    pub gt: Tensor<3>,
    /// `[B, 1, H, W]` index of the nearest plane, `argmin_d |depths[d] − gt|`.
    pub index: Tensor<4, Int>,
    /// `[B, H, W]` depth of the nearest plane.
    pub plane: Tensor<3>,
    /// `[B, H, W]` local spacing at the nearest plane, `s_gt`.
    pub spacing: Tensor<3>,
}

/// Validity, nearest plane and its spacing for every pixel.
///
/// # Shapes
/// `depths [B, D]`, `spacing [B, D]`, `gt [B, H, W]` → see [`GtTarget`]
pub fn gt_target(depths: &Tensor<2>, spacing: &Tensor<2>, gt: Tensor<3>) -> GtTarget {
    let [b, h, w] = gt.dims();
    let [_, d] = depths.dims();
    let gt = gt.detach();
    let depths = depths.clone().detach();
    let spacing = spacing.clone().detach();
    let lo = depths
        .clone()
        .min_dim(1)
        .reshape([b, 1, 1])
        .expand([b, h, w]);
    let hi = depths
        .clone()
        .max_dim(1)
        .reshape([b, 1, 1])
        .expand([b, h, w]);
    let valid = gt
        .clone()
        .is_finite()
        .bool_and(gt.clone().greater_elem(0.0))
        .bool_and(gt.clone().greater_equal(lo))
        .bool_and(gt.clone().lower_equal(hi));
    let first = depths
        .clone()
        .narrow(1, 0, 1)
        .reshape([b, 1, 1])
        .expand([b, h, w]);
    let gt = gt.mask_where(valid.clone().bool_not(), first);
    let planes = depths.reshape([b, d, 1, 1]).expand([b, d, h, w]);
    let index = (planes.clone() - gt.clone().reshape([b, 1, h, w]))
        .abs()
        .argmin(1);
    let plane = planes.gather(1, index.clone()).reshape([b, h, w]);
    let s_gt = spacing
        .reshape([b, d, 1, 1])
        .expand([b, d, h, w])
        .gather(1, index.clone())
        .reshape([b, h, w]);
    GtTarget {
        valid,
        gt,
        index,
        plane,
        spacing: s_gt,
    }
}

/// Soft-argmin L1 in spacing units: `|Σ_d P(d)·d − gt| / s_gt`.
///
/// # Shapes
/// `prob [B, D, H, W]`, `depths [B, D]` → `[B, H, W]`
pub fn l1_map(prob: Tensor<4>, depths: &Tensor<2>, target: &GtTarget) -> Tensor<3> {
    let [b, d, h, w] = prob.dims();
    let expectation = (prob * depths.clone().reshape([b, d, 1, 1]))
        .sum_dim(1)
        .reshape([b, h, w]);
    ((expectation - target.gt.clone()) / target.spacing.clone()).abs()
}

/// Cross entropy against the nearest plane: `−log_softmax(logits)[k]`.
///
/// # Shapes
/// `log_prob [B, D, H, W]` → `[B, H, W]`
pub fn ce_map(log_prob: Tensor<4>, target: &GtTarget) -> Tensor<3> {
    let [b, _, h, w] = log_prob.dims();
    log_prob
        .gather(1, target.index.clone())
        .reshape([b, h, w])
        .neg()
}

/// L1 of the offset at the GT's plane, in spacing units: `|d_k + u_k·s_k − gt| / s_gt`
/// (`s_k = s_gt`, so this is `|(d_k − gt)/s_gt + u_k|`).
///
/// # Shapes
/// `offset_units [B, D, H, W]` → `[B, H, W]`
pub fn offset_l1_map(offset_units: Tensor<4>, target: &GtTarget) -> Tensor<3> {
    let [b, _, h, w] = offset_units.dims();
    let u = offset_units
        .gather(1, target.index.clone())
        .reshape([b, h, w]);
    ((target.plane.clone() - target.gt.clone()) / target.spacing.clone() + u).abs()
}

/// `Δ_d = (d + u_d·s_d − gt) / s_gt` (`offset_units = None`: `(d − gt) / s_gt`).
///
/// # Shapes
/// `depths [B, D]`, `spacing [B, D]`, `offset_units [B, D, H, W]`, `dims = [B, D, H, W]`
/// → `[B, D, H, W]`
pub fn displacement_units(
    depths: &Tensor<2>,
    spacing: &Tensor<2>,
    offset_units: Option<Tensor<4>>,
    target: &GtTarget,
    dims: [usize; 4],
) -> Tensor<4> {
    let [b, d, h, w] = dims;
    let gt = target.gt.clone().reshape([b, 1, h, w]);
    let s_gt = target.spacing.clone().reshape([b, 1, h, w]);
    let base = (depths.clone().reshape([b, d, 1, 1]) - gt) / s_gt.clone();
    match offset_units {
        Some(u) => base + u * (spacing.clone().reshape([b, d, 1, 1]) / s_gt),
        None => base.expand([b, d, h, w]),
    }
}

/// The Wasserstein-p distance to the GT Dirac in spacing units:
/// `(Σ_d P(d)·|Δ_d|^p)^(1/p)`; p = 2 as `sqrt(Σ P·Δ² + eps) − sqrt(eps)`.
///
/// # Shapes
/// `prob [B, D, H, W]`, `delta [B, D, H, W]` (see [`displacement_units`]) → `[B, H, W]`
pub fn wasserstein_map(prob: Tensor<4>, delta: Tensor<4>, p: u32, eps: f64) -> Tensor<3> {
    let [b, _, h, w] = prob.dims();
    if p == 2 {
        (prob * delta.powi_scalar(2))
            .sum_dim(1)
            .reshape([b, h, w])
            .add_scalar(eps)
            .sqrt()
            .sub_scalar(eps.sqrt())
    } else {
        (prob * delta.abs()).sum_dim(1).reshape([b, h, w])
    }
}

/// The masked mean of a per-pixel map: per image over its valid pixels, then over the images
/// that have any (0 if none has).
///
/// # Shapes
/// `map [B, H, W]`, `valid [B, H, W]` → (`[1]` the mean, `[B]` valid pixels per image)
pub fn masked_image_mean(map: Tensor<3>, valid: Tensor<3, Bool>) -> (Tensor<1>, Tensor<1>) {
    let [b, h, w] = map.dims();
    let counts = valid.clone().float().reshape([b, h * w]).sum_dim(1);
    let sums = map
        .mask_fill(valid.bool_not(), 0.0)
        .reshape([b, h * w])
        .sum_dim(1);
    let per_image = sums / counts.clone().clamp_min(1.0);
    let images = counts
        .clone()
        .greater_elem(0.0)
        .float()
        .sum()
        .clamp_min(1.0);
    (per_image.sum() / images, counts.reshape([b]))
}

/// One weighted per-pixel term of a loss.
#[derive(Debug, Clone)]
pub struct LossMap {
    /// Its name in [`LossOutput::parts`].
    pub name: &'static str,
    /// Its weight in the total.
    pub weight: f64,
    /// `[B, H, W]` its value per pixel (meaningful where `target.valid`).
    pub map: Tensor<3>,
}

/// A loss before averaging: its terms per pixel and the GT target.
#[derive(Debug, Clone)]
pub struct LossMaps {
    /// Validity, nearest plane and spacing of every pixel.
    pub target: GtTarget,
    /// The weighted terms (one, or two for `ce_offset` and `adaptive_wasserstein`).
    pub terms: Vec<LossMap>,
}

impl LossMaps {
    /// `Σ weight · map` per pixel.
    ///
    /// # Shapes
    /// → `[B, H, W]`
    pub fn total_map(&self) -> Tensor<3> {
        let mut total = self.target.gt.zeros_like();
        for t in &self.terms {
            total = total + t.map.clone().mul_scalar(t.weight);
        }
        total
    }
}

fn shape_err(what: &'static str, expected: String, got: String) -> NetError {
    NetError::Shape {
        what,
        expected,
        got,
    }
}

fn check_shapes(
    logits: &Tensor<4>,
    offset_units: &Tensor<4>,
    depths: &Tensor<2>,
    spacing: &Tensor<2>,
    gt: &Tensor<3>,
) -> Result<(), NetError> {
    let [b, d, h, w] = logits.dims();
    if b == 0 || d < 2 || h == 0 || w == 0 {
        return Err(shape_err(
            "loss logits",
            "[B ≥ 1, D ≥ 2, H ≥ 1, W ≥ 1]".into(),
            format!("{:?}", logits.dims()),
        ));
    }
    if offset_units.dims() != [b, d, h, w] {
        return Err(shape_err(
            "loss offset_units",
            format!("{:?} (as the logits)", [b, d, h, w]),
            format!("{:?}", offset_units.dims()),
        ));
    }
    if depths.dims() != [b, d] || spacing.dims() != [b, d] {
        return Err(shape_err(
            "loss hypotheses",
            format!("depths and spacing {:?}", [b, d]),
            format!("{:?} and {:?}", depths.dims(), spacing.dims()),
        ));
    }
    if gt.dims() != [b, h, w] {
        return Err(shape_err(
            "loss gt",
            format!("{:?}", [b, h, w]),
            format!("{:?}", gt.dims()),
        ));
    }
    Ok(())
}

/// The per-pixel terms of the loss `cfg` (no averaging, no readback).
///
/// # Shapes
/// `logits [B, D, H, W]`, `offset_units [B, D, H, W]` (spacing units), `depths [B, D]`,
/// `spacing [B, D]`, `gt [B, H, W]` → maps `[B, H, W]`
pub fn loss_maps(
    cfg: &LossConfig,
    logits: Tensor<4>,
    offset_units: Tensor<4>,
    depths: Tensor<2>,
    spacing: Tensor<2>,
    gt: Tensor<3>,
) -> Result<LossMaps, NetError> {
    cfg.validate()?;
    check_shapes(&logits, &offset_units, &depths, &spacing, &gt)?;
    let dims = logits.dims();
    let target = gt_target(&depths, &spacing, gt);
    let log_prob = log_softmax(logits, 1);
    let term = |name, weight, map| LossMap { name, weight, map };
    let wasserstein = |log_prob: Tensor<4>| {
        let units = cfg.use_offset.then(|| offset_units.clone());
        let delta = displacement_units(&depths, &spacing, units, &target, dims);
        wasserstein_map(log_prob.exp(), delta, cfg.p, cfg.eps)
    };
    let terms = match cfg.kind {
        LossKind::L1 => vec![term("l1", 1.0, l1_map(log_prob.exp(), &depths, &target))],
        LossKind::Ce => vec![term("ce", 1.0, ce_map(log_prob, &target))],
        LossKind::CeOffset => vec![
            term("ce", 1.0, ce_map(log_prob, &target)),
            term(
                "offset_l1",
                cfg.offset_l1_weight,
                offset_l1_map(offset_units, &target),
            ),
        ],
        LossKind::Wasserstein => vec![term("wasserstein", 1.0, wasserstein(log_prob))],
        LossKind::AdaptiveWasserstein => vec![
            term("wasserstein", 1.0, wasserstein(log_prob.clone())),
            term("ce", cfg.ce_weight, ce_map(log_prob, &target)),
        ],
    };
    Ok(LossMaps { target, terms })
}

/// Reads a small `[n]` tensor back to the host, checking its length.
fn read_back(t: Tensor<1>, n: usize) -> Result<Vec<f32>, NetError> {
    let v = t
        .try_into_vec_as::<f32>()
        .map_err(|e| NetError::Readback(e.to_string()))?;
    if v.len() != n {
        return Err(NetError::Readback(format!(
            "expected {n} values, got {}",
            v.len()
        )));
    }
    Ok(v)
}

/// The loss `cfg` from the network's raw outputs (what [`loss`] calls).
///
/// Reads back one small tensor (the parts and the valid counts) for [`LossOutput`].
///
/// # Shapes
/// `logits [B, D, H, W]`, `offset_units [B, D, H, W]` (spacing units), `depths [B, D]`,
/// `spacing [B, D]`, `gt [B, H, W]` → `total [1]`
pub fn loss_from_parts(
    cfg: &LossConfig,
    logits: Tensor<4>,
    offset_units: Tensor<4>,
    depths: Tensor<2>,
    spacing: Tensor<2>,
    gt: Tensor<3>,
) -> Result<LossOutput, NetError> {
    let maps = loss_maps(cfg, logits, offset_units, depths, spacing, gt)?;
    let valid = maps.target.valid.clone();
    let mut total: Option<Tensor<1>> = None;
    let mut means = Vec::with_capacity(maps.terms.len());
    let mut counts = None;
    for t in &maps.terms {
        let (mean, c) = masked_image_mean(t.map.clone(), valid.clone());
        let weighted = mean.clone().mul_scalar(t.weight);
        total = Some(match total {
            Some(acc) => acc + weighted,
            None => weighted,
        });
        means.push(mean.detach());
        counts = Some(c);
    }
    let (Some(total), Some(counts)) = (total, counts) else {
        return Err(NetError::Invalid("a loss without terms".into()));
    };
    let k = maps.terms.len();
    let b = counts.dims()[0];
    let host = read_back(
        Tensor::cat(means.into_iter().chain([counts.detach()]).collect(), 0),
        k + b,
    )?;
    let parts = maps
        .terms
        .iter()
        .zip(&host)
        .map(|(t, v)| (t.name, f64::from(*v)))
        .collect();
    let per_image = host.get(k..).unwrap_or_default();
    Ok(LossOutput {
        total,
        parts,
        num_valid: per_image.iter().map(|c| c.round() as usize).sum(),
        num_valid_images: per_image.iter().filter(|c| **c > 0.0).count(),
    })
}

/// The loss `cfg` of a training pass against the GT depth map.
///
/// # Shapes
/// `out` of a `[B, D, H, W]` pass, `gt [B, H, W]` (0 or NaN where unknown) → `total [1]`
pub fn loss(cfg: &LossConfig, out: &TrainOutput, gt: Tensor<3>) -> Result<LossOutput, NetError> {
    loss_from_parts(
        cfg,
        out.logits.clone(),
        out.offset_units.clone(),
        out.depths.clone(),
        out.spacing.clone(),
        gt,
    )
}

/// Depth-map errors for training logs, on the valid pixels (same rule as the losses) and
/// averaged the same way (per image, then over the images with valid pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthMetrics {
    /// Mean `|pred − gt|` in scene units.
    pub mean_abs_err: f64,
    /// Mean `|pred − gt| / s_gt` (in intervals of the local spacing at the GT).
    pub mean_abs_err_intervals: f64,
    /// Fraction of valid pixels with `|pred − gt| ≤ 1 · s_gt`.
    pub frac_within_1: f64,
    /// Fraction of valid pixels with `|pred − gt| ≤ 3 · s_gt`.
    pub frac_within_3: f64,
    /// Valid pixels over the batch (all other fields are 0 when there are none).
    pub num_valid: usize,
}

/// Errors of a predicted depth map (e.g. [`TrainOutput::depth`]) against the GT.
///
/// A non-finite prediction at a valid pixel makes the mean errors NaN (and counts as outside
/// both thresholds). Gradients are not tracked.
///
/// # Shapes
/// `pred [B, H, W]`, `gt [B, H, W]`, `planes` `[B, D]`
pub fn depth_metrics(
    pred: Tensor<3>,
    gt: Tensor<3>,
    planes: &HypothesisPlanes,
) -> Result<DepthMetrics, NetError> {
    let (b, d) = planes.dims();
    let [pb, h, w] = pred.dims();
    if pb != b || gt.dims() != [b, h, w] || d < 2 || planes.spacing.dims() != [b, d] {
        return Err(shape_err(
            "depth metrics",
            format!("pred and gt [{b}, H, W] for hypotheses [{b}, D ≥ 2]"),
            format!(
                "pred {:?}, gt {:?}, hypotheses {:?}",
                pred.dims(),
                gt.dims(),
                planes.depths.dims()
            ),
        ));
    }
    let target = gt_target(&planes.depths, &planes.spacing, gt);
    let err = (pred.detach() - target.gt.clone()).abs();
    let err_units = err.clone() / target.spacing.clone();
    let within = |k: f64| err_units.clone().lower_equal_elem(k).float();
    let mean = |m: Tensor<3>| masked_image_mean(m, target.valid.clone());
    let (abs, counts) = mean(err);
    let host = read_back(
        Tensor::cat(
            vec![
                abs,
                mean(err_units.clone()).0,
                mean(within(1.0)).0,
                mean(within(3.0)).0,
                counts,
            ],
            0,
        ),
        4 + b,
    )?;
    let (stats, per_image) = host.split_at(4);
    let num_valid = per_image.iter().map(|c| c.round() as usize).sum();
    let [abs, units, w1, w3] =
        [0, 1, 2, 3].map(|i| stats.get(i).map_or(f64::NAN, |v| f64::from(*v)));
    Ok(DepthMetrics {
        mean_abs_err: abs,
        mean_abs_err_intervals: units,
        frac_within_1: w1,
        frac_within_3: w3,
        num_valid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_core::{DepthHypotheses, DepthRange, DepthSampling};
    use burn::tensor::{Device, TensorData};

    const KINDS: [LossKind; 5] = [
        LossKind::L1,
        LossKind::Ce,
        LossKind::CeOffset,
        LossKind::Wasserstein,
        LossKind::AdaptiveWasserstein,
    ];

    fn dev() -> Device {
        Device::flex().autodiff()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.try_into_vec_as::<f32>().unwrap()
    }

    fn scalar(t: &Tensor<1>) -> f64 {
        f64::from(host(t.clone())[0])
    }

    fn t4(v: Vec<f32>, shape: [usize; 4], dev: &Device) -> Tensor<4> {
        Tensor::from_data(TensorData::new(v, shape), dev)
    }

    fn t3(v: Vec<f32>, shape: [usize; 3], dev: &Device) -> Tensor<3> {
        Tensor::from_data(TensorData::new(v, shape), dev)
    }

    fn planes(sets: &[Vec<f64>], dev: &Device) -> HypothesisPlanes {
        HypothesisPlanes::from_depths(sets, dev).unwrap()
    }

    fn inverse(lo: f64, hi: f64, n: usize, reversed: bool) -> Vec<f64> {
        let range = DepthRange::new(lo, hi).unwrap();
        DepthHypotheses::new(range, n, DepthSampling::InverseDepth, reversed)
            .unwrap()
            .depths()
            .to_vec()
    }

    /// Depths 2.0, 2.5, …: spacing 0.5 everywhere, exact in f32.
    fn uniform(n: usize) -> Vec<f64> {
        (0..n).map(|i| 2.0 + 0.5 * i as f64).collect()
    }

    fn spacing_of(p: &HypothesisPlanes) -> Vec<f32> {
        host(p.spacing.clone())
    }

    /// `[1, D, 1, 1]` logits: 0 at bin k, −1e4 elsewhere (P is exactly one-hot in f32).
    fn one_hot(d: usize, k: usize, dev: &Device) -> Tensor<4> {
        let v = (0..d).map(|i| if i == k { 0.0 } else { -1e4 }).collect();
        t4(v, [1, d, 1, 1], dev)
    }

    fn run(
        cfg: &LossConfig,
        logits: Tensor<4>,
        units: Tensor<4>,
        p: &HypothesisPlanes,
        gt: Tensor<3>,
    ) -> LossOutput {
        loss_from_parts(cfg, logits, units, p.depths.clone(), p.spacing.clone(), gt).unwrap()
    }

    /// Deterministic pseudo-random values in [lo, hi).
    fn noise(n: usize, seed: u64, lo: f32, hi: f32) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                lo + (hi - lo) * ((s >> 40) as f32 / (1u64 << 24) as f32)
            })
            .collect()
    }

    #[test]
    fn config_defaults_names_and_validation() {
        let cfg = LossConfig::default();
        assert_eq!(cfg.kind, LossKind::AdaptiveWasserstein);
        assert_eq!((cfg.p, cfg.use_offset), (1, true));
        assert_eq!((cfg.ce_weight, cfg.offset_l1_weight), (1.0, 1.0));
        assert_eq!(serde_json::from_str::<LossConfig>("{}").unwrap(), cfg);
        for k in KINDS {
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(serde_json::from_str::<LossKind>(&json).unwrap(), k);
        }
        let c: LossConfig = serde_json::from_str(r#"{"kind": "ce_offset", "p": 2}"#).unwrap();
        assert_eq!((c.kind, c.p), (LossKind::CeOffset, 2));
        assert!(serde_json::from_str::<LossConfig>(r#"{"lambda": 1}"#).is_err());
        for bad in [
            LossConfig {
                p: 3,
                ..cfg.clone()
            },
            LossConfig {
                p: 0,
                ..cfg.clone()
            },
            LossConfig {
                eps: 0.0,
                ..cfg.clone()
            },
            LossConfig {
                ce_weight: -1.0,
                ..cfg.clone()
            },
            LossConfig {
                offset_l1_weight: f64::NAN,
                ..cfg.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let dev = Device::flex();
        let p = planes(&[uniform(4)], &dev);
        let cfg = LossConfig::default();
        let logits = Tensor::<4>::zeros([1, 4, 2, 2], &dev);
        let gt = Tensor::<3>::ones([1, 2, 2], &dev);
        let call = |l: Tensor<4>, u: Tensor<4>, g: Tensor<3>| {
            loss_from_parts(&cfg, l, u, p.depths.clone(), p.spacing.clone(), g)
        };
        assert!(call(logits.clone(), logits.clone(), gt.clone()).is_ok());
        let wrong = Tensor::<4>::zeros([1, 3, 2, 2], &dev);
        assert!(call(wrong.clone(), wrong, gt.clone()).is_err());
        assert!(call(logits.clone(), Tensor::zeros([1, 4, 2, 3], &dev), gt).is_err());
        assert!(call(logits.clone(), logits, Tensor::ones([1, 2, 3], &dev)).is_err());
        let bad_cfg = LossConfig {
            p: 3,
            ..cfg.clone()
        };
        let z = Tensor::<4>::zeros([1, 4, 2, 2], &dev);
        let r = loss_from_parts(
            &bad_cfg,
            z.clone(),
            z,
            p.depths.clone(),
            p.spacing.clone(),
            Tensor::ones([1, 2, 2], &dev),
        );
        assert!(matches!(r, Err(NetError::Config(_))));
        let m = depth_metrics(
            Tensor::zeros([1, 2, 2], &dev),
            Tensor::zeros([1, 2, 3], &dev),
            &p,
        );
        assert!(m.is_err());
    }

    /// A one-hot at the GT's nearest plane with the exact offset costs exactly 0 (p = 1, 2),
    /// for uniform and reversed inverse-depth planes.
    #[test]
    fn wasserstein_is_zero_for_exact_offset_at_the_gt_plane() {
        let dev = dev();
        for depths in [uniform(8), inverse(1.0, 10.0, 8, true)] {
            let p = planes(std::slice::from_ref(&depths), &dev);
            let sp = spacing_of(&p);
            for gt in [2.3f64, 3.74, 5.1, 1.4, 7.9] {
                let lo = depths.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = depths.iter().cloned().fold(0.0, f64::max);
                if gt < lo || gt > hi {
                    continue;
                }
                let k = (0..8)
                    .min_by(|&a, &b| (depths[a] - gt).abs().total_cmp(&(depths[b] - gt).abs()))
                    .unwrap();
                let mut u = vec![0.3f32; 8];
                u[k] = ((gt - depths[k]) / f64::from(sp[k])) as f32;
                assert!(u[k].abs() <= 0.5 + 1e-6);
                for pw in [1, 2] {
                    let cfg = LossConfig {
                        kind: LossKind::Wasserstein,
                        p: pw,
                        ..LossConfig::default()
                    };
                    let out = run(
                        &cfg,
                        one_hot(8, k, &dev),
                        t4(u.clone(), [1, 8, 1, 1], &dev),
                        &p,
                        t3(vec![gt as f32], [1, 1, 1], &dev),
                    );
                    let v = scalar(&out.total);
                    assert!(v.abs() < 1e-5, "p={pw} gt={gt} k={k}: W = {v}");
                    assert_eq!(out.num_valid, 1);
                }
            }
        }
    }

    /// W1 of a one-hot k planes away from the GT without offset is exactly k (uniform spacing);
    /// W2 too (a Dirac); zero offsets with `use_offset` give the same.
    #[test]
    fn wasserstein_grows_linearly_with_displacement() {
        let dev = dev();
        let d = 8;
        let p = planes(&[uniform(d)], &dev);
        let j = 2;
        let gt = t3(vec![(2.0 + 0.5 * j as f64) as f32], [1, 1, 1], &dev);
        for k in 0..d {
            for (pw, use_offset) in [(1, false), (1, true), (2, false)] {
                let cfg = LossConfig {
                    kind: LossKind::Wasserstein,
                    p: pw,
                    use_offset,
                    eps: 1e-12,
                    ..LossConfig::default()
                };
                let units = if use_offset {
                    Tensor::zeros([1, d, 1, 1], &dev)
                } else {
                    t4(vec![0.4; d], [1, d, 1, 1], &dev)
                };
                let out = run(&cfg, one_hot(d, k, &dev), units, &p, gt.clone());
                let want = (k as f64 - j as f64).abs();
                let v = scalar(&out.total);
                assert!((v - want).abs() < 1e-5 * want.max(1.0), "k={k} p={pw}: {v}");
            }
        }
    }

    /// W2 of P = a·δ(bin i) + (1 − a)·δ(bin j) with offsets: sqrt(a Δi² + (1 − a) Δj²).
    #[test]
    fn w2_of_a_two_point_distribution_matches_the_closed_form() {
        let dev = dev();
        let d = 6;
        for depths in [uniform(d), inverse(1.0, 10.0, d, true)] {
            let p = planes(std::slice::from_ref(&depths), &dev);
            let sp = spacing_of(&p);
            let (i, j, a) = (1usize, 4usize, 0.3f64);
            let mut logits = vec![-1e4f32; d];
            logits[i] = a.ln() as f32;
            logits[j] = (1.0 - a).ln() as f32;
            let u: Vec<f32> = noise(d, 3, -0.5, 0.5);
            let gt = 0.5 * (depths[2] + depths[3]) + 0.01;
            let k = (0..d)
                .min_by(|&x, &y| (depths[x] - gt).abs().total_cmp(&(depths[y] - gt).abs()))
                .unwrap();
            let s_gt = f64::from(sp[k]);
            let delta = |m: usize| (depths[m] + f64::from(u[m]) * f64::from(sp[m]) - gt) / s_gt;
            let eps = 1e-6;
            let want =
                (a * delta(i).powi(2) + (1.0 - a) * delta(j).powi(2) + eps).sqrt() - eps.sqrt();
            let want_w1 = a * delta(i).abs() + (1.0 - a) * delta(j).abs();
            for (pw, want) in [(2, want), (1, want_w1)] {
                let cfg = LossConfig {
                    kind: LossKind::Wasserstein,
                    p: pw,
                    ..LossConfig::default()
                };
                let out = run(
                    &cfg,
                    t4(logits.clone(), [1, d, 1, 1], &dev),
                    t4(u.clone(), [1, d, 1, 1], &dev),
                    &p,
                    t3(vec![gt as f32], [1, 1, 1], &dev),
                );
                let v = scalar(&out.total);
                assert!(
                    (v - want).abs() < 2e-5 * want.max(1.0),
                    "p={pw}: {v} vs {want}"
                );
            }
        }
    }

    /// The CE label is the plane nearest in depth: for reversed inverse-depth planes it is
    /// neither the nearest in inverse depth nor the "uniform index" guess, and CE is lowest
    /// when the distribution peaks there.
    #[test]
    fn ce_prefers_the_plane_nearest_in_depth_for_inverse_depth_planes() {
        let dev = dev();
        let d = 8;
        let depths = inverse(1.0, 10.0, d, true);
        let p = planes(std::slice::from_ref(&depths), &dev);
        let gt = 7.0f64;
        let by_depth = (0..d)
            .min_by(|&a, &b| (depths[a] - gt).abs().total_cmp(&(depths[b] - gt).abs()))
            .unwrap();
        let by_inverse = (0..d)
            .min_by(|&a, &b| {
                (1.0 / depths[a] - 1.0 / gt)
                    .abs()
                    .total_cmp(&(1.0 / depths[b] - 1.0 / gt).abs())
            })
            .unwrap();
        // as if the planes were uniform over [1, 10], reversed
        let by_index = d - 1 - ((gt - 1.0) / 9.0 * (d - 1) as f64).round() as usize;
        assert!(by_depth != by_inverse && by_depth != by_index);
        let gt_t = t3(vec![gt as f32], [1, 1, 1], &dev);
        let target = gt_target(&p.depths, &p.spacing, gt_t.clone());
        assert_eq!(host(target.index.float()), vec![by_depth as f32]);
        let cfg = LossConfig::of(LossKind::Ce);
        let ce_peak_at = |k: usize| {
            let v = (0..d).map(|i| if i == k { 5.0 } else { 0.0 }).collect();
            let out = run(
                &cfg,
                t4(v, [1, d, 1, 1], &dev),
                Tensor::zeros([1, d, 1, 1], &dev),
                &p,
                gt_t.clone(),
            );
            scalar(&out.total)
        };
        let best = ce_peak_at(by_depth);
        let want = -(5f64.exp() / (5f64.exp() + (d - 1) as f64)).ln();
        assert!((best - want).abs() < 1e-5, "{best} vs {want}");
        for k in (0..d).filter(|&k| k != by_depth) {
            assert!(ce_peak_at(k) > best + 1.0, "peak at {k}");
        }
        // with random logits CE is −log_softmax at that plane
        let l = noise(d, 5, -3.0, 3.0);
        let m = l.iter().cloned().fold(f32::MIN, f32::max) as f64;
        let lse = m + l
            .iter()
            .map(|x| (f64::from(*x) - m).exp())
            .sum::<f64>()
            .ln();
        let out = run(
            &cfg,
            t4(l.clone(), [1, d, 1, 1], &dev),
            Tensor::zeros([1, d, 1, 1], &dev),
            &p,
            gt_t,
        );
        let want = lse - f64::from(l[by_depth]);
        assert!((scalar(&out.total) - want).abs() < 1e-5);
    }

    /// L1 of the soft-argmin and the offset L1 of `ce_offset` on hand-computed cases.
    #[test]
    fn l1_and_ce_offset_values() {
        let dev = dev();
        let d = 5;
        let p = planes(&[uniform(d)], &dev); // 2.0 … 4.0, spacing 0.5
        let gt = 3.1f64;
        let (a, i, j) = (0.25f64, 0usize, 3usize);
        let mut logits = vec![-1e4f32; d];
        logits[i] = a.ln() as f32;
        logits[j] = (1.0 - a).ln() as f32;
        let expectation = a * 2.0 + (1.0 - a) * 3.5;
        let out = run(
            &LossConfig::of(LossKind::L1),
            t4(logits, [1, d, 1, 1], &dev),
            Tensor::zeros([1, d, 1, 1], &dev),
            &p,
            t3(vec![gt as f32], [1, 1, 1], &dev),
        );
        let want = (expectation - gt).abs() / 0.5;
        assert!((scalar(&out.total) - want).abs() < 1e-5);
        assert!((out.part("l1").unwrap() - want).abs() < 1e-5);

        // nearest plane of 3.1 is 3.0 (k = 2); offset 0.1 → error |3.0 + 0.05 − 3.1| / 0.5 = 0.1
        let mut u = vec![0.0f32; d];
        u[2] = 0.1;
        let cfg = LossConfig {
            offset_l1_weight: 2.0,
            ..LossConfig::of(LossKind::CeOffset)
        };
        let out = run(
            &cfg,
            one_hot(d, 2, &dev),
            t4(u, [1, d, 1, 1], &dev),
            &p,
            t3(vec![gt as f32], [1, 1, 1], &dev),
        );
        assert!(out.part("ce").unwrap().abs() < 1e-6);
        assert!((out.part("offset_l1").unwrap() - 0.1).abs() < 1e-5);
        assert!((scalar(&out.total) - 0.2).abs() < 1e-5);
    }

    /// A batch of two images: item 0 uniform, item 1 reversed inverse depth, H = 2, W = 5,
    /// with one valid-pixel layout and several ways of being invalid.
    fn mixed_gt(variant: usize) -> Vec<f32> {
        // item 0 planes 2.0 … 5.5 (8 planes); item 1 inverse over [1.5, 9]
        let (a, c): ([f32; 5], [f32; 5]) = match variant {
            0 => (
                [0.0, f32::NAN, f32::INFINITY, 1.9, 5.6],
                [0.0, f32::NAN, f32::INFINITY, 1.2, 9.5],
            ),
            _ => (
                [f32::NAN, -1.0, 0.0, f32::NEG_INFINITY, 100.0],
                [-3.0, 0.0, f32::NAN, 1.49, 9.01],
            ),
        };
        vec![
            // item 0: valid 2.0 (= min), 3.3, 5.5 (= max), 4.1, 2.74; the rest invalid
            2.0, a[0], 3.3, a[1], 5.5, a[2], 4.1, a[3], 2.74, a[4],
            // item 1: valid 1.5 (= min), 8.2, 9.0 (= max), 3.3; the rest invalid
            1.5, c[4], 8.2, c[0], c[3], 9.0, c[1], 3.3, c[2], 1.49,
        ]
    }

    fn mixed_planes(dev: &Device) -> HypothesisPlanes {
        planes(&[uniform(8), inverse(1.5, 9.0, 8, true)], dev)
    }

    /// Per-pixel total of `cfg` in f64, read back (for host-side averaging).
    fn maps_host(
        cfg: &LossConfig,
        logits: Tensor<4>,
        units: Tensor<4>,
        p: &HypothesisPlanes,
        gt: Tensor<3>,
    ) -> (Vec<f32>, Vec<bool>) {
        let m = loss_maps(cfg, logits, units, p.depths.clone(), p.spacing.clone(), gt).unwrap();
        let valid = host(m.target.valid.clone().float())
            .into_iter()
            .map(|v| v > 0.5)
            .collect();
        (host(m.total_map()), valid)
    }

    #[test]
    fn invalid_pixels_do_not_change_the_loss_or_get_gradient() {
        let dev = dev();
        let p = mixed_planes(&dev);
        let (b, d, h, w) = (2, 8, 2, 5);
        let n = b * d * h * w;
        let logits0 = noise(n, 1, -2.0, 2.0);
        let units0 = noise(n, 2, -0.5, 0.5);
        let valid_want: Vec<bool> = mixed_gt(0)
            .iter()
            .enumerate()
            .map(|(i, _)| matches!(i, 0 | 2 | 4 | 6 | 8 | 10 | 12 | 15 | 17))
            .collect();
        // other logits and offsets at the invalid pixels
        let mut logits1 = logits0.clone();
        let mut units1 = units0.clone();
        let other_l = noise(n, 7, -9.0, 9.0);
        let other_u = noise(n, 8, -0.5, 0.5);
        for bi in 0..b {
            for di in 0..d {
                for px in 0..h * w {
                    if !valid_want[bi * h * w + px] {
                        let i = (bi * d + di) * h * w + px;
                        logits1[i] = other_l[i];
                        units1[i] = other_u[i];
                    }
                }
            }
        }
        for kind in KINDS {
            for pw in [1, 2] {
                let cfg = LossConfig {
                    kind,
                    p: pw,
                    ..LossConfig::default()
                };
                let mut totals = Vec::new();
                for (variant, (l, u)) in [(&logits0, &units0), (&logits1, &units1)]
                    .into_iter()
                    .enumerate()
                {
                    let lt = t4(l.clone(), [b, d, h, w], &dev).require_grad();
                    let ut = t4(u.clone(), [b, d, h, w], &dev).require_grad();
                    let gt = t3(mixed_gt(variant), [b, h, w], &dev);
                    let out = run(&cfg, lt.clone(), ut.clone(), &p, gt.clone());
                    assert_eq!((out.num_valid, out.num_valid_images), (9, 2));
                    let grads = out.total.backward();
                    let gl = host(lt.grad(&grads).unwrap());
                    let gu = ut.grad(&grads).map_or_else(|| vec![0.0; n], host);
                    for (i, (a, c)) in gl.iter().zip(&gu).enumerate() {
                        assert!(a.is_finite() && c.is_finite(), "{kind:?}: grad {i}");
                        let px = (i / (d * h * w)) * h * w + i % (h * w);
                        if !valid_want[px] {
                            assert_eq!((*a, *c), (0.0, 0.0), "{kind:?}: invalid pixel {px}");
                        }
                    }
                    // host mean: per image over its valid pixels, then over the images
                    let (map, valid) = maps_host(&cfg, lt, ut, &p, gt);
                    assert_eq!(valid, valid_want);
                    let mut per_image = Vec::new();
                    for bi in 0..b {
                        let vals: Vec<f64> = (0..h * w)
                            .filter(|px| valid[bi * h * w + px])
                            .map(|px| f64::from(map[bi * h * w + px]))
                            .collect();
                        per_image.push(vals.iter().sum::<f64>() / vals.len() as f64);
                    }
                    let want = per_image.iter().sum::<f64>() / b as f64;
                    let got = scalar(&out.total);
                    assert!(
                        (got - want).abs() < 1e-5 * want.max(1.0),
                        "{kind:?}: {got} {want}"
                    );
                    totals.push(got);
                }
                assert_eq!(totals[0], totals[1], "{kind:?} p={pw}");
            }
        }
    }

    #[test]
    fn images_without_valid_pixels_are_left_out_and_an_empty_batch_gives_zero() {
        let dev = dev();
        let (d, h, w) = (8, 2, 5);
        let p2 = planes(&[uniform(d), uniform(d)], &dev);
        let p1 = planes(&[uniform(d)], &dev);
        let logits = noise(2 * d * h * w, 11, -2.0, 2.0);
        let units = noise(2 * d * h * w, 12, -0.5, 0.5);
        let gt0: Vec<f32> = noise(h * w, 13, 2.0, 5.5);
        let mut gt_both = gt0.clone();
        gt_both.extend([0.0f32; 10]);
        let half = d * h * w;
        for kind in KINDS {
            let cfg = LossConfig::of(kind);
            let both = run(
                &cfg,
                t4(logits.clone(), [2, d, h, w], &dev),
                t4(units.clone(), [2, d, h, w], &dev),
                &p2,
                t3(gt_both.clone(), [2, h, w], &dev),
            );
            let one = run(
                &cfg,
                t4(logits[..half].to_vec(), [1, d, h, w], &dev),
                t4(units[..half].to_vec(), [1, d, h, w], &dev),
                &p1,
                t3(gt0.clone(), [1, h, w], &dev),
            );
            assert_eq!((both.num_valid, both.num_valid_images), (10, 1));
            let (a, c) = (scalar(&both.total), scalar(&one.total));
            assert!((a - c).abs() <= 1e-6 * c.max(1.0), "{kind:?}: {a} vs {c}");

            let lt = t4(logits.clone(), [2, d, h, w], &dev).require_grad();
            let ut = t4(units.clone(), [2, d, h, w], &dev).require_grad();
            let gt_none = vec![0.0, f32::NAN, 1.0, 6.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            let mut gt_none2 = gt_none.clone();
            gt_none2.extend(gt_none.iter().rev());
            let none = run(
                &cfg,
                lt.clone(),
                ut.clone(),
                &p2,
                t3(gt_none2, [2, h, w], &dev),
            );
            assert!(!none.has_valid());
            assert_eq!((none.num_valid, none.num_valid_images), (0, 0));
            assert_eq!(scalar(&none.total), 0.0);
            assert!(none.parts.iter().all(|(_, v)| *v == 0.0));
            let grads = none.total.backward();
            assert!(host(lt.grad(&grads).unwrap()).iter().all(|g| *g == 0.0));
        }
    }

    /// The loss is in units of the local spacing: scaling the scene leaves it unchanged.
    #[test]
    fn losses_do_not_depend_on_the_scene_unit() {
        let dev = Device::flex();
        let (b, d, h, w) = (2, 8, 2, 5);
        let logits = noise(b * d * h * w, 21, -2.0, 2.0);
        let units = noise(b * d * h * w, 22, -0.5, 0.5);
        let sets = [uniform(d), inverse(1.5, 9.0, d, true)];
        let gt = mixed_gt(0);
        for kind in KINDS {
            for pw in [1, 2] {
                let cfg = LossConfig {
                    kind,
                    p: pw,
                    ..LossConfig::default()
                };
                let values: Vec<f64> = [1.0f64, 1000.0]
                    .iter()
                    .map(|&scale| {
                        let scaled: Vec<Vec<f64>> = sets
                            .iter()
                            .map(|s| s.iter().map(|x| x * scale).collect())
                            .collect();
                        let g: Vec<f32> =
                            gt.iter().map(|x| (f64::from(*x) * scale) as f32).collect();
                        let out = run(
                            &cfg,
                            t4(logits.clone(), [b, d, h, w], &dev),
                            t4(units.clone(), [b, d, h, w], &dev),
                            &planes(&scaled, &dev),
                            t3(g, [b, h, w], &dev),
                        );
                        assert_eq!(out.num_valid, 9);
                        scalar(&out.total)
                    })
                    .collect();
                assert!(
                    (values[0] - values[1]).abs() < 1e-4 * values[0].max(1.0),
                    "{kind:?}: {values:?}"
                );
            }
        }
    }

    /// Gradients are finite for every loss, W2 included at a perfect prediction (Δ = 0).
    #[test]
    fn gradients_are_finite_including_w2_at_zero() {
        let dev = dev();
        let d = 6;
        let p = planes(&[uniform(d)], &dev);
        // GT on plane 2 exactly, one-hot there, zero offset: every Δ at the mass is 0
        for kind in KINDS {
            for pw in [1, 2] {
                let cfg = LossConfig {
                    kind,
                    p: pw,
                    ..LossConfig::default()
                };
                let lt = one_hot(d, 2, &dev).require_grad();
                let ut = Tensor::<4>::zeros([1, d, 1, 1], &dev).require_grad();
                let out = run(
                    &cfg,
                    lt.clone(),
                    ut.clone(),
                    &p,
                    t3(vec![3.0], [1, 1, 1], &dev),
                );
                assert!(scalar(&out.total).abs() < 1e-6, "{kind:?}");
                let grads = out.total.backward();
                let gl = host(lt.grad(&grads).unwrap());
                assert!(gl.iter().all(|g| g.is_finite()), "{kind:?} p={pw}: {gl:?}");
                if let Some(gu) = ut.grad(&grads) {
                    assert!(host(gu).iter().all(|g| g.is_finite()), "{kind:?} p={pw}");
                }
            }
        }
        // and on random inputs
        let (b, h, w) = (2, 2, 5);
        let p = mixed_planes(&dev);
        for kind in KINDS {
            for pw in [1, 2] {
                let cfg = LossConfig {
                    kind,
                    p: pw,
                    ..LossConfig::default()
                };
                let lt = t4(noise(b * 8 * h * w, 31, -4.0, 4.0), [b, 8, h, w], &dev).require_grad();
                let ut = t4(noise(b * 8 * h * w, 32, -0.5, 0.5), [b, 8, h, w], &dev).require_grad();
                let out = run(
                    &cfg,
                    lt.clone(),
                    ut.clone(),
                    &p,
                    t3(mixed_gt(1), [b, h, w], &dev),
                );
                let grads = out.total.backward();
                let gl = host(lt.grad(&grads).unwrap());
                assert!(gl.iter().all(|g| g.is_finite()) && gl.iter().any(|g| *g != 0.0));
                // the logits' gradient of a softmax loss sums to 0 over D
                for i in 0..b * h * w {
                    let (bi, px) = (i / (h * w), i % (h * w));
                    let s: f32 = (0..8).map(|di| gl[(bi * 8 + di) * h * w + px]).sum();
                    assert!(s.abs() < 1e-5, "{kind:?}: {s}");
                }
            }
        }
    }

    /// dW1/du_d = P_d · sign(Δ_d) · s_d / s_gt: an offset that overshoots the GT is pushed back.
    #[test]
    fn w1_offset_gradient_has_the_right_sign_and_size() {
        let dev = dev();
        let d = 6;
        let depths = inverse(1.0, 10.0, d, false);
        let p = planes(std::slice::from_ref(&depths), &dev);
        let sp = spacing_of(&p);
        let logits = noise(d, 41, -1.0, 1.0);
        let m = logits.iter().cloned().fold(f32::MIN, f32::max);
        let z: f32 = logits.iter().map(|l| (l - m).exp()).sum();
        let prob: Vec<f32> = logits.iter().map(|l| (l - m).exp() / z).collect();
        let u = noise(d, 42, -0.5, 0.5);
        // GT near each end, and one in the middle (masses on both sides)
        for gt in [1.0f64, 1.9, 9.99] {
            let k = (0..d)
                .min_by(|&a, &b| (depths[a] - gt).abs().total_cmp(&(depths[b] - gt).abs()))
                .unwrap();
            let lt = t4(logits.clone(), [1, d, 1, 1], &dev).require_grad();
            let ut = t4(u.clone(), [1, d, 1, 1], &dev).require_grad();
            let cfg = LossConfig::of(LossKind::Wasserstein);
            let out = run(
                &cfg,
                lt,
                ut.clone(),
                &p,
                t3(vec![gt as f32], [1, 1, 1], &dev),
            );
            let grads = out.total.backward();
            let gu = host(ut.grad(&grads).unwrap());
            for di in 0..d {
                let delta = depths[di] + f64::from(u[di]) * f64::from(sp[di]) - gt;
                let want = f64::from(prob[di]) * delta.signum() * f64::from(sp[di] / sp[k]);
                assert!(
                    (f64::from(gu[di]) - want).abs() < 1e-5 * want.abs().max(1.0),
                    "gt {gt} d {di}: {} vs {want}",
                    gu[di]
                );
                assert_eq!(gu[di] > 0.0, delta > 0.0);
            }
        }
    }

    #[test]
    fn depth_metrics_use_the_same_validity_and_averaging() {
        let dev = Device::flex();
        let p = planes(&[uniform(8), uniform(8)], &dev); // spacing 0.5
        // item 0: errors 0.25, 0.5, 1.0, 2.0 (0.5, 1, 2, 4 intervals) and 2 invalid pixels;
        // item 1: errors 0, 0.5 and 4 invalid; item-mean then batch-mean.
        let gt = vec![
            3.0f32,
            3.0,
            3.0,
            3.0,
            0.0,
            f32::NAN,
            4.0,
            4.0,
            0.0,
            9.0,
            1.0,
            -1.0,
        ];
        let pred = vec![
            3.25f32, 2.5, 4.0, 5.0, 3.0, 3.0, 4.0, 4.5, 1.0, 2.0, 3.0, 4.0,
        ];
        let m = depth_metrics(t3(pred, [2, 2, 3], &dev), t3(gt, [2, 2, 3], &dev), &p).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
        assert_eq!(m.num_valid, 6);
        assert!(close(m.mean_abs_err, (0.9375 + 0.25) / 2.0), "{m:?}");
        assert!(
            close(m.mean_abs_err_intervals, (1.875 + 0.5) / 2.0),
            "{m:?}"
        );
        assert!(close(m.frac_within_1, (0.5 + 1.0) / 2.0), "{m:?}");
        assert!(close(m.frac_within_3, (0.75 + 1.0) / 2.0), "{m:?}");
        let none = depth_metrics(
            Tensor::ones([2, 2, 3], &dev),
            Tensor::zeros([2, 2, 3], &dev),
            &p,
        )
        .unwrap();
        assert_eq!(none.num_valid, 0);
        assert_eq!(none.mean_abs_err, 0.0);
    }

    /// `loss` on a real training pass: finite, and its gradient reaches the network.
    #[test]
    fn loss_of_a_training_pass_back_propagates() {
        use crate::{AwmvsNet, MvsBatch, NetConfig};
        use awmvs_core::{Camera, DVec3, camera::mat3_from_rows};
        let dev = dev();
        dev.seed(3);
        let net = AwmvsNet::new(NetConfig::default(), &dev).unwrap();
        let (h, w) = (8, 8);
        let k = mat3_from_rows([[7.0, 0.0, 3.5], [0.0, 7.0, 3.5], [0.0, 0.0, 1.0]]);
        let cams: Vec<Camera> = [0.0, 0.4]
            .iter()
            .map(|x| Camera::look_at(k, DVec3::new(*x, 0.0, -6.0), DVec3::ZERO, DVec3::Y).unwrap())
            .collect();
        let images = crate::standardize(Tensor::from_data(
            TensorData::new(noise(2 * 3 * h * w, 51, 0.0, 255.0), [1, 2, 3, h, w]),
            &dev,
        ));
        let hyp = planes(&[vec![5.0, 5.5, 6.0, 6.5]], &dev);
        let batch = MvsBatch::new(images, vec![cams], hyp.clone()).unwrap();
        let out = net.forward_train(&batch).unwrap();
        let gt = t3(noise(h * w, 52, 4.8, 6.7), [1, h, w], &dev);
        let l = loss(&LossConfig::default(), &out, gt.clone()).unwrap();
        assert!(scalar(&l.total).is_finite() && l.num_valid > 0);
        assert_eq!(l.parts.len(), 2);
        let grads = l.total.backward();
        let g = net.offset_head.conv1.weight.grad(&grads).unwrap();
        assert!(host(g).iter().any(|v| *v != 0.0));
        let m = depth_metrics(out.depth, gt, &hyp).unwrap();
        assert!(m.num_valid > 0 && m.mean_abs_err.is_finite());
    }
}
