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

simd_fn! {
    /// [`affine`] in place: `values = [relu](values · scale + shift)`.
    fn affine_in_place(values: &mut [f32], scale: f32, shift: f32, relu: bool) {
        if relu {
            for v in values.iter_mut() {
                *v = (*v * scale + shift).max(0.0);
            }
        } else {
            for v in values.iter_mut() {
                *v = *v * scale + shift;
            }
        }
    }
}

/// `d` where the forward's ReLU (`v·scale + shift > 0`) let the value through, else 0.
#[inline(always)]
fn unclipped(d: f32, v: f32, scale: f32, shift: f32, relu: bool) -> f32 {
    if relu && v * scale + shift <= 0.0 {
        0.0
    } else {
        d
    }
}

simd_fn! {
    /// One channel's `(Σ d·x̂, Σ d)`, `x̂ = (v − mean)·rstd`, `d` the unclipped `dy`: eight f32
    /// lanes over blocks of 256 values, the blocks added up in f64.
    fn channel_sums(
        xc: &[f32],
        dyc: &[f32],
        mean: f32,
        rstd: f32,
        scale: f32,
        shift: f32,
        relu: bool,
    ) -> (f64, f64) {
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for (xb, db) in xc.chunks(256).zip(dyc.chunks(256)) {
            let (mut a, mut b) = ([0.0f32; 8], [0.0f32; 8]);
            let mut xl = xb.chunks_exact(8);
            let mut dl = db.chunks_exact(8);
            for (xv, dv) in (&mut xl).zip(&mut dl) {
                for l in 0..8 {
                    let d = unclipped(dv[l], xv[l], scale, shift, relu);
                    a[l] += d * ((xv[l] - mean) * rstd);
                    b[l] += d;
                }
            }
            for (&v, &d) in xl.remainder().iter().zip(dl.remainder()) {
                let d = unclipped(d, v, scale, shift, relu);
                a[0] += d * ((v - mean) * rstd);
                b[0] += d;
            }
            s1 += a.iter().map(|&x| x as f64).sum::<f64>();
            s2 += b.iter().map(|&x| x as f64).sum::<f64>();
        }
        (s1, s2)
    }
}

/// One channel's constants for [`input_grad_row`].
#[derive(Clone, Copy)]
struct InputGradRow {
    mean: f32,
    rstd: f32,
    gamma: f32,
    /// The forward's affine `v·scale + shift` (for the ReLU mask).
    scale: f32,
    shift: f32,
    /// The group's means of `dx̂` and `dx̂·x̂`.
    m1: f32,
    m2: f32,
}

simd_fn! {
    /// `dx = rstd·(d·gamma − m1 − x̂·m2)` over one channel.
    fn input_grad_row(dxc: &mut [f32], xc: &[f32], dyc: &[f32], c: InputGradRow, relu: bool) {
        for ((o, &v), &d) in dxc.iter_mut().zip(xc).zip(dyc) {
            let d = unclipped(d, v, c.scale, c.shift, relu);
            let xh = (v - c.mean) * c.rstd;
            *o = c.rstd * (d * c.gamma - c.m1 - xh * c.m2);
        }
    }
}

