//! Winograd F(2x2, 3x3): the 3x3, stride-1, undilated convolution with 2.25x fewer multiplies
//! than the direct (im2col) product, for the forward pass and so for the input gradient (which
//! is the forward of the flipped weights, `conv2d::input_grad`).
//!
//! Each 2x2 output tile is `Y = Aᵀ [Σ_ci (G g Gᵀ) ⊙ (Bᵀ d B)] A` (Lavin & Gray 2016), with `d` the
//! tile's 4x4 input window and `g` the 3x3 kernel: 16 products per tile and input channel where
//! the direct conv has 36. The sum over input channels is 16 GEMMs per block of tiles, one per
//! position `ξ` of the 4x4 transformed tile: `M_ξ[T, C_out] = V_ξ[T, C_in] · U_ξ[C_in, C_out]`,
//! tiles on the long side.
//!
//! - **weights:** `U = G g Gᵀ` once per call, stored `[ξ, C_out, C_in]` (f64 then rounded once).
//! - **blocks:** the tiles of one image in raster order, cut into blocks of whole tile rows (or
//!   equal parts of one tile row where a row is long) of about [`BLOCK_FLOATS`] floats, in
//!   parallel. The cut depends on the geometry only, so the result is bit-identical at any
//!   thread count.
//! - **input transform:** per input channel and tile row, the four input rows are split into
//!   even and odd columns, so that `Bᵀ d B` is contiguous (vectorised) arithmetic over the
//!   tiles of the row.
//! - **output transform:** `Aᵀ M A` vectorised over the block's tiles, plus the bias, written
//!   to the NCHW output (the parts of edge tiles outside the output are dropped).
//!
//! Exactness: the transforms only add, subtract and halve (exact scalings), so the result
//! differs from the direct product by float rounding (tests: against the direct kernel, 1e-5).
//!
//! # Shapes
//! `x [N, C_in, H, W]`, `weight [C_out, C_in, 3, 3]`, `bias [C_out]` →
//! `[N, C_out, H + 2·p_h − 2, W + 2·p_w − 2]`

use super::conv2d::{ChannelParts, Conv2dGeometry, SharedMut};
use super::lstm_gates;
use gemm::Parallelism;
use rayon::prelude::*;
use std::cell::RefCell;

/// Floats of a block's transformed input and products (`16·T·(C_in + C_out)`), about: half a
/// MiB, so that they stay in a core's L2 cache between the transforms and the GEMMs.
const BLOCK_FLOATS: usize = 1 << 17;
/// Fewest and most tiles per block (its GEMMs' `m`).
const BLOCK_TILES: [usize; 2] = [64, 512];
/// Fewest input channels (the GEMMs' `k`) and output channels (their `n`) for which Winograd is
/// faster than the direct kernel on this project's machine (at 160x128, one thread: 1.3–1.5x at
/// 32–96 input channels, 0.9–1.1x at 16, 0.75x at 8). Narrower layers (DRENet's first two,
/// the gate's 32→4, the depth logit) stay on the direct kernel.
pub const MIN_CHANNELS: [usize; 2] = [32, 16];
/// Positions of the transformed 4x4 tile.
const XI: usize = 16;

/// The environment variable that switches Winograd off: `AWMVS_WINOGRAD=0` runs every 3x3
/// convolution on the direct kernel (for before/after comparisons with one binary).
pub const WINOGRAD_ENV: &str = "AWMVS_WINOGRAD";

/// Whether Winograd is in use (`AWMVS_WINOGRAD` is not `0`). Read once per process.
pub fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var(WINOGRAD_ENV).map_or(true, |v| v != "0"))
}

/// Whether [`forward`] handles the geometry: a supported 3x3 undilated convolution (any
/// padding) with at least [`MIN_CHANNELS`] input and output channels. Dilated layers stay on
/// the direct kernel: run as one Winograd convolution per residue class of the pixels, they
/// were no faster (0.9–1.0x measured).
pub fn applies(g: &Conv2dGeometry) -> bool {
    g.kh == 3
        && g.kw == 3
        && g.dilation == [1, 1]
        && g.c_in >= MIN_CHANNELS[0]
        && g.c_out >= MIN_CHANNELS[1]
        && g.supported()
}

