//! The geometric round trip reference → source → reference, and D²HC-RMVSNet's dynamic
//! consistency check built on it (mvs-notes §2.7).
//!
//! For a reference pixel `(x, y)` with depth `d_ref`, and one source view:
//! 1. back-project `(x, y, d_ref)` into the reference camera frame, move it into the source
//!    frame and project it: pixel `(u, v)`;
//! 2. sample the source depth at `(u, v)` bilinearly: `d_src`;
//! 3. back-project `(u, v, d_src)` in the source camera, move it into the reference frame and
//!    project it: pixel `(x_r, y_r)`, z-depth `d_reproj`;
//! 4. `reproj_error_px = ‖(x_r, y_r) − (x, y)‖`, `rel_depth_error = |d_reproj − d_ref| / d_ref`.
//!
//! All geometry is `f64`. **Holes**: the round trip fails (the source counts as inconsistent)
//! when the point is behind the source camera, when any of the four bilinear neighbours of
//! `(u, v)` is outside the source image or has no depth (0 or non-finite) — so depth is never
//! interpolated across a hole or an image border — or when the returning point is behind the
//! reference camera. (`cv2.remap` in the reference code blends the zeros in instead; the
//! blended depth then almost always fails the relative test anyway, but at borders it could
//! pass by accident.) Reference pixels without a depth are not checked and count 0 everywhere.

use crate::FusionError;
use crate::config::{FusionConfig, MAX_SOURCES_LIMIT};
use awmvs_core::{Camera, DMat3, DVec2, DVec3, DepthMap, Grid};
use rayon::prelude::*;
use std::ops::RangeInclusive;

/// A camera and the depth map it sees: one view as the consistency check needs it.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    pub camera: &'a Camera,
    pub depth: &'a DepthMap,
}

/// Where a reference pixel's 3-D point comes back to after the round trip through a source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundTrip {
    /// Reprojected pixel in the reference image.
    pub pixel: DVec2,
    /// z-depth of the returning point in the reference camera.
    pub depth: f64,
}

/// The precomputed geometry of one (reference, source) camera pair.
#[derive(Debug, Clone, Copy)]
pub struct PairGeometry {
    /// Reference camera frame → source camera frame.
    r_rs: DMat3,
    t_rs: DVec3,
    k_s: DMat3,
    k_s_inv: DMat3,
    /// Source camera frame → reference camera frame.
    r_sr: DMat3,
    t_sr: DVec3,
    k_r: DMat3,
}

impl PairGeometry {
    pub fn new(reference: &Camera, source: &Camera) -> Self {
        let (r_rs, t_rs) = reference.relative_pose_to(source);
        let (r_sr, t_sr) = source.relative_pose_to(reference);
        Self {
            r_rs,
            t_rs,
            k_s: source.k(),
            k_s_inv: source.k_inv(),
            r_sr,
            t_sr,
            k_r: reference.k(),
        }
    }

    /// The round trip of the reference-frame point `x_ref` (see the module docs); `None` where
    /// it fails (behind a camera, outside the source image, a hole in the source depth).
    #[inline]
    pub fn round_trip(&self, x_ref: DVec3, source_depth: &DepthMap) -> Option<RoundTrip> {
        let xs = self.r_rs * x_ref + self.t_rs;
        if xs.z.is_nan() || xs.z <= 0.0 {
            return None;
        }
        let h = self.k_s * xs;
        let (u, v) = (h.x / h.z, h.y / h.z);
        let d_src = source_depth.sample_bilinear(u, v)?;
        let q = self.k_s_inv * DVec3::new(u, v, 1.0);
        let xs2 = q * (d_src / q.z);
        let xr = self.r_sr * xs2 + self.t_sr;
        if xr.z.is_nan() || xr.z <= 0.0 {
            return None;
        }
        let hr = self.k_r * xr;
        Some(RoundTrip {
            pixel: DVec2::new(hr.x / hr.z, hr.y / hr.z),
            depth: xr.z,
        })
    }
}

/// The reference-camera-frame point of pixel `(c, r)` at z-depth `d` (as
/// [`Camera::back_project_camera`]).
#[inline]
pub(crate) fn ref_point(k_inv: &DMat3, c: usize, r: usize, d: f64) -> DVec3 {
    let ray = *k_inv * DVec3::new(c as f64, r as f64, 1.0);
    ray * (d / ray.z)
}

/// The per-level thresholds of the dynamic check.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    min_level: u32,
    /// `(reproj_error_px, rel_depth_error)` limits of each level, tightest first.
    limits: Vec<(f64, f64)>,
}

impl Levels {
    /// The levels `cfg.min_level ..= cfg.max_level`: level `i` allows
    /// `i·reproj_px_per_level` px and `i·rel_depth_per_level`.
    pub fn from_config(cfg: &FusionConfig) -> Self {
        Self {
            min_level: cfg.min_level,
            limits: (cfg.min_level..=cfg.max_level)
                .map(|i| {
                    (
                        f64::from(i) * cfg.reproj_px_per_level,
                        f64::from(i) * cfg.rel_depth_per_level,
                    )
                })
                .collect(),
        }
    }

    pub fn range(&self) -> RangeInclusive<u32> {
        self.min_level..=self.min_level + self.limits.len() as u32 - 1
    }

    pub fn len(&self) -> usize {
        self.limits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.limits.is_empty()
    }

    /// The `(reproj_error_px, rel_depth_error)` limits of each level, tightest first.
    pub fn limits(&self) -> &[(f64, f64)] {
        &self.limits
    }
}

