//! The gated cost's elementwise arithmetic (`cost::gated_term`) fused into single passes,
//! forward and backward:
//!
//! - [`sq_diff`]: `sq = (warped − reference)²`, whose gradients are `±2·(warped − reference)·g`;
//! - [`gate_scale`]: `term = sq · (1 + w)` with the gate's one-channel weight `w` broadcast
//!   over the channels; the gradients are `g·(1 + w)` and `Σ_c g·sq`.
//!
//! burn builds the same from four elementwise ops (a subtraction, a product, a scalar add and a
//! broadcast product), each a pass over memory with its own output, and its backward from as
//! many more plus a reduction for the broadcast. The forward values are computed with the same
//! f32 operations in the same order as burn's ops (bit-identical); the weight's gradient sums
//! the channels in order.
//!
//! # Shapes
//! `warped, reference, sq, term [N, C, H, W]`, `w [N, 1, H, W]`

use rayon::prelude::*;

/// Elements per parallel chunk: large enough that a task outweighs its scheduling.
const CHUNK: usize = 1 << 14;

/// Sizes of [`gate_scale`]: batch, channels, pixels per plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GateScaleGeometry {
    pub batch: usize,
    pub channels: usize,
    pub pixels: usize,
}

impl GateScaleGeometry {
    fn check(&self, sq: &[f32], w: &[f32]) {
        assert_eq!(
            sq.len(),
            self.batch * self.channels * self.pixels,
            "gate scale: sq"
        );
        assert_eq!(w.len(), self.batch * self.pixels, "gate scale: w");
    }
}

simd_fn! {
    /// `dst = (a − b)²` elementwise.
    pub(super) fn sq_diff_chunk(dst: &mut [f32], a: &[f32], b: &[f32]) {
        for ((d, &x), &y) in dst.iter_mut().zip(a).zip(b) {
            let diff = x - y;
            *d = diff * diff;
        }
    }
}

simd_fn! {
    fn sq_diff_backward_chunk(da: &mut [f32], db: &mut [f32], a: &[f32], b: &[f32], g: &[f32]) {
        let n = g.len();
        let (da, db, a, b) = (&mut da[..n], &mut db[..n], &a[..n], &b[..n]);
        for p in 0..n {
            // As burn's autodiff: `g·diff` from each factor of `diff·diff`, summed (= 2·g·diff
            // exactly), then the subtraction's `+` and `−`.
            let t = g[p] * (a[p] - b[p]);
            let twice = t + t;
            da[p] = twice;
            db[p] = -twice;
        }
    }
}

/// `(a − b)²` elementwise.
///
/// # Shapes
/// `a, b [..]` (equal lengths) → the same length
///
/// # Panics
/// When the lengths differ.
pub fn sq_diff(a: &[f32], b: &[f32]) -> Vec<f32> {
    assert_eq!(a.len(), b.len(), "sq diff: operands");
    let mut out = vec![0.0f32; a.len()];
    out.par_chunks_mut(CHUNK)
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .for_each(|(d, (x, y))| sq_diff_chunk(d, x, y));
    out
}

/// The gradients of [`sq_diff`]: `(2·(a − b)·g, −2·(a − b)·g)`.
///
/// # Shapes
/// `a, b, g [..]` (equal lengths) → two of the same length
///
/// # Panics
/// When the lengths differ.
pub fn sq_diff_backward(a: &[f32], b: &[f32], g: &[f32]) -> (Vec<f32>, Vec<f32>) {
    assert!(
        a.len() == b.len() && b.len() == g.len(),
        "sq diff backward: operands"
    );
    let mut da = vec![0.0f32; a.len()];
    let mut db = vec![0.0f32; a.len()];
    da.par_chunks_mut(CHUNK)
        .zip(db.par_chunks_mut(CHUNK))
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .zip(g.par_chunks(CHUNK))
        .for_each(|(((da, db), (a, b)), g)| sq_diff_backward_chunk(da, db, a, b, g));
    (da, db)
}

simd_fn! {
    fn gate_scale_plane(dst: &mut [f32], sq: &[f32], w: &[f32]) {
        for ((d, &s), &wv) in dst.iter_mut().zip(sq).zip(w) {
            *d = s * (wv + 1.0);
        }
    }
}

simd_fn! {
    fn gate_scale_plane_in_place(sq: &mut [f32], w: &[f32]) {
        for (s, &wv) in sq.iter_mut().zip(w) {
            *s *= wv + 1.0;
        }
    }
}

simd_fn! {
    fn gate_scale_backward_plane(d_sq: &mut [f32], d_w: &mut [f32], sq: &[f32], w: &[f32], g: &[f32]) {
        let n = g.len();
        let (d_sq, d_w, sq, w) = (&mut d_sq[..n], &mut d_w[..n], &sq[..n], &w[..n]);
        for p in 0..n {
            d_sq[p] = g[p] * (w[p] + 1.0);
            d_w[p] += g[p] * sq[p];
        }
    }
}

