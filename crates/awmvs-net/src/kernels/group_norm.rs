//! GroupNorm (affine) with an optional ReLU fused on f32 NCHW slices: forward and backward.
//!
//! burn builds GroupNorm from a reshape, two reductions, a subtraction, a square, a division and
//! the affine (and the network's ReLU after it), each a pass over memory; here the statistics are
//! one pass per group (sums in f64, the population variance as PyTorch and burn compute it) and
//! the normalisation, affine and ReLU one more. Groups run in parallel.
//!
//! # Shapes
//! `x, y [N, C, H, W]` (any trailing dims flattened to `P` pixels), `gamma, beta [C]`, `G` groups
//! of `C/G` channels

use rayon::prelude::*;

/// Sizes of one GroupNorm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupNormGeometry {
    pub batch: usize,
    pub channels: usize,
    pub pixels: usize,
    pub groups: usize,
    pub epsilon: f64,
    /// ReLU after the affine.
    pub relu: bool,
}

impl GroupNormGeometry {
    /// Whether the sizes are consistent (groups divide the channels).
    pub fn supported(&self) -> bool {
        self.groups > 0
            && self.channels.is_multiple_of(self.groups)
            && self.pixels > 0
            && self.batch > 0
    }

    fn group_len(&self) -> usize {
        self.channels / self.groups * self.pixels
    }

    fn check(&self, x: &[f32], gamma: &[f32], beta: &[f32]) {
        assert!(
            self.supported(),
            "group norm: unsupported geometry {self:?}"
        );
        assert_eq!(
            x.len(),
            self.batch * self.channels * self.pixels,
            "group norm: x"
        );
        assert_eq!(gamma.len(), self.channels, "group norm: gamma");
        assert_eq!(beta.len(), self.channels, "group norm: beta");
    }
}

simd_fn! {
    /// `Σ (v − shift)` and `Σ (v − shift)²`: eight f32 lanes over blocks of 256 values, the
    /// blocks added up in f64 (vectorised, and accurate for any group size).
    fn shifted_sums(values: &[f32], shift: f32) -> (f64, f64) {
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for block in values.chunks(256) {
            let (mut a, mut b) = ([0.0f32; 8], [0.0f32; 8]);
            let mut lanes = block.chunks_exact(8);
            for c in &mut lanes {
                for l in 0..8 {
                    let d = c[l] - shift;
                    a[l] += d;
                    b[l] += d * d;
                }
            }
            for &v in lanes.remainder() {
                let d = v - shift;
                a[0] += d;
                b[0] += d * d;
            }
            s1 += a.iter().map(|&x| x as f64).sum::<f64>();
            s2 += b.iter().map(|&x| x as f64).sum::<f64>();
        }
        (s1, s2)
    }
}

simd_fn! {
    /// `out = [relu](v · scale + shift)`.
    fn affine(out: &mut [f32], values: &[f32], scale: f32, shift: f32, relu: bool) {
        if relu {
            for (o, &v) in out.iter_mut().zip(values) {
                *o = (v * scale + shift).max(0.0);
            }
        } else {
            for (o, &v) in out.iter_mut().zip(values) {
                *o = v * scale + shift;
            }
        }
    }
}

/// Mean and `1/sqrt(var + eps)` of one group's values (population variance; two passes, the
/// second about the mean).
fn stats(values: &[f32], epsilon: f64) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = shifted_sums(values, 0.0).0 / n;
    let (d1, d2) = shifted_sums(values, mean as f32);
    let var = (d2 / n - (d1 / n) * (d1 / n)).max(0.0);
    (mean, 1.0 / (var + epsilon).sqrt())
}

/// `y = [relu](gamma · (x − mean)/sqrt(var + eps) + beta)` per group.
///
/// # Shapes
/// `x [N, C, P]`, `gamma, beta [C]` → `[N, C, P]`
pub fn forward(g: &GroupNormGeometry, x: &[f32], gamma: &[f32], beta: &[f32]) -> Vec<f32> {
    g.check(x, gamma, beta);
    let len = g.group_len();
    let cpg = g.channels / g.groups;
    let mut y = vec![0.0f32; x.len()];
    y.par_chunks_mut(len)
        .zip(x.par_chunks(len))
        .enumerate()
        .for_each(|(ng, (yg, xg))| {
            let (mean, rstd) = stats(xg, g.epsilon);
            let (mean, rstd) = (mean as f32, rstd as f32);
            let c0 = (ng % g.groups) * cpg;
            for (k, (yc, xc)) in yg.chunks_mut(g.pixels).zip(xg.chunks(g.pixels)).enumerate() {
                let scale = gamma[c0 + k] * rstd;
                let shift = beta[c0 + k] - mean * scale;
                affine(yc, xc, scale, shift, g.relu);
            }
        });
    y
}

