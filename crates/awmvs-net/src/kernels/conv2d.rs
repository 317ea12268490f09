//! Stride-1, ungrouped 2-D convolution on f32 NCHW slices: forward, input gradient, weight
//! gradient and bias gradient, as cache-sized GEMMs straight from NCHW.
//!
//! Every product puts the pixels on the long side (`m`, or `k` for the weight gradient), where
//! the `gemm` crate's microkernel is fastest (docs/performance.md), and runs on tiles of whole
//! output rows in parallel (rayon), so that even batch 1 uses every core:
//!
//! - **forward:** per tile, the im2col columns of its rows (`K = C_in·kh·kw` rows of `P_t`
//!   pixels, a few hundred KiB, reused per thread), then `out[P_t, C_out] = cols · Wᵀ` written
//!   straight into the NCHW output (column-major destination, no scatter). 1x1 convolutions
//!   without padding skip the copy and read the input in place. 3x3 convolutions (any
//!   dilation) with at least 8 channels each way run Winograd F(2x2, 3x3) instead
//!   ([`super::winograd`], 2.25x fewer multiplies); [`forward_direct`] is the im2col path.
//! - **input gradient:** the forward on `dy` with the weights transposed and flipped and the
//!   complementary padding `d·(k−1) − p` (exact for stride 1), so Winograd where it applies.
//! - **weight gradient:** per tile, the input and `dy` rows copied channel-last, then one GEMM
//!   per tap over the tile's pixels (`dW[:, :, ky, kx] += dytᵀ · xp` at the tap's offset), one
//!   partial sum per rayon job, added at the end in tile order.
//!
//! # Shapes
//! `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]`,
//! `out / dy [N, C_out, H_out, W_out]` with `H_out = H + 2·p_h − d_h·(kh − 1)` (likewise W).

use super::{narrow, winograd};
use gemm::Parallelism;
use rayon::prelude::*;
use std::cell::RefCell;

/// Output pixels per tile of the forward pass (rounded to whole rows).
const TILE_PX: usize = 1024;
/// Output pixels per tile of the weight gradient (its GEMM's inner dimension).
const TILE_PX_WGRAD: usize = 2048;
/// Tiles per image at least (where it has the rows), so that small images still keep several
/// threads busy.
const MIN_TILES: usize = 8;
/// Weight-gradient tiles computed in parallel before their partial sums are added, in tile
/// order (a fixed order: the result does not depend on the thread count or on scheduling).
const WGRAD_GROUP: usize = 16;

/// Geometry of one stride-1, ungrouped 2-D convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Conv2dGeometry {
    pub batch: usize,
    pub c_in: usize,
    pub c_out: usize,
    /// Input height and width.
    pub height: usize,
    pub width: usize,
    /// Kernel height and width.
    pub kh: usize,
    pub kw: usize,
    /// Dilation (rows, columns).
    pub dilation: [usize; 2],
    /// Zero padding on each side (rows, columns).
    pub padding: [usize; 2],
}

impl Conv2dGeometry {
    /// Output height; `None` when the kernel's extent exceeds the padded input.
    pub fn h_out(&self) -> Option<usize> {
        (self.height + 2 * self.padding[0]).checked_sub(self.dilation[0] * (self.kh - 1))
    }

    /// Output width; `None` when the kernel's extent exceeds the padded input.
    pub fn w_out(&self) -> Option<usize> {
        (self.width + 2 * self.padding[1]).checked_sub(self.dilation[1] * (self.kw - 1))
    }

    /// Rows of the im2col matrix: `C_in·kh·kw`.
    pub fn k(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    /// Whether these kernels handle the geometry: a non-empty output, and (for the input
    /// gradient) padding no larger than the kernel's extent.
    pub fn supported(&self) -> bool {
        self.batch > 0
            && self.c_in > 0
            && self.c_out > 0
            && self.kh > 0
            && self.kw > 0
            && self.dilation[0] > 0
            && self.dilation[1] > 0
            && self.h_out().is_some_and(|h| h > 0)
            && self.w_out().is_some_and(|w| w > 0)
            && self.padding[0] <= self.dilation[0] * (self.kh - 1)
            && self.padding[1] <= self.dilation[1] * (self.kw - 1)
    }

    fn out_hw(&self) -> (usize, usize) {
        (self.h_out().unwrap_or(0), self.w_out().unwrap_or(0))
    }

    /// The convolution whose forward pass is this one's input gradient: `dy` as input, the
    /// transposed and flipped weights, padding `d·(k−1) − p`.
    fn transposed(&self) -> Conv2dGeometry {
        let (h_out, w_out) = self.out_hw();
        Conv2dGeometry {
            batch: self.batch,
            c_in: self.c_out,
            c_out: self.c_in,
            height: h_out,
            width: w_out,
            kh: self.kh,
            kw: self.kw,
            dilation: self.dilation,
            padding: [
                self.dilation[0] * (self.kh - 1) - self.padding[0],
                self.dilation[1] * (self.kw - 1) - self.padding[1],
            ],
        }
    }

    /// Whether the input can serve as its own im2col matrix (1x1, no padding).
    pub(super) fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.padding == [0, 0]
    }
}

/// A convolution's input given as blocks of channels, read in place: either the blocks follow
/// one another along the channel axis (the concatenation `cat(parts, dim 1)`, [`Self::new`]) or
/// they are stacked along a new axis after the channels (`stack(parts, dim 2)` seen as
/// `[N, C·K, H, W]`, [`Self::interleaved`]). The network's ConvLSTM cells and DRENet's last
/// layer convolve such concatenations, and the offset head's 3x3x3 convolutions such stacks of
/// three depth slices; at 1600x1200 each would be a fresh block of 184–737 MB, written once and
/// read once.
///
/// # Shapes
/// part `p`: `[N, C_p, H, W]`, all with the same `N, H, W`; together `[N, Σ C_p, H, W]`
#[derive(Debug, Clone, Copy)]
pub struct ChannelParts<'a> {
    /// Each part's values and channel count.
    parts: &'a [(&'a [f32], usize)],
    /// Pixels of one channel plane (`H·W`).
    plane: usize,
    /// Whether channel `ci` is channel `ci / K` of part `ci % K` (`K` parts of equal channel
    /// counts), not the parts' channels one part after another.
    interleaved: bool,
}

