//! The photometric loss of self-supervised MVS: supervision from the images alone, for
//! adapting the network to a scene without ground truth (`awmvs adapt`, `[adapt] supervision =
//! "photometric"`).
//!
//! Each source image is warped into the reference through the predicted depth map and compared
//! with the reference image. The depth is the probability-weighted mean of the offset-moved
//! planes, `z = Σ_d p_d·(d + u_d·s_d)` ([`mean_moved_depth`]), so that the gradient reaches both
//! the distribution and the offsets. Per reference pixel `x` and source `s`:
//!
//! `e_s(x) = α·(1 − SSIM(x))/2 + (1 − α)·mean_c |I_ref(x) − I_s→ref(x)|`
//!
//! with SSIM over the 3x3 window centred at `x` (constants `C1 = 0.01²`, `C2 = 0.03²`), on the
//! interior pixels, which have a whole window (Monodepth2, Godard et al. 2019, α = 0.85). A
//! sample counts only where it lies inside its source image; per pixel the minimum of `e_s` over
//! the sources that see it is taken (robust to occlusion: some source usually sees the point),
//! or their mean, and pixels no source sees are left out. The mean is per image over its
//! counted pixels, then over the images ([`crate::loss::masked_image_mean`]).
//!
//! The images are the network's standardised inputs (per image and channel), which also takes
//! out exposure and white-balance differences between the views.
//!
//! Plus an edge-aware smoothness of the mean-normalised inverse depth `δ = (1/z)/mean(1/z)`
//! (Monodepth2): `mean |∂x δ|·exp(−mean_c |∂x I_ref|) + mean |∂y δ|·exp(−mean_c |∂y I_ref|)`.
//!
//! `total = reprojection + smoothness_weight · smoothness`.

use crate::NetError;
use crate::loss::masked_image_mean;
use crate::warp::{WarpGeometry, sample_bilinear_zeros};
use awmvs_core::Camera;
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// SSIM's stabilising constants (for intensities of unit range).
const SSIM_C1: f64 = 0.01 * 0.01;
const SSIM_C2: f64 = 0.03 * 0.03;
/// The error given to a sample outside its source: far above any real error, so that the
/// minimum over the sources takes one that sees the pixel.
const UNSEEN: f64 = 1e4;
/// Depths below this are clamped before the inverse is taken (the smoothness term).
const MIN_DEPTH: f64 = 1e-6;

/// Weights of the photometric loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhotometricConfig {
    /// α: weight of the SSIM term against the L1 term (Monodepth2: 0.85).
    pub ssim_weight: f64,
    /// Weight of the edge-aware smoothness (Monodepth2: 1e-3).
    pub smoothness_weight: f64,
    /// Per pixel, the minimum of the error over the sources (default; robust to occlusion)
    /// instead of the mean over the sources that see it.
    pub min_over_sources: bool,
}

impl Default for PhotometricConfig {
    fn default() -> Self {
        Self {
            ssim_weight: 0.85,
            smoothness_weight: 1e-3,
            min_over_sources: true,
        }
    }
}

impl PhotometricConfig {
    /// Rejects values no run can use, naming the field.
    pub fn validate(&self) -> Result<(), NetError> {
        if !(self.ssim_weight.is_finite() && (0.0..=1.0).contains(&self.ssim_weight)) {
            return Err(NetError::Config(format!(
                "photometric.ssim_weight = {} must be in [0, 1]",
                self.ssim_weight
            )));
        }
        if !(self.smoothness_weight.is_finite() && self.smoothness_weight >= 0.0) {
            return Err(NetError::Config(format!(
                "photometric.smoothness_weight = {} must be finite and >= 0",
                self.smoothness_weight
            )));
        }
        Ok(())
    }
}

/// The loss of a batch, and its two terms.
#[derive(Debug, Clone)]
pub struct PhotometricLoss {
    /// `[1]` `reprojection + smoothness_weight · smoothness`.
    pub total: Tensor<1>,
    /// `[1]` the masked mean of the per-pixel reprojection error.
    pub reprojection: Tensor<1>,
    /// `[1]` the edge-aware smoothness (unweighted).
    pub smoothness: Tensor<1>,
}

/// The probability-weighted mean of the offset-moved planes.
///
/// # Shapes
/// `prob [B, D, H, W]`, `offset_units [B, D, H, W]`, `depths [B, D]`, `spacing [B, D]` →
/// `[B, H, W]`
pub fn mean_moved_depth(
    prob: Tensor<4>,
    offset_units: Tensor<4>,
    depths: Tensor<2>,
    spacing: Tensor<2>,
) -> Tensor<3> {
    let [b, d, h, w] = prob.dims();
    let moved = depths.reshape([b, d, 1, 1]) + offset_units * spacing.reshape([b, d, 1, 1]);
    (prob * moved).sum_dim(1).reshape([b, h, w])
}

/// The 3x3 box mean over the interior.
///
/// # Shapes
/// `[N, C, H, W]` → `[N, C, H − 2, W − 2]`
fn box3(x: Tensor<4>) -> Tensor<4> {
    let [_, _, h, w] = x.dims();
    let tap = |dy: usize, dx: usize| x.clone().narrow(2, dy, h - 2).narrow(3, dx, w - 2);
    let mut acc = tap(0, 0);
    for (dy, dx) in (0..3).flat_map(|dy| (0..3).map(move |dx| (dy, dx))).skip(1) {
        acc = acc + tap(dy, dx);
    }
    acc.div_scalar(9.0)
}