/// `U = G g Gᵀ` for every (output, input) channel pair, stored `u[(ξ·C_out + co)·C_in + ci]`.
///
/// # Shapes
/// `weight [C_out, C_in, 3, 3]` → `[16, C_out, C_in]`
fn transform_weights(c_out: usize, c_in: usize, weight: &[f32]) -> Vec<f32> {
    let mut u = vec![0.0f32; XI * c_out * c_in];
    for co in 0..c_out {
        for ci in 0..c_in {
            let w = &weight[(co * c_in + ci) * 9..(co * c_in + ci + 1) * 9];
            let g = |r: usize, c: usize| w[r * 3 + c] as f64;
            // t = G g: 4 rows of 3.
            let t: [[f64; 3]; 4] = [
                std::array::from_fn(|c| g(0, c)),
                std::array::from_fn(|c| 0.5 * (g(0, c) + g(1, c) + g(2, c))),
                std::array::from_fn(|c| 0.5 * (g(0, c) - g(1, c) + g(2, c))),
                std::array::from_fn(|c| g(2, c)),
            ];
            for (a, row) in t.iter().enumerate() {
                let v = [
                    row[0],
                    0.5 * (row[0] + row[1] + row[2]),
                    0.5 * (row[0] - row[1] + row[2]),
                    row[2],
                ];
                for (b, &val) in v.iter().enumerate() {
                    u[((a * 4 + b) * c_out + co) * c_in + ci] = val as f32;
                }
            }
        }
    }
    u
}

/// A block of tiles of one image: tile rows `ty0..ty1`, tile columns `tx0..tx1` (tile
/// `(ty, tx)` has the outputs `(2ty + r, 2tx + c)`, `r, c ∈ {0, 1}`).
#[derive(Debug, Clone, Copy)]
struct Block {
    n: usize,
    ty0: usize,
    ty1: usize,
    tx0: usize,
    tx1: usize,
}

impl Block {
    fn cols(&self) -> usize {
        self.tx1 - self.tx0
    }

    fn len(&self) -> usize {
        (self.ty1 - self.ty0) * self.cols()
    }
}

/// The blocks of every image: whole tile rows, about [`BLOCK_FLOATS`]` / (16·(C_in + C_out))`
/// tiles a block (within [`BLOCK_TILES`]), or equal parts of one tile row where a row alone
/// has more than the most. Depends on the geometry only.
fn blocks(g: &Conv2dGeometry) -> Vec<Block> {
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let (tiles_y, tiles_x) = (h_out.div_ceil(2), w_out.div_ceil(2));
    let mut out = Vec::new();
    if tiles_y == 0 || tiles_x == 0 {
        return out;
    }
    let target = (BLOCK_FLOATS / (XI * (g.c_in + g.c_out))).clamp(BLOCK_TILES[0], BLOCK_TILES[1]);
    let chunk_x = tiles_x.div_ceil(tiles_x.div_ceil(BLOCK_TILES[1]));
    let rows = (target / tiles_x).clamp(1, tiles_y);
    for n in 0..g.batch {
        for ty0 in (0..tiles_y).step_by(rows) {
            for tx0 in (0..tiles_x).step_by(chunk_x) {
                out.push(Block {
                    n,
                    ty0,
                    ty1: (ty0 + rows).min(tiles_y),
                    tx0,
                    tx1: (tx0 + chunk_x).min(tiles_x),
                });
            }
        }
    }
    out
}

/// Per-thread buffers: the block's transformed input `[16, C_in, T]`, its products
/// `[16, C_out, T]`, and the scratch rows of the transforms.
#[derive(Default)]
struct Scratch {
    v: Vec<f32>,
    m: Vec<f32>,
    rows: Vec<f32>,
    /// A block's gates, `[4C, rows, width]`, for [`forward_lstm`].
    gates: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}

/// The tile columns `lo..hi` of `0..l` whose even and odd input columns, `col0 + 2j` and
/// `col0 + 2j + 1`, both lie in `0..w` (`col0` is negative where the padding begins).
fn interior(col0: isize, w: usize, l: usize) -> (usize, usize) {
    let lo = if col0 >= 0 { 0 } else { (1 - col0) / 2 };
    let last = w as isize - 2 - col0;
    let hi = if last < 0 { 0 } else { last / 2 + 1 };
    let lo = (lo as usize).min(l);
    (lo, (hi as usize).clamp(lo, l))
}

/// `even[j] = src[i0 + 2j]`, `odd[j] = src[i0 + 2j + 1]` (all inside `src`).
fn deinterleave(src: &[f32], i0: usize, even: &mut [f32], odd: &mut [f32]) {
    let s = &src[i0..i0 + 2 * even.len()];
    for ((e, o), p) in even.iter_mut().zip(odd.iter_mut()).zip(s.chunks_exact(2)) {
        *e = p[0];
        *o = p[1];
    }
}

