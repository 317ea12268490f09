//! Direct convolution for narrow layers: the forward pass of convolutions with few output
//! channels (so also the input gradient of layers with few input channels, which is the
//! forward of the flipped weights) and the weight gradient of layers with few output channels.
//!
//! Their im2col GEMMs have 1–8 columns, too narrow for the `gemm` crate's 16x6 microkernel
//! (15–50% of the GEMM peak, docs/performance.md). Here the pixels are the vector lanes and
//! every output channel stays in registers:
//!
//! - **forward:** a strip of `8·S` output pixels of one row, `C_out · S` vector accumulators;
//!   per tap `(ci, ky, kx)`, `S` input loads and `C_out` weight broadcasts feed `C_out · S`
//!   multiply-adds.
//! - **weight gradient:** per input channel and kernel row, `kw · C_out · S` accumulators (one
//!   per weight and lane group); per strip, `C_out · S` gradient loads and `kw · S` input loads
//!   feed `kw · C_out · S` multiply-adds. Lanes are summed at the end in a fixed order. Layers
//!   with many outputs and few inputs (DRENet's 3→16) run it turned around: per output
//!   channel, one gradient load feeds `kw · C_in · S` multiply-adds with the shifted inputs.
//!
//! Each tile of output rows first copies its input rows, zero-padded on every side, so that
//! the inner loops have no borders. The tiling depends on the geometry only: results are
//! bit-identical at any thread count. On x86-64 the loops are compiled for AVX2 + FMA (AVX2
//! intrinsics, fused multiply-adds) and picked at run time; the baseline build runs the same
//! loops on arrays of eight lanes, with separate multiplies and adds.
//!
//! # Shapes
//! `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]`,
//! `out / dy [N, C_out, H_out, W_out]` (as [`super::conv2d`]).

// The hot loops index their fixed-size accumulator arrays with constant-range loops on purpose:
// fully unrolled, they stay in registers (iterators the compiler did not inline kept them in
// memory, see `weight_grad_rows`).
#![allow(clippy::needless_range_loop)]

use super::conv2d::{Conv2dGeometry, SharedMut, Tile, ordered_tile_sum, tiles};
use rayon::prelude::*;
use std::cell::RefCell;

/// Most output channels for which the forward pass runs here: the network's narrow layers have
/// at most 8; wider layers keep the im2col GEMM (not measured here above 8).
pub const MAX_C_OUT: usize = 8;
/// Most output (or, turned around, input) channels for which the weight gradient runs here:
/// its accumulators are `3 · C` vectors and must fit the registers.
pub const MAX_C_OUT_WEIGHT_GRAD: usize = 4;
/// f32 lanes of one accumulator (one AVX2 register).
const LANES: usize = 8;
/// Output pixels per tile (rounded to whole rows), forward and weight gradient.
const TILE_PX: usize = 4096;

/// The environment variable that switches this kernel off: `AWMVS_NARROW=0` runs narrow layers
/// on the im2col GEMM (for before/after comparisons with one binary).
pub const NARROW_ENV: &str = "AWMVS_NARROW";

/// Whether the narrow kernel is in use (`AWMVS_NARROW` is not `0`). Read once per process.
pub fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var(NARROW_ENV).map_or(true, |v| v != "0"))
}

/// Whether [`forward`] handles the geometry: supported, at most [`MAX_C_OUT`] outputs.
pub fn applies(g: &Conv2dGeometry) -> bool {
    g.supported() && g.c_out <= MAX_C_OUT
}

/// Whether [`weight_grad`] handles the geometry: supported, at most
/// [`MAX_C_OUT_WEIGHT_GRAD`] outputs or inputs, a kernel 3 wide. (For 1x1 layers the im2col
/// GEMM reads the input in place and is as fast: both are bound by memory there.)
pub fn applies_weight_grad(g: &Conv2dGeometry) -> bool {
    g.supported() && g.c_out.min(g.c_in) <= MAX_C_OUT_WEIGHT_GRAD && g.kw == 3
}

/// Eight f32 lanes: an AVX2 register where the CPU has AVX2 + FMA, an array otherwise. Written
/// out rather than left to the vectoriser, which kept the weight gradient's accumulators scalar.
trait Vector: Copy {
    fn splat(v: f32) -> Self;
    /// The eight values at `p`.
    ///
    /// # Safety
    /// Eight floats must be readable at `p`.
    unsafe fn load_ptr(p: *const f32) -> Self;
    /// `a·b + c` (one rounding where fused).
    fn mul_add(a: Self, b: Self, c: Self) -> Self;
    fn add(a: Self, b: Self) -> Self;
    /// Into the first eight values of `s`.
    fn store(self, s: &mut [f32]);
    fn to_array(self) -> [f32; LANES];
}