/// Result of the dynamic check of one reference view: per pixel, how many source views are
/// consistent at each level, and the sum of the reprojected depths of those consistent at the
/// loosest level (what the mean fusion averages).
#[derive(Debug, Clone, PartialEq)]
pub struct Consistency {
    width: usize,
    height: usize,
    min_level: u32,
    num_levels: usize,
    /// Pixel-major: `counts[(r·width + c)·num_levels + (level − min_level)]`.
    counts: Vec<u8>,
    /// `Σ d_reproj` over the sources consistent at the loosest level.
    depth_sum: Vec<f64>,
}

impl Consistency {
    /// `(width, height)` of the reference view.
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The levels checked.
    pub fn levels(&self) -> RangeInclusive<u32> {
        self.min_level..=self.min_level + self.num_levels as u32 - 1
    }

    /// Consistent source counts of pixel `(c, r)`, one per level, tightest first.
    pub fn counts(&self, c: usize, r: usize) -> &[u8] {
        let i = (r * self.width + c) * self.num_levels;
        &self.counts[i..i + self.num_levels]
    }

    /// Number of source views consistent with pixel `(c, r)` at `level`; `None` for a level
    /// outside [`Self::levels`] or a pixel outside the image.
    pub fn count(&self, c: usize, r: usize, level: u32) -> Option<u8> {
        if c >= self.width || r >= self.height || !self.levels().contains(&level) {
            return None;
        }
        Some(self.counts(c, r)[(level - self.min_level) as usize])
    }

    /// Sources consistent at the loosest level (the ones averaged).
    pub fn loosest_count(&self, c: usize, r: usize) -> u8 {
        self.counts(c, r)[self.num_levels - 1]
    }

    /// `Σ d_reproj` over the sources consistent at the loosest level.
    pub fn depth_sum(&self, c: usize, r: usize) -> f64 {
        self.depth_sum[r * self.width + c]
    }

    /// D²HC's count rule: kept when at some level `i` at least `i` sources are consistent.
    ///
    /// (D²HC writes `count_10 ≥ n ∨ ⋁_{i=2}^{n−1} count_i ≥ i` with `n = #sources + 1`; since a
    /// count never exceeds `#sources`, that is the same as this rule over levels 2..=10.)
    pub fn passes(&self, c: usize, r: usize) -> bool {
        self.counts(c, r)
            .iter()
            .zip(self.levels())
            .any(|(&n, level)| u32::from(n) >= level)
    }

    /// The geometric mask: [`Self::passes`] for every pixel.
    pub fn geo_mask(&self) -> Grid<bool> {
        Grid::from_fn(self.width, self.height, |c, r| self.passes(c, r))
    }

    /// The mean of the reference depth and the consistent reprojected depths (D²HC:
    /// `(Σ d_reproj + d_ref) / (count_10 + 1)`).
    pub fn fused_depth(&self, c: usize, r: usize, d_ref: f64) -> f64 {
        (self.depth_sum(c, r) + d_ref) / (f64::from(self.loosest_count(c, r)) + 1.0)
    }
}

/// Runs the dynamic consistency check of `reference` against `sources` with the levels of
/// `cfg` (the photometric filter is not applied here: D²HC checks every pixel with a depth and
/// intersects with the photometric mask afterwards, and uses the sources' unfiltered depths).
///
/// Parallel over rows; the result does not depend on the thread count.
pub fn check_consistency(
    reference: DepthView<'_>,
    sources: &[DepthView<'_>],
    cfg: &FusionConfig,
) -> Result<Consistency, FusionError> {
    cfg.validate()?;
    if sources.len() > MAX_SOURCES_LIMIT {
        return Err(FusionError::TooManySources {
            id: 0,
            count: sources.len(),
            max: MAX_SOURCES_LIMIT,
        });
    }
    let levels = Levels::from_config(cfg);
    let nl = levels.len();
    let (w, h) = reference.depth.dims();
    let pairs: Vec<(PairGeometry, &DepthMap)> = sources
        .iter()
        .map(|s| (PairGeometry::new(reference.camera, s.camera), s.depth))
        .collect();
    let k_inv = reference.camera.k_inv();
    let limits = levels.limits();
    let (loose_px, loose_rel) = limits[nl - 1];
    let mut counts = vec![0u8; w * h * nl];
    let mut depth_sum = vec![0.0f64; w * h];
    if w > 0 && h > 0 {
        counts
            .par_chunks_mut(w * nl)
            .zip(depth_sum.par_chunks_mut(w))
            .enumerate()
            .for_each(|(r, (crow, srow))| {
                let drow = reference.depth.row(r);
                for c in 0..w {
                    let d = drow[c];
                    if !DepthMap::is_valid_depth(d) {
                        continue;
                    }
                    let d = f64::from(d);
                    let x_ref = ref_point(&k_inv, c, r, d);
                    let px = DVec2::new(c as f64, r as f64);
                    let cnt = &mut crow[c * nl..(c + 1) * nl];
                    for (g, sd) in &pairs {
                        let Some(rt) = g.round_trip(x_ref, sd) else {
                            continue;
                        };
                        let dist = (rt.pixel - px).length();
                        let rel = (rt.depth - d).abs() / d;
                        for (n, &(lp, lr)) in cnt.iter_mut().zip(limits) {
                            if dist < lp && rel < lr {
                                *n += 1;
                            }
                        }
                        if dist < loose_px && rel < loose_rel {
                            srow[c] += rt.depth;
                        }
                    }
                }
            });
    }
    Ok(Consistency {
        width: w,
        height: h,
        min_level: cfg.min_level,
        num_levels: nl,
        counts,
        depth_sum,
    })
}