/// `sq · (1 + w)`, the weight broadcast over the channels.
///
/// # Shapes
/// `sq [N, C, P]`, `w [N, 1, P]` → `[N, C, P]`
///
/// # Panics
/// When the lengths do not match `g`.
pub fn gate_scale(g: &GateScaleGeometry, sq: &[f32], w: &[f32]) -> Vec<f32> {
    g.check(sq, w);
    let mut out = vec![0.0f32; sq.len()];
    if g.pixels == 0 {
        return out;
    }
    out.par_chunks_mut(g.pixels)
        .zip(sq.par_chunks(g.pixels))
        .enumerate()
        .for_each(|(nc, (d, s))| {
            let n = nc / g.channels.max(1);
            gate_scale_plane(d, s, &w[n * g.pixels..(n + 1) * g.pixels]);
        });
    out
}

/// [`gate_scale`] in place: `sq ← sq · (1 + w)` (for a `sq` no one else holds; the same
/// values, bit for bit).
///
/// # Shapes
/// `sq [N, C, P]`, `w [N, 1, P]`
///
/// # Panics
/// When the lengths do not match `g`.
pub fn gate_scale_in_place(g: &GateScaleGeometry, sq: &mut [f32], w: &[f32]) {
    g.check(sq, w);
    if g.pixels == 0 {
        return;
    }
    sq.par_chunks_mut(g.pixels).enumerate().for_each(|(nc, d)| {
        let n = nc / g.channels.max(1);
        gate_scale_plane_in_place(d, &w[n * g.pixels..(n + 1) * g.pixels]);
    });
}

/// The gradients of [`gate_scale`]: `d_sq = g·(1 + w)` and `d_w = Σ_c g·sq` (channels summed
/// in order).
///
/// # Shapes
/// `sq, dy [N, C, P]`, `w [N, 1, P]` → `(d_sq [N, C, P], d_w [N, 1, P])`
///
/// # Panics
/// When the lengths do not match `g`.
pub fn gate_scale_backward(
    g: &GateScaleGeometry,
    sq: &[f32],
    w: &[f32],
    dy: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    g.check(sq, w);
    assert_eq!(dy.len(), sq.len(), "gate scale backward: dy");
    let mut d_sq = vec![0.0f32; sq.len()];
    let mut d_w = vec![0.0f32; w.len()];
    let plane = g.channels * g.pixels;
    if plane == 0 {
        return (d_sq, d_w);
    }
    // One task per batch item: its channels add into the same weight plane, in order.
    d_sq.par_chunks_mut(plane)
        .zip(d_w.par_chunks_mut(g.pixels))
        .enumerate()
        .for_each(|(n, (dsq_n, dw_n))| {
            let wn = &w[n * g.pixels..(n + 1) * g.pixels];
            for c in 0..g.channels {
                let at = (n * g.channels + c) * g.pixels;
                gate_scale_backward_plane(
                    &mut dsq_n[c * g.pixels..(c + 1) * g.pixels],
                    dw_n,
                    &sq[at..at + g.pixels],
                    wn,
                    &dy[at..at + g.pixels],
                );
            }
        });
    (d_sq, d_w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 0x5ca1e, -2.0, 2.0)
    }

    #[test]
    fn sq_diff_and_its_gradients_match_the_definition() {
        // Longer than one chunk, not a multiple of it or of a vector.
        let n = CHUNK + 37;
        let (a, b, g) = (values(n, 1), values(n, 2), values(n, 3));
        let sq = sq_diff(&a, &b);
        let (da, db) = sq_diff_backward(&a, &b, &g);
        for i in 0..n {
            let d = f64::from(a[i]) - f64::from(b[i]);
            assert!(
                (f64::from(sq[i]) - d * d).abs() <= 1e-6 * (1.0 + d * d),
                "sq at {i}"
            );
            let want = 2.0 * d * f64::from(g[i]);
            assert!(
                (f64::from(da[i]) - want).abs() <= 1e-5 * (1.0 + want.abs()),
                "da at {i}"
            );
            assert_eq!(db[i], -da[i], "db at {i}");
        }
    }

    #[test]
    fn gate_scale_and_its_gradients_match_the_definition() {
        let g = GateScaleGeometry {
            batch: 2,
            channels: 3,
            pixels: 29,
        };
        let (sq, w, dy) = (
            values(2 * 3 * 29, 4),
            values(2 * 29, 5),
            values(2 * 3 * 29, 6),
        );
        let out = gate_scale(&g, &sq, &w);
        let mut in_place = sq.clone();
        gate_scale_in_place(&g, &mut in_place, &w);
        assert!(in_place == out, "in place: the same values");
        let (d_sq, d_w) = gate_scale_backward(&g, &sq, &w, &dy);
        for n in 0..2 {
            for p in 0..29 {
                let wv = f64::from(w[n * 29 + p]);
                let mut want_dw = 0.0;
                for c in 0..3 {
                    let i = (n * 3 + c) * 29 + p;
                    let want = f64::from(sq[i]) * (1.0 + wv);
                    assert!((f64::from(out[i]) - want).abs() <= 1e-5 * (1.0 + want.abs()));
                    let want_dsq = f64::from(dy[i]) * (1.0 + wv);
                    assert!((f64::from(d_sq[i]) - want_dsq).abs() <= 1e-5 * (1.0 + want_dsq.abs()));
                    want_dw += f64::from(dy[i]) * f64::from(sq[i]);
                }
                let got = f64::from(d_w[n * 29 + p]);
                assert!(
                    (got - want_dw).abs() <= 1e-5 * (1.0 + want_dw.abs()),
                    "d_w at {n}, {p}"
                );
            }
        }
    }
}
