//! Colour maps for depth and confidence previews (a person would rather look than read PFM).

use crate::{DepthMap, Grid, RgbImage};

/// The Turbo colour map (Mikhail, Google 2019), by its published polynomial fit.
/// `t` is clamped to [0, 1]; 0 is dark blue (near), 1 is dark red (far).
pub fn turbo(t: f64) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (t2, t3, t4, t5) = (t * t, t * t * t, t.powi(4), t.powi(5));
    let r = 0.13572138 + 4.61539260 * t - 42.66032258 * t2 + 132.13108234 * t3 - 152.94239396 * t4
        + 59.28637943 * t5;
    let g = 0.09140261 + 2.19418839 * t + 4.84296658 * t2 - 14.18503333 * t3
        + 4.27729857 * t4
        + 2.82956604 * t5;
    let b = 0.10667330 + 12.64194608 * t - 60.58204836 * t2 + 110.36276771 * t3 - 89.90310912 * t4
        + 27.34824973 * t5;
    let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// Colour-maps a depth map over `[near, far]`; pixels without depth are black.
/// With `range = None` the 2nd and 98th percentiles of the valid depths are used, so a few
/// outliers do not wash out the picture.
pub fn colorize_depth(depth: &DepthMap, range: Option<(f32, f32)>) -> RgbImage {
    let (near, far) = range
        .or_else(|| percentile_range(depth))
        .unwrap_or((0.0, 1.0));
    let span = f64::from(far - near).max(f64::MIN_POSITIVE);
    depth.map(|&d| {
        if DepthMap::is_valid_depth(d) {
            turbo(f64::from(d - near) / span)
        } else {
            [0, 0, 0]
        }
    })
}

/// Colour-maps values in [0, 1] (confidence, probability); non-finite is black.
pub fn colorize_unit(values: &Grid<f32>) -> RgbImage {
    values.map(|&v| {
        if v.is_finite() {
            turbo(f64::from(v))
        } else {
            [0, 0, 0]
        }
    })
}

fn percentile_range(depth: &DepthMap) -> Option<(f32, f32)> {
    let mut valid: Vec<f32> = depth
        .data()
        .iter()
        .copied()
        .filter(|&d| DepthMap::is_valid_depth(d))
        .collect();
    if valid.is_empty() {
        return None;
    }
    valid.sort_by(f32::total_cmp);
    let at = |q: f64| valid[((valid.len() - 1) as f64 * q).round() as usize];
    Some((at(0.02), at(0.98)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_end_points_and_middle() {
        // The polynomial's values: at 0 the constant terms, at 1 the coefficient sums.
        assert_eq!(turbo(0.0), [35, 23, 27]);
        assert_eq!(turbo(1.0), [144, 13, 0]);
        let mid = turbo(0.5);
        assert!(mid[1] > mid[0] && mid[1] > mid[2], "{mid:?}");
        assert_eq!(turbo(f64::NAN), turbo(0.0));
        assert_eq!(turbo(7.0), turbo(1.0));
    }

    #[test]
    fn invalid_depth_is_black_and_range_is_monotone() {
        let d = DepthMap::from_vec(3, 1, vec![0.0, 1.0, 2.0]).unwrap();
        let c = colorize_depth(&d, Some((1.0, 2.0)));
        assert_eq!(*c.at(0, 0), [0, 0, 0]);
        assert_eq!(*c.at(1, 0), turbo(0.0));
        assert_eq!(*c.at(2, 0), turbo(1.0));
    }
}
