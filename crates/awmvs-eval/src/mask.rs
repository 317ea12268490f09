//! DTU's observability mask (`ObsMask{scan}_10.mat`) and ground plane (`Plane{scan}.mat`).
//!
//! The mask says which voxels of the scan's bounding box the structured-light scanner could
//! observe; prediction points elsewhere are not scored for accuracy, because the ground truth
//! has no surface there to compare with. The plane removes the table the objects stand on from
//! the ground truth before completeness. Semantics follow DTUeval-python (mvs-notes §4.2),
//! which agrees with the official MATLAB code to ~0.015%.

use crate::EvalError;
use crate::mat::{MatData, find_var, read_mat};
use std::path::Path;

/// A boolean voxel grid over an axis-aligned box, with DTU's lookup rules.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsMask {
    dims: [usize; 3],
    /// Column-major (x fastest), as MATLAB stores it.
    voxels: Vec<bool>,
    bb_min: [f64; 3],
    bb_max: [f64; 3],
    res: f64,
}

impl ObsMask {
    /// A mask of `dims` voxels (x, y, z), `voxels` in column-major order (x fastest), voxel
    /// `(i, j, k)` centred at `bb_min + res·(i, j, k)`; `bb_max` only bounds the inbound box.
    pub fn new(
        dims: [usize; 3],
        voxels: Vec<bool>,
        bb_min: [f64; 3],
        bb_max: [f64; 3],
        res: f64,
    ) -> Result<Self, String> {
        let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if n != Some(voxels.len()) {
            return Err(format!(
                "a mask of {dims:?} voxels needs {} values, found {}",
                dims.iter().map(|&d| d as u128).product::<u128>(),
                voxels.len()
            ));
        }
        if !(res.is_finite() && res > 0.0) {
            return Err(format!("expected a positive voxel size Res, found {res}"));
        }
        if bb_min.iter().chain(&bb_max).any(|v| !v.is_finite()) {
            return Err(format!(
                "expected a finite bounding box, found min {bb_min:?} max {bb_max:?}"
            ));
        }
        Ok(Self {
            dims,
            voxels,
            bb_min,
            bb_max,
            res,
        })
    }

