//! Plane-sweep warping of source features onto the reference view, in pixel coordinates.
//!
//! Reference pixel `(u, v)` (centres at integers) at the fronto-parallel plane `z_ref = d` maps to
//! `p = K_s (R_src_from_ref K_r⁻¹ [u, v, 1]ᵀ · d + t_src_from_ref) = a(u, v)·d + b`, `(u_s, v_s) = p_xy / p_z`.
//! `a` and `b` depend only on the camera pair, so they are computed once per sample (in f64 on
//! the host) and each slice costs one multiply-add, one division and one bilinear sample.
//! Sampling is bilinear with zeros outside, i.e. `grid_sample(align_corners = true)` with
//! `x_n = u_s / ((W − 1)/2) − 1`; points behind the source camera (`p_z ≤ 1e-6`) sample 0.

use crate::NetError;
use awmvs_core::{Camera, DVec3};
use burn::tensor::{Device, Tensor, TensorData};

/// Smallest source-camera depth `p_z` that is sampled; nearer or behind gives 0.
pub const MIN_SOURCE_DEPTH: f64 = 1e-6;

/// Normalised coordinate written for invalid samples: far outside `[-1, 1]`, so all four
/// bilinear taps fall outside and read 0.
const OUTSIDE: f32 = -4.0;

/// The per-pixel projection coefficients of one camera pair: `p(d) = a·d + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionRays {
    /// `a(u, v) = K_s R_src_from_ref K_r⁻¹ [u, v, 1]ᵀ`, row-major over the reference pixels.
    pub a: Vec<DVec3>,
    /// `b = K_s t_src_from_ref`.
    pub b: DVec3,
    pub height: usize,
    pub width: usize,
}

impl ProjectionRays {
    /// Coefficients for every pixel of a `height`x`width` reference image.
    pub fn new(reference: &Camera, src: &Camera, height: usize, width: usize) -> Self {
        let (r_src_from_ref, t_src_from_ref) = reference.relative_pose_to(src);
        let m = src.k() * r_src_from_ref * reference.k_inv();
        let b = src.k() * t_src_from_ref;
        let mut a = Vec::with_capacity(height * width);
        for v in 0..height {
            for u in 0..width {
                a.push(m * DVec3::new(u as f64, v as f64, 1.0));
            }
        }
        Self {
            a,
            b,
            height,
            width,
        }
    }

    /// Source pixel `(u_s, v_s)` of reference pixel index `i` (row-major) at depth `depth`;
    /// `None` if the point is not in front of the source camera (or `i` is out of range).
    pub fn project(&self, i: usize, depth: f64) -> Option<[f64; 2]> {
        let p = *self.a.get(i)? * depth + self.b;
        (p.z > MIN_SOURCE_DEPTH).then(|| [p.x / p.z, p.y / p.z])
    }
}

/// The sampling grid in pixel coordinates: for each reference pixel (row-major), where the
/// plane `z_ref = depth` puts it in `src`, or `None` behind the source camera.
pub fn sampling_grid_px(
    reference: &Camera,
    src: &Camera,
    depth: f64,
    height: usize,
    width: usize,
) -> Vec<Option<[f64; 2]>> {
    let rays = ProjectionRays::new(reference, src, height, width);
    (0..height * width)
        .map(|i| rays.project(i, depth))
        .collect()
}

/// Projection coefficients of `N` camera pairs as tensors, pre-scaled to normalised grid units.
#[derive(Debug, Clone)]
pub struct WarpGeometry {
    /// `a` with x scaled by `2/(W−1)` and y by `2/(H−1)`, `[N, H, W, 3]`.
    a: Tensor<4>,
    /// `b` scaled likewise, `[N, 1, 1, 3]`.
    b: Tensor<4>,
    height: usize,
    width: usize,
}

impl WarpGeometry {
    /// Coefficients for the pairs `(reference, source)`, in that order along `N`.
    pub fn new(
        pairs: &[(&Camera, &Camera)],
        height: usize,
        width: usize,
        device: &Device,
    ) -> Result<Self, NetError> {
        if pairs.is_empty() {
            return Err(NetError::Invalid(
                "warping needs at least one camera pair".into(),
            ));
        }
        if height < 2 || width < 2 {
            return Err(NetError::Shape {
                what: "feature map",
                expected: "height and width of at least 2".into(),
                got: format!("{width}x{height}"),
            });
        }
        let sx = 2.0 / (width - 1) as f64;
        let sy = 2.0 / (height - 1) as f64;
        let n = pairs.len();
        let mut a = Vec::with_capacity(n * height * width * 3);
        let mut b = Vec::with_capacity(n * 3);
        for (reference, src) in pairs {
            let rays = ProjectionRays::new(reference, src, height, width);
            for p in &rays.a {
                a.extend_from_slice(&[(p.x * sx) as f32, (p.y * sy) as f32, p.z as f32]);
            }
            b.extend_from_slice(&[
                (rays.b.x * sx) as f32,
                (rays.b.y * sy) as f32,
                rays.b.z as f32,
            ]);
        }
        Ok(Self {
            a: Tensor::from_data(TensorData::new(a, [n, height, width, 3]), device),
            b: Tensor::from_data(TensorData::new(b, [n, 1, 1, 3]), device),
            height,
            width,
        })
    }

