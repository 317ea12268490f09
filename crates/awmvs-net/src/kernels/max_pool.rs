//! 2x2 max pooling with stride 2 (the HU-LSTM's downsampling, `floor` sizes) on f32 NCHW
//! slices: forward and backward.
//!
//! burn-flex's `max_pool2d` is a general windowed loop (4.7% of a streaming pass on the
//! AVX-512 Xeon, docs/performance.md); here each output row reads its two input rows once.
//! Ties and NaN follow PyTorch: the first maximum of the window in row-major order wins, and a
//! NaN wins over any number (the last NaN of the window).
//!
//! # Shapes
//! `x [N, C, H, W]` → `[N, C, ⌊H/2⌋, ⌊W/2⌋]`

use rayon::prelude::*;

/// Sizes of one 2x2, stride-2 max pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaxPoolGeometry {
    pub batch: usize,
    pub channels: usize,
    /// Input height and width.
    pub height: usize,
    pub width: usize,
}

impl MaxPoolGeometry {
    /// Output height and width.
    pub fn out_hw(&self) -> (usize, usize) {
        (self.height / 2, self.width / 2)
    }

    /// Whether the output is non-empty.
    pub fn supported(&self) -> bool {
        self.batch > 0 && self.channels > 0 && self.height >= 2 && self.width >= 2
    }
}

/// Index in `0..4` (row-major in the window) of the maximum of `w`: the first of equal
/// maxima, the last NaN (PyTorch's `val > max || isnan(val)`).
#[inline(always)]
fn argmax4(w: [f32; 4]) -> usize {
    let mut best = 0;
    for (i, &v) in w.iter().enumerate().skip(1) {
        if v > w[best] || v.is_nan() {
            best = i;
        }
    }
    best
}

/// The running maximum `m` after `v`, as [`argmax4`] moves: `v` where `v > m` or `v` is NaN.
/// A select, not an index, so that rows of them vectorise.
#[inline(always)]
fn max_step(m: f32, v: f32) -> f32 {
    if v > m || v.is_nan() { v } else { m }
}

simd_fn! {
    /// One output row from its two input rows: `w[argmax4(w)]` of each window, as a chain of
    /// selects (the same value, NaN included).
    fn forward_row(out: &mut [f32], top: &[f32], bottom: &[f32]) {
        let n = out.len();
        let (top, bottom) = (&top[..2 * n], &bottom[..2 * n]);
        for (j, o) in out.iter_mut().enumerate() {
            let m = max_step(top[2 * j], top[2 * j + 1]);
            *o = max_step(max_step(m, bottom[2 * j]), bottom[2 * j + 1]);
        }
    }
}

/// The 2x2 maxima.
///
/// # Shapes
/// `x [N, C, H, W]` → `[N, C, ⌊H/2⌋, ⌊W/2⌋]`
pub fn forward(g: &MaxPoolGeometry, x: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "max pool: unsupported geometry {g:?}");
    let (h, w) = (g.height, g.width);
    let (ho, wo) = g.out_hw();
    assert_eq!(x.len(), g.batch * g.channels * h * w, "max pool: x");
    let mut out = vec![0.0f32; g.batch * g.channels * ho * wo];
    out.par_chunks_mut(ho * wo)
        .zip(x.par_chunks(h * w))
        .for_each(|(op, xp)| {
            for (i, orow) in op.chunks_mut(wo).enumerate() {
                let top = &xp[2 * i * w..(2 * i + 1) * w];
                let bottom = &xp[(2 * i + 1) * w..(2 * i + 2) * w];
                forward_row(orow, top, bottom);
            }
        });
    out
}

