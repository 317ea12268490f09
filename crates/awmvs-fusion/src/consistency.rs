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

/// The precomputed geometry of one (reference, source) camera pair: the round trip folded
/// into two affine maps, so that each pixel costs two 3x3 products and one bilinear sample.
#[derive(Debug, Clone, Copy)]
pub struct PairGeometry {
    /// Reference camera frame → source homogeneous pixel: `K_s (R_rs x + t_src_from_ref)`.
    fwd: DMat3,
    fwd_t: DVec3,
    /// z in the source camera frame: third row of `R_rs`, and `t_src_from_ref.z`.
    fwd_z: DVec3,
    fwd_tz: f64,
    /// Third row of `K_s⁻¹`: the z of the source ray of a pixel `(u, v, 1)`.
    inv_z: DVec3,
    /// Source pixel `(u, v, 1)` → reference homogeneous pixel, per unit of `d_src / ray.z`:
    /// `K_r R_sr K_s⁻¹`, and the constant `K_r t_ref_from_src`.
    back: DMat3,
    back_t: DVec3,
    /// z in the reference camera frame: third row of `R_sr K_s⁻¹`, and `t_ref_from_src.z`.
    back_z: DVec3,
    back_tz: f64,
    /// `inv_z == (0, 0, 1)` (every `K` with last row `0 0 1`): source rays have z = 1.
    unit_ray_z: bool,
}

impl PairGeometry {
    pub fn new(reference: &Camera, source: &Camera) -> Self {
        let (r_src_from_ref, t_src_from_ref) = reference.relative_pose_to(source);
        let (r_ref_from_src, t_ref_from_src) = source.relative_pose_to(reference);
        let k_s = source.k();
        let k_s_inv = source.k_inv();
        let k_r = reference.k();
        let r_ref_from_src_kinv = r_ref_from_src * k_s_inv;
        Self {
            fwd: k_s * r_src_from_ref,
            fwd_t: k_s * t_src_from_ref,
            fwd_z: r_src_from_ref.row(2),
            fwd_tz: t_src_from_ref.z,
            inv_z: k_s_inv.row(2),
            back: k_r * r_ref_from_src_kinv,
            back_t: k_r * t_ref_from_src,
            back_z: r_ref_from_src_kinv.row(2),
            back_tz: t_ref_from_src.z,
            unit_ray_z: k_s_inv.row(2) == DVec3::Z,
        }
    }

    /// The round trip of the reference-frame point `x_ref` (see the module docs); `None` where
    /// it fails (behind a camera, outside the source image, a hole in the source depth).
    #[inline]
    pub fn round_trip(&self, x_ref: DVec3, source_depth: &DepthMap) -> Option<RoundTrip> {
        let zs = self.fwd_z.dot(x_ref) + self.fwd_tz;
        if zs.is_nan() || zs <= 0.0 {
            return None;
        }
        let h = self.fwd * x_ref + self.fwd_t;
        // One division per projection: a reciprocal and two products.
        let inv = 1.0 / h.z;
        let (u, v) = (h.x * inv, h.y * inv);
        let d_src = sample_bilinear(source_depth, u, v)?;
        let p = DVec3::new(u, v, 1.0);
        let s = if self.unit_ray_z {
            d_src
        } else {
            d_src / self.inv_z.dot(p)
        };
        let zr = s * self.back_z.dot(p) + self.back_tz;
        if zr.is_nan() || zr <= 0.0 {
            return None;
        }
        let hr = (self.back * p) * s + self.back_t;
        let inv_r = 1.0 / hr.z;
        Some(RoundTrip {
            pixel: DVec2::new(hr.x * inv_r, hr.y * inv_r),
            depth: zr,
        })
    }
}

