//! Depth ranges and the sets of fronto-parallel depth hypotheses swept by plane-sweep MVS.

use crate::GeometryError;
use serde::{Deserialize, Serialize};

/// A validated depth range `0 < min < max`, in scene units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthRange {
    min: f64,
    max: f64,
}

impl DepthRange {
    pub fn new(min: f64, max: f64) -> Result<Self, GeometryError> {
        if !(min.is_finite() && max.is_finite() && min > 0.0 && max > min) {
            return Err(GeometryError::BadDepthRange { min, max });
        }
        Ok(Self { min, max })
    }

    /// MVSNet's 2-value form: `num` planes spaced `interval` from `min`,
    /// so `max = min + interval·(num − 1)`.
    pub fn from_min_interval(min: f64, interval: f64, num: usize) -> Result<Self, GeometryError> {
        if num < 2 {
            return Err(GeometryError::TooFewHypotheses { num });
        }
        Self::new(min, min + interval * (num as f64 - 1.0))
    }

    pub fn min(&self) -> f64 {
        self.min
    }

    pub fn max(&self) -> f64 {
        self.max
    }

    pub fn contains(&self, depth: f64) -> bool {
        depth >= self.min && depth <= self.max
    }
}

/// How hypotheses are spread over the range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthSampling {
    /// Equal steps in depth (DTU in the paper).
    #[default]
    Uniform,
    /// Equal steps in inverse depth (Tanks and Temples, unbounded scenes).
    InverseDepth,
}

/// An ordered set of depth planes. Order is the sweep order (training also sweeps reversed).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthHypotheses {
    depths: Vec<f64>,
}

impl DepthHypotheses {
    /// `num` planes from `range.min()` to `range.max()` inclusive, near to far unless `reversed`.
    pub fn new(
        range: DepthRange,
        num: usize,
        sampling: DepthSampling,
        reversed: bool,
    ) -> Result<Self, GeometryError> {
        if num < 2 {
            return Err(GeometryError::TooFewHypotheses { num });
        }
        let last = (num - 1) as f64;
        let mut depths: Vec<f64> = (0..num)
            .map(|i| {
                let a = i as f64 / last;
                match sampling {
                    DepthSampling::Uniform => range.min() + a * (range.max() - range.min()),
                    DepthSampling::InverseDepth => {
                        let (inv_near, inv_far) = (1.0 / range.min(), 1.0 / range.max());
                        1.0 / (inv_near + a * (inv_far - inv_near))
                    }
                }
            })
            .collect();
        // Pin the end points exactly (inverse sampling rounds them).
        depths[0] = range.min();
        depths[num - 1] = range.max();
        if reversed {
            depths.reverse();
        }
        Ok(Self { depths })
    }

    pub fn depths(&self) -> &[f64] {
        &self.depths
    }

    pub fn len(&self) -> usize {
        self.depths.len()
    }

    pub fn is_empty(&self) -> bool {
        self.depths.is_empty()
    }

    /// Local spacing at plane `i`: the distance to the neighbouring planes, averaged where
    /// there are two (always positive, whatever the sweep order).
    pub fn spacing(&self, i: usize) -> f64 {
        local_spacing(&self.depths, i)
    }

    /// Index of the plane nearest to `depth` (the class label of a ground-truth depth).
    pub fn nearest(&self, depth: f64) -> usize {
        let mut best = 0;
        for (i, d) in self.depths.iter().enumerate() {
            if (d - depth).abs() < (self.depths[best] - depth).abs() {
                best = i;
            }
        }
        best
    }
}

/// The local spacing of plane `i` of any plane list with at least 2 planes: the distance to the
/// neighbour at the ends, half the distance between both neighbours inside (what offsets and
/// interval-relative errors are measured in).
pub fn local_spacing(depths: &[f64], i: usize) -> f64 {
    let n = depths.len();
    if i == 0 {
        (depths[1] - depths[0]).abs()
    } else if i == n - 1 {
        (depths[n - 1] - depths[n - 2]).abs()
    } else {
        0.5 * (depths[i + 1] - depths[i - 1]).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_matches_mvsnet_linspace() {
        // DTU training: 425 mm, 2.5 mm x 1.06, 192 planes.
        let interval = 2.5 * 1.06;
        let range = DepthRange::from_min_interval(425.0, interval, 192).unwrap();
        let h = DepthHypotheses::new(range, 192, DepthSampling::Uniform, false).unwrap();
        assert_eq!(h.len(), 192);
        assert_eq!(h.depths()[0], 425.0);
        assert!((h.depths()[191] - (425.0 + 191.0 * interval)).abs() < 1e-9);
        for i in 0..192 {
            assert!((h.spacing(i) - interval).abs() < 1e-9);
            assert!((h.depths()[i] - (425.0 + i as f64 * interval)).abs() < 1e-9);
        }
    }

    #[test]
    fn inverse_depth_is_uniform_in_inverse() {
        let range = DepthRange::new(1.0, 100.0).unwrap();
        let h = DepthHypotheses::new(range, 5, DepthSampling::InverseDepth, false).unwrap();
        let inv: Vec<f64> = h.depths().iter().map(|d| 1.0 / d).collect();
        let step = inv[1] - inv[0];
        for w in inv.windows(2) {
            assert!((w[1] - w[0] - step).abs() < 1e-12);
        }
        assert_eq!(h.depths()[4], 100.0);
        // Spacing grows with depth.
        assert!(h.spacing(3) > h.spacing(1));
        let r = DepthHypotheses::new(range, 5, DepthSampling::InverseDepth, true).unwrap();
        let mut back = r.depths().to_vec();
        back.reverse();
        assert_eq!(back, h.depths());
        assert_eq!(r.spacing(0), h.spacing(4));
    }

    #[test]
    fn nearest_uses_depth_distance_not_index() {
        let range = DepthRange::new(1.0, 9.0).unwrap();
        let h = DepthHypotheses::new(range, 3, DepthSampling::InverseDepth, false).unwrap();
        // Planes at 1, 1.8, 9: 5.5 is nearer to 1.8 (3.7 away) than to 9 (3.5 away)? No: 3.5 < 3.7.
        assert_eq!(h.nearest(5.5), 2);
        assert_eq!(h.nearest(5.3), 1);
        assert_eq!(h.nearest(0.1), 0);
    }

    #[test]
    fn bad_ranges_are_refused() {
        assert!(DepthRange::new(0.0, 1.0).is_err());
        assert!(DepthRange::new(2.0, 1.0).is_err());
        assert!(DepthRange::new(1.0, f64::INFINITY).is_err());
        assert!(DepthRange::from_min_interval(1.0, -0.1, 10).is_err());
        let r = DepthRange::new(1.0, 2.0).unwrap();
        assert!(DepthHypotheses::new(r, 1, DepthSampling::Uniform, false).is_err());
    }
}