/// Gradients of [`forward`] given `dy`: `(dx, dgamma, dbeta)`.
///
/// # Shapes
/// `x, dy [N, C, P]`, `gamma, beta [C]` → `([N, C, P], [C], [C])`
pub fn backward(
    g: &GroupNormGeometry,
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    g.check(x, gamma, beta);
    assert_eq!(dy.len(), x.len(), "group norm: dy");
    let len = g.group_len();
    let cpg = g.channels / g.groups;
    let mut dx = vec![0.0f32; x.len()];
    // Per group: dx written in place, and its channels' (dgamma, dbeta) partials.
    let partials: Vec<(usize, Vec<(f64, f64)>)> = dx
        .par_chunks_mut(len)
        .zip(x.par_chunks(len))
        .zip(dy.par_chunks(len))
        .enumerate()
        .map(|(ng, ((dxg, xg), dyg))| {
            let (mean, rstd) = stats(xg, g.epsilon);
            let c0 = (ng % g.groups) * cpg;
            let mut per_channel = Vec::with_capacity(cpg);
            // Sums over the group of dx̂ = dy_eff·gamma and dx̂·x̂.
            let (mut s1, mut s2) = (0.0f64, 0.0f64);
            for (k, (xc, dyc)) in xg.chunks(g.pixels).zip(dyg.chunks(g.pixels)).enumerate() {
                let (gm, bt) = (gamma[c0 + k] as f64, beta[c0 + k] as f64);
                let (mut dgm, mut dbt) = (0.0f64, 0.0f64);
                for (&v, &d) in xc.iter().zip(dyc) {
                    let xh = (v as f64 - mean) * rstd;
                    let d = if g.relu && gm * xh + bt <= 0.0 {
                        0.0
                    } else {
                        d as f64
                    };
                    dgm += d * xh;
                    dbt += d;
                    s1 += d * gm;
                    s2 += d * gm * xh;
                }
                per_channel.push((dgm, dbt));
            }
            let n = len as f64;
            let (m1, m2) = (s1 / n, s2 / n);
            for (k, ((dxc, xc), dyc)) in dxg
                .chunks_mut(g.pixels)
                .zip(xg.chunks(g.pixels))
                .zip(dyg.chunks(g.pixels))
                .enumerate()
            {
                let (gm, bt) = (gamma[c0 + k] as f64, beta[c0 + k] as f64);
                for ((o, &v), &d) in dxc.iter_mut().zip(xc).zip(dyc) {
                    let xh = (v as f64 - mean) * rstd;
                    let d = if g.relu && gm * xh + bt <= 0.0 {
                        0.0
                    } else {
                        d as f64
                    };
                    *o = (rstd * (d * gm - m1 - xh * m2)) as f32;
                }
            }
            (ng, per_channel)
        })
        .collect();
    let mut dgamma = vec![0.0f64; g.channels];
    let mut dbeta = vec![0.0f64; g.channels];
    for (ng, per_channel) in partials {
        let c0 = (ng % g.groups) * cpg;
        for (k, (dgm, dbt)) in per_channel.into_iter().enumerate() {
            dgamma[c0 + k] += dgm;
            dbeta[c0 + k] += dbt;
        }
    }
    let to_f32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect();
    (dx, to_f32(dgamma), to_f32(dbeta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 5, -1.0, 1.0)
    }

    #[test]
    fn backward_matches_central_differences() {
        for relu in [false, true] {
            let g = GroupNormGeometry {
                batch: 2,
                channels: 6,
                pixels: 5,
                groups: 3,
                epsilon: 1e-5,
                relu,
            };
            let x = values(60, 1);
            let gamma = values(6, 2);
            let beta = values(6, 3);
            let dy = values(60, 4);
            let loss = |x: &[f32], gm: &[f32], bt: &[f32]| -> f64 {
                forward(&g, x, gm, bt)
                    .iter()
                    .zip(&dy)
                    .map(|(a, b)| *a as f64 * *b as f64)
                    .sum()
            };
            let (dx, dgm, dbt) = backward(&g, &x, &gamma, &beta, &dy);
            let eps = 1e-3f32;
            let fd = |f: &dyn Fn(f32) -> f64| (f(eps) - f(-eps)) / (2.0 * eps as f64);
            for i in 0..60 {
                let num = fd(&|e| {
                    let mut x2 = x.clone();
                    x2[i] += e;
                    loss(&x2, &gamma, &beta)
                });
                assert!(
                    (dx[i] as f64 - num).abs() < 2e-2 * num.abs().max(0.05),
                    "relu {relu} dx[{i}]: {} vs {num}",
                    dx[i]
                );
            }
            for c in 0..6 {
                let num = fd(&|e| {
                    let mut gm = gamma.clone();
                    gm[c] += e;
                    loss(&x, &gm, &beta)
                });
                assert!(
                    (dgm[c] as f64 - num).abs() < 2e-2 * num.abs().max(0.05),
                    "dgamma[{c}]"
                );
                let num = fd(&|e| {
                    let mut bt = beta.clone();
                    bt[c] += e;
                    loss(&x, &gamma, &bt)
                });
                assert!(
                    (dbt[c] as f64 - num).abs() < 2e-2 * num.abs().max(0.05),
                    "dbeta[{c}]"
                );
            }
        }
    }
}