    /// Number of camera pairs `N`.
    pub fn len(&self) -> usize {
        self.a.dims()[0]
    }

    /// Always false (construction needs a pair); for clippy's `len` rule.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The normalised sampling grid of every pair at its own depth.
    ///
    /// # Shapes
    /// `depth [N]` → grid `[N, H, W, 2]` in `grid_sample`'s `align_corners = true` units
    pub fn grid(&self, depth: Tensor<1>) -> Tensor<4> {
        if let Some(grid) =
            crate::kernels::plane_grid(&self.a, &self.b, &depth, MIN_SOURCE_DEPTH, OUTSIDE)
        {
            return grid;
        }
        let n = self.a.dims()[0];
        grid_by_ops(&self.a, &self.b, depth.reshape([n, 1, 1, 1]))
    }

    /// The normalised sampling grid of every pair at a depth per reference pixel (a depth
    /// map instead of a plane): where each pixel's 3-D point lands in the source.
    ///
    /// # Shapes
    /// `depth [N, H, W]` → grid `[N, H, W, 2]`
    pub fn grid_per_pixel(&self, depth: Tensor<3>) -> Tensor<4> {
        let [n, h, w, _] = self.a.dims();
        grid_by_ops(&self.a, &self.b, depth.reshape([n, h, w, 1]))
    }

    /// Bilinearly samples `src` (one feature map per pair) at the plane of each pair.
    ///
    /// # Shapes
    /// `src [N, C, H, W]`, `depth [N]` → `[N, C, H, W]`
    pub fn warp(&self, src: Tensor<4>, depth: Tensor<1>) -> Tensor<4> {
        sample_bilinear_zeros(src, self.grid(depth))
    }

    /// `(height, width)` of the reference grid.
    pub fn size(&self) -> (usize, usize) {
        (self.height, self.width)
    }
}

/// The sampling grid `p = a·d + b → p_xy / max(p_z, MIN_SOURCE_DEPTH) − 1`, and −4 (outside
/// every image) where `p_z ≤ MIN_SOURCE_DEPTH`, in burn's own ops: what the `plane_grid`
/// kernel computes in one pass, and the path for per-pixel depths and other backends.
///
/// # Shapes
/// `a, b [N, H, W, 3]`, `depth [N, 1, 1, 1]` or `[N, H, W, 1]` → grid `[N, H, W, 2]`
pub fn grid_by_ops(a: &Tensor<4>, b: &Tensor<4>, depth: Tensor<4>) -> Tensor<4> {
    let [n, h, w, _] = a.dims();
    let p = a.clone() * depth + b.clone();
    let z = p.clone().narrow(3, 2, 1);
    let behind = z.clone().lower_equal_elem(MIN_SOURCE_DEPTH);
    // Clamp before dividing so that masked entries stay finite (and so do their gradients).
    let xy = p.narrow(3, 0, 2) / z.clamp_min(MIN_SOURCE_DEPTH);
    xy.sub_scalar(1.0)
        .mask_fill(behind.expand([n, h, w, 2]), OUTSIDE)
}

/// `grid_sample` with bilinear taps, zeros outside and `align_corners = true` (pixel centres at
/// integers; `x_n = −1` is the centre of column 0, `+1` the centre of column W−1).
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` (x, y) → `[N, C, H, W]`
pub fn sample_bilinear_zeros(src: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    crate::kernels::grid_sample_bilinear_zeros(src, grid)
}

/// Warps one source feature map per batch item to its reference at one depth per item.
///
/// Convenience over [`WarpGeometry`] for one slice; the network builds the geometry once per
/// sample instead.
///
/// # Shapes
/// `src_fea [B, C, H, W]`, `depths [B]` → `[B, C, H, W]`
pub fn warp_features(
    src_fea: Tensor<4>,
    ref_cams: &[Camera],
    src_cams: &[Camera],
    depths: Tensor<1>,
) -> Result<Tensor<4>, NetError> {
    let [b, _, h, w] = src_fea.dims();
    if ref_cams.len() != b || src_cams.len() != b || depths.dims()[0] != b {
        return Err(NetError::Shape {
            what: "warp_features cameras/depths",
            expected: format!("{b} reference cameras, {b} source cameras and {b} depths"),
            got: format!(
                "{}, {} and {}",
                ref_cams.len(),
                src_cams.len(),
                depths.dims()[0]
            ),
        });
    }
    let pairs: Vec<(&Camera, &Camera)> = ref_cams.iter().zip(src_cams).collect();
    let geometry = WarpGeometry::new(&pairs, h, w, &src_fea.device())?;
    Ok(geometry.warp(src_fea, depths))
}