/// The 1-D transform `Bᵀ x`, elementwise over `y`'s length: `y = (x0 − x2, x1 + x2, x2 − x1,
/// x1 − x3)`. Both passes of `Bᵀ d B` are this one (inlined into each `simd_fn!` variant).
#[inline(always)]
fn bt_1d(x: [&[f32]; 4], y: [&mut [f32]; 4]) {
    let [y0, y1, y2, y3] = y;
    let n = y0.len();
    let [x0, x1, x2, x3] = x.map(|s| &s[..n]);
    let (y1, y2, y3) = (&mut y1[..n], &mut y2[..n], &mut y3[..n]);
    for i in 0..n {
        y0[i] = x0[i] - x2[i];
        y1[i] = x1[i] + x2[i];
        y2[i] = x2[i] - x1[i];
        y3[i] = x1[i] - x3[i];
    }
}

simd_fn! {
    /// The row pass of `Bᵀ d B`, elementwise over `len` columns: `u0 = d0 − d2`, `u1 = d1 + d2`,
    /// `u2 = d2 − d1`, `u3 = d1 − d3`, with `d_r = d[r·len..]` and `u_a = u[a·len..]`.
    fn rows_bt(d: &[f32], u: &mut [f32], len: usize) {
        let (d0, d1, d2, d3) = (&d[..len], &d[len..2 * len], &d[2 * len..3 * len], &d[3 * len..4 * len]);
        let (u0, rest) = u.split_at_mut(len);
        let (u1, rest) = rest.split_at_mut(len);
        let (u2, rest) = rest.split_at_mut(len);
        let u3 = &mut rest[..len];
        bt_1d([d0, d1, d2, d3], [u0, u1, u2, u3]);
    }
}

simd_fn! {
    /// The column pass of `Bᵀ d B` for `cols` tiles of one tile row: row `a` of the row pass is
    /// `u[a·2l..]`, its even columns then its odd ones (`l = cols + 1` each); tile `j` has the
    /// columns `(e[j], o[j], e[j+1], o[j+1])`. Writes `v[ξ·cols + j]`, `ξ = 4a + b`:
    /// `w0 = c0 − c2`, `w1 = c1 + c2`, `w2 = c2 − c1`, `w3 = c1 − c3`.
    fn cols_b(u: &[f32], cols: usize, v: &mut [f32]) {
        let l = cols + 1;
        for (a, out) in v.chunks_exact_mut(4 * cols).take(4).enumerate() {
            let e = &u[a * 2 * l..a * 2 * l + l];
            let o = &u[a * 2 * l + l..(a + 1) * 2 * l];
            let (v0, rest) = out.split_at_mut(cols);
            let (v1, rest) = rest.split_at_mut(cols);
            let (v2, v3) = rest.split_at_mut(cols);
            // (c0, c1, c2, c3) = (e[j], o[j], e[j+1], o[j+1])
            bt_1d([&e[..cols], &o[..cols], &e[1..=cols], &o[1..=cols]], [v0, v1, v2, v3]);
        }
    }
}

simd_fn! {
    /// `Aᵀ M A` for `t` tiles: `M_ξ = m[ξ·stride..][..t]`; writes `y[q·t + i]` for the tile's
    /// outputs `q = (0,0), (0,1), (1,0), (1,1)`.
    fn output_transform(m: &[f32], stride: usize, t: usize, y: &mut [f32]) {
        let s = |xi: usize| &m[xi * stride..xi * stride + t];
        let (m0, m1, m2, m3) = (s(0), s(1), s(2), s(3));
        let (m4, m5, m6, m7) = (s(4), s(5), s(6), s(7));
        let (m8, m9, m10, m11) = (s(8), s(9), s(10), s(11));
        let (m12, m13, m14, m15) = (s(12), s(13), s(14), s(15));
        let (y00, rest) = y.split_at_mut(t);
        let (y01, rest) = rest.split_at_mut(t);
        let (y10, rest) = rest.split_at_mut(t);
        let y11 = &mut rest[..t];
        for i in 0..t {
            // Rows: s0 = M0 + M1 + M2, s1 = M1 − M2 − M3 (row a of M is m[4a..4a + 4]).
            let s00 = m0[i] + m4[i] + m8[i];
            let s01 = m1[i] + m5[i] + m9[i];
            let s02 = m2[i] + m6[i] + m10[i];
            let s03 = m3[i] + m7[i] + m11[i];
            let s10 = m4[i] - m8[i] - m12[i];
            let s11 = m5[i] - m9[i] - m13[i];
            let s12 = m6[i] - m10[i] - m14[i];
            let s13 = m7[i] - m11[i] - m15[i];
            y00[i] = s00 + s01 + s02;
            y01[i] = s01 - s02 - s03;
            y10[i] = s10 + s11 + s12;
            y11[i] = s11 - s12 - s13;
        }
    }
}

