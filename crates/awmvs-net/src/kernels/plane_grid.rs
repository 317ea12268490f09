//! The plane sweep's sampling grid in one pass (`warp::WarpGeometry::grid`): for pair `n` at
//! the plane `z_ref = d[n]`, `p = a·d + b`, grid `= p_xy / max(p_z, z_min) − 1`, or
//! [`OUTSIDE`](crate::warp) where `p_z ≤ z_min` (behind the source camera). burn builds it from
//! seven ops (a product, a sum, two narrows, a comparison, a clamp, a division, a scalar
//! subtraction and a masked fill), each a pass with its own output, once per slice and
//! source; here each grid point is one pass, with the same f32 operations in the same order
//! (bit-identical values).
//!
//! The backward gives the gradients of `a`, `b` and `d` (masked points contribute none), so the
//! op is also right where its inputs are tracked, which the network's sweep never does.
//!
//! # Shapes
//! `a [N, H, W, 3]`, `b [N, 1, 1, 3]`, `d [N]` → grid `[N, H, W, 2]`

use rayon::prelude::*;

/// Sizes: pairs `N`, grid points per pair `H·W`; the depth threshold and the masked value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneGridGeometry {
    pub pairs: usize,
    pub points: usize,
    /// Smallest sampled source depth `z_min` (f32, as burn's comparison with the f64 scalar).
    pub min_depth: f32,
    /// Grid value written where `p_z ≤ z_min`.
    pub outside: f32,
}

impl PlaneGridGeometry {
    fn check(&self, a: &[f32], b: &[f32], d: &[f32]) {
        assert_eq!(a.len(), self.pairs * self.points * 3, "plane grid: a");
        assert_eq!(b.len(), self.pairs * 3, "plane grid: b");
        assert_eq!(d.len(), self.pairs, "plane grid: depth");
    }
}

simd_fn! {
    fn grid_pair(dst: &mut [f32], a: &[f32], b: [f32; 3], d: f32, z_min: f32, outside: f32) {
        let n = dst.len() / 2;
        let (dst, a) = (&mut dst[..2 * n], &a[..3 * n]);
        for i in 0..n {
            let px = a[3 * i] * d + b[0];
            let py = a[3 * i + 1] * d + b[1];
            let pz = a[3 * i + 2] * d + b[2];
            let z = pz.max(z_min);
            let behind = pz <= z_min;
            dst[2 * i] = if behind { outside } else { px / z - 1.0 };
            dst[2 * i + 1] = if behind { outside } else { py / z - 1.0 };
        }
    }
}

/// The grid of every pair at its own depth.
///
/// # Shapes
/// `a [N, P, 3]`, `b [N, 3]`, `d [N]` → `[N, P, 2]`
///
/// # Panics
/// When the lengths do not match `g`.
pub fn forward(g: &PlaneGridGeometry, a: &[f32], b: &[f32], d: &[f32]) -> Vec<f32> {
    g.check(a, b, d);
    let mut out = vec![0.0f32; g.pairs * g.points * 2];
    if g.points == 0 {
        return out;
    }
    out.par_chunks_mut(2 * g.points)
        .zip(a.par_chunks(3 * g.points))
        .enumerate()
        .for_each(|(n, (dst, an))| {
            let bn = [b[3 * n], b[3 * n + 1], b[3 * n + 2]];
            grid_pair(dst, an, bn, d[n], g.min_depth, g.outside);
        });
    out
}