/// The baseline build's vector (separate multiply and add: `mul_add` would be a libm call).
#[derive(Clone, Copy)]
struct Lanes([f32; LANES]);

impl Vector for Lanes {
    #[inline(always)]
    fn splat(v: f32) -> Self {
        Lanes([v; LANES])
    }
    #[inline(always)]
    unsafe fn load_ptr(p: *const f32) -> Self {
        // SAFETY: eight floats are readable at `p` (the caller's contract).
        Lanes(unsafe { p.cast::<[f32; LANES]>().read_unaligned() })
    }
    #[inline(always)]
    fn mul_add(a: Self, b: Self, c: Self) -> Self {
        let mut out = c.0;
        for l in 0..LANES {
            out[l] += a.0[l] * b.0[l];
        }
        Lanes(out)
    }
    #[inline(always)]
    fn add(a: Self, b: Self) -> Self {
        let mut out = a.0;
        for l in 0..LANES {
            out[l] += b.0[l];
        }
        Lanes(out)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..LANES].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn to_array(self) -> [f32; LANES] {
        self.0
    }
}

/// An AVX2 register. Only ever used inside the functions that `dispatch_vector!` compiles for
/// AVX2 + FMA and calls after checking that the CPU has both (which makes the intrinsics
/// below sound).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx(std::arch::x86_64::__m256);

#[cfg(target_arch = "x86_64")]
impl Vector for Avx {
    #[inline(always)]
    fn splat(v: f32) -> Self {
        // SAFETY: AVX is present (see the type's comment).
        Avx(unsafe { std::arch::x86_64::_mm256_set1_ps(v) })
    }
    #[inline(always)]
    unsafe fn load_ptr(p: *const f32) -> Self {
        // SAFETY: eight floats are readable at `p` (the caller's contract); AVX is present.
        Avx(unsafe { std::arch::x86_64::_mm256_loadu_ps(p) })
    }
    #[inline(always)]
    fn mul_add(a: Self, b: Self, c: Self) -> Self {
        // SAFETY: FMA is present (see the type's comment).
        Avx(unsafe { std::arch::x86_64::_mm256_fmadd_ps(a.0, b.0, c.0) })
    }
    #[inline(always)]
    fn add(a: Self, b: Self) -> Self {
        // SAFETY: AVX is present (see the type's comment).
        Avx(unsafe { std::arch::x86_64::_mm256_add_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        let s = &mut s[..LANES];
        // SAFETY: eight floats are writable at `s` (just sliced); AVX is present.
        unsafe { std::arch::x86_64::_mm256_storeu_ps(s.as_mut_ptr(), self.0) };
    }
    #[inline(always)]
    fn to_array(self) -> [f32; LANES] {
        let mut out = [0.0f32; LANES];
        // SAFETY: `out` has room for eight floats; AVX is present.
        unsafe { std::arch::x86_64::_mm256_storeu_ps(out.as_mut_ptr(), self.0) };
        out
    }
}

/// Defines `$name(args)`, which runs `$body::<Avx>` compiled for AVX-512 or AVX2 + FMA where
/// the CPU has them (checked at run time) and `$body::<Lanes>` otherwise.
macro_rules! dispatch_vector {
    (fn $name:ident => $body:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)?) => {
        #[allow(clippy::too_many_arguments)]
        fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $body::<Avx>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $body::<Avx>($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features `avx512` is compiled for (just checked).
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU has the features `avx2` is compiled for (just checked).
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body::<Lanes>($($arg),*)
        }
    };
}

/// Per-thread buffers: the tile's padded input rows and (weight gradient) its padded `dy` rows.
#[derive(Default)]
struct Scratch {
    x: Vec<f32>,
    dy: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// The padded input rows of one tile: `rows` rows of `wp` floats per input channel.
struct Rows<'a> {
    buf: &'a [f32],
    rows: usize,
    wp: usize,
}

impl Rows<'_> {
    /// Row `r` of channel `ci`: input row `y0 + r − p_h`, column `c` = input column `c − p_w`.
    #[inline(always)]
    fn row(&self, ci: usize, r: usize) -> &[f32] {
        &self.buf[(ci * self.rows + r) * self.wp..][..self.wp]
    }
}

