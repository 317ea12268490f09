//! The network's input: standardised images, cameras and depth hypotheses of a batch, and the
//! collation of cropped samples (training's and prediction's) into one.

use crate::NetError;
use awmvs_core::{Camera, DepthHypotheses, DepthMap, RgbImage};
use burn::tensor::{Device, Tensor, TensorData};

/// Depth planes of every batch item with their local spacing, in sweep order.
///
/// The spacing of plane d is the mean distance to its neighbours (one-sided at the ends), as
/// [`DepthHypotheses::spacing`]; the offset head works in these units, so inverse-depth sampling
/// (spacing growing with depth) is handled.
#[derive(Debug, Clone)]
pub struct HypothesisPlanes {
    /// `[B, D]` depths in sweep order.
    pub depths: Tensor<2>,
    /// `[B, D]` local spacing, always positive.
    pub spacing: Tensor<2>,
}

fn spacing_of(depths: &[f64]) -> Vec<f64> {
    (0..depths.len())
        .map(|i| awmvs_core::local_spacing(depths, i))
        .collect()
}

impl HypothesisPlanes {
    /// From one awmvs-core hypothesis set per batch item (uniform or inverse, either order).
    pub fn from_hypotheses(sets: &[DepthHypotheses], device: &Device) -> Result<Self, NetError> {
        let depths: Vec<Vec<f64>> = sets.iter().map(|s| s.depths().to_vec()).collect();
        Self::from_depths(&depths, device)
    }

    /// From explicit depth lists, one per batch item, all of the same length `D ≥ 2`.
    ///
    /// Depths must be finite and positive, and neighbouring planes distinct.
    pub fn from_depths(depths: &[Vec<f64>], device: &Device) -> Result<Self, NetError> {
        let b = depths.len();
        if b == 0 {
            return Err(NetError::Invalid("no hypothesis sets (batch of 0)".into()));
        }
        let d = depths[0].len();
        if d < 2 {
            return Err(NetError::Invalid(format!(
                "{d} depth hypotheses: at least 2 are needed (the offset is in units of the spacing)"
            )));
        }
        let mut flat_depths = Vec::with_capacity(b * d);
        let mut flat_spacing = Vec::with_capacity(b * d);
        for (i, set) in depths.iter().enumerate() {
            if set.len() != d {
                return Err(NetError::Shape {
                    what: "hypotheses",
                    expected: format!("{d} planes for every batch item"),
                    got: format!("{} planes for item {i}", set.len()),
                });
            }
            if let Some(bad) = set.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                return Err(NetError::Invalid(format!(
                    "depth hypothesis {bad} of item {i} is not finite and positive"
                )));
            }
            let spacing = spacing_of(set);
            if spacing.iter().any(|s| *s <= 0.0 || s.is_nan()) {
                return Err(NetError::Invalid(format!(
                    "item {i} has repeated neighbouring depth hypotheses (zero spacing)"
                )));
            }
            flat_depths.extend(set.iter().map(|&x| x as f32));
            flat_spacing.extend(spacing.iter().map(|&x| x as f32));
        }
        Ok(Self {
            depths: Tensor::from_data(TensorData::new(flat_depths, [b, d]), device),
            spacing: Tensor::from_data(TensorData::new(flat_spacing, [b, d]), device),
        })
    }

    /// Builds from tensors, checking that the shapes agree.
    ///
    /// # Shapes
    /// `depths [B, D]`, `spacing [B, D]`
    pub fn new(depths: Tensor<2>, spacing: Tensor<2>) -> Result<Self, NetError> {
        if depths.dims() != spacing.dims() || depths.dims()[1] < 2 {
            return Err(NetError::Shape {
                what: "hypotheses",
                expected: "depths and spacing of the same shape [B, D], D ≥ 2".into(),
                got: format!("{:?} and {:?}", depths.dims(), spacing.dims()),
            });
        }
        Ok(Self { depths, spacing })
    }

    /// The same planes swept in the opposite order (D²HC trains on both).
    pub fn reversed(&self) -> Self {
        Self {
            depths: self.depths.clone().flip([1]),
            spacing: self.spacing.clone().flip([1]),
        }
    }

    /// `(B, D)`.
    pub fn dims(&self) -> (usize, usize) {
        let [b, d] = self.depths.dims();
        (b, d)
    }
}

/// One batch of multi-view samples. View 0 of every item is the reference.
#[derive(Debug, Clone)]
pub struct MvsBatch {
    /// `[B, V, 3, H, W]`, each image standardised per channel (see [`standardize`]).
    pub images: Tensor<5>,
    /// `B` lists of `V` cameras for the images as given (already resized/cropped).
    pub cameras: Vec<Vec<Camera>>,
    /// Depth planes of each item.
    pub hypotheses: HypothesisPlanes,
}

/// Sizes of a validated batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchDims {
    pub batch: usize,
    pub views: usize,
    pub depths: usize,
    pub height: usize,
    pub width: usize,
}

