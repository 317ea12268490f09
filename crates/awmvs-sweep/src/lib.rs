//! Classical plane-sweep stereo (Collins 1996) with ZNCC matching: the baseline a learned depth
//! map has to beat, and a depth method that needs no weights.
//!
//! For every hypothesis plane (fronto-parallel in the reference camera, the same planes the
//! network sweeps) each source image is warped onto the reference by the plane's homography, the
//! zero-mean normalised cross-correlation of grey values is taken over a square window, averaged
//! over the sources that see the window, and the per-pixel argmin of `1 − ZNCC` picks the depth.
//! No smoothing, no sub-plane refinement: the "per-pixel argmin of the photometric cost".
//! Memory is O(H·W) per worker thread, independent of the number of planes.

use awmvs_core::{Camera, DepthHypotheses, DepthMap, Grid, RgbImage, plane_homography};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Matching window and validity rules of the plane sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlaneSweepConfig {
    /// The ZNCC window is `(2r+1)²` pixels (3 → 7x7, a common COLMAP-era choice).
    pub window_radius_px: usize,
    /// A source counts for a pixel when at least this fraction of the window lands inside it.
    pub min_window_coverage: f64,
    /// Windows whose grey standard deviation (grey in [0, 1]) is below this are textureless
    /// there: the correlation is undefined and the source does not count.
    pub min_window_std: f64,
    /// Sources that must count for a plane to be scored at a pixel.
    pub min_sources: usize,
}

impl Default for PlaneSweepConfig {
    fn default() -> Self {
        Self {
            window_radius_px: 3,
            min_window_coverage: 0.75,
            min_window_std: 0.005,
            min_sources: 1,
        }
    }
}

impl PlaneSweepConfig {
    /// Rejects values no run can use.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min_window_coverage > 0.0 && self.min_window_coverage <= 1.0) {
            return Err(format!(
                "plane_sweep.min_window_coverage = {} must be in (0, 1]",
                self.min_window_coverage
            ));
        }
        if !(self.min_window_std.is_finite() && self.min_window_std >= 0.0) {
            return Err(format!(
                "plane_sweep.min_window_std = {} must be ≥ 0",
                self.min_window_std
            ));
        }
        if self.min_sources == 0 {
            return Err("plane_sweep.min_sources must be at least 1".into());
        }
        Ok(())
    }
}

/// The plane sweep's depth map and its matching score.
#[derive(Debug, Clone)]
pub struct PlaneSweepResult {
    /// The best plane's depth per pixel; 0 where no plane could be scored.
    pub depth: DepthMap,
    /// Mean ZNCC at the best plane, clamped to [0, 1] (0 where no plane could be scored): the
    /// confidence `awmvs fuse` filters on.
    pub score: Grid<f32>,
}

/// Rec. 601 luma in [0, 1].
fn grey(image: &RgbImage) -> Grid<f32> {
    image.map(|p| {
        (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])) / 255.0
    })
}

/// Sums of `values` over the `(2r+1)²` window around every pixel, truncated at the borders
/// (two running-sum passes, O(W·H)).
fn box_sum(values: &[f64], w: usize, h: usize, r: usize) -> Vec<f64> {
    let mut rows = vec![0.0; w * h];
    for y in 0..h {
        let line = &values[y * w..(y + 1) * w];
        let mut prefix = vec![0.0; w + 1];
        for x in 0..w {
            prefix[x + 1] = prefix[x] + line[x];
        }
        for x in 0..w {
            rows[y * w + x] = prefix[(x + r + 1).min(w)] - prefix[x.saturating_sub(r)];
        }
    }
    let mut out = vec![0.0; w * h];
    let mut prefix = vec![0.0; h + 1];
    for x in 0..w {
        for y in 0..h {
            prefix[y + 1] = prefix[y] + rows[y * w + x];
        }
        for y in 0..h {
            out[y * w + x] = prefix[(y + r + 1).min(h)] - prefix[y.saturating_sub(r)];
        }
    }
    out
}