/// The convolution `out = conv(x, weight) + bias` by Winograd F(2x2, 3x3).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, 3, 3]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or [`applies`] is false for `g`.
pub fn forward(g: &Conv2dGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let parts = [(x, g.c_in)];
    let Some(x) = ChannelParts::new(g, &parts) else {
        panic!(
            "winograd: x has {} values, not N·C_in·H·W for {g:?}",
            x.len()
        );
    };
    forward_parts(g, x, weight, bias)
}

/// [`forward`] on an input given as a concatenation of channel blocks, read in place (the
/// same values, bit for bit, as `forward` on the concatenated input).
///
/// # Shapes
/// `x`: the parts of `[N, C_in, H, W]`, `weight [C_out, C_in, 3, 3]`, `bias [C_out]` →
/// `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or [`applies`] is false for `g`.
pub fn forward_parts(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert!(applies(g), "winograd kernel: unsupported geometry {g:?}");
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    assert_eq!(weight.len(), g.c_out * g.c_in * 9, "winograd: weight");
    if let Some(b) = bias {
        assert_eq!(b.len(), g.c_out, "winograd: bias");
    }
    let len = g.batch * g.c_out * h_out * w_out;
    // Not zeroed: the blocks write every element once (each output pixel lies in exactly one
    // tile; the tests compare every element with the direct kernel).
    let mut out: Vec<f32> = Vec::with_capacity(len);
    run(
        g,
        x,
        weight,
        bias,
        BlockOut::Store(SharedMut(out.as_mut_ptr())),
    );
    // SAFETY: every one of the `len` elements was written above (see the comment there).
    unsafe { out.set_len(len) };
    out
}

/// A ConvLSTM cell's step with its gates' convolution by Winograd and the gate arithmetic
/// applied block by block, so that the gates `[N, 4C, H, W]` are never written out: each
/// block's gates stay in the thread's buffer, and only `c'` and `h'` reach memory (at
/// 1600x1200 the first cell's gates are a 491 MB block a slice). The same values, bit for
/// bit, as [`forward_parts`] followed by `lstm_gates::cell_state` and `lstm_gates::hidden`.
///
/// # Shapes
/// `x`: the parts of `[N, C_in, H, W]` (the cell's input and `h`), `weight [4C, C_in, 3, 3]`,
/// `bias [4C]`, `c [N, C, H_out, W_out]` → `(c', h')`, both `[N, C, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, `C_out` is not a multiple of 4, or [`applies`]
/// is false for `g`.
pub fn forward_lstm(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
    c: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let len = lstm_state_len(g);
    assert_eq!(c.len(), len, "winograd lstm: c");
    // Not zeroed: every pixel of every state plane is written once, by the block holding it.
    let mut c_next = Vec::<f32>::with_capacity(len);
    let h_next = run_lstm(g, x, weight, bias, Some(c), SharedMut(c_next.as_mut_ptr()));
    // SAFETY: every one of the `len` elements was written by `run_lstm`.
    unsafe { c_next.set_len(len) };
    (c_next, h_next)
}

/// [`forward_lstm`] with `c'` written over `c` (each pixel's `c` is read only by the block that
/// writes its `c'`, just before): no fresh state block a step. The same values, bit for bit.
/// Returns `h'`.
///
/// # Shapes
/// As [`forward_lstm`]; `c [N, C, H_out, W_out]` becomes `c'`.
///
/// # Panics
/// As [`forward_lstm`].
pub fn forward_lstm_in_place(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
    c: &mut [f32],
) -> Vec<f32> {
    assert_eq!(c.len(), lstm_state_len(g), "winograd lstm: c");
    run_lstm(g, x, weight, bias, None, SharedMut(c.as_mut_ptr()))
}

/// The length of a ConvLSTM state of `g`'s gates (`C_out = 4C`).
fn lstm_state_len(g: &Conv2dGeometry) -> usize {
    assert!(applies(g), "winograd kernel: unsupported geometry {g:?}");
    assert_eq!(
        g.c_out % 4,
        0,
        "winograd lstm: C_out = {} is not 4·C",
        g.c_out
    );
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    g.batch * (g.c_out / 4) * h_out * w_out
}

