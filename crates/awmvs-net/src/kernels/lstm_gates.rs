//! The ConvLSTM cell's gate arithmetic fused into two passes over f32 slices, forward and
//! backward: `c' = σ(f)·c + σ(i)·tanh(g)` ([`cell_state`]) and `h' = σ(o)·tanh(c')`
//! ([`hidden`]), with the gate pre-activations `[i, f, o, g]` stacked along channels as the cell's
//! one convolution writes them.
//!
//! burn builds the same from about a dozen elementwise ops, each a pass over memory with a
//! scalar `expf` (its sigmoid); here each output element is one pass, with an exponential that
//! the compiler vectorises (Cephes' polynomial, within 2 ulp of `f32::exp` over the range).
//!
//! # Shapes
//! `gates [N, 4·C, H, W]` (i, f, o, g blocks of C channels), `c, c', h' [N, C, H, W]`

use rayon::prelude::*;

/// `e^x` for f32 without a libm call, so loops over it vectorise: range reduction
/// `x = k·ln2 + r` with |r| ≤ ln2/2, Cephes' degree-6 polynomial for `e^r`, and `2^k` by the
/// exponent bits. Inputs are clamped to [−87.3, 88.0] (normal results, `k ≤ 127`); relative
/// error below 3e-7 (tested against `f32::exp`).
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.3, 88.0);
    let k = (x * LOG2E + 0.5).floor();
    let r = x - k * LN2_HI - k * LN2_LO;
    let r2 = r * r;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let e_r = p * r2 + r + 1.0;
    e_r * pow2i(k)
}

/// `2^k` for an integer-valued `k` in [−126, 127], by the exponent bits. Not `k as i32`: LLVM
/// does that saturating, NaN-checked conversion lane by lane, which made the gate kernels
/// scalar. Adding 1.5·2²³ puts the integer `k` in the low mantissa bits, exactly; a NaN `k`
/// gives other bits (and `exp_f32` a NaN all the same).
#[inline(always)]
fn pow2i(k: f32) -> f32 {
    let k_int = (k + 12_582_912.0).to_bits().wrapping_sub(0x4B40_0000);
    f32::from_bits(k_int.wrapping_add(127) << 23)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// `tanh(x) = 2·σ(2x) − 1` (as the burn fallback's `tanh` in `kernels`).
#[inline(always)]
fn tanh(x: f32) -> f32 {
    2.0 * sigmoid(2.0 * x) - 1.0
}

/// Sizes: batch, state channels, pixels per plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GateGeometry {
    pub batch: usize,
    pub channels: usize,
    pub pixels: usize,
}

impl GateGeometry {
    fn check(&self, gates: &[f32], state: &[f32]) {
        let plane = self.channels * self.pixels;
        assert_eq!(gates.len(), self.batch * 4 * plane, "lstm gates: gates");
        assert_eq!(state.len(), self.batch * plane, "lstm gates: state");
    }

    /// The four gate planes of state plane `nc` (batch item n, channel c): offsets of i, f, o, g.
    fn gate_offsets(&self, nc: usize) -> [usize; 4] {
        let (n, c) = (nc / self.channels, nc % self.channels);
        let base = n * 4 * self.channels * self.pixels;
        [0, 1, 2, 3].map(|k| base + (k * self.channels + c) * self.pixels)
    }
}

simd_fn! {
    /// One plane of [`cell_state`] (or any run of its pixels).
    pub(super) fn cell_state_plane(dst: &mut [f32], gi: &[f32], gf: &[f32], gg: &[f32], cp: &[f32]) {
        for ((((d, &i), &f), &gv), &cv) in dst.iter_mut().zip(gi).zip(gf).zip(gg).zip(cp) {
            *d = sigmoid(f) * cv + sigmoid(i) * tanh(gv);
        }
    }
}

simd_fn! {
    /// [`cell_state_plane`] with `c'` written over `c`: the same operations, the same bits.
    pub(super) fn cell_state_plane_in_place(c: &mut [f32], gi: &[f32], gf: &[f32], gg: &[f32]) {
        for (((cv, &i), &f), &gv) in c.iter_mut().zip(gi).zip(gf).zip(gg) {
            *cv = sigmoid(f) * *cv + sigmoid(i) * tanh(gv);
        }
    }
}

simd_fn! {
    /// One plane of [`hidden`] (or any run of its pixels).
    pub(super) fn hidden_plane(dst: &mut [f32], go: &[f32], cp: &[f32]) {
        for ((d, &o), &cv) in dst.iter_mut().zip(go).zip(cp) {
            *d = sigmoid(o) * tanh(cv);
        }
    }
}