/// Copies the input rows that output rows `y0..y0 + rows − d_h·(kh − 1)` of image `x_n` read,
/// zero outside the image: `buf[(ci·rows + r)·wp + c] = x_n[ci, y0 + r − p_h, c − p_w]`.
///
/// # Shapes
/// `x_n [C_in, H, W]` → `buf [C_in, rows, wp]`, `wp ≥ W + p_w`
#[inline(always)]
fn pad_rows<V: Vector>(
    g: &Conv2dGeometry,
    x_n: &[f32],
    y0: usize,
    rows: usize,
    wp: usize,
    buf: &mut [f32],
) {
    let (h, w) = (g.height, g.width);
    let pw = g.padding[1];
    for ci in 0..g.c_in {
        let plane = &x_n[ci * h * w..(ci + 1) * h * w];
        for r in 0..rows {
            let dst = &mut buf[(ci * rows + r) * wp..(ci * rows + r + 1) * wp];
            let iy = (y0 + r).wrapping_sub(g.padding[0]);
            if iy >= h {
                zero_row::<V>(dst);
                continue;
            }
            // Zeros on both sides first (whole vectors, which may reach into the row's span),
            // then the input row over them.
            zero_span::<V>(dst, 0, pw);
            zero_span::<V>(dst, pw + w, wp);
            copy_row::<V>(&plane[iy * w..(iy + 1) * w], &mut dst[pw..pw + w]);
        }
    }
}

/// `dst.copy_from_slice(src)` in vector registers, inlined: rows are short (tens to hundreds
/// of floats) and many, and a `memcpy` call per row cost as much as the narrowest layers' math.
#[inline(always)]
fn copy_row<V: Vector>(src: &[f32], dst: &mut [f32]) {
    let n = src.len().min(dst.len());
    if n < LANES {
        dst[..n].copy_from_slice(&src[..n]);
        return;
    }
    // Whole vectors, the last one ending at `n` (overlapping the one before it).
    let mut i = 0;
    loop {
        let at = i.min(n - LANES);
        // SAFETY: `at + 8 ≤ n ≤ src.len()`.
        let v = unsafe { V::load_ptr(src.as_ptr().add(at)) };
        v.store(&mut dst[at..]);
        if at == n - LANES {
            break;
        }
        i += LANES;
    }
}

/// `dst.fill(0.0)` in vector registers, inlined (see [`copy_row`]).
#[inline(always)]
fn zero_row<V: Vector>(dst: &mut [f32]) {
    let n = dst.len();
    if n < LANES {
        dst.fill(0.0);
        return;
    }
    // Whole vectors, the last one ending at `n` (as in `copy_row`).
    let mut i = 0;
    loop {
        let at = i.min(n - LANES);
        V::splat(0.0).store(&mut dst[at..]);
        if at == n - LANES {
            break;
        }
        i += LANES;
    }
}

/// Zeros `dst[lo..hi]`, in whole vectors that may also cover some of `dst[hi − 8..lo]` or
/// `dst[lo..lo + 8]` (never outside `dst`): for the padding around a row written afterwards.
#[inline(always)]
fn zero_span<V: Vector>(dst: &mut [f32], lo: usize, hi: usize) {
    if lo >= hi {
        return;
    }
    if hi - lo >= LANES {
        zero_row::<V>(&mut dst[lo..hi]);
    } else if hi >= LANES {
        V::splat(0.0).store(&mut dst[hi - LANES..]);
    } else if dst.len() >= LANES {
        V::splat(0.0).store(dst);
    } else {
        dst[lo..hi].fill(0.0);
    }
}

fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}

/// The weights as `wt[((ci·kh + ky)·kw + kx)·C_out + co]`, so that a tap's `C_out` weights
/// are adjacent.
///
/// # Shapes
/// `weight [C_out, C_in, kh, kw]` → `[C_in, kh, kw, C_out]`
fn taps_major(g: &Conv2dGeometry, weight: &[f32]) -> Vec<f32> {
    let k = g.k();
    let mut wt = vec![0.0f32; weight.len()];
    for co in 0..g.c_out {
        for kk in 0..k {
            wt[kk * g.c_out + co] = weight[co * k + kk];
        }
    }
    wt
}

/// The convolution `out = conv(x, weight) + bias` for at most [`MAX_C_OUT`] output channels.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or [`applies`] is false for `g`.
pub fn forward(g: &Conv2dGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    assert!(applies(g), "narrow conv kernel: unsupported geometry {g:?}");
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    assert_eq!(
        x.len(),
        g.batch * g.c_in * g.height * g.width,
        "narrow conv: x"
    );
    assert_eq!(weight.len(), g.c_out * g.k(), "narrow conv: weight");
    let mut b = [0.0f32; MAX_C_OUT];
    if let Some(bias) = bias {
        assert_eq!(bias.len(), g.c_out, "narrow conv: bias");
        b[..g.c_out].copy_from_slice(bias);
    }
    let wt = taps_major(g, weight);
    let len = g.batch * g.c_out * h_out * w_out;
    // Not zeroed: every tile writes every pixel of its rows in every output channel (the tests
    // compare every element with the definition).
    let mut out: Vec<f32> = Vec::with_capacity(len);
    let dst = SharedMut(out.as_mut_ptr());
    tiles(g, TILE_PX).into_par_iter().for_each(|t| {
        SCRATCH.with(|s| forward_tile(g, x, &wt, &b, t, &mut s.borrow_mut().x, dst));
    });
    // SAFETY: every one of the `len` elements was written above (see the comment there).
    unsafe { out.set_len(len) };
    out
}