/// The blocks of a ConvLSTM step: `c'` from `c_prev` (or, with `None`, from what `c_next`
/// holds, in place) into `c_next`, and `h'`, returned. `c_next` must point at
/// [`lstm_state_len`] floats that no one else reads or writes meanwhile.
fn run_lstm(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
    c_prev: Option<&[f32]>,
    c_next: SharedMut,
) -> Vec<f32> {
    let len = lstm_state_len(g);
    let mut h_next = Vec::<f32>::with_capacity(len);
    let out = BlockOut::Lstm {
        c_prev,
        c_next,
        h_next: SharedMut(h_next.as_mut_ptr()),
    };
    run(g, x, weight, bias, out);
    // SAFETY: every one of the `len` elements was written above (each pixel by its block).
    unsafe { h_next.set_len(len) };
    h_next
}

/// Where the blocks' outputs go.
#[derive(Clone, Copy)]
enum BlockOut<'a> {
    /// The NCHW output `[N, C_out, H_out, W_out]`.
    Store(SharedMut),
    /// The thread's gate buffer, then the ConvLSTM update from `c_prev` (or, `None`, from
    /// `c_next` itself, in place) into `c_next` and `h_next` (all `[N, C_out / 4, H_out, W_out]`).
    Lstm {
        c_prev: Option<&'a [f32]>,
        c_next: SharedMut,
        h_next: SharedMut,
    },
}

/// The weights' transform, then every block in parallel.
fn run(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
    out: BlockOut<'_>,
) {
    let u = transform_weights(g.c_out, g.c_in, weight);
    blocks(g).into_par_iter().for_each(|b| {
        SCRATCH.with(|s| run_block(g, &x, &u, bias, b, &mut s.borrow_mut(), out));
    });
}