simd_fn! {
    /// One plane of [`cell_state_backward`].
    fn cell_state_backward_plane(
        d_i: &mut [f32],
        d_f: &mut [f32],
        d_g: &mut [f32],
        dc: &mut [f32],
        gi: &[f32],
        gf: &[f32],
        gg: &[f32],
        cp: &[f32],
        d: &[f32],
    ) {
        let n = d.len();
        let (d_i, d_f, d_g, dc) = (&mut d_i[..n], &mut d_f[..n], &mut d_g[..n], &mut dc[..n]);
        let (gi, gf, gg, cp) = (&gi[..n], &gf[..n], &gg[..n], &cp[..n]);
        for p in 0..n {
            let i = sigmoid(gi[p]);
            let f = sigmoid(gf[p]);
            let t = tanh(gg[p]);
            d_i[p] = d[p] * t * i * (1.0 - i);
            d_f[p] = d[p] * cp[p] * f * (1.0 - f);
            d_g[p] = d[p] * i * (1.0 - t * t);
            dc[p] = d[p] * f;
        }
    }
}

simd_fn! {
    /// One plane of [`hidden_backward`].
    fn hidden_backward_plane(d_o: &mut [f32], dc: &mut [f32], go: &[f32], cp: &[f32], d: &[f32]) {
        let n = d.len();
        let (d_o, dc, go, cp) = (&mut d_o[..n], &mut dc[..n], &go[..n], &cp[..n]);
        for p in 0..n {
            let o = sigmoid(go[p]);
            let t = tanh(cp[p]);
            d_o[p] = d[p] * t * o * (1.0 - o);
            dc[p] = d[p] * o * (1.0 - t * t);
        }
    }
}

/// `c' = σ(f)·c + σ(i)·tanh(g)`.
///
/// # Shapes
/// `gates [N, 4C, H, W]`, `c [N, C, H, W]` → `[N, C, H, W]`
pub fn cell_state(g: &GateGeometry, gates: &[f32], c: &[f32]) -> Vec<f32> {
    g.check(gates, c);
    let mut out = vec![0.0f32; c.len()];
    out.par_chunks_mut(g.pixels)
        .enumerate()
        .for_each(|(nc, dst)| {
            let [oi, of, _, og] = g.gate_offsets(nc);
            let (gi, gf, gg) = (
                &gates[oi..oi + g.pixels],
                &gates[of..of + g.pixels],
                &gates[og..og + g.pixels],
            );
            let cp = &c[nc * g.pixels..(nc + 1) * g.pixels];
            cell_state_plane(dst, gi, gf, gg, cp);
        });
    out
}

/// Gradients of [`cell_state`] given `dc_next`: `(d gates, d c)`, the first with the `o` block
/// zero.
///
/// # Shapes
/// `gates [N, 4C, H, W]`, `c, dc_next [N, C, H, W]` → `([N, 4C, H, W], [N, C, H, W])`
pub fn cell_state_backward(
    g: &GateGeometry,
    gates: &[f32],
    c: &[f32],
    dc_next: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    g.check(gates, c);
    assert_eq!(dc_next.len(), c.len(), "lstm gates: dc_next");
    let mut dgates = vec![0.0f32; gates.len()];
    let mut dc = vec![0.0f32; c.len()];
    let n = g.pixels;
    if n == 0 || g.channels == 0 {
        return (dgates, dc);
    }
    // Each job writes one state plane's gradient and the three gate planes it feeds, in place.
    gate_blocks(g, &mut dgates)
        .zip(dc.par_chunks_mut(n))
        .enumerate()
        .for_each(|(nc, ([d_i, d_f, _, d_g], dc_plane))| {
            let [oi, of, _, og] = g.gate_offsets(nc);
            let cp = &c[nc * n..(nc + 1) * n];
            let d = &dc_next[nc * n..(nc + 1) * n];
            let (gi, gf, gg) = (&gates[oi..oi + n], &gates[of..of + n], &gates[og..og + n]);
            cell_state_backward_plane(d_i, d_f, d_g, dc_plane, gi, gf, gg, cp, d);
        });
    (dgates, dc)
}