dispatch_vector! {
    fn forward_tile => forward_tile_body(
        g: &Conv2dGeometry,
        x: &[f32],
        wt: &[f32],
        bias: &[f32; MAX_C_OUT],
        t: Tile,
        buf: &mut Vec<f32>,
        dst: SharedMut,
    )
}

/// One tile of the forward pass: pad its input rows, then every strip of every output row.
#[inline(always)]
fn forward_tile_body<V: Vector>(
    g: &Conv2dGeometry,
    x: &[f32],
    wt: &[f32],
    bias: &[f32; MAX_C_OUT],
    t: Tile,
    buf: &mut Vec<f32>,
    dst: SharedMut,
) {
    // Strip widths by output channels: `C·S` accumulators, at most 12 of the 16 registers.
    match g.c_out {
        1 => forward_tile_c::<V, 1, 8>(g, x, wt, bias, t, buf, dst),
        2 => forward_tile_c::<V, 2, 3>(g, x, wt, bias, t, buf, dst),
        3 => forward_tile_c::<V, 3, 2>(g, x, wt, bias, t, buf, dst),
        4 => forward_tile_c::<V, 4, 2>(g, x, wt, bias, t, buf, dst),
        5 => forward_tile_c::<V, 5, 2>(g, x, wt, bias, t, buf, dst),
        6 => forward_tile_c::<V, 6, 2>(g, x, wt, bias, t, buf, dst),
        7 => forward_tile_c::<V, 7, 1>(g, x, wt, bias, t, buf, dst),
        _ => forward_tile_c::<V, 8, 1>(g, x, wt, bias, t, buf, dst),
    }
}

/// One tile with `C` output channels. Pointwise layers (1x1, no padding) read the input in
/// place, the tile's pixels as one span; others pad the tile's input rows first and run each
/// output row as a span.
#[inline(always)]
fn forward_tile_c<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    x: &[f32],
    wt: &[f32],
    bias: &[f32; MAX_C_OUT],
    t: Tile,
    buf: &mut Vec<f32>,
    dst: SharedMut,
) {
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let hw_out = h_out * w_out;
    let b: [f32; C] = std::array::from_fn(|c| bias[c]);
    let x_n = &x[t.n * g.c_in * g.height * g.width..(t.n + 1) * g.c_in * g.height * g.width];
    // SAFETY: output plane c of image n, `H_out·W_out` floats inside the output of
    // `N·C_out·H_out·W_out`; only the tile's rows y0..y1 are written, which belong to it alone.
    let mut planes: [&mut [f32]; C] = std::array::from_fn(|c| unsafe {
        std::slice::from_raw_parts_mut(dst.ptr().add((t.n * g.c_out + c) * hw_out), hw_out)
    });
    if g.is_pointwise() {
        let src = Rows {
            buf: x_n,
            rows: 1,
            wp: hw_out,
        };
        let span = [t.y0 * w_out, t.y1 * w_out];
        forward_span::<V, C, S, 1>(g, &src, wt, &b, 0, span, span[0], &mut planes);
        return;
    }
    let rows = (t.y1 - t.y0) + g.dilation[0] * (g.kh - 1);
    let wp = w_out.next_multiple_of(LANES) + g.dilation[1] * (g.kw - 1);
    grow(buf, g.c_in * rows * wp);
    pad_rows::<V>(g, x_n, t.y0, rows, wp, buf);
    let src = Rows { buf, rows, wp };
    for y in t.y0..t.y1 {
        let (r0, span, out0) = (y - t.y0, [0, w_out], y * w_out);
        if g.kw == 3 {
            forward_span::<V, C, S, 3>(g, &src, wt, &b, r0, span, out0, &mut planes);
        } else {
            forward_span::<V, C, S, 0>(g, &src, wt, &b, r0, span, out0, &mut planes);
        }
    }
}