/// `(1 − SSIM)/2`, clamped to [0, 1] and averaged over the channels.
///
/// # Shapes
/// `x [N, C, H, W]`, `y [N, C, H, W]` → `[N, 1, H − 2, W − 2]`
fn dssim(x: Tensor<4>, y: Tensor<4>) -> Tensor<4> {
    let mx = box3(x.clone());
    let my = box3(y.clone());
    let sxx = box3(x.clone() * x.clone()) - mx.clone() * mx.clone();
    let syy = box3(y.clone() * y.clone()) - my.clone() * my.clone();
    let sxy = box3(x * y) - mx.clone() * my.clone();
    let num = (mx.clone() * my.clone())
        .mul_scalar(2.0)
        .add_scalar(SSIM_C1)
        * sxy.mul_scalar(2.0).add_scalar(SSIM_C2);
    let den =
        (mx.clone() * mx + my.clone() * my).add_scalar(SSIM_C1) * (sxx + syy).add_scalar(SSIM_C2);
    (num / den)
        .neg()
        .add_scalar(1.0)
        .div_scalar(2.0)
        .clamp(0.0, 1.0)
        .mean_dim(1)
}

/// The photometric loss of depth maps `depth` of the reference views of `images` (see the
/// module docs).
///
/// # Shapes
/// `images [B, V, C, H, W]` (reference first), `cameras` B lists of ≥ V cameras of those
/// images, `depth [B, H, W]` → three `[1]`
pub fn photometric_loss(
    images: &Tensor<5>,
    cameras: &[Vec<Camera>],
    depth: Tensor<3>,
    cfg: &PhotometricConfig,
) -> Result<PhotometricLoss, NetError> {
    let [b, v, c, h, w] = images.dims();
    if v < 2 || h < 3 || w < 3 || depth.dims() != [b, h, w] || cameras.len() != b {
        return Err(NetError::Shape {
            what: "photometric loss",
            expected: format!(
                "images [B, V ≥ 2, C, H ≥ 3, W ≥ 3], depth [B, H, W] and B camera lists; B = {b}"
            ),
            got: format!(
                "images {:?}, depth {:?}, {} camera lists",
                images.dims(),
                depth.dims(),
                cameras.len()
            ),
        });
    }
    if let Some(short) = cameras.iter().find(|cams| cams.len() < v) {
        return Err(NetError::Shape {
            what: "photometric loss cameras",
            expected: format!("{v} cameras per item"),
            got: format!("{}", short.len()),
        });
    }
    let s = v - 1;
    let pairs: Vec<(&Camera, &Camera)> = cameras
        .iter()
        .flat_map(|cams| (1..v).map(move |i| (&cams[0], &cams[i])))
        .collect();
    let geometry = WarpGeometry::new(&pairs, h, w, &images.device())?;
    let per_pair = |t: Tensor<4>| {
        t.reshape([b, 1, c, h, w])
            .repeat_dim(1, s)
            .reshape([b * s, c, h, w])
    };
    let grid = geometry.grid_per_pixel(
        depth
            .clone()
            .reshape([b, 1, h, w])
            .repeat_dim(1, s)
            .reshape([b * s, h, w]),
    );
    let sources = images.clone().narrow(1, 1, s).reshape([b * s, c, h, w]);
    let warped = sample_bilinear_zeros(sources, grid.clone());
    let reference = images.clone().narrow(1, 0, 1).reshape([b, c, h, w]);
    let reference_pp = per_pair(reference.clone());
    let interior = |t: Tensor<4>| t.narrow(2, 1, h - 2).narrow(3, 1, w - 2);
    let (hi, wi) = (h - 2, w - 2);
    // Inside the source: both normalised coordinates within [−1, 1] (as 1.0 / 0.0).
    let seen = interior(
        grid.abs()
            .max_dim(3)
            .lower_equal_elem(1.0)
            .float()
            .reshape([b * s, 1, h, w]),
    );
    let alpha = cfg.ssim_weight;
    let l1 = interior((warped.clone() - reference_pp.clone()).abs().mean_dim(1));
    let err = dssim(reference_pp, warped).mul_scalar(alpha) + l1.mul_scalar(1.0 - alpha);
    let unseen = seen.clone().lower_elem(0.5);
    let err = err.reshape([b, s, hi, wi]);
    let seen = seen.reshape([b, s, hi, wi]);
    let (per_pixel, counted) = if cfg.min_over_sources {
        let best = err
            .mask_fill(unseen.reshape([b, s, hi, wi]), UNSEEN)
            .min_dim(1)
            .reshape([b, hi, wi]);
        let counted = best.clone().lower_elem(UNSEEN * 0.5);
        (best, counted)
    } else {
        let n = seen.clone().sum_dim(1).reshape([b, hi, wi]);
        let sum = (err * seen).sum_dim(1).reshape([b, hi, wi]);
        (sum / n.clone().clamp_min(1.0), n.greater_elem(0.5))
    };
    let (reprojection, _) = masked_image_mean(per_pixel, counted);

    let inv = depth.clamp_min(MIN_DEPTH).recip();
    let mean = inv
        .clone()
        .reshape([b, h * w])
        .mean_dim(1)
        .reshape([b, 1, 1]);
    let delta = inv / mean;
    let edge = |axis: usize, n: usize| {
        let d = (delta.clone().narrow(axis, 1, n - 1) - delta.clone().narrow(axis, 0, n - 1)).abs();
        let g = (reference.clone().narrow(axis + 1, 1, n - 1)
            - reference.clone().narrow(axis + 1, 0, n - 1))
        .abs()
        .mean_dim(1);
        let dims = d.dims();
        (d * g.reshape(dims).neg().exp()).mean()
    };
    let smoothness = edge(2, w) + edge(1, h);
    let total = reprojection.clone() + smoothness.clone().mul_scalar(cfg.smoothness_weight);
    Ok(PhotometricLoss {
        total,
        reprojection,
        smoothness,
    })
}