impl<'a> ChannelParts<'a> {
    /// The parts of an input of `g`'s geometry, or `None` when their channels do not add up to
    /// `g.c_in` or a part's length is not `N·C_p·H·W`.
    pub fn new(g: &Conv2dGeometry, parts: &'a [(&'a [f32], usize)]) -> Option<Self> {
        let plane = g.height * g.width;
        let lengths_match = parts.iter().all(|&(v, c)| v.len() == g.batch * c * plane);
        let channels: usize = parts.iter().map(|&(_, c)| c).sum();
        (lengths_match && channels == g.c_in).then_some(Self {
            parts,
            plane,
            interleaved: false,
        })
    }

    /// The parts of `g`'s input `stack(parts, dim 2)` seen as `[N, C·K, H, W]` (channel
    /// `c·K + k` is channel `c` of part `k`), or `None` when the parts' channel counts differ,
    /// do not make `g.c_in` together, or do not match their lengths.
    pub fn interleaved(g: &Conv2dGeometry, parts: &'a [(&'a [f32], usize)]) -> Option<Self> {
        let equal = parts.windows(2).all(|p| p[0].1 == p[1].1);
        let parts = Self::new(g, parts).filter(|_| equal && !parts.is_empty())?;
        Some(Self {
            interleaved: true,
            ..parts
        })
    }

    /// Plane `ci` (of the concatenation or stack) of batch item `n`.
    ///
    /// # Shapes
    /// → `[H, W]`
    ///
    /// # Panics
    /// When `ci` is not below the total channel count.
    pub fn plane(&self, n: usize, ci: usize) -> &'a [f32] {
        if self.interleaved {
            let k = self.parts.len();
            let (values, channels) = self.parts[ci % k];
            assert!(
                ci / k < channels,
                "channel {ci} is past the parts' channels"
            );
            let start = (n * channels + ci / k) * self.plane;
            return &values[start..start + self.plane];
        }
        let mut c = ci;
        for &(values, channels) in self.parts {
            if c < channels {
                let start = (n * channels + c) * self.plane;
                return &values[start..start + self.plane];
            }
            c -= channels;
        }
        panic!("channel {ci} is past the parts' channels");
    }

    /// The input as one contiguous NCHW block where it already is one (a single part).
    ///
    /// # Shapes
    /// → `[N, C, H, W]`
    pub fn contiguous(&self) -> Option<&'a [f32]> {
        match self.parts {
            [(values, _)] => Some(values),
            _ => None,
        }
    }

    /// The concatenation (or stack) itself, as one contiguous NCHW block.
    ///
    /// # Shapes
    /// → `[N, Σ C_p, H, W]`
    pub fn concat(&self, batch: usize) -> Vec<f32> {
        let total: usize = self.parts.iter().map(|&(_, c)| c).sum();
        let mut out = Vec::with_capacity(batch * total * self.plane);
        for n in 0..batch {
            if self.interleaved {
                for ci in 0..total {
                    out.extend_from_slice(self.plane(n, ci));
                }
                continue;
            }
            for &(values, channels) in self.parts {
                out.extend_from_slice(
                    &values[n * channels * self.plane..(n + 1) * channels * self.plane],
                );
            }
        }
        out
    }
}

/// A tile: batch item `n`, output rows `y0..y1`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Tile {
    pub(super) n: usize,
    pub(super) y0: usize,
    pub(super) y1: usize,
}

/// Tiles of whole output rows, about `target_px` pixels each and at least [`MIN_TILES`] per
/// image where it has the rows, over every batch item. The tiling depends on the geometry only,
/// never on the thread count, so every sum is taken in the same order on any machine (training
/// is bit-for-bit reproducible).
pub(super) fn tiles(g: &Conv2dGeometry, target_px: usize) -> Vec<Tile> {
    let (h_out, w_out) = g.out_hw();
    let rows = (target_px / w_out.max(1))
        .min(h_out.div_ceil(MIN_TILES))
        .clamp(1, h_out.max(1));
    let mut out = Vec::with_capacity(g.batch * h_out.div_ceil(rows));
    for n in 0..g.batch {
        let mut y0 = 0;
        while y0 < h_out {
            let y1 = (y0 + rows).min(h_out);
            out.push(Tile { n, y0, y1 });
            y0 = y1;
        }
    }
    out
}

thread_local! {
    /// One im2col buffer per thread, grown as needed and reused by every tile.
    static COLS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// The weight gradient's channel-last input rows and `dy` rows, per thread.
    static WGRAD_BUFS: RefCell<(Vec<f32>, Vec<f32>)> =
        const { RefCell::new((Vec::new(), Vec::new())) };
}

/// Writes the im2col columns of output rows `y0..y1` of one image: row `kk = (ci·kh + ky)·kw + kx`
/// holds, for each output pixel of the tile, the input value its tap `(ky, kx)` reads (zero in
/// the padding).
///
/// # Shapes
/// `x_n [C_in, H, W]` → `cols [K, (y1 − y0)·W_out]`
fn im2col_rows(g: &Conv2dGeometry, x_n: &[f32], y0: usize, y1: usize, cols: &mut [f32]) {
    let (_, w_out) = g.out_hw();
    let pt = (y1 - y0) * w_out;
    let (h, w) = (g.height, g.width);
    let [dh, dw] = g.dilation;
    let [ph, pw] = g.padding;
    for ci in 0..g.c_in {
        let plane = &x_n[ci * h * w..(ci + 1) * h * w];
        for ky in 0..g.kh {
            for kx in 0..g.kw {
                let kk = (ci * g.kh + ky) * g.kw + kx;
                let row = &mut cols[kk * pt..(kk + 1) * pt];
                // Output columns whose input column `xo + kx·dw − pw` lies inside the image.
                let shift = kx * dw;
                let lo = pw.saturating_sub(shift).min(w_out);
                let hi = (w + pw).saturating_sub(shift).min(w_out).max(lo);
                for y in y0..y1 {
                    let dst = &mut row[(y - y0) * w_out..(y - y0 + 1) * w_out];
                    let iy = (y + ky * dh).wrapping_sub(ph);
                    if iy >= h {
                        dst.fill(0.0);
                        continue;
                    }
                    dst[..lo].fill(0.0);
                    dst[hi..].fill(0.0);
                    if hi > lo {
                        let ix0 = lo + shift - pw;
                        dst[lo..hi].copy_from_slice(&plane[iy * w + ix0..iy * w + ix0 + (hi - lo)]);
                    }
                }
            }
        }
    }
}

/// A raw pointer that may cross threads; every tile writes a disjoint set of its elements.
#[derive(Clone, Copy)]
pub(super) struct SharedMut(pub(super) *mut f32);
// SAFETY: used only to write disjoint elements from different rayon jobs (see each use).
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