/// Pixels `span[0]..span[1]` of row `r0` of `src` (`r0 + ky·d_h` for the kernel's rows), into
/// `planes[c][out0 + x]`: strips of `8·S` pixels, then of 8, then the rest one at a time.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_span<V: Vector, const C: usize, const S: usize, const KW: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    b: &[f32; C],
    r0: usize,
    span: [usize; 2],
    out0: usize,
    planes: &mut [&mut [f32]; C],
) {
    let [mut x0, x1] = span;
    let at = |x: usize| out0 + x - span[0];
    while x0 + S * LANES <= x1 {
        let acc = forward_strip::<V, C, S, KW>(g, src, wt, b, r0, x0);
        store_strip(&acc, planes, at(x0));
        x0 += S * LANES;
    }
    // Wide strips leave up to 8·S − 8 pixels: half-width strips first where S > 4.
    while S > 4 && x0 + 4 * LANES <= x1 {
        let acc = forward_strip::<V, C, 4, KW>(g, src, wt, b, r0, x0);
        store_strip(&acc, planes, at(x0));
        x0 += 4 * LANES;
    }
    while x0 + LANES <= x1 {
        let acc = forward_strip::<V, C, 1, KW>(g, src, wt, b, r0, x0);
        store_strip(&acc, planes, at(x0));
        x0 += LANES;
    }
    for x in x0..x1 {
        let mut sum = *b;
        for ci in 0..g.c_in {
            for ky in 0..g.kh {
                let row = src.row(ci, r0 + ky * g.dilation[0]);
                for kx in 0..g.kw {
                    let v = row[x + kx * g.dilation[1]];
                    let w = &wt[((ci * g.kh + ky) * g.kw + kx) * C..][..C];
                    for (s, &wc) in sum.iter_mut().zip(w) {
                        *s += wc * v;
                    }
                }
            }
        }
        for (plane, s) in planes.iter_mut().zip(sum) {
            plane[at(x)] = s;
        }
    }
}

/// Stores a strip's outputs: `planes[c][at + 8s..][..8] = acc[c][s]`.
#[inline(always)]
fn store_strip<V: Vector, const C: usize, const S: usize>(
    acc: &[[V; S]; C],
    planes: &mut [&mut [f32]; C],
    at: usize,
) {
    // Index loops, fully unrolled (see `add_lane_sums`).
    for c in 0..C {
        for s in 0..S {
            acc[c][s].store(&mut planes[c][at + s * LANES..]);
        }
    }
}

/// The outputs of pixels `x0..x0 + 8·S` of output row `y0 + r0` in every channel:
/// `acc[c][s][l] = bias[c] + Σ_{ci, ky, kx} w[c, ci, ky, kx] · rows[ci, r0 + ky·d_h][x0 + 8s + l + kx·d_w]`.
///
/// # Shapes
/// `wt [C_in, kh, kw, C]` → `[C, S, 8]`
#[inline(always)]
fn forward_strip<V: Vector, const C: usize, const S: usize, const KW: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    bias: &[f32; C],
    r0: usize,
    x0: usize,
) -> [[V; S]; C] {
    // `KW` is the kernel width where it is known at compile time (3), 0 where it is not.
    let kw = if KW > 0 { KW } else { g.kw };
    let dw = g.dilation[1];
    // Every load below reads 8 floats at `x0 + kx·d_w + 8s` of a row (kx < kw, s < S).
    assert!(
        x0 + (kw - 1) * dw + S * LANES <= src.wp,
        "narrow conv: strip"
    );
    // Plain loops rather than `array::from_fn` in this function and the weight gradient's: the
    // compiler left `from_fn` calls out of line in the hot loops.
    let mut acc = [[V::splat(0.0); S]; C];
    for c in 0..C {
        acc[c] = [V::splat(bias[c]); S];
    }
    // An FMA waits ~4–5 cycles for its accumulator and two issue per cycle: fewer than 8
    // independent accumulators leave the units idle. Then odd input channels go to a second
    // set, added at the end (a compile-time choice per `C`, `S`).
    let split = C * S < 8;
    let mut odd = [[V::splat(0.0); S]; C];
    let mut ci = 0;
    while ci < g.c_in {
        forward_taps::<V, C, S>(g, src, wt, kw, r0, x0, ci, &mut acc);
        if split && ci + 1 < g.c_in {
            forward_taps::<V, C, S>(g, src, wt, kw, r0, x0, ci + 1, &mut odd);
            ci += 2;
        } else {
            ci += 1;
        }
    }
    if split {
        for c in 0..C {
            for s in 0..S {
                acc[c][s] = V::add(acc[c][s], odd[c][s]);
            }
        }
    }
    acc
}

/// `acc[c][s] += Σ_{ky, kx} w[c, ci, ky, kx] · rows[ci, r0 + ky·d_h][x0 + 8s + kx·d_w ..][..8]`
/// (the taps of one input channel; bounds checked by the caller).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_taps<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    kw: usize,
    r0: usize,
    x0: usize,
    ci: usize,
    acc: &mut [[V; S]; C],
) {
    let kh = g.kh;
    let [dh, dw] = g.dilation;
    for ky in 0..kh {
        let row = src.row(ci, r0 + ky * dh).as_ptr();
        let taps = &wt[(ci * kh + ky) * kw * C..][..kw * C];
        for kx in 0..kw {
            // SAFETY: inside the row of `src.wp` floats (`forward_strip`'s assert).
            let mut xv = [V::splat(0.0); S];
            for (s, v) in xv.iter_mut().enumerate() {
                *v = unsafe { V::load_ptr(row.add(x0 + kx * dw + s * LANES)) };
            }
            for c in 0..C {
                let w = V::splat(taps[kx * C + c]);
                for s in 0..S {
                    acc[c][s] = V::mul_add(w, xv[s], acc[c][s]);
                }
            }
        }
    }
}