/// [`DepthMap::sample_bilinear`], same semantics and the same arithmetic (so bit-identical
/// results), written for the inner loop: one bounds test instead of four.
#[inline]
pub fn sample_bilinear(depth: &DepthMap, u: f64, v: f64) -> Option<f64> {
    let (w, h) = depth.dims();
    // Also rejects NaN and negative coordinates.
    if !(u >= 0.0 && v >= 0.0) {
        return None;
    }
    // Truncation is the floor for u, v >= 0 (and much cheaper than `floor` without SSE4.1).
    let (c0, r0) = (u as usize, v as usize);
    // Also rejects +inf (saturated to usize::MAX).
    if c0 >= w || r0 >= h {
        return None;
    }
    let (c0f, r0f) = (c0 as f64, r0 as f64);
    let (fu, fv) = (u - c0f, v - r0f);
    let c1 = c0 + usize::from(fu > 0.0);
    let r1 = r0 + usize::from(fv > 0.0);
    if c1 >= w || r1 >= h {
        return None;
    }
    let data = depth.data();
    // A depth is valid iff it is positive and finite, i.e. its bits lie in (0, +inf): one
    // unsigned comparison each, combined without branches.
    let ok = |d: f32| d.to_bits().wrapping_sub(1) < f32::INFINITY.to_bits() - 1;
    let (d00, d10) = (data[r0 * w + c0], data[r0 * w + c1]);
    let (d01, d11) = (data[r1 * w + c0], data[r1 * w + c1]);
    if !(ok(d00) & ok(d10) & ok(d01) & ok(d11)) {
        return None;
    }
    Some(
        (1.0 - fu) * (1.0 - fv) * f64::from(d00)
            + fu * (1.0 - fv) * f64::from(d10)
            + (1.0 - fu) * fv * f64::from(d01)
            + fu * fv * f64::from(d11),
    )
}

/// The reference-camera-frame point of pixel `(c, r)` at z-depth `d` (as
/// [`Camera::back_project_camera`]).
#[inline]
pub(crate) fn ref_point(k_inv: &DMat3, c: usize, r: usize, d: f64) -> DVec3 {
    let ray = *k_inv * DVec3::new(c as f64, r as f64, 1.0);
    ray * (d / ray.z)
}

/// The limits of one level of the dynamic check: a source agrees when the round trip lands
/// within `reproj_px` pixels and `|d_reproj − d_ref| < rel_depth·d_ref + abs_depth`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelLimit {
    /// Round-trip reprojection error allowed, pixels.
    pub reproj_px: f64,
    /// Depth error allowed as a fraction of the reference depth ([`DepthTolerance::Relative`]).
    ///
    /// [`DepthTolerance::Relative`]: crate::DepthTolerance::Relative
    pub rel_depth: f64,
    /// Depth error allowed in scene units ([`DepthTolerance::Spacing`]: a multiple of the
    /// reference view's depth interval).
    ///
    /// [`DepthTolerance::Spacing`]: crate::DepthTolerance::Spacing
    pub abs_depth: f64,
}

/// What the adaptive tolerances need to know about a reference view's hypothesis sweep (its
/// `cams/` depth line). All `None` (the [`Default`]) gives the paper's fixed tolerances.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sweep {
    /// Spacing of the hypotheses, scene units ([`crate::DepthTolerance::Spacing`]).
    pub depth_interval: Option<f64>,
    /// Number of hypotheses ([`crate::PixelTolerance::Spacing`]).
    pub planes: Option<usize>,
}

/// The per-level thresholds of the dynamic check.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    min_level: u32,
    /// Limits of each level, tightest first.
    limits: Vec<LevelLimit>,
}