/// The input gradient: each output's `dy` at its window's maximum, zero elsewhere (and in the
/// last row or column an odd size leaves out).
///
/// # Shapes
/// `x [N, C, H, W]`, `dy [N, C, ⌊H/2⌋, ⌊W/2⌋]` → `[N, C, H, W]`
pub fn backward(g: &MaxPoolGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "max pool: unsupported geometry {g:?}");
    let (h, w) = (g.height, g.width);
    let (ho, wo) = g.out_hw();
    assert_eq!(x.len(), g.batch * g.channels * h * w, "max pool: x");
    assert_eq!(dy.len(), g.batch * g.channels * ho * wo, "max pool: dy");
    let mut dx = vec![0.0f32; x.len()];
    dx.par_chunks_mut(h * w)
        .zip(x.par_chunks(h * w))
        .zip(dy.par_chunks(ho * wo))
        .for_each(|((dp, xp), dyp)| {
            for i in 0..ho {
                for j in 0..wo {
                    let at = [
                        2 * i * w + 2 * j,
                        2 * i * w + 2 * j + 1,
                        (2 * i + 1) * w + 2 * j,
                        (2 * i + 1) * w + 2 * j + 1,
                    ];
                    let best = argmax4(at.map(|k| xp[k]));
                    dp[at[best]] = dyp[i * wo + j];
                }
            }
        });
    dx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_and_nan_follow_pytorch() {
        // The first of equal maxima; NaN over numbers.
        assert_eq!(argmax4([1.0, 3.0, 3.0, 2.0]), 1);
        assert_eq!(argmax4([5.0, 5.0, 5.0, 5.0]), 0);
        assert_eq!(argmax4([1.0, f32::NAN, 9.0, 2.0]), 1);
        assert_eq!(argmax4([-1.0, -2.0, -0.5, -3.0]), 2);
    }

    #[test]
    fn the_forward_takes_the_window_s_argmax_value_bit_for_bit() {
        // Windows with NaNs (with payloads, so that "the last NaN" shows), signed zeros and
        // ties, 40 windows wide (vectorised and remainder lanes).
        let g = MaxPoolGeometry {
            batch: 1,
            channels: 1,
            height: 2,
            width: 80,
        };
        let specials = [
            f32::from_bits(0x7fc0_0001),
            f32::from_bits(0xffc0_0002),
            0.0,
            -0.0,
            1.0,
            1.0,
            -2.0,
        ];
        let mut x = crate::kernels::test_values(160, 3, 5, -1.0, 1.0);
        for (i, v) in x.iter_mut().enumerate() {
            if i % 3 == 0 {
                *v = specials[(i / 3) % specials.len()];
            }
        }
        let out = forward(&g, &x);
        for j in 0..40 {
            let w = [x[2 * j], x[2 * j + 1], x[80 + 2 * j], x[80 + 2 * j + 1]];
            assert_eq!(
                out[j].to_bits(),
                w[argmax4(w)].to_bits(),
                "window {j}: {w:?}"
            );
        }
    }

    #[test]
    fn forward_and_backward_match_the_definition_on_odd_sizes() {
        let g = MaxPoolGeometry {
            batch: 2,
            channels: 3,
            height: 7,
            width: 9,
        };
        let x = crate::kernels::test_values(2 * 3 * 7 * 9, 1, 5, -1.0, 1.0);
        let (ho, wo) = g.out_hw();
        let dy = crate::kernels::test_values(2 * 3 * ho * wo, 2, 5, -1.0, 1.0);
        let out = forward(&g, &x);
        let dx = backward(&g, &x, &dy);
        let mut dx_ref = vec![0.0f32; x.len()];
        for p in 0..6 {
            for i in 0..ho {
                for j in 0..wo {
                    let idx = |dy_: usize, dx_: usize| p * 63 + (2 * i + dy_) * 9 + 2 * j + dx_;
                    let cands = [idx(0, 0), idx(0, 1), idx(1, 0), idx(1, 1)];
                    let k = *cands
                        .iter()
                        .max_by(|&&a, &&b| x[a].total_cmp(&x[b]))
                        .unwrap();
                    assert_eq!(out[(p * ho + i) * wo + j], x[k]);
                    dx_ref[k] = dy[(p * ho + i) * wo + j];
                }
            }
        }
        assert_eq!(dx, dx_ref);
    }
}