impl MvsBatch {
    /// Builds and validates a batch (see [`MvsBatch::dims`] for the rules).
    pub fn new(
        images: Tensor<5>,
        cameras: Vec<Vec<Camera>>,
        hypotheses: HypothesisPlanes,
    ) -> Result<Self, NetError> {
        let batch = Self {
            images,
            cameras,
            hypotheses,
        };
        batch.dims()?;
        Ok(batch)
    }

    /// Checks the batch and returns its sizes: `V ≥ 2` views with 3 channels, one camera per
    /// view, `[B, D]` hypotheses, and H, W multiples of 4 (the regulariser pools twice).
    pub fn dims(&self) -> Result<BatchDims, NetError> {
        let [b, v, c, h, w] = self.images.dims();
        if c != 3 || v < 2 || b == 0 {
            return Err(NetError::Shape {
                what: "images",
                expected: "[B ≥ 1, V ≥ 2, 3, H, W]".into(),
                got: format!("{:?}", [b, v, c, h, w]),
            });
        }
        if !h.is_multiple_of(4) || !w.is_multiple_of(4) || h == 0 || w == 0 {
            return Err(NetError::SizeNotMultipleOf4 {
                height: h,
                width: w,
            });
        }
        if self.cameras.len() != b || self.cameras.iter().any(|c| c.len() != v) {
            return Err(NetError::Shape {
                what: "cameras",
                expected: format!("{b} lists of {v} cameras"),
                got: format!(
                    "{:?}",
                    self.cameras.iter().map(Vec::len).collect::<Vec<_>>()
                ),
            });
        }
        let (hb, d) = self.hypotheses.dims();
        if hb != b || self.hypotheses.spacing.dims() != [b, d] {
            return Err(NetError::Shape {
                what: "hypotheses",
                expected: format!("depths and spacing [{b}, D]"),
                got: format!(
                    "{:?} and {:?}",
                    self.hypotheses.depths.dims(),
                    self.hypotheses.spacing.dims()
                ),
            });
        }
        Ok(BatchDims {
            batch: b,
            views: v,
            depths: d,
            height: h,
            width: w,
        })
    }
}

/// Per image and channel, `(x − mean) / sqrt(var + 1e-8)` with the population variance.
///
/// The result does not depend on the image's scale ([0, 255] or [0, 1]) beyond the epsilon.
///
/// # Shapes
/// `[B, V, 3, H, W] → [B, V, 3, H, W]`
pub fn standardize(images: Tensor<5>) -> Tensor<5> {
    let [b, v, c, h, w] = images.dims();
    let x = images.reshape([b, v, c, h * w]);
    let mean = x.clone().mean_dim(3);
    let centred = x - mean;
    let var = (centred.clone() * centred.clone()).mean_dim(3);
    (centred / var.add_scalar(1e-8).sqrt()).reshape([b, v, c, h, w])
}

/// One cropped sample, ready to collate.
#[derive(Debug, Clone)]
pub struct Sample {
    /// `V` cropped images, the reference first.
    pub images: Vec<RgbImage>,
    /// Cameras of the cropped images.
    pub cameras: Vec<Camera>,
    /// Planes in sweep order.
    pub hypotheses: DepthHypotheses,
    /// Cropped GT depth of the reference (0 where unknown).
    pub gt: DepthMap,
}

/// Stacks samples into a batch with per-image standardised images and the GT depth.
///
/// # Shapes
/// `n` samples of `V` views `H x W` → images `[n, V, 3, H, W]`, hypotheses `[n, D]`,
/// GT `[n, H, W]` (0 where unknown)
pub fn collate(samples: &[Sample], device: &Device) -> Result<(MvsBatch, Tensor<3>), NetError> {
    let first = samples
        .first()
        .ok_or_else(|| NetError::Invalid("cannot collate an empty batch".into()))?;
    let v = first.images.len();
    let (w, h) = first.gt.dims();
    let mut pixels = Vec::with_capacity(samples.len() * v * 3 * h * w);
    let mut gt = Vec::with_capacity(samples.len() * h * w);
    for s in samples {
        if s.images.len() != v || s.images.iter().any(|i| i.dims() != (w, h)) {
            return Err(NetError::Invalid(
                "samples of one batch must have the same number of views and size".into(),
            ));
        }
        for img in &s.images {
            for ch in 0..3 {
                pixels.extend(img.data().iter().map(|p| f32::from(p[ch])));
            }
        }
        gt.extend_from_slice(s.gt.data());
    }
    let n = samples.len();
    let images = standardize(Tensor::from_data(
        TensorData::new(pixels, [n, v, 3, h, w]),
        device,
    ));
    let sets: Vec<DepthHypotheses> = samples.iter().map(|s| s.hypotheses.clone()).collect();
    let hypotheses = HypothesisPlanes::from_hypotheses(&sets, device)?;
    let cameras = samples.iter().map(|s| s.cameras.clone()).collect();
    let batch = MvsBatch::new(images, cameras, hypotheses)?;
    let gt = Tensor::from_data(TensorData::new(gt, [n, h, w]), device);
    Ok((batch, gt))
}