/// The gradient with respect to the weights, for at most [`MAX_C_OUT_WEIGHT_GRAD`] output
/// channels and kernels 1 or 3 wide.
///
/// # Shapes
/// `x [N, C_in, H, W]`, `dy [N, C_out, H_out, W_out]` → `[C_out, C_in, kh, kw]`
///
/// # Panics
/// When the slice lengths do not match `g`, or [`applies_weight_grad`] is false for `g`.
pub fn weight_grad(g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
    assert!(
        applies_weight_grad(g),
        "narrow conv kernel: unsupported geometry {g:?}"
    );
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    assert_eq!(
        x.len(),
        g.batch * g.c_in * g.height * g.width,
        "narrow conv: x"
    );
    assert_eq!(
        dy.len(),
        g.batch * g.c_out * h_out * w_out,
        "narrow conv: dy"
    );
    ordered_tile_sum(&tiles(g, TILE_PX), g.c_out * g.k(), |t| {
        let mut partial = vec![0.0f32; g.c_out * g.k()];
        SCRATCH.with(|s| weight_grad_tile(g, x, dy, t, &mut s.borrow_mut(), &mut partial));
        partial
    })
}

dispatch_vector! {
    fn weight_grad_tile => weight_grad_tile_body(
        g: &Conv2dGeometry,
        x: &[f32],
        dy: &[f32],
        t: Tile,
        scratch: &mut Scratch,
        partial: &mut [f32],
    )
}

/// One tile of the weight gradient, by output channels (or, for layers with many outputs and
/// few inputs, by input channels): strips of `8·S` pixels with `3·C·S` accumulators, at most 12
/// of the 16 registers.
#[inline(always)]
fn weight_grad_tile_body<V: Vector>(
    g: &Conv2dGeometry,
    x: &[f32],
    dy: &[f32],
    t: Tile,
    scratch: &mut Scratch,
    partial: &mut [f32],
) {
    match (g.c_out, g.c_in) {
        (1, _) => weight_grad_strips::<V, 1, 3, 4, false>(g, x, dy, t, scratch, partial),
        (2, _) => weight_grad_strips::<V, 2, 3, 2, false>(g, x, dy, t, scratch, partial),
        (3, _) => weight_grad_strips::<V, 3, 3, 1, false>(g, x, dy, t, scratch, partial),
        (4, _) => weight_grad_strips::<V, 4, 3, 1, false>(g, x, dy, t, scratch, partial),
        (_, 1) => weight_grad_strips::<V, 1, 3, 4, true>(g, x, dy, t, scratch, partial),
        (_, 2) => weight_grad_strips::<V, 2, 3, 2, true>(g, x, dy, t, scratch, partial),
        (_, 3) => weight_grad_strips::<V, 3, 3, 1, true>(g, x, dy, t, scratch, partial),
        _ => weight_grad_strips::<V, 4, 3, 1, true>(g, x, dy, t, scratch, partial),
    }
}

/// Pads the tile's input rows and its `dy` rows (zero past the row's end, so that whole strips
/// run to the padded end), then accumulates into `partial`.
#[inline(always)]
fn weight_grad_strips<
    V: Vector,
    const C: usize,
    const KW: usize,
    const S: usize,
    const BY_INPUT: bool,
>(
    g: &Conv2dGeometry,
    x: &[f32],
    dy: &[f32],
    t: Tile,
    scratch: &mut Scratch,
    partial: &mut [f32],
) {
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let wq = w_out.next_multiple_of(S * LANES);
    let rows_out = t.y1 - t.y0;
    let rows = rows_out + g.dilation[0] * (g.kh - 1);
    let wp = wq + g.dilation[1] * (KW - 1);
    grow(&mut scratch.x, g.c_in * rows * wp);
    grow(&mut scratch.dy, g.c_out * rows_out * wq);
    let x_n = &x[t.n * g.c_in * g.height * g.width..(t.n + 1) * g.c_in * g.height * g.width];
    pad_rows::<V>(g, x_n, t.y0, rows, wp, &mut scratch.x);
    for c in 0..g.c_out {
        for r in 0..rows_out {
            let from = ((t.n * g.c_out + c) * h_out + t.y0 + r) * w_out;
            let to = &mut scratch.dy[(c * rows_out + r) * wq..(c * rows_out + r + 1) * wq];
            copy_row::<V>(&dy[from..from + w_out], &mut to[..w_out]);
            zero_row::<V>(&mut to[w_out..]);
        }
    }
    let src = Rows {
        buf: &scratch.x,
        rows,
        wp,
    };
    let d = Rows {
        buf: &scratch.dy,
        rows: rows_out,
        wp: wq,
    };
    if BY_INPUT {
        weight_grad_rows_by_input::<V, C, KW, S>(g, &src, &d, partial);
    } else {
        weight_grad_rows::<V, C, KW, S>(g, &src, &d, partial);
    }
}