/// Bilinear grey value at `(u, v)`, `None` outside the pixel centres' hull.
fn sample(img: &Grid<f32>, u: f64, v: f64) -> Option<f64> {
    let (w, h) = img.dims();
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f64 && v <= (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let at = |x: usize, y: usize| f64::from(*img.at(x, y));
    let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
    let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

/// Per-pixel cost `1 − mean ZNCC` of plane `depth`; `f64::INFINITY` where fewer than
/// `min_sources` sources count.
fn plane_cost(
    reference: &Camera,
    ref_grey: &Grid<f32>,
    sources: &[(Camera, Grid<f32>)],
    depth: f64,
    cfg: &PlaneSweepConfig,
) -> Vec<f64> {
    let (w, h) = ref_grey.dims();
    let r = cfg.window_radius_px;
    let mut zncc_sum = vec![0.0; w * h];
    let mut counted = vec![0usize; w * h];
    let ref_vals: Vec<f64> = ref_grey.data().iter().map(|&g| f64::from(g)).collect();
    let min_var = cfg.min_window_std * cfg.min_window_std;
    for (cam, img) in sources {
        let hm = plane_homography(reference, cam, depth);
        // Per pixel: validity, warped value, and the products the window sums need.
        let mut valid = vec![0.0; w * h];
        let mut a = vec![0.0; w * h]; // reference, where valid
        let mut b = vec![0.0; w * h]; // warped source
        for y in 0..h {
            for x in 0..w {
                let p = hm * awmvs_core::DVec3::new(x as f64, y as f64, 1.0);
                if p.z <= 0.0 {
                    continue;
                }
                if let Some(s) = sample(img, p.x / p.z, p.y / p.z) {
                    let i = y * w + x;
                    valid[i] = 1.0;
                    a[i] = ref_vals[i];
                    b[i] = s;
                }
            }
        }
        let aa: Vec<f64> = a.iter().map(|v| v * v).collect();
        let bb: Vec<f64> = b.iter().map(|v| v * v).collect();
        let ab: Vec<f64> = a.iter().zip(&b).map(|(x, y)| x * y).collect();
        let [n, sa, sb, saa, sbb, sab] =
            [&valid, &a, &b, &aa, &bb, &ab].map(|v| box_sum(v, w, h, r));
        for y in 0..h {
            // Truncated windows at the borders have fewer pixels.
            let rows = (y + r + 1).min(h) - y.saturating_sub(r);
            for x in 0..w {
                let cols = (x + r + 1).min(w) - x.saturating_sub(r);
                let i = y * w + x;
                let count = n[i];
                if count < cfg.min_window_coverage * (rows * cols) as f64 {
                    continue;
                }
                let var_a = saa[i] / count - (sa[i] / count).powi(2);
                let var_b = sbb[i] / count - (sb[i] / count).powi(2);
                if var_a < min_var || var_b < min_var {
                    continue;
                }
                let cov = sab[i] / count - (sa[i] / count) * (sb[i] / count);
                zncc_sum[i] += (cov / (var_a * var_b).sqrt()).clamp(-1.0, 1.0);
                counted[i] += 1;
            }
        }
    }
    zncc_sum
        .iter()
        .zip(&counted)
        .map(|(&s, &c)| {
            if c >= cfg.min_sources {
                1.0 - s / c as f64
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// Best `(cost, plane index)` per pixel; ties go to the lower index so the result does not
/// depend on how the planes are split over threads.
#[derive(Clone)]
struct Best(Vec<(f64, usize)>);

impl Best {
    fn new(n: usize) -> Self {
        Self(vec![(f64::INFINITY, usize::MAX); n])
    }
    fn merge(mut self, other: &[(f64, usize)]) -> Self {
        for (mine, theirs) in self.0.iter_mut().zip(other) {
            if theirs.0 < mine.0 || (theirs.0 == mine.0 && theirs.1 < mine.1) {
                *mine = *theirs;
            }
        }
        self
    }
}

/// Plane sweep of the reference (`images[0]`, `cameras[0]`) against the other views over
/// `hypotheses`. All images must have the reference's size (as `predict` prepares them).
///
/// # Shapes
/// `images`: V images of W x H; result maps W x H.
pub fn plane_sweep(
    images: &[RgbImage],
    cameras: &[Camera],
    hypotheses: &DepthHypotheses,
    cfg: &PlaneSweepConfig,
) -> Result<PlaneSweepResult, String> {
    cfg.validate()?;
    if images.len() < 2 || images.len() != cameras.len() {
        return Err(format!(
            "plane sweep needs a reference and at least one source with a camera each ({} images, {} cameras)",
            images.len(),
            cameras.len()
        ));
    }
    let (w, h) = images[0].dims();
    if let Some(bad) = images.iter().find(|i| i.dims() != (w, h)) {
        return Err(format!(
            "plane sweep: a source is {}x{}, the reference {w}x{h}",
            bad.width(),
            bad.height()
        ));
    }
    let ref_grey = grey(&images[0]);
    let sources: Vec<(Camera, Grid<f32>)> = cameras[1..]
        .iter()
        .zip(&images[1..])
        .map(|(c, i)| (*c, grey(i)))
        .collect();
    let depths = hypotheses.depths();
    let best = (0..depths.len())
        .into_par_iter()
        .fold(
            || Best::new(w * h),
            |best, k| {
                let cost = plane_cost(&cameras[0], &ref_grey, &sources, depths[k], cfg);
                let tagged: Vec<(f64, usize)> = cost.into_iter().map(|c| (c, k)).collect();
                best.merge(&tagged)
            },
        )
        .reduce(|| Best::new(w * h), |a, b| a.merge(&b.0));
    let depth: Vec<f32> = best
        .0
        .iter()
        .map(|&(c, k)| if c.is_finite() { depths[k] as f32 } else { 0.0 })
        .collect();
    let score: Vec<f32> = best
        .0
        .iter()
        .map(|&(c, _)| {
            if c.is_finite() {
                (1.0 - c).clamp(0.0, 1.0) as f32
            } else {
                0.0
            }
        })
        .collect();
    let grid = |v: Vec<f32>| Grid::from_vec(w, h, v).ok_or("plane sweep: size mismatch");
    Ok(PlaneSweepResult {
        depth: grid(depth)?,
        score: grid(score)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use awmvs_core::{DVec3, DepthRange, DepthSampling, camera::mat3_from_rows};

    /// A hashed, smoothed texture so that windows have contrast everywhere.
    fn texture(x: f64, y: f64) -> f64 {
        let s = (x * 0.9).sin() * (y * 0.7).cos() + (x * 0.31 + y * 0.53).sin();
        0.5 + 0.2 * s
    }

    #[test]
    fn box_sum_matches_brute_force() {
        let (w, h, r) = (7, 5, 2);
        let v: Vec<f64> = (0..w * h).map(|i| ((i * 37) % 11) as f64).collect();
        let s = box_sum(&v, w, h, r);
        for y in 0..h {
            for x in 0..w {
                let mut want = 0.0;
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                        want += v[yy * w + xx];
                    }
                }
                assert_eq!(s[y * w + x], want, "({x}, {y})");
            }
        }
    }

    /// A fronto-parallel textured wall seen by a reference and a source shifted sideways: the
    /// sweep picks the wall's plane (one of the hypotheses, not the middle one) wherever the
    /// source sees the window.
    #[test]
    fn finds_the_true_plane_of_a_textured_wall() {
        for wall_z in [5.0, 4.2] {
            let (w, h) = (48usize, 40usize);
            let k = mat3_from_rows([[40.0, 0.0, 23.5], [0.0, 40.0, 19.5], [0.0, 0.0, 1.0]]);
            let look = |x: f64| {
                Camera::look_at(
                    k,
                    DVec3::new(x, 0.0, 0.0),
                    DVec3::new(x, 0.0, 5.0),
                    DVec3::NEG_Y,
                )
                .unwrap()
            };
            let (reference, source) = (look(0.0), look(0.6));
            // Render the wall z = wall_z (world) into each camera analytically.
            let render = |cam: &Camera| {
                RgbImage::from_fn(w, h, |c, r| {
                    let x = cam.back_project(awmvs_core::DVec2::new(c as f64, r as f64), wall_z);
                    let g = (texture(x.x * 20.0, x.y * 20.0) * 255.0).round() as u8;
                    [g, g, g]
                })
            };
            let images = vec![render(&reference), render(&source)];
            // Planes 3.4, 3.6, …, 7.4: the wall is plane 8 (5.0) or plane 4 (4.2) of 21.
            let range = DepthRange::new(3.4, 7.4).unwrap();
            let hyp = DepthHypotheses::new(range, 21, DepthSampling::Uniform, false).unwrap();
            assert!(hyp.depths().iter().any(|d| (d - wall_z).abs() < 1e-9));
            let out = plane_sweep(
                &images,
                &[reference, source],
                &hyp,
                &PlaneSweepConfig::default(),
            )
            .unwrap();
            // The source sees columns up to w − 40·0.6/z ≈ 42 of the reference.
            let mut right = 0;
            let mut scored = 0;
            for y in 4..h - 4 {
                for x in 4..36 {
                    let d = f64::from(*out.depth.at(x, y));
                    if d > 0.0 {
                        scored += 1;
                        if (d - wall_z).abs() < 1e-5 {
                            right += 1;
                        }
                    }
                }
            }
            assert_eq!(scored, 32 * (h - 8));
            assert!(
                right as f64 >= 0.98 * scored as f64,
                "{right} of {scored} at {wall_z}"
            );
            // Rendered with the true plane, the matched windows correlate almost perfectly.
            assert!(*out.score.at(20, 20) > 0.95, "{}", out.score.at(20, 20));
        }
    }

    #[test]
    fn sizes_and_settings_are_checked() {
        let img = RgbImage::filled(8, 8, [0, 0, 0]);
        let small = RgbImage::filled(4, 8, [0, 0, 0]);
        let cam = Camera::look_at(
            mat3_from_rows([[8.0, 0.0, 3.5], [0.0, 8.0, 3.5], [0.0, 0.0, 1.0]]),
            DVec3::ZERO,
            DVec3::Z,
            DVec3::NEG_Y,
        )
        .unwrap();
        let hyp = DepthHypotheses::new(
            DepthRange::new(1.0, 2.0).unwrap(),
            4,
            DepthSampling::Uniform,
            false,
        )
        .unwrap();
        let cfg = PlaneSweepConfig::default();
        assert!(plane_sweep(std::slice::from_ref(&img), &[cam], &hyp, &cfg).is_err());
        let e = plane_sweep(&[img.clone(), small], &[cam, cam], &hyp, &cfg).unwrap_err();
        assert!(e.contains("4x8"), "{e}");
        let bad = PlaneSweepConfig {
            min_sources: 0,
            ..cfg
        };
        assert!(plane_sweep(&[img.clone(), img], &[cam, cam], &hyp, &bad).is_err());
    }
}