/// The gradients of [`forward`] with respect to `a`, `b` and `d`, given the grid's `dy`:
/// where `p_z > z_min`, `∂/∂p = (dy_x / p_z, dy_y / p_z, −(dy_x·p_x + dy_y·p_y) / p_z²)`,
/// then `∂a = ∂p·d`, `∂b = Σ ∂p`, `∂d = Σ ∂p·a` (sums over the pair's points, in order, in f64).
///
/// # Shapes
/// `a [N, P, 3]`, `b [N, 3]`, `d [N]`, `dy [N, P, 2]` → `(∂a [N, P, 3], ∂b [N, 3], ∂d [N])`
///
/// # Panics
/// When the lengths do not match `g`.
pub fn backward(
    g: &PlaneGridGeometry,
    a: &[f32],
    b: &[f32],
    d: &[f32],
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    g.check(a, b, d);
    assert_eq!(dy.len(), g.pairs * g.points * 2, "plane grid backward: dy");
    let mut da = vec![0.0f32; a.len()];
    let mut db = vec![0.0f32; b.len()];
    let mut dd = vec![0.0f32; d.len()];
    if g.points == 0 {
        return (da, db, dd);
    }
    da.par_chunks_mut(3 * g.points)
        .zip(db.par_chunks_mut(3))
        .zip(dd.par_chunks_mut(1))
        .enumerate()
        .for_each(|(n, ((da_n, db_n), dd_n))| {
            let dn = d[n];
            let mut sum_b = [0.0f64; 3];
            let mut sum_d = 0.0f64;
            for i in 0..g.points {
                let at = n * g.points + i;
                let an = &a[3 * at..3 * at + 3];
                let p = [0, 1, 2].map(|k| an[k] * dn + b[3 * n + k]);
                if p[2] <= g.min_depth {
                    continue;
                }
                let (gx, gy) = (dy[2 * at], dy[2 * at + 1]);
                let dp = [
                    gx / p[2],
                    gy / p[2],
                    -(gx * p[0] + gy * p[1]) / (p[2] * p[2]),
                ];
                for k in 0..3 {
                    da_n[3 * i + k] = dp[k] * dn;
                    sum_b[k] += f64::from(dp[k]);
                    sum_d += f64::from(dp[k]) * f64::from(an[k]);
                }
            }
            for k in 0..3 {
                db_n[k] = sum_b[k] as f32;
            }
            dd_n[0] = sum_d as f32;
        });
    (da, db, dd)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn geometry(pairs: usize, points: usize) -> PlaneGridGeometry {
        PlaneGridGeometry {
            pairs,
            points,
            min_depth: 1e-6,
            outside: -4.0,
        }
    }

    /// `a` with `z` components around 1 and some negative, so that some points are behind.
    fn inputs(pairs: usize, points: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut a = crate::kernels::test_values(pairs * points * 3, 7, 0x9a1d, -1.0, 1.0);
        for (i, v) in a.iter_mut().enumerate() {
            if i % 3 == 2 {
                *v = 1.0 + 0.9 * *v;
            }
        }
        a[2] = -0.5;
        let b = crate::kernels::test_values(pairs * 3, 8, 0x9a1d, -0.2, 0.2);
        let d = (0..pairs).map(|n| 1.5 + n as f32).collect();
        (a, b, d)
    }

    #[test]
    fn grid_matches_the_definition_and_masks_points_behind() {
        let g = geometry(2, 41);
        let (a, b, d) = inputs(2, 41);
        let grid = forward(&g, &a, &b, &d);
        let mut behind = 0;
        for n in 0..2 {
            for i in 0..41 {
                let at = n * 41 + i;
                let p: Vec<f64> = (0..3)
                    .map(|k| f64::from(a[3 * at + k]) * f64::from(d[n]) + f64::from(b[3 * n + k]))
                    .collect();
                for k in 0..2 {
                    let got = f64::from(grid[2 * at + k]);
                    if p[2] <= 1e-6 {
                        assert_eq!(got, -4.0);
                    } else {
                        let want = p[k] / p[2] - 1.0;
                        assert!(
                            (got - want).abs() <= 1e-5 * (1.0 + want.abs()),
                            "{n} {i} {k}"
                        );
                    }
                }
                behind += usize::from(p[2] <= 1e-6);
            }
        }
        assert!(behind > 0, "the test needs a point behind the camera");
    }

    #[test]
    fn gradients_match_central_differences_in_f64() {
        let g = geometry(2, 13);
        let (a, b, d) = inputs(2, 13);
        let dy = crate::kernels::test_values(2 * 13 * 2, 9, 0x9a1d, -1.0, 1.0);
        let (da, db, dd) = backward(&g, &a, &b, &d, &dy);
        // The loss Σ dy·grid in f64, from f64 inputs, masked as the kernel.
        let loss = |a: &[f64], b: &[f64], d: &[f64]| {
            let mut s = 0.0;
            for n in 0..2 {
                for i in 0..13 {
                    let at = n * 13 + i;
                    let p: Vec<f64> = (0..3)
                        .map(|k| a[3 * at + k] * d[n] + b[3 * n + k])
                        .collect();
                    if p[2] > 1e-6 {
                        s += f64::from(dy[2 * at]) * p[0] / p[2];
                        s += f64::from(dy[2 * at + 1]) * p[1] / p[2];
                    }
                }
            }
            s
        };
        let to64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        let (a64, b64, d64) = (to64(&a), to64(&b), to64(&d));
        let h = 1e-6;
        let check = |got: f32, plus: f64, minus: f64, what: &str| {
            let want = (plus - minus) / (2.0 * h);
            assert!(
                (f64::from(got) - want).abs() <= 1e-3 * (1.0 + want.abs()),
                "{what}: {got} against {want}"
            );
        };
        for n in 0..2 {
            let (mut dp, mut dm) = (d64.clone(), d64.clone());
            dp[n] += h;
            dm[n] -= h;
            check(dd[n], loss(&a64, &b64, &dp), loss(&a64, &b64, &dm), "d");
            for k in 0..3 {
                let (mut bp, mut bm) = (b64.clone(), b64.clone());
                bp[3 * n + k] += h;
                bm[3 * n + k] -= h;
                check(
                    db[3 * n + k],
                    loss(&a64, &bp, &d64),
                    loss(&a64, &bm, &d64),
                    "b",
                );
            }
        }
        for j in [0, 4, 17, 3 * 13 + 5, 3 * 26 - 1] {
            let (mut ap, mut am) = (a64.clone(), a64.clone());
            ap[j] += h;
            am[j] -= h;
            check(da[j], loss(&ap, &b64, &d64), loss(&am, &b64, &d64), "a");
        }
    }
}