/// `partial[c, ci, ky, kx] += Σ_{r, x} dy[c, r, x] · rows[ci, r + ky·d_h][x + kx·d_w]` over the
/// tile's rows `r` and padded columns `x` (in strips of `8·S`; `dy` is zero past the row).
///
/// # Shapes
/// `src [C_in, rows, wp]`, `d [C, rows_out, wq]` → `partial [C, C_in, kh, KW]`
#[inline(always)]
fn weight_grad_rows<V: Vector, const C: usize, const KW: usize, const S: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    d: &Rows<'_>,
    partial: &mut [f32],
) {
    let [dh, dw] = g.dilation;
    let kh = g.kh;
    assert!(
        d.wp.is_multiple_of(S * LANES) && d.wp + (KW - 1) * dw <= src.wp,
        "narrow conv: rows"
    );
    for ci in 0..g.c_in {
        for ky in 0..kh {
            let mut acc = [[[V::splat(0.0); S]; C]; KW];
            for r in 0..d.rows {
                let row = src.row(ci, r + ky * dh).as_ptr();
                let mut dys = [std::ptr::null::<f32>(); C];
                for (c, p) in dys.iter_mut().enumerate() {
                    *p = d.row(c, r).as_ptr();
                }
                let mut x0 = 0;
                while x0 < d.wp {
                    for s in 0..S {
                        let i = x0 + s * LANES;
                        // SAFETY: `i + 8 ≤ d.wp` and `i + (KW − 1)·d_w + 8 ≤ src.wp` (the
                        // assert above): inside the rows.
                        let mut xv = [V::splat(0.0); KW];
                        for (kx, v) in xv.iter_mut().enumerate() {
                            *v = unsafe { V::load_ptr(row.add(i + kx * dw)) };
                        }
                        for c in 0..C {
                            // SAFETY: as above.
                            let dv = unsafe { V::load_ptr(dys[c].add(i)) };
                            for kx in 0..KW {
                                acc[kx][c][s] = V::mul_add(dv, xv[kx], acc[kx][c][s]);
                            }
                        }
                    }
                    x0 += S * LANES;
                }
            }
            add_lane_sums(&acc, partial, |c, kx| {
                ((c * g.c_in + ci) * kh + ky) * KW + kx
            });
        }
    }
}

/// `partial[index(a, kx)] += Σ_{s, lane} acc[kx][a][s][lane]`, summed in that order (so the
/// result does not depend on which caller ran).
#[inline(always)]
fn add_lane_sums<V: Vector, const A: usize, const KW: usize, const S: usize>(
    acc: &[[[V; S]; A]; KW],
    partial: &mut [f32],
    index: impl Fn(usize, usize) -> usize,
) {
    // Plain index loops (fully unrolled): an iterator that the compiler does not inline
    // would take the accumulators' address and keep them in memory.
    for kx in 0..KW {
        for a in 0..A {
            let mut sum = 0.0f32;
            for s in 0..S {
                for v in acc[kx][a][s].to_array() {
                    sum += v;
                }
            }
            partial[index(a, kx)] += sum;
        }
    }
}