impl Levels {
    /// The levels `min ..= cfg.max_level` for a reference view `width_px` wide with `sources`
    /// source views, swept as `sweep` says, `min` being [`FusionConfig::min_level_for`]: level
    /// `i` allows `i` times [`FusionConfig::reproj_px_per_level_for`] pixels and `i` times
    /// [`FusionConfig::depth_tolerance_per_level`].
    pub fn for_view(cfg: &FusionConfig, width_px: usize, sources: usize, sweep: Sweep) -> Self {
        let (rel, abs) = cfg.depth_tolerance_per_level(sweep.depth_interval);
        let px = cfg.reproj_px_per_level_for(width_px, sweep.planes);
        let min_level = cfg.min_level_for(sources);
        Self {
            min_level,
            limits: (min_level..=cfg.max_level)
                .map(|i| {
                    let i = f64::from(i);
                    LevelLimit {
                        reproj_px: i * px,
                        rel_depth: i * rel,
                        abs_depth: i * abs,
                    }
                })
                .collect(),
        }
    }

    /// [`Self::for_view`] without sweep information (the paper's fixed tolerances), for a view
    /// with at least `min_level` sources.
    pub fn from_config(cfg: &FusionConfig) -> Self {
        Self::for_view(cfg, 0, usize::MAX, Sweep::default())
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

    /// The limits of each level, tightest first.
    pub fn limits(&self) -> &[LevelLimit] {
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
            .enumerate()
            .any(|(k, &n)| u32::from(n) >= self.min_level + k as u32)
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

/// [`check_consistency_with_sweep`] without the reference view's sweep: the tolerances are
/// the fixed ones (`reproj_px_per_level`, `rel_depth_per_level`) whatever
/// `cfg.pixel_tolerance` and `cfg.depth_tolerance` say.
pub fn check_consistency(
    reference: DepthView<'_>,
    sources: &[DepthView<'_>],
    cfg: &FusionConfig,
) -> Result<Consistency, FusionError> {
    check_consistency_with_sweep(reference, sources, cfg, Sweep::default())
}

/// Runs the dynamic consistency check of `reference` against `sources` with the levels of
/// `cfg` for a reference view swept as `sweep` says ([`Levels::for_view`]) (the photometric filter is not applied here: D²HC checks every pixel with a depth and
/// intersects with the photometric mask afterwards, and uses the sources' unfiltered depths).
///
/// Parallel over rows; the result does not depend on the thread count.
pub fn check_consistency_with_sweep(
    reference: DepthView<'_>,
    sources: &[DepthView<'_>],
    cfg: &FusionConfig,
    sweep: Sweep,
) -> Result<Consistency, FusionError> {
    cfg.validate()?;
    if sources.len() > MAX_SOURCES_LIMIT {
        return Err(FusionError::TooManySources {
            id: None,
            count: sources.len(),
            max: MAX_SOURCES_LIMIT,
        });
    }
    let (w, h) = reference.depth.dims();
    let levels = Levels::for_view(cfg, w, sources.len(), sweep);
    let nl = levels.len();
    let pairs: Vec<(PairGeometry, &DepthMap)> = sources
        .iter()
        .map(|s| (PairGeometry::new(reference.camera, s.camera), s.depth))
        .collect();
    let k_inv = reference.camera.k_inv();
    let limits = RowLimits::new(&levels);
    let mut counts = vec![0u8; w * h * nl];
    let mut depth_sum = vec![0.0f64; w * h];
    if w > 0 && h > 0 {
        counts
            .par_chunks_mut(w * nl)
            .zip(depth_sum.par_chunks_mut(w))
            .enumerate()
            .for_each_init(RowScratch::default, |scratch, (r, (crow, srow))| {
                check_row(
                    reference.depth.row(r),
                    r,
                    &k_inv,
                    &pairs,
                    &limits,
                    scratch,
                    crow,
                    srow,
                );
            });
    }
    Ok(Consistency {
        width: w,
        height: h,
        min_level: levels.range().start().to_owned(),
        num_levels: nl,
        counts,
        depth_sum,
    })
}

/// The level limits in the form the row kernel compares against.
struct RowLimits {
    /// Squared pixel limits, so the kernel needs no square root.
    px2: Vec<f64>,
    /// Relative limits; the kernel tests `|d_reproj − d_ref| < rel·d_ref + abs` (no division).
    rel: Vec<f64>,
    /// Absolute limits, scene units. With a relative tolerance they are all 0, and
    /// `rel·d_ref + 0` is `rel·d_ref` exactly, so the paper's masks are bit for bit those of
    /// the relative-only kernel.
    abs: Vec<f64>,
}

impl RowLimits {
    fn new(levels: &Levels) -> Self {
        Self {
            px2: levels
                .limits()
                .iter()
                .map(|l| l.reproj_px * l.reproj_px)
                .collect(),
            rel: levels.limits().iter().map(|l| l.rel_depth).collect(),
            abs: levels.limits().iter().map(|l| l.abs_depth).collect(),
        }
    }
}

/// Per-row buffers (structure of arrays over the row's pixels with a depth), reused across
/// rows by each worker.
#[derive(Default)]
struct RowScratch {
    col: Vec<usize>,
    d: Vec<f64>,
    x: Vec<DVec3>,
    uv: Vec<DVec2>,
    ds: Vec<f64>,
    dist2: Vec<f64>,
    err: Vec<f64>,
    zr: Vec<f64>,
    fails: Vec<u32>,
}

/// The dynamic check of one row, source by source, in three passes over the row's pixels
/// (project, sample, return and test) so that the arithmetic runs without data-dependent
/// branches; the same arithmetic as [`PairGeometry::round_trip`], so the same results.
/// Each agreeing source is counted at the first level it passes (the limits grow with the
/// level, so it passes every looser one too); the per-level counts are the running sums.
#[allow(clippy::too_many_arguments)]
fn check_row(
    drow: &[f32],
    r: usize,
    k_inv: &DMat3,
    pairs: &[(PairGeometry, &DepthMap)],
    limits: &RowLimits,
    sc: &mut RowScratch,
    crow: &mut [u8],
    srow: &mut [f64],
) {
    let nl = limits.px2.len();
    sc.col.clear();
    sc.d.clear();
    sc.x.clear();
    for (c, &d) in drow.iter().enumerate() {
        if DepthMap::is_valid_depth(d) {
            let d = f64::from(d);
            sc.col.push(c);
            sc.d.push(d);
            sc.x.push(ref_point(k_inv, c, r, d));
        }
    }
    let n = sc.col.len();
    sc.uv.resize(n, DVec2::ZERO);
    sc.ds.resize(n, 0.0);
    sc.dist2.resize(n, 0.0);
    sc.err.resize(n, 0.0);
    sc.zr.resize(n, 0.0);
    sc.fails.resize(n, 0);
    let y = r as f64;
    for (g, sd) in pairs {
        for (uv, &x) in sc.uv.iter_mut().zip(&sc.x) {
            let zs = g.fwd_z.dot(x) + g.fwd_tz;
            let h = g.fwd * x + g.fwd_t;
            let inv = 1.0 / h.z;
            // Behind the source camera: NaN, which the sampler rejects.
            *uv = if zs > 0.0 {
                DVec2::new(h.x * inv, h.y * inv)
            } else {
                DVec2::NAN
            };
        }
        for (ds, uv) in sc.ds.iter_mut().zip(&sc.uv) {
            *ds = sample_bilinear(sd, uv.x, uv.y).unwrap_or(f64::NAN);
        }
        for j in 0..n {
            let (uv, d_src, d) = (sc.uv[j], sc.ds[j], sc.d[j]);
            let p = DVec3::new(uv.x, uv.y, 1.0);
            let s = if g.unit_ray_z {
                d_src
            } else {
                d_src / g.inv_z.dot(p)
            };
            let zr = s * g.back_z.dot(p) + g.back_tz;
            let hr = (g.back * p) * s + g.back_t;
            let inv_r = 1.0 / hr.z;
            let (dx, dy) = (hr.x * inv_r - sc.col[j] as f64, hr.y * inv_r - y);
            sc.dist2[j] = dx * dx + dy * dy;
            sc.err[j] = (zr - d).abs();
            sc.zr[j] = zr;
        }
        // Level by level over the row (vectorises): how many levels each source fails. NaN
        // (a failed sample) fails every comparison.
        sc.fails.iter_mut().for_each(|f| *f = 0);
        for ((&p2, &rl), &al) in limits.px2.iter().zip(&limits.rel).zip(&limits.abs) {
            for (((f, &dist2), &err), &d) in
                sc.fails.iter_mut().zip(&sc.dist2).zip(&sc.err).zip(&sc.d)
            {
                *f += u32::from(!((dist2 < p2) & (err < rl * d + al)));
            }
        }
        for j in 0..n {
            let (fails, zr) = (sc.fails[j] as usize, sc.zr[j]);
            if fails < nl && zr > 0.0 {
                let c = sc.col[j];
                crow[c * nl + fails] += 1;
                srow[c] += zr;
            }
        }
    }
    for &c in &sc.col {
        let cnt = &mut crow[c * nl..(c + 1) * nl];
        for k in 1..nl {
            cnt[k] += cnt[k - 1];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_bilinear_sampling_is_bit_identical_to_the_core_one() {
        let mut d = DepthMap::from_fn(7, 5, |c, r| 1.0 + 0.37 * c as f32 + 0.11 * (r * r) as f32);
        *d.at_mut(3, 2) = 0.0;
        *d.at_mut(5, 4) = f32::NAN;
        *d.at_mut(1, 1) = f32::INFINITY;
        *d.at_mut(4, 0) = -2.0;
        *d.at_mut(0, 3) = f32::from_bits(1); // the smallest subnormal: a (tiny) valid depth
        *d.at_mut(6, 2) = -0.0;
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut coords: Vec<(f64, f64)> = (0..20000)
            .map(|_| (next() * 9.0 - 1.0, next() * 7.0 - 1.0))
            .collect();
        coords.extend([
            (6.0, 4.0),
            (6.0, 0.0),
            (0.0, 4.0),
            (2.0, 3.0),
            (6.0 + 1e-12, 1.0),
            (f64::NAN, 1.0),
            (1.0, f64::INFINITY),
            (1e300, 1.0),
            (-0.0, 0.0),
        ]);
        for (u, v) in coords {
            let a = sample_bilinear(&d, u, v);
            let b = d.sample_bilinear(u, v);
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "({u}, {v})");
        }
    }

    #[test]
    fn round_trip_of_a_consistent_point_returns_to_its_pixel() {
        let k = awmvs_core::camera::mat3_from_rows([
            [300.0, 0.0, 80.0],
            [0.0, 310.0, 60.0],
            [0.0, 0.0, 1.0],
        ]);
        let target = DVec3::new(0.0, 0.0, 4.0);
        let a = Camera::look_at(k, DVec3::ZERO, target, DVec3::Y).unwrap();
        let b = Camera::look_at(k, DVec3::new(0.6, -0.2, 0.1), target, DVec3::Y).unwrap();
        // The source sees the plane z = 4 (world); its depth map is exact.
        let depth_b = DepthMap::from_fn(160, 120, |c, r| {
            let ray = b.back_project(DVec2::new(c as f64, r as f64), 1.0) - b.center();
            ((4.0 - b.center().z) / ray.z * b.cam_from_world(b.center() + ray).z) as f32
        });
        let g = PairGeometry::new(&a, &b);
        let x_ref = a.back_project_camera(DVec2::new(70.0, 50.0), 4.0);
        let rt = g.round_trip(x_ref, &depth_b).unwrap();
        assert!(
            (rt.pixel - DVec2::new(70.0, 50.0)).length() < 0.05,
            "{rt:?}"
        );
        assert!((rt.depth - 4.0).abs() < 1e-3, "{rt:?}");
        // Behind the source camera: no round trip.
        assert!(g.round_trip(DVec3::new(0.0, 0.0, -1.0), &depth_b).is_none());
    }
}