/// One block: the input transform of its tiles, the 16 GEMMs, the output transform.
fn run_block(
    g: &Conv2dGeometry,
    x: &ChannelParts<'_>,
    u: &[f32],
    bias: Option<&[f32]>,
    b: Block,
    s: &mut Scratch,
    out: BlockOut<'_>,
) {
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let (h, w) = (g.height, g.width);
    let [ph, pw] = g.padding;
    let (t, cols) = (b.len(), b.cols());
    let l = cols + 1;
    grow(&mut s.v, XI * g.c_in * t);
    grow(&mut s.m, XI * g.c_out * t);
    grow(&mut s.rows, 16 * l + XI * cols + 4 * t);
    let (d, rest) = s.rows.split_at_mut(8 * l);
    let (ur, rest) = rest.split_at_mut(8 * l);
    let (vt, rest) = rest.split_at_mut(XI * cols);
    let y4 = &mut rest[..4 * t];

    // Input transform: V[ξ, ci, i] for the block's tiles i = (ty − ty0)·cols + (tx − tx0).
    // Input column of tile column 0's even column (negative in the padding).
    let col0 = (2 * b.tx0) as isize - pw as isize;
    let (lo, hi) = interior(col0, w, l);
    for ci in 0..g.c_in {
        let plane = x.plane(b.n, ci);
        for ty in b.ty0..b.ty1 {
            for (r, row) in d.chunks_exact_mut(2 * l).enumerate() {
                // Input row 2·ty + r − p_h, split into even and odd columns from 2·tx0 − p_w.
                let iy = (2 * ty + r).wrapping_sub(ph);
                if iy >= h {
                    row.fill(0.0);
                    continue;
                }
                let src = &plane[iy * w..(iy + 1) * w];
                let (even, odd) = row.split_at_mut(l);
                // Columns partly or wholly in the padding, one at a time.
                let at = |ix: isize| usize::try_from(ix).ok().and_then(|i| src.get(i));
                for j in (0..lo).chain(hi..l) {
                    let ix = col0 + 2 * j as isize;
                    even[j] = at(ix).copied().unwrap_or(0.0);
                    odd[j] = at(ix + 1).copied().unwrap_or(0.0);
                }
                deinterleave(
                    src,
                    (col0 + 2 * lo as isize) as usize,
                    &mut even[lo..hi],
                    &mut odd[lo..hi],
                );
            }
            rows_bt(d, ur, 2 * l);
            cols_b(ur, cols, vt);
            let base = ci * t + (ty - b.ty0) * cols;
            for xi in 0..XI {
                let off = xi * g.c_in * t + base;
                s.v[off..off + cols].copy_from_slice(&vt[xi * cols..(xi + 1) * cols]);
            }
        }
    }

    // M_ξ[T, C_out] = V_ξ[T, C_in] · U_ξ[C_in, C_out], stored M[ξ, co, i].
    for xi in 0..XI {
        // SAFETY: dst(i, co) = m[(ξ·C_out + co)·T + i], lhs(i, ci) = v[(ξ·C_in + ci)·T + i] and
        // rhs(ci, co) = u[(ξ·C_out + co)·C_in + ci] lie inside the buffers grown above.
        unsafe {
            gemm::gemm(
                t,
                g.c_out,
                g.c_in,
                s.m.as_mut_ptr().add(xi * g.c_out * t),
                t as isize,
                1,
                false,
                s.v.as_ptr().add(xi * g.c_in * t),
                t as isize,
                1,
                u.as_ptr().add(xi * g.c_out * g.c_in),
                g.c_in as isize,
                1,
                0.0,
                1.0,
                false,
                false,
                false,
                Parallelism::None,
            );
        }
    }

    // Output transform and bias: into the NCHW output, or into the gate buffer and from it
    // through the ConvLSTM update.
    // Output rows 2·ty0 .. 2·ty0 + rows and columns 2·tx0 .. 2·tx0 + width are the block's.
    let rows = (2 * (b.ty1 - b.ty0)).min(h_out - 2 * b.ty0);
    let width = (2 * cols).min(w_out - 2 * b.tx0);
    match out {
        BlockOut::Store(dst) => {
            for co in 0..g.c_out {
                output_transform(&s.m[co * t..], g.c_out * t, t, y4);
                let bias_co = bias.map_or(0.0, |bv| bv[co]);
                let start = ((b.n * g.c_out + co) * h_out + 2 * b.ty0) * w_out + 2 * b.tx0;
                // SAFETY: the block's rows and columns of plane (n, co) lie inside `out` and
                // belong to this block alone; row r starts at `start + r·W_out`.
                unsafe {
                    write_channel(y4, t, b, rows, width, bias_co, dst.ptr().add(start), w_out)
                };
            }
        }
        BlockOut::Lstm {
            c_prev,
            c_next,
            h_next,
        } => {
            let plane = rows * width;
            grow(&mut s.gates, g.c_out * plane);
            for co in 0..g.c_out {
                output_transform(&s.m[co * t..], g.c_out * t, t, y4);
                let bias_co = bias.map_or(0.0, |bv| bv[co]);
                // SAFETY: `gates` holds `C_out` planes of `rows·width` (grown above).
                unsafe {
                    let p = s.gates.as_mut_ptr().add(co * plane);
                    write_channel(y4, t, b, rows, width, bias_co, p, width);
                }
            }
            let state = g.c_out / 4;
            for k in 0..state {
                let gate = |q: usize, r: usize| {
                    let o = ((q * state + k) * rows + r) * width;
                    &s.gates[o..o + width]
                };
                for r in 0..rows {
                    let at = ((b.n * state + k) * h_out + 2 * b.ty0 + r) * w_out + 2 * b.tx0;
                    // SAFETY: row 2·ty0 + r, columns 2·tx0 .. + width of state plane (n, k)
                    // lie inside `c_next` and `h_next` and are this block's alone (with
                    // `c_prev` `None`, no one else reads `c_next` meanwhile).
                    let (cn, hn) = unsafe {
                        (
                            std::slice::from_raw_parts_mut(c_next.ptr().add(at), width),
                            std::slice::from_raw_parts_mut(h_next.ptr().add(at), width),
                        )
                    };
                    let (gi, gf, gg) = (gate(0, r), gate(1, r), gate(3, r));
                    match c_prev {
                        Some(c_prev) => {
                            lstm_gates::cell_state_plane(cn, gi, gf, gg, &c_prev[at..at + width])
                        }
                        None => lstm_gates::cell_state_plane_in_place(cn, gi, gf, gg),
                    }
                    lstm_gates::hidden_plane(hn, gate(2, r), cn);
                }
            }
        }
    }
}