/// [`weight_grad_rows`] with the roles turned: `C` counts the input channels (few), the loop
/// runs over the output channels, and one `dy` load feeds `3·C·S` multiply-adds with the
/// shifted inputs: `partial[co, ci, ky, kx] += Σ_{r, x} dy[co, r, x] · rows[ci, r + ky·d_h][x + kx·d_w]`.
///
/// # Shapes
/// `src [C, rows, wp]`, `d [C_out, rows_out, wq]` → `partial [C_out, C, kh, KW]`
#[inline(always)]
fn weight_grad_rows_by_input<V: Vector, const C: usize, const KW: usize, const S: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    d: &Rows<'_>,
    partial: &mut [f32],
) {
    let [dh, dw] = g.dilation;
    let kh = g.kh;
    assert!(
        g.c_in == C && d.wp.is_multiple_of(S * LANES) && d.wp + (KW - 1) * dw <= src.wp,
        "narrow conv: rows"
    );
    for co in 0..g.c_out {
        for ky in 0..kh {
            let mut acc = [[[V::splat(0.0); S]; C]; KW];
            for r in 0..d.rows {
                let dyr = d.row(co, r).as_ptr();
                let mut xr = [std::ptr::null::<f32>(); C];
                for (ci, p) in xr.iter_mut().enumerate() {
                    *p = src.row(ci, r + ky * dh).as_ptr();
                }
                let mut x0 = 0;
                while x0 < d.wp {
                    for s in 0..S {
                        let i = x0 + s * LANES;
                        // SAFETY: `i + 8 ≤ d.wp` and `i + (KW − 1)·d_w + 8 ≤ src.wp` (the
                        // assert above): inside the rows.
                        let dv = unsafe { V::load_ptr(dyr.add(i)) };
                        for ci in 0..C {
                            for kx in 0..KW {
                                // SAFETY: as above.
                                let xv = unsafe { V::load_ptr(xr[ci].add(i + kx * dw)) };
                                acc[kx][ci][s] = V::mul_add(dv, xv, acc[kx][ci][s]);
                            }
                        }
                    }
                    x0 += S * LANES;
                }
            }
            add_lane_sums(&acc, partial, |ci, kx| ((co * C + ci) * kh + ky) * KW + kx);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::conv2d;
    use super::*;

    fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 777, -0.5, 0.5)
    }

    fn close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-5 * scale, "{what}[{i}]: {x} vs {y}");
        }
    }

    /// Every output width from 1 to past two strips (the strip, tail and partial-tail paths),
    /// every channel count 1–8, dilations 1–3, paddings 0 to the kernel's extent, batch 2, and
    /// row counts that do and do not divide into tiles: against the im2col GEMM kernel.
    #[test]
    fn matches_the_gemm_kernel_on_every_width_and_channel_count() {
        let mut case = 0u32;
        for c_out in 1..=MAX_C_OUT {
            for (k, d, p, width, height, c_in, batch) in [
                (3, 1, 1, 1 + 5 * c_out, 7, 3, 1),
                (3, 2, 2, 40 + c_out, 19, 5, 2),
                (3, 3, 1, 70 + 3 * c_out, 11, 2, 1),
                (1, 1, 0, 9 * c_out + 1, 5, 4, 1),
                (3, 1, 0, 17, 130, 6, 1),
            ] {
                case += 1;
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
                assert!(applies(&g), "{g:?}");
                let x = values(batch * c_in * height * width, case);
                let w = values(c_out * g.k(), 100 + case);
                let b = values(c_out, 200 + case);
                let what = format!("{g:?}");
                close(
                    &forward(&g, &x, &w, Some(&b)),
                    &conv2d::forward_direct(&g, &x, &w, Some(&b)),
                    &format!("forward {what}"),
                );
                if applies_weight_grad(&g) {
                    let n_out = batch * c_out * g.h_out().unwrap() * g.w_out().unwrap();
                    let dy = values(n_out, 300 + case);
                    close(
                        &weight_grad(&g, &x, &dy),
                        &conv2d::weight_grad_direct(&g, &x, &dy),
                        &format!("weight grad {what}"),
                    );
                }
            }
        }
    }

    /// The weight gradient by input channels (many outputs, 1–4 inputs, as DRENet's 3→16).
    #[test]
    fn weight_grad_by_input_matches_the_gemm_kernel() {
        for c_in in 1..=MAX_C_OUT_WEIGHT_GRAD {
            for (d, p, width, height, batch) in [(1, 1, 37, 21, 2), (2, 1, 9, 30, 1)] {
                let g = Conv2dGeometry {
                    batch,
                    c_in,
                    c_out: 16,
                    height,
                    width,
                    kh: 3,
                    kw: 3,
                    dilation: [d, d],
                    padding: [p, p],
                };
                assert!(applies_weight_grad(&g), "{g:?}");
                let x = values(batch * c_in * height * width, c_in as u32);
                let n_out = batch * 16 * g.h_out().unwrap() * g.w_out().unwrap();
                let dy = values(n_out, 50 + c_in as u32);
                close(
                    &weight_grad(&g, &x, &dy),
                    &conv2d::weight_grad_direct(&g, &x, &dy),
                    &format!("weight grad {g:?}"),
                );
            }
        }
    }

    #[test]
    fn results_are_bit_identical_at_any_thread_count() {
        let g = Conv2dGeometry {
            batch: 2,
            c_in: 7,
            c_out: 3,
            height: 53,
            width: 45,
            kh: 3,
            kw: 3,
            dilation: [2, 2],
            padding: [2, 2],
        };
        let x = values(2 * 7 * 53 * 45, 1);
        let w = values(3 * g.k(), 2);
        let dy = values(2 * 3 * 53 * 45, 3);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| (forward(&g, &x, &w, None), weight_grad(&g, &x, &dy)))
        };
        let one = run(1);
        for threads in [2, 3] {
            assert!(run(threads) == one, "{threads} threads differ from 1");
        }
    }
}