/// Mean and `1/sqrt(var + eps)` of one group (population variance). One pass of sums about
/// a shift, the mean of the first 256 values; a second pass about the mean where that shift
/// lies more than one standard deviation off it (where `E[d]²` would cancel much of `E[d²]`).
fn stats(values: &[f32], epsilon: f64) -> (f64, f64) {
    let n = values.len() as f64;
    let head = &values[..values.len().min(256)];
    let shift = (shifted_sums(head, 0.0).0 / head.len() as f64) as f32;
    let (mut d1, mut d2) = shifted_sums(values, shift);
    let mut mean = shift as f64 + d1 / n;
    if (d1 / n) * (d1 / n) > d2 / n - (d1 / n) * (d1 / n) {
        (d1, d2) = shifted_sums(values, mean as f32);
        mean = mean as f32 as f64 + d1 / n;
    }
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

/// [`forward`] in place, for an `x` no one else holds (at inference): the same values, bit
/// for bit, without a second block of `x`'s size (at 1600x1200, 123–246 MB a layer).
///
/// # Shapes
/// `x [N, C, P]` (overwritten with the output), `gamma, beta [C]`
pub fn forward_in_place(g: &GroupNormGeometry, x: &mut [f32], gamma: &[f32], beta: &[f32]) {
    g.check(x, gamma, beta);
    let len = g.group_len();
    let cpg = g.channels / g.groups;
    x.par_chunks_mut(len).enumerate().for_each(|(ng, xg)| {
        let (mean, rstd) = stats(xg, g.epsilon);
        let (mean, rstd) = (mean as f32, rstd as f32);
        let c0 = (ng % g.groups) * cpg;
        for (k, xc) in xg.chunks_mut(g.pixels).enumerate() {
            let scale = gamma[c0 + k] * rstd;
            let shift = beta[c0 + k] - mean * scale;
            affine_in_place(xc, scale, shift, g.relu);
        }
    });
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
            let (mean, rstd) = (mean as f32, rstd as f32);
            let c0 = (ng % g.groups) * cpg;
            // The forward's affine per channel, whose ReLU mask the gradient takes.
            let affine_of = |k: usize| {
                let scale = gamma[c0 + k] * rstd;
                (scale, beta[c0 + k] - mean * scale)
            };
            // Per channel (Σ d·x̂, Σ d) over the unclipped pixels: dgamma, dbeta, and
            // through gamma the group's sums of dx̂ = d·gamma and dx̂·x̂.
            let per_channel: Vec<(f64, f64)> = xg
                .chunks(g.pixels)
                .zip(dyg.chunks(g.pixels))
                .enumerate()
                .map(|(k, (xc, dyc))| {
                    let (scale, shift) = affine_of(k);
                    channel_sums(xc, dyc, mean, rstd, scale, shift, g.relu)
                })
                .collect();
            let n = len as f64;
            let (s1, s2) = per_channel.iter().enumerate().fold(
                (0.0f64, 0.0f64),
                |(s1, s2), (k, &(dgm, dbt))| {
                    let gm = gamma[c0 + k] as f64;
                    (s1 + gm * dbt, s2 + gm * dgm)
                },
            );
            let (m1, m2) = ((s1 / n) as f32, (s2 / n) as f32);
            for (k, ((dxc, xc), dyc)) in dxg
                .chunks_mut(g.pixels)
                .zip(xg.chunks(g.pixels))
                .zip(dyg.chunks(g.pixels))
                .enumerate()
            {
                let (scale, shift) = affine_of(k);
                let row = InputGradRow {
                    mean,
                    rstd,
                    gamma: gamma[c0 + k],
                    scale,
                    shift,
                    m1,
                    m2,
                };
                input_grad_row(dxc, xc, dyc, row, g.relu);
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

    /// `(mean, 1/sqrt(var + eps))` in f64, two passes: the definition.
    fn reference_stats(v: &[f32], epsilon: f64) -> (f64, f64) {
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        (mean, 1.0 / (var + epsilon).sqrt())
    }

    #[test]
    fn statistics_match_two_passes_in_f64() {
        let t = crate::kernels::test_values;
        // Far from zero with the shift (the first 256 values' mean) near the mean: one pass.
        let near = t(5000, 3, 5, 99.0, 101.0);
        // 300 values near 0 before 3,000 near 1,000: the shift lies about three standard
        // deviations off the mean, so the second pass runs.
        let mut far = t(300, 1, 5, -1.0, 1.0);
        far.extend(t(3000, 2, 5, 999.0, 1001.0));
        // Fewer values than the shift's sample, and a constant group (variance 0).
        let few = t(37, 4, 5, -3.0, 2.0);
        let constant = vec![7.25f32; 600];
        for (name, v) in [
            ("near", near),
            ("far", far),
            ("few", few),
            ("constant", constant),
        ] {
            let (mean, rstd) = stats(&v, 1e-5);
            let (m, r) = reference_stats(&v, 1e-5);
            assert!(
                (mean - m).abs() <= 1e-6 * m.abs().max(1.0),
                "{name}: mean {mean} vs {m}"
            );
            assert!((rstd - r).abs() <= 1e-5 * r, "{name}: rstd {rstd} vs {r}");
        }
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
            let mut in_place = x.clone();
            forward_in_place(&g, &mut in_place, &gamma, &beta);
            assert!(
                in_place == forward(&g, &x, &gamma, &beta),
                "in place, relu {relu}"
            );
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