/// Writes one output channel of block `b`, bias added, from the four quadrants `y4` of its
/// `t` tiles: pixel `(2·ty0 + r, 2·tx0 + x)` goes to `dst + r·stride + x`, for the block's
/// `rows` rows and `width` columns (the parts of edge tiles outside the output are dropped).
///
/// # Safety
/// `dst + r·stride + x` must be valid for writes for every `r < rows`, `x < width`.
#[allow(clippy::too_many_arguments)]
unsafe fn write_channel(
    y4: &[f32],
    t: usize,
    b: Block,
    rows: usize,
    width: usize,
    bias_co: f32,
    dst: *mut f32,
    stride: usize,
) {
    let cols = b.cols();
    let (y00, rest) = y4.split_at(t);
    let (y01, rest) = rest.split_at(t);
    let (y10, y11) = rest.split_at(t);
    // Whole pairs, contiguous: a vectorisable interleave.
    let pairs = width / 2;
    for ty in b.ty0..b.ty1 {
        let i0 = (ty - b.ty0) * cols;
        for (r, (ya, yb)) in [(y00, y01), (y10, y11)].into_iter().enumerate() {
            let row = 2 * (ty - b.ty0) + r;
            if row >= rows {
                break;
            }
            let (ya_p, yb_p) = (&ya[i0..i0 + pairs], &yb[i0..i0 + pairs]);
            // SAFETY: columns 0..width of row `row` (the caller's promise).
            unsafe {
                let p = dst.add(row * stride);
                for j in 0..pairs {
                    p.add(2 * j).write(ya_p[j] + bias_co);
                    p.add(2 * j + 1).write(yb_p[j] + bias_co);
                }
                if 2 * pairs < width {
                    // The last tile column's single pixel (odd W_out).
                    p.add(2 * pairs).write(ya[i0 + pairs] + bias_co);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv2d;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 777, -0.5, 0.5)
    }

    fn geometry(
        batch: usize,
        c_in: usize,
        c_out: usize,
        h: usize,
        w: usize,
        p: usize,
    ) -> Conv2dGeometry {
        Conv2dGeometry {
            batch,
            c_in,
            c_out,
            height: h,
            width: w,
            kh: 3,
            kw: 3,
            dilation: [1, 1],
            padding: [p, p],
        }
    }

    #[test]
    fn matches_the_direct_kernel_on_odd_shapes() {
        // Odd and even output sizes (edge tiles half outside), paddings 0–2, batch 2, a row
        // longer than the most tiles a block takes (1203 wide: 602 tiles, two parts), several
        // rows per block, channel counts that are not multiples of the GEMM's tiles, and the
        // network's widest (96 in).
        let cases = [
            (2, 32, 16, 13, 11, 1),
            (1, 33, 17, 7, 9, 0),
            (1, 32, 20, 10, 10, 2),
            (1, 32, 16, 3, 1203, 1),
            (2, 40, 19, 33, 17, 1),
            (1, 48, 64, 24, 40, 1),
            (1, 96, 32, 9, 14, 1),
            (1, 35, 16, 2, 2, 2),
        ];
        for (i, &(batch, c_in, c_out, h, w, p)) in cases.iter().enumerate() {
            let g = geometry(batch, c_in, c_out, h, w, p);
            assert!(applies(&g), "case {i}");
            let x = values(batch * c_in * h * w, 10 + i as u32);
            let wt = values(c_out * c_in * 9, 20 + i as u32);
            let b = values(c_out, 30 + i as u32);
            let ours = forward(&g, &x, &wt, Some(&b));
            let direct = conv2d::forward_direct(&g, &x, &wt, Some(&b));
            assert_eq!(ours.len(), direct.len(), "case {i}: lengths");
            let scale = direct.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            for (j, (a, d)) in ours.iter().zip(&direct).enumerate() {
                assert!((a - d).abs() <= 1e-5 * scale, "case {i}[{j}]: {a} vs {d}");
            }
        }
    }

    #[test]
    fn parts_read_in_place_give_the_concatenation_bit_for_bit() {
        // Batch 2 (each item's channels come from every part in turn), three parts of 16, 1
        // and 16 channels (a one-channel plane between two wide ones), odd sizes, a block
        // boundary inside a tile row (1203 wide).
        for (i, &(batch, h, w)) in [(2usize, 13usize, 11usize), (1, 3, 1203)]
            .iter()
            .enumerate()
        {
            let channels = [16usize, 1, 16];
            let g = geometry(batch, channels.iter().sum(), 17, h, w, 1);
            let xs: Vec<Vec<f32>> = channels
                .iter()
                .enumerate()
                .map(|(p, &c)| values(batch * c * h * w, 40 + p as u32))
                .collect();
            // The concatenation written out by hand: item n is part 0's planes of n, then
            // part 1's, then part 2's.
            let mut cat = Vec::new();
            for n in 0..batch {
                for (x, &c) in xs.iter().zip(&channels) {
                    cat.extend_from_slice(&x[n * c * h * w..(n + 1) * c * h * w]);
                }
            }
            let slices: Vec<(&[f32], usize)> =
                xs.iter().zip(channels).map(|(x, c)| (&x[..], c)).collect();
            let parts = ChannelParts::new(&g, &slices).expect("parts");
            assert!(parts.concat(batch) == cat, "case {i}: concat");
            let wt = values(17 * g.c_in * 9, 50);
            let b = values(17, 51);
            let ours = forward_parts(&g, parts, &wt, Some(&b));
            assert!(ours == forward(&g, &cat, &wt, Some(&b)), "case {i}: values");
        }
        // Parts that do not make the input are refused.
        let g = geometry(1, 32, 16, 4, 4, 1);
        let x = values(16 * 16, 1);
        assert!(
            ChannelParts::new(&g, &[(&x, 16), (&x, 15)]).is_none(),
            "31 channels"
        );
        assert!(
            ChannelParts::new(&g, &[(&x, 16), (&x[1..], 16)]).is_none(),
            "short part"
        );
    }

    #[test]
    fn the_lstm_epilogue_gives_the_gate_kernels_values_bit_for_bit() {
        use crate::kernels::lstm_gates::{self, GateGeometry};
        // Batch 2 with padding 1, and padding 0 (the state is 2 smaller than the input each
        // way); odd output sizes (edge tiles half outside); a 1203-wide row (two blocks in a
        // tile row); several rows per block.
        for (i, &(batch, h, w, p)) in [(2, 13, 11, 1), (1, 9, 14, 0), (1, 3, 1203, 1)]
            .iter()
            .enumerate()
        {
            let (state, channels) = (8usize, [24usize, 8]);
            let g = geometry(batch, 32, 4 * state, h, w, p);
            let (h_out, w_out) = (g.h_out().unwrap(), g.w_out().unwrap());
            let xs: Vec<Vec<f32>> = channels
                .iter()
                .enumerate()
                .map(|(k, &c)| values(batch * c * h * w, 60 + k as u32))
                .collect();
            let slices: Vec<(&[f32], usize)> =
                xs.iter().zip(channels).map(|(x, c)| (&x[..], c)).collect();
            let parts = ChannelParts::new(&g, &slices).expect("parts");
            let wt = values(4 * state * 32 * 9, 70);
            let b = values(4 * state, 71);
            let c = values(batch * state * h_out * w_out, 72);
            let (c_next, h_next) = forward_lstm(&g, parts, &wt, Some(&b), &c);
            let gates = forward_parts(&g, parts, &wt, Some(&b));
            let gg = GateGeometry {
                batch,
                channels: state,
                pixels: h_out * w_out,
            };
            let c_want = lstm_gates::cell_state(&gg, &gates, &c);
            let h_want = lstm_gates::hidden(&gg, &gates, &c_want);
            assert!(c_next == c_want, "case {i}: c'");
            assert!(h_next == h_want, "case {i}: h'");
            // `c'` written over `c`: the same bits.
            let mut c_in_place = c.clone();
            let h_in_place = forward_lstm_in_place(&g, parts, &wt, Some(&b), &mut c_in_place);
            assert!(c_in_place == c_want, "case {i}: c' in place");
            assert!(h_in_place == h_want, "case {i}: h' with c' in place");
        }
    }

    #[test]
    fn results_are_bit_identical_at_any_thread_count() {
        let g = geometry(2, 32, 17, 37, 29, 1);
        let x = values(2 * 32 * 37 * 29, 1);
        let wt = values(17 * 32 * 9, 2);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| forward(&g, &x, &wt, None))
        };
        let one = run(1);
        for threads in [2, 3] {
            assert!(run(threads) == one, "{threads} threads differ from 1");
        }
    }

    #[test]
    fn narrow_dilated_and_non_3x3_convolutions_are_left_to_the_direct_kernel() {
        assert!(applies(&geometry(1, 32, 16, 8, 8, 1)));
        assert!(!applies(&geometry(1, 16, 32, 8, 8, 1)), "16 input channels");
        assert!(!applies(&geometry(1, 32, 4, 8, 8, 1)), "4 output channels");
        let dilated = Conv2dGeometry {
            dilation: [2, 2],
            padding: [2, 2],
            ..geometry(1, 32, 32, 8, 8, 1)
        };
        assert!(!applies(&dilated), "dilation 2");
        let pointwise = Conv2dGeometry {
            kh: 1,
            kw: 1,
            padding: [0, 0],
            ..geometry(1, 32, 32, 8, 8, 1)
        };
        assert!(!applies(&pointwise), "1x1");
    }
}