/// The gate planes `[i, f, o, g]` of each state plane `nc` (batch item n, channel c) of a
/// `[N, 4C, P]` buffer, in the order of `nc`, as disjoint slices for parallel writes.
fn gate_blocks<'a>(
    g: &GateGeometry,
    dgates: &'a mut [f32],
) -> impl IndexedParallelIterator<Item = [&'a mut [f32]; 4]> + 'a {
    let (n, plane) = (g.pixels, g.channels * g.pixels);
    let items: Vec<[&'a mut [f32]; 4]> = dgates
        .chunks_mut(4 * plane)
        .flat_map(|item| {
            let (i, rest) = item.split_at_mut(plane);
            let (f, rest) = rest.split_at_mut(plane);
            let (o, gg) = rest.split_at_mut(plane);
            i.chunks_mut(n)
                .zip(f.chunks_mut(n))
                .zip(o.chunks_mut(n))
                .zip(gg.chunks_mut(n))
                .map(|(((i, f), o), gg)| [i, f, o, gg])
        })
        .collect();
    items.into_par_iter()
}

/// `h' = σ(o)·tanh(c')`.
///
/// # Shapes
/// `gates [N, 4C, H, W]`, `c_next [N, C, H, W]` → `[N, C, H, W]`
pub fn hidden(g: &GateGeometry, gates: &[f32], c_next: &[f32]) -> Vec<f32> {
    g.check(gates, c_next);
    let mut out = vec![0.0f32; c_next.len()];
    out.par_chunks_mut(g.pixels)
        .enumerate()
        .for_each(|(nc, dst)| {
            let [_, _, oo, _] = g.gate_offsets(nc);
            let go = &gates[oo..oo + g.pixels];
            let cp = &c_next[nc * g.pixels..(nc + 1) * g.pixels];
            hidden_plane(dst, go, cp);
        });
    out
}

/// Gradients of [`hidden`] given `dh`: `(d gates, d c_next)`, the first zero but for the `o`
/// block.
///
/// # Shapes
/// `gates [N, 4C, H, W]`, `c_next, dh [N, C, H, W]` → `([N, 4C, H, W], [N, C, H, W])`
pub fn hidden_backward(
    g: &GateGeometry,
    gates: &[f32],
    c_next: &[f32],
    dh: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    g.check(gates, c_next);
    assert_eq!(dh.len(), c_next.len(), "lstm gates: dh");
    let mut dgates = vec![0.0f32; gates.len()];
    let mut dc = vec![0.0f32; c_next.len()];
    let n = g.pixels;
    if n == 0 || g.channels == 0 {
        return (dgates, dc);
    }
    gate_blocks(g, &mut dgates)
        .zip(dc.par_chunks_mut(n))
        .enumerate()
        .for_each(|(nc, ([_, _, d_o, _], dc_plane))| {
            let [_, _, oo, _] = g.gate_offsets(nc);
            let cp = &c_next[nc * n..(nc + 1) * n];
            let d = &dh[nc * n..(nc + 1) * n];
            hidden_backward_plane(d_o, dc_plane, &gates[oo..oo + n], cp, d);
        });
    (dgates, dc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_3e_7_of_libm() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp();
            let got = exp_f32(x) as f64;
            worst = worst.max((got - want).abs() / want);
            x += 0.0137;
        }
        // 2^k without the cast is the one with it, for every k the clamp leaves.
        for k in -126..=127 {
            let with_cast = f32::from_bits(((k as f32 as i32 + 127) as u32) << 23);
            assert_eq!(pow2i(k as f32).to_bits(), with_cast.to_bits(), "2^{k}");
        }
        assert!(exp_f32(f32::NAN).is_nan());
        assert!(worst < 3e-7, "max relative error {worst:e}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(-1000.0) >= 0.0 && exp_f32(-1000.0) < 1e-37);
        assert!(exp_f32(1000.0).is_finite());
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 99, -3.0, 3.0)
    }

    #[test]
    fn forward_and_backward_match_the_formulas_in_f64() {
        let g = GateGeometry {
            batch: 2,
            channels: 3,
            pixels: 7,
        };
        let gates = values(2 * 4 * 3 * 7, 1);
        let c = values(2 * 3 * 7, 2);
        let dc_next = values(c.len(), 3);
        let dh = values(c.len(), 4);
        let s = |x: f64| 1.0 / (1.0 + (-x).exp());
        let c_next = cell_state(&g, &gates, &c);
        let h = hidden(&g, &gates, &c_next);
        let (dg1, dc) = cell_state_backward(&g, &gates, &c, &dc_next);
        let (dg2, dcn) = hidden_backward(&g, &gates, &c_next, &dh);
        for nc in 0..6 {
            let [oi, of, oo, og] = g.gate_offsets(nc);
            for p in 0..7 {
                let at = nc * 7 + p;
                let (gi, gf, go, gg) = (
                    gates[oi + p] as f64,
                    gates[of + p] as f64,
                    gates[oo + p] as f64,
                    gates[og + p] as f64,
                );
                let cv = c[at] as f64;
                let cn = s(gf) * cv + s(gi) * gg.tanh();
                let tol = |v: f64| 2e-6 * v.abs().max(1.0);
                assert!((c_next[at] as f64 - cn).abs() < tol(cn), "c' {at}");
                let hv = s(go) * (c_next[at] as f64).tanh();
                assert!((h[at] as f64 - hv).abs() < tol(hv), "h' {at}");
                let d = dc_next[at] as f64;
                let want_i = d * gg.tanh() * s(gi) * (1.0 - s(gi));
                let want_f = d * cv * s(gf) * (1.0 - s(gf));
                let want_g = d * s(gi) * (1.0 - gg.tanh().powi(2));
                for (got, want) in [
                    (dg1[oi + p], want_i),
                    (dg1[of + p], want_f),
                    (dg1[og + p], want_g),
                    (dc[at], d * s(gf)),
                    (dg1[oo + p], 0.0),
                ] {
                    assert!((got as f64 - want).abs() < tol(want), "cell backward {at}");
                }
                let dhv = dh[at] as f64;
                let t = (c_next[at] as f64).tanh();
                for (got, want) in [
                    (dg2[oo + p], dhv * t * s(go) * (1.0 - s(go))),
                    (dcn[at], dhv * s(go) * (1.0 - t * t)),
                    (dg2[oi + p], 0.0),
                ] {
                    assert!(
                        (got as f64 - want).abs() < tol(want),
                        "hidden backward {at}"
                    );
                }
            }
        }
    }
}