    /// Reads `ObsMask{scan}_10.mat`: `ObsMask` (3-D logical), `BB` (2x3 double, rows min and
    /// max) and `Res` (scalar double).
    ///
    /// BB is rounded to f32, as DTUeval-python does (`BB.astype(np.float32)`), so that voxel
    /// lookups agree with it at cell boundaries.
    pub fn read(path: &Path) -> Result<Self, EvalError> {
        let vars = read_mat(path)?;
        let mask = find_var(path, &vars, "ObsMask")?;
        let bb = find_var(path, &vars, "BB")?;
        let res = find_var(path, &vars, "Res")?;
        let err = |m: String| EvalError::mat(path, m);
        let dims: [usize; 3] = match mask.dims.as_slice() {
            [a, b, c] => [*a, *b, *c],
            [a, b] => [*a, *b, 1],
            other => {
                return Err(err(format!(
                    "expected 'ObsMask' to be a 3-D array, found dimensions {other:?}"
                )));
            }
        };
        let voxels: Vec<bool> = match &mask.data {
            MatData::U8(v) => v.iter().map(|&b| b != 0).collect(),
            MatData::F64(v) => v.iter().map(|&b| b != 0.0).collect(),
            MatData::Unsupported(why) => return Err(err(why.clone())),
        };
        let bb_v = bb.to_f64().unwrap_or_default();
        if bb.dims != [2, 3] {
            return Err(err(format!(
                "expected 'BB' to be 2x3 (rows: min, max), found dimensions {:?}",
                bb.dims
            )));
        }
        // Column-major 2x3: [min_x, max_x, min_y, max_y, min_z, max_z].
        let f32r = |v: f64| f64::from(v as f32);
        let bb_min = [f32r(bb_v[0]), f32r(bb_v[2]), f32r(bb_v[4])];
        let bb_max = [f32r(bb_v[1]), f32r(bb_v[3]), f32r(bb_v[5])];
        let res_v = res.to_f64().unwrap_or_default();
        let [r] = res_v.as_slice() else {
            return Err(err(format!(
                "expected 'Res' to be a scalar, found dimensions {:?}",
                res.dims
            )));
        };
        Self::new(dims, voxels, bb_min, bb_max, *r).map_err(err)
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn bb_min(&self) -> [f64; 3] {
        self.bb_min
    }

    pub fn bb_max(&self) -> [f64; 3] {
        self.bb_max
    }

    /// Voxel size in scene units (mm on DTU).
    pub fn res(&self) -> f64 {
        self.res
    }

    /// Number of observed voxels.
    pub fn count_observed(&self) -> usize {
        self.voxels.iter().filter(|&&b| b).count()
    }

    /// DTUeval-python's coarse crop: `BB_min − margin ≤ p < BB_max + 2·margin` on every axis
    /// (its `patch_size` is 60 mm). Points outside are dropped from the prediction before
    /// completeness too, so that far-away clutter cannot serve as a nearest neighbour.
    pub fn inbound(&self, p: [f64; 3], margin: f64) -> bool {
        (0..3).all(|a| p[a] >= self.bb_min[a] - margin && p[a] < self.bb_max[a] + 2.0 * margin)
    }

    /// The voxel of `p`: `round((p − BB_min)/Res)` with ties to even (numpy's `around`; the
    /// MATLAB code rounds ties away from zero, which differs only exactly on a half-voxel),
    /// `None` outside the grid.
    pub fn voxel(&self, p: [f64; 3]) -> Option<[usize; 3]> {
        let mut ijk = [0usize; 3];
        for a in 0..3 {
            let g = ((p[a] - self.bb_min[a]) / self.res).round_ties_even();
            // NaN fails both comparisons and is rejected too.
            if !(g >= 0.0 && g < self.dims[a] as f64) {
                return None;
            }
            ijk[a] = g as usize;
        }
        Some(ijk)
    }

    /// Whether `p` falls in an observed voxel.
    pub fn observed(&self, p: [f64; 3]) -> bool {
        self.voxel(p)
            .is_some_and(|[i, j, k]| self.voxels[i + self.dims[0] * (j + self.dims[1] * k)])
    }
}

/// Reads `Plane{scan}.mat`: the variable `P`, 4 values `[a, b, c, d]` of the plane
/// `a·x + b·y + c·z + d = 0`, whose positive side holds the object.
pub fn read_plane(path: &Path) -> Result<[f64; 4], EvalError> {
    let vars = read_mat(path)?;
    let p = find_var(path, &vars, "P")?;
    let v = p.to_f64().unwrap_or_default();
    match v.as_slice() {
        [a, b, c, d] if v.iter().all(|x| x.is_finite()) => Ok([*a, *b, *c, *d]),
        _ => Err(EvalError::mat(
            path,
            format!(
                "expected 'P' to hold 4 finite values (a 4x1 plane), found dimensions {:?}",
                p.dims
            ),
        )),
    }
}

/// DTU's `StlAbovePlane`: `P·[x; 1] > 0`.
pub fn above_plane(plane: &[f64; 4], p: [f64; 3]) -> bool {
    plane[0] * p[0] + plane[1] * p[1] + plane[2] * p[2] + plane[3] > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask_2x2x2() -> ObsMask {
        // Only voxel (1, 0, 1) observed: index 1 + 2·(0 + 2·1) = 5.
        let mut v = vec![false; 8];
        v[5] = true;
        ObsMask::new([2, 2, 2], v, [0.0; 3], [2.0; 3], 1.0).unwrap()
    }

    #[test]
    fn voxel_lookup_rounds_to_nearest_centre() {
        let m = mask_2x2x2();
        assert_eq!(m.voxel([0.4, 0.0, 0.0]), Some([0, 0, 0]));
        assert_eq!(m.voxel([0.6, 0.0, 0.0]), Some([1, 0, 0]));
        // Ties go to even, like numpy.
        assert_eq!(m.voxel([0.5, 0.0, 0.0]), Some([0, 0, 0]));
        assert_eq!(m.voxel([1.49, 0.0, 0.0]), Some([1, 0, 0]));
        assert_eq!(m.voxel([1.6, 0.0, 0.0]), None);
        assert_eq!(m.voxel([-0.6, 0.0, 0.0]), None);
        assert_eq!(m.voxel([-0.4, 0.0, 0.0]), Some([0, 0, 0]));
        assert_eq!(m.voxel([f64::NAN, 0.0, 0.0]), None);
        assert!(m.observed([1.0, 0.2, 0.9]));
        assert!(!m.observed([0.0, 0.2, 0.9]));
        assert!(!m.observed([1.0, 1.0, 0.9]));
        assert_eq!(m.count_observed(), 1);
    }

    #[test]
    fn inbound_box_is_asymmetric() {
        let m = mask_2x2x2();
        assert!(m.inbound([-1.0, 0.0, 0.0], 1.0));
        assert!(!m.inbound([-1.01, 0.0, 0.0], 1.0));
        assert!(m.inbound([3.99, 0.0, 0.0], 1.0));
        assert!(!m.inbound([4.0, 0.0, 0.0], 1.0));
    }

    #[test]
    fn plane_side() {
        let p = [0.0, 0.0, 1.0, -1.0];
        assert!(above_plane(&p, [5.0, 5.0, 1.5]));
        assert!(!above_plane(&p, [5.0, 5.0, 1.0]));
        assert!(!above_plane(&p, [5.0, 5.0, 0.0]));
    }

    #[test]
    fn bad_masks_are_refused() {
        assert!(ObsMask::new([2, 2, 2], vec![true; 7], [0.0; 3], [1.0; 3], 1.0).is_err());
        assert!(ObsMask::new([1, 1, 1], vec![true], [0.0; 3], [1.0; 3], 0.0).is_err());
        assert!(ObsMask::new([1, 1, 1], vec![true], [f64::NAN; 3], [1.0; 3], 1.0).is_err());
    }
}