impl SharedMut {
    /// The pointer (a method, so that closures capture the whole `Send` wrapper).
    pub(super) fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// One tile's GEMM of the direct convolution: `dst(p, co) += Σ_kk lhs(p, kk) · w(kk, co)` for
/// the tile's `pt` pixels `p` and every output channel `co`, with `dst(p, co) = dst[co·dst_cs
/// + p]`, `lhs(p, kk) = lhs.0[kk·lhs.1 + p·lhs.2]` (as [`with_cols`] gives it) and
/// `w(kk, co) = weight[co·K + kk]`.
///
/// # Safety
/// `dst(p, co)` must be writable and `lhs(p, kk)` readable for `p < pt`, `co < C_out`,
/// `kk < K`, and no one else may touch those `dst` elements meanwhile.
unsafe fn tile_gemm(
    g: &Conv2dGeometry,
    pt: usize,
    dst: *mut f32,
    dst_cs: usize,
    lhs: (*const f32, isize, isize),
    weight: &[f32],
) {
    let k = g.k();
    assert_eq!(weight.len(), g.c_out * k, "conv2d: weight");
    // SAFETY: the caller's promises for dst and lhs; rhs(kk, co) = weight[co·K + kk] lies
    // inside `weight` (asserted above).
    unsafe {
        gemm::gemm(
            pt,
            g.c_out,
            k,
            dst,
            dst_cs as isize,
            1,
            true,
            lhs.0,
            lhs.1,
            lhs.2,
            weight.as_ptr(),
            k as isize,
            1,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// [`forward_direct`] with its `4C` output channels taken as the four phases of a stride-2
/// transposed convolution and written to their places: output channel `q·C + c` (phase
/// `q = 2a + b`) at pixel `(y, x)` goes to channel `c`, pixel `(2y + a, 2x + b)`. Each tile's
/// GEMM (the same as [`forward_direct`]'s, so the same sums bit for bit) writes into the
/// thread's buffer, which is interleaved into the output while it is in the cache: the phases
/// are never written out whole and copied afterwards (at 1600x1200 the HU-LSTM's last
/// upsampling makes 123 MB of them a slice, and the interleaving copied as much again).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [4C, C_in, kh, kw]`, `bias [4C]` → `[N, C, 2·H_out, 2·W_out]`
///
/// # Panics
/// As [`forward_direct`], and when `C_out` is not a multiple of 4.
pub fn forward_direct_phases(
    g: &Conv2dGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    assert_eq!(
        g.c_out % 4,
        0,
        "conv2d phases: C_out = {} is not 4·C",
        g.c_out
    );
    let (h_out, w_out) = g.out_hw();
    let (c, k) = (g.c_out / 4, g.k());
    // Pixels of one output plane, and its row length.
    let (plane, row) = (4 * h_out * w_out, 2 * w_out);
    assert_eq!(x.len(), g.batch * g.c_in * g.height * g.width, "conv2d: x");
    assert_eq!(weight.len(), g.c_out * k, "conv2d: weight");
    if let Some(b) = bias {
        assert_eq!(b.len(), g.c_out, "conv2d: bias");
    }
    let len = g.batch * c * plane;
    // Not zeroed: every tile writes every pixel of its rows in every channel.
    let mut out: Vec<f32> = Vec::with_capacity(len);
    let dst = SharedMut(out.as_mut_ptr());
    tiles(g, TILE_PX).into_par_iter().for_each(|t| {
        let pt = (t.y1 - t.y0) * w_out;
        PHASES.with(|buf| {
            let mut y4 = buf.borrow_mut();
            y4.resize(g.c_out * pt, 0.0);
            // The GEMM adds to what is there: each channel's bias (or zero) first.
            for (co, p) in y4[..g.c_out * pt].chunks_exact_mut(pt).enumerate() {
                p.fill(bias.map_or(0.0, |b| b[co]));
            }
            with_cols(g, x, t, |lhs, lhs_cs, lhs_rs| {
                // SAFETY: dst(p, co) = y4[co·P_t + p] for p < P_t, co < C_out lies inside the
                // buffer (resized above); lhs is the tile's im2col matrix (`with_cols`).
                unsafe { tile_gemm(g, pt, y4.as_mut_ptr(), pt, (lhs, lhs_cs, lhs_rs), weight) };
            });
            for ch in 0..c {
                for r in 0..t.y1 - t.y0 {
                    for a in 0..2 {
                        let phase =
                            |b: usize| &y4[((2 * a + b) * c + ch) * pt + r * w_out..][..w_out];
                        let (even, odd) = (phase(0), phase(1));
                        let at = (t.n * c + ch) * plane + (2 * (t.y0 + r) + a) * row;
                        // SAFETY: row 2·(y0 + r) + a of output plane (n, ch), `2·W_out` floats
                        // inside `out`, belongs to this tile alone (its rows y0..y1).
                        let dst_row =
                            unsafe { std::slice::from_raw_parts_mut(dst.ptr().add(at), row) };
                        for ((pair, &e), &o) in dst_row.chunks_exact_mut(2).zip(even).zip(odd) {
                            pair[0] = e;
                            pair[1] = o;
                        }
                    }
                }
            }
        });
    });
    // SAFETY: every one of the `len` elements was written above (each tile its rows' pixels in
    // every channel; the tiles cover the rows).
    unsafe { out.set_len(len) };
    out
}

thread_local! {
    /// [`forward_direct_phases`]'s tile output, before it is interleaved.
    static PHASES: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with the tile's im2col matrix: the input itself for pointwise convolutions
/// (`(pointer, column stride, row stride)` of `lhs(kk, p)`), the thread's buffer otherwise.
fn with_cols<R>(
    g: &Conv2dGeometry,
    x: &[f32],
    t: Tile,
    f: impl FnOnce(*const f32, isize, isize) -> R,
) -> R {
    let (h_out, w_out) = g.out_hw();
    let x_n = &x[t.n * g.c_in * g.height * g.width..(t.n + 1) * g.c_in * g.height * g.width];
    let pt = (t.y1 - t.y0) * w_out;
    if g.is_pointwise() {
        debug_assert_eq!((h_out, w_out), (g.height, g.width));
        // lhs(p, ci) = x_n[ci·H·W + y0·W + p]
        let base = x_n[t.y0 * g.width..].as_ptr();
        return f(base, (g.height * g.width) as isize, 1);
    }
    COLS.with(|buf| {
        let mut cols = buf.borrow_mut();
        let len = g.k() * pt;
        if cols.len() < len {
            cols.resize(len, 0.0);
        }
        im2col_rows(g, x_n, t.y0, t.y1, &mut cols[..len]);
        // lhs(p, kk) = cols[kk·P_t + p]
        f(cols.as_ptr(), pt as isize, 1)
    })
}

/// The convolution `out = conv(x, weight) + bias`: by Winograd F(2x2, 3x3) where it applies
/// ([`super::winograd::applies`], unless `AWMVS_WINOGRAD=0`), by the narrow kernel for few
/// output channels ([`super::narrow::applies`], unless `AWMVS_NARROW=0`), by
/// [`forward_direct`] otherwise.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or `g` is not [`Conv2dGeometry::supported`].
pub fn forward(g: &Conv2dGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    if winograd::enabled() && winograd::applies(g) {
        return winograd::forward(g, x, weight, bias);
    }
    if narrow::enabled() && narrow::applies(g) {
        return narrow::forward(g, x, weight, bias);
    }
    forward_direct(g, x, weight, bias)
}

/// [`forward`] of an input given in parts ([`ChannelParts`]): the same kernel for the same
/// geometry, so the same numbers bit for bit. Winograd and the narrow kernel read the parts in
/// place; the im2col GEMM gets them written out as one block first.
///
/// # Shapes
/// `x`: `[N, C_in, H, W]` in parts, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` →
/// `[N, C_out, H_out, W_out]`
///
/// # Panics
/// As [`forward`].
pub fn forward_parts(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    if winograd::enabled() && winograd::applies(g) {
        return winograd::forward_parts(g, x, weight, bias);
    }
    if narrow::enabled() && narrow::applies(g) {
        return narrow::forward_parts(g, x, weight, bias);
    }
    match x.contiguous() {
        Some(values) => forward_direct(g, values, weight, bias),
        None => forward_direct(g, &x.concat(g.batch), weight, bias),
    }
}

/// The convolution `out = conv(x, weight) + bias` as im2col GEMMs (any supported geometry).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or `g` is not [`Conv2dGeometry::supported`].
pub fn forward_direct(
    g: &Conv2dGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    let (h_out, w_out) = g.out_hw();
    let hw_out = h_out * w_out;
    let k = g.k();
    assert_eq!(x.len(), g.batch * g.c_in * g.height * g.width, "conv2d: x");
    assert_eq!(weight.len(), g.c_out * k, "conv2d: weight");
    let mut out = vec![0.0f32; g.batch * g.c_out * hw_out];
    if let Some(b) = bias {
        assert_eq!(b.len(), g.c_out, "conv2d: bias");
        for (i, plane) in out.chunks_mut(hw_out).enumerate() {
            plane.fill(b[i % g.c_out]);
        }
    }
    let dst = SharedMut(out.as_mut_ptr());
    tiles(g, TILE_PX).into_par_iter().for_each(|t| {
        let pt = (t.y1 - t.y0) * w_out;
        with_cols(g, x, t, |lhs, lhs_cs, lhs_rs| {
            // SAFETY: dst(p, co) = out[(n·C_out + co)·HW_out + y0·W_out + p] for p < P_t lies
            // inside `out` and belongs to this tile alone (rows y0..y1 of image n); lhs(p, kk)
            // stays inside the tile's columns (or the input, pointwise).
            unsafe {
                let dst = dst.ptr().add(t.n * g.c_out * hw_out + t.y0 * w_out);
                tile_gemm(g, pt, dst, hw_out, (lhs, lhs_cs, lhs_rs), weight);
            }
        });
    });
    out
}

/// The gradient of the loss with respect to `x`, given `dy` (the gradient of the output): the
/// forward of `dy` with the flipped, transposed weights (by Winograd where it applies).
///
/// # Shapes
/// `weight [C_out, C_in, kh, kw]`, `dy [N, C_out, H_out, W_out]` → `[N, C_in, H, W]`
pub fn input_grad(g: &Conv2dGeometry, weight: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    let dx = forward(&g.transposed(), dy, &flipped_weights(g, weight), None);
    debug_assert_eq!(dx.len(), g.batch * g.c_in * g.height * g.width);
    dx
}

/// [`input_grad`] on the direct kernel only (for comparisons).
///
/// # Shapes
/// `weight [C_out, C_in, kh, kw]`, `dy [N, C_out, H_out, W_out]` → `[N, C_in, H, W]`
pub fn input_grad_direct(g: &Conv2dGeometry, weight: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    forward_direct(&g.transposed(), dy, &flipped_weights(g, weight), None)
}

/// Which kernel runs a pass (`awmvs bench kernels` reports it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum ConvKernel {
    /// The im2col GEMM ([`forward_direct`], [`weight_grad_im2col`]).
    Im2col,
    /// The weight gradient's GEMMs on channel-last rows ([`weight_grad_direct`] where a
    /// channel count reaches 16).
    ChannelsLast,
    /// Winograd F(2x2, 3x3) ([`super::winograd`]).
    Winograd,
    /// The direct kernel for few output channels ([`super::narrow`]).
    Narrow,
}

impl ConvKernel {
    pub fn name(self) -> &'static str {
        match self {
            ConvKernel::Im2col => "im2col",
            ConvKernel::ChannelsLast => "chlast",
            ConvKernel::Winograd => "winograd",
            ConvKernel::Narrow => "narrow",
        }
    }
}

/// The kernel of a forward pass of `g` (so of the input gradient, for `g.transposed()`).
fn forward_kernel(g: &Conv2dGeometry) -> ConvKernel {
    if winograd::enabled() && winograd::applies(g) {
        ConvKernel::Winograd
    } else if narrow::enabled() && narrow::applies(g) {
        ConvKernel::Narrow
    } else {
        ConvKernel::Im2col
    }
}

/// The kernels that run the forward pass, the input gradient and the weight gradient of `g`.
pub fn pass_kernels(g: &Conv2dGeometry) -> [ConvKernel; 3] {
    if !g.supported() {
        return [ConvKernel::Im2col; 3];
    }
    let weight_grad = if narrow::enabled() && narrow::applies_weight_grad(g) {
        ConvKernel::Narrow
    } else if uses_channels_last(g) {
        ConvKernel::ChannelsLast
    } else {
        ConvKernel::Im2col
    };
    [
        forward_kernel(g),
        forward_kernel(&g.transposed()),
        weight_grad,
    ]
}

/// The weights of the input gradient's convolution: transposed and flipped,
/// `w_t[ci, co, ky, kx] = weight[co, ci, kh−1−ky, kw−1−kx]`.
///
/// # Shapes
/// `weight [C_out, C_in, kh, kw]` → `[C_in, C_out, kh, kw]`
fn flipped_weights(g: &Conv2dGeometry, weight: &[f32]) -> Vec<f32> {
    let (kh, kw) = (g.kh, g.kw);
    let mut w_t = vec![0.0f32; weight.len()];
    for co in 0..g.c_out {
        for ci in 0..g.c_in {
            for ky in 0..kh {
                for kx in 0..kw {
                    w_t[((ci * g.c_out + co) * kh + ky) * kw + kx] =
                        weight[((co * g.c_in + ci) * kh + (kh - 1 - ky)) * kw + (kw - 1 - kx)];
                }
            }
        }
    }
    w_t
}

/// The gradient with respect to the weights: by the narrow kernel for few output channels
/// ([`super::narrow::applies_weight_grad`], unless `AWMVS_NARROW=0`), by
/// [`weight_grad_direct`] otherwise.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `dy [N, C_out, H_out, W_out]` → `[C_out, C_in, kh, kw]`
pub fn weight_grad(g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    if narrow::enabled() && narrow::applies_weight_grad(g) {
        return narrow::weight_grad(g, x, dy);
    }
    weight_grad_direct(g, x, dy)
}

/// The gradient with respect to the weights as GEMMs (any supported geometry; the reference
/// the narrow kernel's weight gradient is tested against): [`weight_grad_channels_last`] where
/// a channel count reaches 16, one microkernel vector (the DRENet, gate and ConvLSTM layers),
/// [`weight_grad_im2col`] below that.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `dy [N, C_out, H_out, W_out]` → `[C_out, C_in, kh, kw]`
pub fn weight_grad_direct(g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    if uses_channels_last(g) {
        weight_grad_channels_last(g, x, dy)
    } else {
        weight_grad_im2col(g, x, dy)
    }
}

/// Whether [`weight_grad_direct`] runs [`weight_grad_channels_last`].
fn uses_channels_last(g: &Conv2dGeometry) -> bool {
    g.c_in.max(g.c_out) >= 16
}

/// The weight gradient as one im2col GEMM per tile, `dWᵀ[K, C_out] += cols · dy_tileᵀ`: both
/// operands run along the pixels, which `gemm` takes with its dot-product kernels where the
/// channel pairs are few (under 16 channels each way; [`weight_grad_channels_last`] otherwise).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `dy [N, C_out, H_out, W_out]` → `[C_out, C_in, kh, kw]`
pub fn weight_grad_im2col(g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(g.supported(), "conv2d kernel: unsupported geometry {g:?}");
    let (h_out, w_out) = g.out_hw();
    let hw_out = h_out * w_out;
    let k = g.k();
    assert_eq!(x.len(), g.batch * g.c_in * g.height * g.width, "conv2d: x");
    assert_eq!(dy.len(), g.batch * g.c_out * hw_out, "conv2d: dy");
    ordered_tile_sum(&tiles(g, TILE_PX_WGRAD), g.c_out * k, |t| {
        let mut acc = vec![0.0f32; g.c_out * k];
        let pt = (t.y1 - t.y0) * w_out;
        with_cols(g, x, t, |lhs, lhs_cs, lhs_rs| {
            // SAFETY: dst(kk, co) = acc[co·K + kk] inside `acc` (owned by this job);
            // lhs(kk, p) is the transpose of the forward's lhs(p, kk), inside the same
            // memory; rhs(p, co) = dy[(n·C_out + co)·HW_out + y0·W_out + p] inside `dy`.
            unsafe {
                gemm::gemm(
                    k,
                    g.c_out,
                    pt,
                    acc.as_mut_ptr(),
                    k as isize,
                    1,
                    true,
                    lhs,
                    lhs_rs,
                    lhs_cs,
                    dy[t.n * g.c_out * hw_out + t.y0 * w_out..].as_ptr(),
                    hw_out as isize,
                    1,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    Parallelism::None,
                );
            }
        });
        acc
    })
}

/// The weight gradient as GEMMs on channel-last copies.
///
/// Per tile of output rows, the input rows it reads (with their zero padding) are copied once
/// channel-last, `xp[r, c, ci]` over the padded width `W_p = W + 2·p_w`, and `dy`'s rows likewise,
/// `dyt[q, co]` over the same pixel grid `q = y·W_p + x` with zeros in the columns
/// `W_out ≤ x < W_p`. Tap `(ky, kx)` then reads `xp` at the fixed offset `ky·d_h·W_p + kx·d_w`
/// from every `q`, so its weights are one GEMM over the pixels, `dW[:, :, ky, kx] += dytᵀ · xp`,
/// with both operands contiguous along the channels the microkernel runs across (the kk-major
/// im2col matrix left `gemm` a strided transpose to pack: 21–46% of the AVX-512 peak, issue
/// 12). The columns past `W_out` pair wrapped input values with zeros in `dyt` (so an infinite
/// input value there would give NaN, as it does in any column it reaches).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `dy [N, C_out, H_out, W_out]` → `[C_out, C_in, kh, kw]`
fn weight_grad_channels_last(g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let (h_out, w_out) = g.out_hw();
    let hw_out = h_out * w_out;
    let (h, w) = (g.height, g.width);
    let k = g.k();
    let taps = g.kh * g.kw;
    let [dh, dw] = g.dilation;
    let [ph, pw] = g.padding;
    let wp = w + 2 * pw;
    assert_eq!(x.len(), g.batch * g.c_in * h * w, "conv2d: x");
    assert_eq!(dy.len(), g.batch * g.c_out * hw_out, "conv2d: dy");
    // The GEMM's `m` (the microkernel's vector side, contiguous in both the operand and the
    // partial sums): a channel count of at least 16, preferably a multiple of 16 (else `gemm`
    // repacks that operand into zero-padded panels), then the one that fills the widest
    // panels better (AVX-512: 4 vectors of 16 rows), then the larger. The partials are laid
    // out `[tap][n][m]` and put in the weights' order at the end.
    let score = |m: usize| {
        let fill = m as f64 / m.next_multiple_of(64) as f64;
        (m >= 16, m.is_multiple_of(16), fill, m)
    };
    let cin_is_m = score(g.c_in) > score(g.c_out);
    let (m, n) = if cin_is_m {
        (g.c_in, g.c_out)
    } else {
        (g.c_out, g.c_in)
    };
    let per_tap = g.c_in * g.c_out;
    let sum = ordered_tile_sum(&tiles(g, TILE_PX_WGRAD), g.c_out * k, |t| {
        let mut acc = vec![0.0f32; g.c_out * k];
        let rows = t.y1 - t.y0;
        let rows_in = rows + (g.kh - 1) * dh;
        let q = (rows - 1) * wp + w_out;
        let x_n = &x[t.n * g.c_in * h * w..(t.n + 1) * g.c_in * h * w];
        let dy_n = &dy[t.n * g.c_out * hw_out..(t.n + 1) * g.c_out * hw_out];
        WGRAD_BUFS.with(|bufs| {
            let (xp, dyt) = &mut *bufs.borrow_mut();
            xp.resize(rows_in * wp * g.c_in, 0.0);
            dyt.resize(rows * wp * g.c_out, 0.0);
            for r in 0..rows_in {
                let row = &mut xp[r * wp * g.c_in..(r + 1) * wp * g.c_in];
                // Padded row `t.y0 + r` is input row `t.y0 + r − p_h`.
                let iy = (t.y0 + r).wrapping_sub(ph);
                if iy >= h {
                    row.fill(0.0);
                    continue;
                }
                row[..pw * g.c_in].fill(0.0);
                row[(pw + w) * g.c_in..].fill(0.0);
                to_channels_last(x_n, g.c_in, h * w, iy * w, w, &mut row[pw * g.c_in..]);
            }
            for r in 0..rows {
                let row = &mut dyt[r * wp * g.c_out..(r + 1) * wp * g.c_out];
                row[w_out * g.c_out..].fill(0.0);
                let start = (t.y0 + r) * w_out;
                to_channels_last(dy_n, g.c_out, hw_out, start, w_out, row);
            }
            for ky in 0..g.kh {
                for kx in 0..g.kw {
                    let tap = ky * g.kw + kx;
                    let xs = xp[(ky * dh * wp + kx * dw) * g.c_in..].as_ptr();
                    let (lhs, rhs) = if cin_is_m {
                        (xs, dyt.as_ptr())
                    } else {
                        (dyt.as_ptr(), xs)
                    };
                    // SAFETY: dst(i, j) = acc[tap·C_in·C_out + j·m + i] inside `acc` (owned
                    // by this job); lhs(i, q) = lhs[q·m + i] and rhs(q, j) = rhs[q·n + j],
                    // where dyt(q, co) = dyt[q·C_out + co] and xp(q, ci) = xs[q·C_in + ci]
                    // for q < Q: (Q − 1 + ky·d_h·W_p + kx·d_w + 1)·C_in ≤ rows_in·W_p·C_in,
                    // since W_out + (kw − 1)·d_w = W_p.
                    unsafe {
                        #[rustfmt::skip]
                        gemm::gemm(
                            m, n, q,
                            acc.as_mut_ptr().add(tap * per_tap), m as isize, 1, true,
                            lhs, m as isize, 1,
                            rhs, 1, n as isize,
                            1.0, 1.0, false, false, false, Parallelism::None,
                        );
                    }
                }
            }
        });
        acc
    });
    // [tap][n][m] → [C_out, C_in, kh, kw]
    let mut dw_out = vec![0.0f32; g.c_out * k];
    for tap in 0..taps {
        for co in 0..g.c_out {
            for ci in 0..g.c_in {
                let (i, j) = if cin_is_m { (ci, co) } else { (co, ci) };
                dw_out[(co * g.c_in + ci) * taps + tap] = sum[tap * per_tap + j * m + i];
            }
        }
    }
    dw_out
}

/// Copies `len` consecutive pixels from `start` of each of `channels` planes `plane_len`
/// apart, channel-last: `dst[p·channels + c] = src[c·plane_len + start + p]`. Where the CPU
/// has AVX2 (checked at run time), blocks of 8 channels by 8 pixels are transposed in
/// registers; the rest (and CPUs without AVX2) go through [`to_channels_last_scalar`].
///
/// # Shapes
/// `src [channels, plane_len]` → `dst [len, channels]` (its first `len·channels` values)
///
/// # Panics
/// When `src` or `dst` is too short.
pub(super) fn to_channels_last(
    src: &[f32],
    channels: usize,
    plane_len: usize,
    start: usize,
    len: usize,
    dst: &mut [f32],
) {
    if channels == 0 || len == 0 {
        return;
    }
    let dst = &mut dst[..len * channels];
    assert!(
        (channels - 1) * plane_len + start + len <= src.len(),
        "to_channels_last: src"
    );
    let (c8, p8) = transpose_blocks(src, channels, plane_len, start, len, dst);
    // What the blocks left: the last `channels − c8` channels of every pixel, and the pixels
    // from `p8` of the first `c8` channels.
    to_channels_last_scalar(
        src,
        channels,
        plane_len,
        start,
        [c8, channels],
        [0, len],
        dst,
    );
    to_channels_last_scalar(src, channels, plane_len, start, [0, c8], [p8, len], dst);
}

/// The 8x8 blocks of [`to_channels_last`] where the CPU has AVX2: returns how many channels
/// and pixels `(c8, p8)` they covered (`(0, 0)` without AVX2).
fn transpose_blocks(
    src: &[f32],
    channels: usize,
    plane_len: usize,
    start: usize,
    len: usize,
    dst: &mut [f32],
) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if channels >= 8 && len >= 8 && std::arch::is_x86_feature_detected!("avx2") {
        let (c8, p8) = (channels / 8 * 8, len / 8 * 8);
        // SAFETY: the CPU has AVX2 (just checked); the reads stay inside `src` (the caller's
        // assert: channel `c < c8 ≤ channels`, pixel `p < p8 ≤ len`) and the writes inside
        // `dst` (`len·channels` values).
        unsafe { transpose_blocks_avx2(src, channels, plane_len, start, c8, p8, dst) };
        return (c8, p8);
    }
    let _ = (src, channels, plane_len, start, len, dst);
    (0, 0)
}

/// [`to_channels_last`] for channels `cs[0]..cs[1]` and pixels `ps[0]..ps[1]`, in blocks of 16
/// pixels (one cache line of each plane, the block's output within L1).
fn to_channels_last_scalar(
    src: &[f32],
    channels: usize,
    plane_len: usize,
    start: usize,
    cs: [usize; 2],
    ps: [usize; 2],
    dst: &mut [f32],
) {
    const BLOCK: usize = 16;
    for p0 in (ps[0]..ps[1]).step_by(BLOCK) {
        let p1 = (p0 + BLOCK).min(ps[1]);
        for c in cs[0]..cs[1] {
            let from = c * plane_len + start;
            for (i, &v) in src[from + p0..from + p1].iter().enumerate() {
                dst[(p0 + i) * channels + c] = v;
            }
        }
    }
}

/// The 8x8 blocks of [`to_channels_last`]: channels `0..c8`, pixels `0..p8` (multiples of 8),
/// a block of pixels at a time (so that `dst` is written row after row).
///
/// # Safety
/// The CPU must have AVX2; `src` must hold `src[c·plane_len + start + p]` for `c < c8`,
/// `p < p8`, and `dst` `p8·channels` values, with `c8 ≤ channels`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transpose_blocks_avx2(
    src: &[f32],
    channels: usize,
    plane_len: usize,
    start: usize,
    c8: usize,
    p8: usize,
    dst: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    for p0 in (0..p8).step_by(8) {
        for c0 in (0..c8).step_by(8) {
            // SAFETY (all loads and stores): inside `src` and `dst` by the caller's contract.
            unsafe {
                let r = |i: usize| _mm256_loadu_ps(s.add((c0 + i) * plane_len + start + p0));
                let (r0, r1, r2, r3) = (r(0), r(1), r(2), r(3));
                let (r4, r5, r6, r7) = (r(4), r(5), r(6), r(7));
                let t0 = _mm256_unpacklo_ps(r0, r1);
                let t1 = _mm256_unpackhi_ps(r0, r1);
                let t2 = _mm256_unpacklo_ps(r2, r3);
                let t3 = _mm256_unpackhi_ps(r2, r3);
                let t4 = _mm256_unpacklo_ps(r4, r5);
                let t5 = _mm256_unpackhi_ps(r4, r5);
                let t6 = _mm256_unpacklo_ps(r6, r7);
                let t7 = _mm256_unpackhi_ps(r6, r7);
                let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
                let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
                let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
                let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
                let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
                let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
                let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
                let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
                let out = [
                    _mm256_permute2f128_ps::<0x20>(u0, u4),
                    _mm256_permute2f128_ps::<0x20>(u1, u5),
                    _mm256_permute2f128_ps::<0x20>(u2, u6),
                    _mm256_permute2f128_ps::<0x20>(u3, u7),
                    _mm256_permute2f128_ps::<0x31>(u0, u4),
                    _mm256_permute2f128_ps::<0x31>(u1, u5),
                    _mm256_permute2f128_ps::<0x31>(u2, u6),
                    _mm256_permute2f128_ps::<0x31>(u3, u7),
                ];
                for (j, v) in out.into_iter().enumerate() {
                    _mm256_storeu_ps(d.add((p0 + j) * channels + c0), v);
                }
            }
        }
    }
}

/// `Σ_t partial(t)` over `all` (each `len` floats): computed in parallel a group of tiles at
/// a time and added in tile order, so the same sums in the same order whatever the thread
/// count (rayon's fold/reduce would group them by work stealing).
pub(super) fn ordered_tile_sum(
    all: &[Tile],
    len: usize,
    partial: impl Fn(Tile) -> Vec<f32> + Sync,
) -> Vec<f32> {
    let mut total = vec![0.0f32; len];
    for group in all.chunks(WGRAD_GROUP) {
        let partials: Vec<Vec<f32>> = group.par_iter().map(|&t| partial(t)).collect();
        for p in partials {
            total.iter_mut().zip(&p).for_each(|(a, b)| *a += b);
        }
    }
    total
}

/// The gradient with respect to the bias: `dy` summed over batch and pixels.
///
/// # Shapes
/// `dy [N, C_out, H_out, W_out]` → `[C_out]`
pub fn bias_grad(g: &Conv2dGeometry, dy: &[f32]) -> Vec<f32> {
    let (h_out, w_out) = g.out_hw();
    let hw_out = h_out * w_out;
    assert_eq!(dy.len(), g.batch * g.c_out * hw_out, "conv2d: dy");
    (0..g.c_out)
        .into_par_iter()
        .map(|co| {
            (0..g.batch)
                .map(|n| {
                    plane_sum(&dy[(n * g.c_out + co) * hw_out..(n * g.c_out + co + 1) * hw_out])
                })
                .sum::<f64>() as f32
        })
        .collect()
}

simd_fn! {
    /// `Σ plane` in f64 (so that the order hardly matters), as eight interleaved partial sums
    /// added at the end: a fixed order, vectorised.
    fn plane_sum(plane: &[f32]) -> f64 {
        let mut acc = [0.0f64; 8];
        let chunks = plane.chunks_exact(8);
        let rest = chunks.remainder();
        for c in chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += v as f64;
            }
        }
        acc.iter().sum::<f64>() + rest.iter().map(|&v| v as f64).sum::<f64>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct (seven-loop) convolution, the definition.
    fn reference(g: &Conv2dGeometry, x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
        let (ho, wo) = g.out_hw();
        let mut out = vec![0.0f64; g.batch * g.c_out * ho * wo];
        for n in 0..g.batch {
            for co in 0..g.c_out {
                for y in 0..ho {
                    for xo in 0..wo {
                        let mut s = b[co] as f64;
                        for ci in 0..g.c_in {
                            for ky in 0..g.kh {
                                for kx in 0..g.kw {
                                    let iy =
                                        (y + ky * g.dilation[0]) as isize - g.padding[0] as isize;
                                    let ix =
                                        (xo + kx * g.dilation[1]) as isize - g.padding[1] as isize;
                                    if iy < 0
                                        || ix < 0
                                        || iy >= g.height as isize
                                        || ix >= g.width as isize
                                    {
                                        continue;
                                    }
                                    let xv = x[((n * g.c_in + ci) * g.height + iy as usize)
                                        * g.width
                                        + ix as usize];
                                    let wv = w[((co * g.c_in + ci) * g.kh + ky) * g.kw + kx];
                                    s += xv as f64 * wv as f64;
                                }
                            }
                        }
                        out[((n * g.c_out + co) * ho + y) * wo + xo] = s;
                    }
                }
            }
        }
        out.into_iter().map(|v| v as f32).collect()
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 12345, -0.5, 0.5)
    }

    fn close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-4 * scale, "{what}[{i}]: {x} vs {y}");
        }
    }

    #[test]
    fn phases_written_in_place_are_the_interleaved_direct_output_bit_for_bit() {
        // The deconv's 2x2 over its padded input (16 → 4·16), a pointwise layer (its input is
        // its own im2col matrix) and a padded 3x3; batch 2, odd sizes; biases per phase.
        for (i, &(c_in, c, k, p, h, w)) in [
            (16, 16, 2, 0, 8, 20),
            (3, 2, 1, 0, 5, 6),
            (5, 1, 3, 1, 7, 9),
        ]
        .iter()
        .enumerate()
        {
            let g = Conv2dGeometry {
                batch: 2,
                c_in,
                c_out: 4 * c,
                height: h,
                width: w,
                kh: k,
                kw: k,
                dilation: [1, 1],
                padding: [p, p],
            };
            let x = values(g.batch * c_in * h * w, 30 + i as u32);
            let wt = values(g.c_out * g.k(), 40 + i as u32);
            let b = values(g.c_out, 50 + i as u32);
            let ours = forward_direct_phases(&g, &x, &wt, Some(&b));
            let y4 = forward_direct(&g, &x, &wt, Some(&b));
            let (ho, wo) = g.out_hw();
            let mut want = vec![0.0f32; y4.len()];
            for n in 0..g.batch {
                for q in 0..4 {
                    for ch in 0..c {
                        for y in 0..ho {
                            for xo in 0..wo {
                                let from = (((n * 4 + q) * c + ch) * ho + y) * wo + xo;
                                let (yy, xx) = (2 * y + q / 2, 2 * xo + q % 2);
                                want[((n * c + ch) * 2 * ho + yy) * 2 * wo + xx] = y4[from];
                            }
                        }
                    }
                }
            }
            assert!(
                ours == want,
                "case {i}: against the interleaved direct output"
            );
        }
    }

    /// Gradients by the definition: dx = Σ dy·w at the taps, dW = Σ dy·x.
    fn reference_grads(
        g: &Conv2dGeometry,
        x: &[f32],
        w: &[f32],
        dy: &[f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let (ho, wo) = g.out_hw();
        let mut dx = vec![0.0f64; x.len()];
        let mut dw = vec![0.0f64; w.len()];
        for n in 0..g.batch {
            for co in 0..g.c_out {
                for y in 0..ho {
                    for xo in 0..wo {
                        let d = dy[((n * g.c_out + co) * ho + y) * wo + xo] as f64;
                        for ci in 0..g.c_in {
                            for ky in 0..g.kh {
                                for kx in 0..g.kw {
                                    let iy =
                                        (y + ky * g.dilation[0]) as isize - g.padding[0] as isize;
                                    let ix =
                                        (xo + kx * g.dilation[1]) as isize - g.padding[1] as isize;
                                    if iy < 0
                                        || ix < 0
                                        || iy >= g.height as isize
                                        || ix >= g.width as isize
                                    {
                                        continue;
                                    }
                                    let xi = ((n * g.c_in + ci) * g.height + iy as usize) * g.width
                                        + ix as usize;
                                    let wi = ((co * g.c_in + ci) * g.kh + ky) * g.kw + kx;
                                    dx[xi] += d * w[wi] as f64;
                                    dw[wi] += d * x[xi] as f64;
                                }
                            }
                        }
                    }
                }
            }
        }
        (
            dx.into_iter().map(|v| v as f32).collect(),
            dw.into_iter().map(|v| v as f32).collect(),
        )
    }

    #[test]
    fn to_channels_last_matches_the_definition_on_odd_sizes() {
        // Channel counts below, at and past the 8x8 blocks, rows shorter and longer than 8.
        for (channels, plane_len, start, len) in [
            (3, 20, 2, 17),
            (8, 16, 0, 16),
            (13, 40, 5, 29),
            (37, 31, 1, 7),
            (16, 64, 7, 57),
        ] {
            let src = crate::kernels::test_values(channels * plane_len, 3, 11, -1.0, 1.0);
            let mut dst = vec![f32::NAN; len * channels + 3];
            to_channels_last(&src, channels, plane_len, start, len, &mut dst);
            for p in 0..len {
                for c in 0..channels {
                    assert_eq!(
                        dst[p * channels + c],
                        src[c * plane_len + start + p],
                        "{channels} channels, pixel {p}, channel {c}"
                    );
                }
            }
            assert!(
                dst[len * channels..].iter().all(|v| v.is_nan()),
                "wrote past the end"
            );
        }
    }

    #[test]
    fn forward_and_gradients_match_the_definition_on_odd_shapes() {
        // Odd sizes (not multiples of any tile), 1 and 3 channels, dilation 1–4, 1x1 and 3x3,
        // batch 2, and an over-padded-free asymmetric case (padding below the extent).
        let cases = [
            (2, 3, 5, 13, 11, 3, 1, 1),
            (1, 1, 4, 9, 17, 3, 2, 2),
            (1, 4, 1, 23, 7, 3, 3, 3),
            (2, 5, 3, 10, 12, 3, 4, 4),
            (1, 6, 2, 7, 9, 1, 1, 0),
            (1, 3, 7, 31, 45, 3, 1, 1),
            (1, 2, 3, 8, 8, 3, 2, 1),
            // More input than output channels (the weight gradient's GEMM then runs along
            // the input channels), dilated, odd width.
            (2, 19, 5, 11, 14, 3, 2, 2),
            (1, 17, 3, 6, 5, 1, 1, 0),
            (1, 5, 16, 9, 13, 3, 1, 1),
        ];
        for (i, &(batch, c_in, c_out, height, width, k, d, p)) in cases.iter().enumerate() {
            let g = Conv2dGeometry {
                batch,
                c_in,
                c_out,
                height,
                width,
                kh: k,
                kw: k,
                dilation: [d, d],
                padding: [p, p],
            };
            assert!(g.supported(), "case {i}");
            let x = values(batch * c_in * height * width, 1 + i as u32);
            let w = values(c_out * g.k(), 100 + i as u32);
            let b = values(c_out, 200 + i as u32);
            let out = forward(&g, &x, &w, Some(&b));
            let want = reference(&g, &x, &w, &b);
            close(&out, &want, &format!("case {i} forward"));
            // The im2col kernels too, where the dispatch chose another (narrow, Winograd).
            let direct = forward_direct(&g, &x, &w, Some(&b));
            close(&direct, &want, &format!("case {i} forward, im2col"));
            let dy = values(out.len(), 300 + i as u32);
            let (dx_ref, dw_ref) = reference_grads(&g, &x, &w, &dy);
            close(&input_grad(&g, &w, &dy), &dx_ref, &format!("case {i} dx"));
            close(
                &input_grad_direct(&g, &w, &dy),
                &dx_ref,
                &format!("case {i} dx, im2col"),
            );
            close(&weight_grad(&g, &x, &dy), &dw_ref, &format!("case {i} dW"));
            close(
                &weight_grad_direct(&g, &x, &dy),
                &dw_ref,
                &format!("case {i} dW, direct"),
            );
            close(
                &weight_grad_im2col(&g, &x, &dy),
                &dw_ref,
                &format!("case {i} dW, im2col"),
            );
            let (ho, wo) = g.out_hw();
            let db: Vec<f32> = (0..c_out)
                .map(|co| {
                    (0..batch)
                        .flat_map(|n| {
                            dy[(n * c_out + co) * ho * wo..(n * c_out + co + 1) * ho * wo].iter()
                        })
                        .sum()
                })
                .collect();
            close(&bias_grad(&g, &dy), &db, &format!("case {i} db"));
        }
    }

    #[test]
    fn results_are_bit_identical_at_any_thread_count() {
        let g = Conv2dGeometry {
            batch: 3,
            c_in: 5,
            c_out: 6,
            height: 41,
            width: 37,
            kh: 3,
            kw: 3,
            dilation: [2, 2],
            padding: [2, 2],
        };
        let x = values(3 * 5 * 41 * 37, 7);
        let w = values(6 * g.k(), 8);
        let dy = values(3 * 6 * 41 * 37, 9);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                (
                    forward(&g, &x, &w, None),
                    input_grad(&g, &w, &dy),
                    weight_grad(&g, &x, &dy),
                )
            })
        };
        let one = run(1);
        for threads in [2, 3, 5] {
            assert!(run(threads) == one, "{threads} threads differ from 1");
        }
    }

    #[test]
    fn unsupported_geometries_are_refused() {
        let g = Conv2dGeometry {
            batch: 1,
            c_in: 1,
            c_out: 1,
            height: 2,
            width: 2,
            kh: 3,
            kw: 3,
            dilation: [2, 2],
            padding: [0, 0],
        };
        assert!(!g.supported(), "kernel larger than the input");
        let over_padded = Conv2dGeometry {
            padding: [5, 5],
            height: 8,
            width: 8,
            ..g
        };
        assert!(
            !over_padded.supported(),
            "padding beyond the kernel's extent"
        );
    }
}
