//! Direct convolution for narrow layers: the forward pass of convolutions with few output
//! channels (so also the input gradient of layers with few input channels, which is the
//! forward of the flipped weights; and, in groups of 8 outputs, 3x3 layers with up to 16
//! outputs on up to 3 inputs) and the weight gradient of layers with few output channels.
//!
//! Their im2col GEMMs have 1–8 columns, too narrow for the `gemm` crate's 16x6 microkernel
//! (15–50% of the GEMM peak, docs/performance.md). Here the pixels are the vector lanes and
//! every output channel stays in registers:
//!
//! - **forward:** a strip of `S` vectors of output pixels (`L` lanes each: a row's consecutive
//!   vectors, or the last vectors of several rows gathered), `C_out · S` vector accumulators;
//!   per tap `(ci, ky, kx)`, `S` input loads and `C_out` weight broadcasts feed `C_out · S`
//!   multiply-adds. With 1–2 output channels on AVX-512 a kernel row's three taps come from
//!   `S + 1` loads and lane shifts (`valignd`) instead of `3·S` loads.
//! - **weight gradient:** per input channel and kernel row, `kw · C_out · S` accumulators (one
//!   per weight and lane group); per strip, `C_out · S` gradient loads and `kw · S` input loads
//!   (or, on AVX-512 for 1–2 outputs, `S` loads and lane shifts) feed `kw · C_out · S`
//!   multiply-adds. The `S` vectors, then their lanes, are summed at the end in a fixed order.
//!   Layers with many outputs and few inputs (DRENet's 3→16) run it turned around: per output
//!   channel, one gradient load feeds `kw · C_in · S` multiply-adds with the shifted inputs.
//!
//! Each tile of output rows first copies its input rows, zero-padded on every side, so that
//! the inner loops have no borders. The tiling depends on the geometry only: results are
//! bit-identical at any thread count. On x86-64 the loops are compiled for AVX-512F (16 lanes,
//! and 32 registers: wider strips) and for AVX2 + FMA (8 lanes), intrinsics with fused
//! multiply-adds, and picked at run time ([`Path`]); the baseline build runs the same loops on
//! arrays of eight lanes, with separate multiplies and adds.
//!
//! # Shapes
//! `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]`,
//! `out / dy [N, C_out, H_out, W_out]` (as [`super::conv2d`]).

// The hot loops index their fixed-size accumulator arrays with constant-range loops on purpose:
// fully unrolled, they stay in registers (iterators the compiler did not inline kept them in
// memory, see `weight_grad_rows`).
#![allow(clippy::needless_range_loop)]

mod in_place;

use super::conv2d::{ChannelParts, Conv2dGeometry, SharedMut, Tile, ordered_tile_sum, tiles};
use rayon::prelude::*;
use std::cell::RefCell;

/// Most output channels for which the forward pass runs here: the network's narrow layers have
/// at most 8; wider layers keep the im2col GEMM (not measured here above 8).
pub const MAX_C_OUT: usize = 8;
/// Most output (or, turned around, input) channels for which the weight gradient runs here:
/// its accumulators are `3 · C` vectors and must fit the registers.
pub const MAX_C_OUT_WEIGHT_GRAD: usize = 4;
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

/// Most input channels of a 3x3 layer whose forward pass runs here in groups of
/// [`MAX_C_OUT`] output channels (DRENet's 3→16: with 27 taps an output, the im2col GEMM ran
/// at about half the peak, the grouped direct kernel at about 70%).
pub const MAX_C_IN_GROUPED: usize = 3;

/// Whether [`forward`] handles the geometry: supported, and at most [`MAX_C_OUT`] outputs, or,
/// where the CPU runs the 16-lane path, at most `2 · MAX_C_OUT` of a 3x3 kernel on at most
/// [`MAX_C_IN_GROUPED`] inputs (run in groups of [`MAX_C_OUT`]; on 8 lanes a group has too few
/// accumulators: 0.70x the im2col GEMM's speed on the Zen 5 with `AWMVS_NARROW_512=0`).
pub fn applies(g: &Conv2dGeometry) -> bool {
    let grouped = g.c_out <= 2 * MAX_C_OUT
        && g.c_in <= MAX_C_IN_GROUPED
        && g.kh == 3
        && g.kw == 3
        && Path::best().lanes() > LANES_8;
    g.supported() && (g.c_out <= MAX_C_OUT || grouped)
}

/// Output channels `c0..c0 + len` (`len ≤ MAX_C_OUT`) and their biases (`bias[..len]`): the
/// part of a forward pass one run of the kernel writes.
#[derive(Clone, Copy)]
struct Group {
    c0: usize,
    len: usize,
    bias: [f32; MAX_C_OUT],
}

/// Whether [`weight_grad`] handles the geometry: supported, at most
/// [`MAX_C_OUT_WEIGHT_GRAD`] outputs or inputs, a kernel 3 wide. (For 1x1 layers the im2col
/// GEMM reads the input in place and is as fast: both are bound by memory there.)
pub fn applies_weight_grad(g: &Conv2dGeometry) -> bool {
    g.supported() && g.c_out.min(g.c_in) <= MAX_C_OUT_WEIGHT_GRAD && g.kw == 3
}

/// A vector of f32 lanes: an AVX-512 register (16 lanes) or an AVX2 one (8) where the CPU has
/// them, an array of 8 otherwise. Written out rather than left to the vectoriser, which kept
/// the weight gradient's accumulators scalar.
trait Vector: Copy {
    /// f32 lanes of one vector.
    const LANES: usize;
    fn splat(v: f32) -> Self;
    /// The `LANES` values at `p`.
    ///
    /// # Safety
    /// `LANES` floats must be readable at `p`.
    unsafe fn load_ptr(p: *const f32) -> Self;
    /// Which lanes a masked load reads: the first `n`.
    type Mask: Copy;
    /// The mask of the first `n ≤ LANES` lanes.
    fn first_lanes(n: usize) -> Self::Mask;
    /// The lanes of `m` from `p`, zeros in the others.
    ///
    /// # Safety
    /// The lanes of `m` must be readable at `p` (the others need not be: with no lanes, `p` may
    /// point anywhere).
    unsafe fn load_masked(p: *const f32, m: Self::Mask) -> Self;
    /// A hint to bring the cache line at `p` into the cache (no access: `p` may point
    /// anywhere). Nothing where the path has no such instruction.
    #[inline(always)]
    fn prefetch(_p: *const f32) {}
    /// `a·b + c` (one rounding where fused).
    fn mul_add(a: Self, b: Self, c: Self) -> Self;
    fn add(a: Self, b: Self) -> Self;
    /// Into the first `LANES` values of `s`.
    fn store(self, s: &mut [f32]);
    /// The first `n ≤ LANES` lanes into `s[..n]`.
    fn store_first(self, s: &mut [f32], n: usize);
    /// The sum of the lanes, added in a fixed order.
    fn lane_sum(self) -> f32;
    /// Whether [`Vector::shifted`] is one register instruction (else the kernels load the
    /// shifted vectors from memory instead).
    const SHIFTS: bool = false;
    /// Lanes `K..K + LANES` of `lo` followed by `hi`: the vector one would load `K` floats
    /// further on, from two loaded ones.
    #[inline(always)]
    fn shifted<const K: usize>(lo: Self, hi: Self) -> Self {
        shifted_through_memory::<Self>(K, lo, hi)
    }
}

/// [`Vector::shifted`] by storing both vectors and loading from `K` floats on.
#[inline(always)]
fn shifted_through_memory<V: Vector>(k: usize, lo: V, hi: V) -> V {
    let mut both = [0.0f32; 2 * LANES_16];
    lo.store(&mut both);
    hi.store(&mut both[V::LANES..]);
    // SAFETY: `LANES` floats from `min(k, LANES) ≤ LANES` are inside `both` (2·LANES ≥ 2·L).
    unsafe { V::load_ptr(both[k.min(V::LANES)..].as_ptr()) }
}

/// [`Vector::load_masked`] where the mask is a lane count and the vector has no masked load:
/// the first `n` floats at `p` copied into a zeroed vector.
///
/// # Safety
/// `n` floats must be readable at `p`.
#[inline(always)]
unsafe fn load_first_copied<V: Vector>(p: *const f32, n: usize) -> V {
    let mut v = [0.0f32; LANES_16];
    let n = n.min(V::LANES);
    if n > 0 {
        // SAFETY: `n` floats are readable at `p` (the caller's contract).
        v[..n].copy_from_slice(unsafe { std::slice::from_raw_parts(p, n) });
    }
    // SAFETY: `LANES ≤ 16` floats of `v`.
    unsafe { V::load_ptr(v.as_ptr()) }
}

/// Lanes of [`Lanes`] and [`Avx`].
const LANES_8: usize = 8;

/// The baseline build's vector (separate multiply and add: `mul_add` would be a libm call).
#[derive(Clone, Copy)]
struct Lanes([f32; LANES_8]);

impl Vector for Lanes {
    const LANES: usize = LANES_8;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        Lanes([v; LANES_8])
    }
    #[inline(always)]
    unsafe fn load_ptr(p: *const f32) -> Self {
        // SAFETY: eight floats are readable at `p` (the caller's contract).
        Lanes(unsafe { p.cast::<[f32; LANES_8]>().read_unaligned() })
    }
    type Mask = usize;
    #[inline(always)]
    fn first_lanes(n: usize) -> usize {
        n.min(LANES_8)
    }
    #[inline(always)]
    unsafe fn load_masked(p: *const f32, n: usize) -> Self {
        // SAFETY: the caller's contract.
        unsafe { load_first_copied(p, n) }
    }
    #[inline(always)]
    fn mul_add(a: Self, b: Self, c: Self) -> Self {
        let mut out = c.0;
        for l in 0..LANES_8 {
            out[l] += a.0[l] * b.0[l];
        }
        Lanes(out)
    }
    #[inline(always)]
    fn add(a: Self, b: Self) -> Self {
        let mut out = a.0;
        for l in 0..LANES_8 {
            out[l] += b.0[l];
        }
        Lanes(out)
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        s[..LANES_8].copy_from_slice(&self.0);
    }
    #[inline(always)]
    fn store_first(self, s: &mut [f32], n: usize) {
        s[..n].copy_from_slice(&self.0[..n]);
    }
    #[inline(always)]
    fn lane_sum(self) -> f32 {
        self.0.iter().fold(0.0, |sum, &v| sum + v)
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
    const LANES: usize = LANES_8;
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
    type Mask = usize;
    #[inline(always)]
    fn first_lanes(n: usize) -> usize {
        n.min(LANES_8)
    }
    #[inline(always)]
    unsafe fn load_masked(p: *const f32, n: usize) -> Self {
        // SAFETY: the caller's contract.
        unsafe { load_first_copied(p, n) }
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
        let s = &mut s[..LANES_8];
        // SAFETY: eight floats are writable at `s` (just sliced); AVX is present.
        unsafe { std::arch::x86_64::_mm256_storeu_ps(s.as_mut_ptr(), self.0) };
    }
    #[inline(always)]
    fn store_first(self, s: &mut [f32], n: usize) {
        let mut out = [0.0f32; LANES_8];
        self.store(&mut out);
        s[..n].copy_from_slice(&out[..n]);
    }
    #[inline(always)]
    fn lane_sum(self) -> f32 {
        let mut out = [0.0f32; LANES_8];
        self.store(&mut out);
        out.iter().fold(0.0, |sum, &v| sum + v)
    }
}

/// Lanes of `Avx512` (x86-64), and the widest vector of any path.
const LANES_16: usize = 16;

/// An AVX-512 register. Only ever used inside the functions that `dispatch_vector!` compiles
/// for AVX-512F and calls after checking that the CPU has it (which makes the intrinsics below
/// sound).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx512(std::arch::x86_64::__m512);

#[cfg(target_arch = "x86_64")]
impl Vector for Avx512 {
    const LANES: usize = LANES_16;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        // SAFETY: AVX-512F is present (see the type's comment).
        Avx512(unsafe { std::arch::x86_64::_mm512_set1_ps(v) })
    }
    #[inline(always)]
    unsafe fn load_ptr(p: *const f32) -> Self {
        // SAFETY: sixteen floats are readable at `p` (the caller's contract); AVX-512F is
        // present.
        Avx512(unsafe { std::arch::x86_64::_mm512_loadu_ps(p) })
    }
    #[inline(always)]
    fn prefetch(p: *const f32) {
        // SAFETY: a prefetch reads nothing and never faults; SSE is part of x86-64.
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast()) };
    }
    type Mask = u16;
    #[inline(always)]
    fn first_lanes(n: usize) -> u16 {
        ((1u32 << n.min(LANES_16)) - 1) as u16
    }
    #[inline(always)]
    unsafe fn load_masked(p: *const f32, m: u16) -> Self {
        // SAFETY: the lanes of `m` are readable at `p` (the caller's contract; masked-off
        // lanes are not read and do not fault); AVX-512F is present.
        Avx512(unsafe { std::arch::x86_64::_mm512_maskz_loadu_ps(m, p) })
    }
    #[inline(always)]
    fn mul_add(a: Self, b: Self, c: Self) -> Self {
        // SAFETY: AVX-512F is present (see the type's comment).
        Avx512(unsafe { std::arch::x86_64::_mm512_fmadd_ps(a.0, b.0, c.0) })
    }
    #[inline(always)]
    fn add(a: Self, b: Self) -> Self {
        // SAFETY: AVX-512F is present (see the type's comment).
        Avx512(unsafe { std::arch::x86_64::_mm512_add_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn store(self, s: &mut [f32]) {
        let s = &mut s[..LANES_16];
        // SAFETY: sixteen floats are writable at `s` (just sliced); AVX-512F is present.
        unsafe { std::arch::x86_64::_mm512_storeu_ps(s.as_mut_ptr(), self.0) };
    }
    #[inline(always)]
    fn store_first(self, s: &mut [f32], n: usize) {
        let s = &mut s[..n.min(LANES_16)];
        let mask = ((1u32 << s.len()) - 1) as u16;
        // SAFETY: the mask writes only the first `s.len()` floats, all inside `s`; AVX-512F is
        // present.
        unsafe { std::arch::x86_64::_mm512_mask_storeu_ps(s.as_mut_ptr(), mask, self.0) };
    }
    #[inline(always)]
    fn lane_sum(self) -> f32 {
        // SAFETY: AVX-512F is present (see the type's comment). A fixed tree of adds.
        unsafe { std::arch::x86_64::_mm512_reduce_add_ps(self.0) }
    }
    const SHIFTS: bool = true;
    #[inline(always)]
    fn shifted<const K: usize>(lo: Self, hi: Self) -> Self {
        use std::arch::x86_64::{_mm512_castps_si512, _mm512_castsi512_ps};
        // `valignd`: the 32 lanes of `hi:lo` shifted down by K.
        // SAFETY: AVX-512F is present (see the type's comment).
        Avx512(unsafe {
            let (lo, hi) = (_mm512_castps_si512(lo.0), _mm512_castps_si512(hi.0));
            _mm512_castsi512_ps(match K {
                0 => lo,
                1 => std::arch::x86_64::_mm512_alignr_epi32::<1>(hi, lo),
                2 => std::arch::x86_64::_mm512_alignr_epi32::<2>(hi, lo),
                15 => std::arch::x86_64::_mm512_alignr_epi32::<15>(hi, lo),
                _ => {
                    return shifted_through_memory::<Self>(
                        K,
                        Avx512(_mm512_castsi512_ps(lo)),
                        Avx512(_mm512_castsi512_ps(hi)),
                    );
                }
            })
        })
    }
}

/// Which vector code the narrow kernel runs. A value other than [`Path::Base`] exists only
/// where the CPU has that path's features: [`Path::available`] is the only place that makes
/// one, after checking (which makes `dispatch_vector!`'s calls sound).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    /// Arrays of 8 lanes, separate multiplies and adds (any CPU).
    Base,
    /// AVX2 + FMA registers of 8 lanes.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// AVX-512F registers of 16 lanes (and 32 of them: wider strips).
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The environment variable that keeps the narrow kernel on 8 lanes where the CPU has AVX-512:
/// `AWMVS_NARROW_512=0` (for before/after comparisons with one binary).
pub const NARROW_512_ENV: &str = "AWMVS_NARROW_512";

impl Path {
    /// The paths this CPU can run, widest first ([`Path::Base`] always, last).
    pub fn available() -> Vec<Path> {
        #[allow(unused_mut)]
        let mut paths = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                paths.push(Path::Avx512);
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                paths.push(Path::Avx2);
            }
        }
        paths.push(Path::Base);
        paths
    }

    /// The path [`forward`] and [`weight_grad`] run: the widest available, without AVX-512
    /// where `AWMVS_NARROW_512=0`. Chosen once per process.
    pub fn best() -> Path {
        static BEST: std::sync::OnceLock<Path> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| {
            let no_512 = std::env::var(NARROW_512_ENV).is_ok_and(|v| v == "0");
            Path::available()
                .into_iter()
                .find(|p| !(no_512 && p.lanes() > LANES_8))
                .unwrap_or(Path::Base)
        })
    }

    /// f32 lanes of one vector on this path.
    pub fn lanes(self) -> usize {
        match self {
            Path::Base => LANES_8,
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => LANES_8,
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => LANES_16,
        }
    }

    /// A name for logs and benchmarks.
    pub fn name(self) -> &'static str {
        match self {
            Path::Base => "baseline (8-lane arrays)",
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => "AVX2 + FMA (8 lanes)",
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => "AVX-512F (16 lanes)",
        }
    }
}

/// Defines `$name(path, args)`, which runs `$body::<Avx512>` compiled for AVX-512F,
/// `$body::<Avx>` compiled for AVX2 + FMA, or `$body::<Lanes>`, by `path`.
macro_rules! dispatch_vector {
    (fn $name:ident => $body:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)?) => {
        #[allow(clippy::too_many_arguments)]
        fn $name(path: Path, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $body::<Avx512>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $body::<Avx>($($arg),*)
                }
                match path {
                    // SAFETY: a `Path::Avx512` exists only where the CPU has AVX-512F (see
                    // `Path`), which `avx512` is compiled for.
                    Path::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above, for AVX2 + FMA.
                    Path::Avx2 => return unsafe { avx2($($arg),*) },
                    Path::Base => {}
                }
            }
            let _ = path;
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

/// Copies the input rows that output rows `y0..y0 + rows − d_h·(kh − 1)` of one image read,
/// zero outside the image: `buf[(ci·rows + r)·wp + c] = x_n[ci, y0 + r − p_h, c − p_w]`, where
/// `plane(ci)` is the image's input plane `ci`.
///
/// # Shapes
/// `plane(ci) [H, W]` for `ci < C_in` → `buf [C_in, rows, wp]`, `wp ≥ W + p_w`
#[inline(always)]
fn pad_rows<'x, V: Vector>(
    g: &Conv2dGeometry,
    plane: impl Fn(usize) -> &'x [f32],
    y0: usize,
    rows: usize,
    wp: usize,
    buf: &mut [f32],
) {
    let (h, w) = (g.height, g.width);
    let pw = g.padding[1];
    for ci in 0..g.c_in {
        let plane = &plane(ci)[..h * w];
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
    if n < V::LANES {
        dst[..n].copy_from_slice(&src[..n]);
        return;
    }
    // Whole vectors, the last one ending at `n` (overlapping the one before it).
    let mut i = 0;
    loop {
        let at = i.min(n - V::LANES);
        // SAFETY: `at + 8 ≤ n ≤ src.len()`.
        let v = unsafe { V::load_ptr(src.as_ptr().add(at)) };
        v.store(&mut dst[at..]);
        if at == n - V::LANES {
            break;
        }
        i += V::LANES;
    }
}

/// `dst.fill(0.0)` in vector registers, inlined (see [`copy_row`]).
#[inline(always)]
fn zero_row<V: Vector>(dst: &mut [f32]) {
    let n = dst.len();
    if n < V::LANES {
        dst.fill(0.0);
        return;
    }
    // Whole vectors, the last one ending at `n` (as in `copy_row`).
    let mut i = 0;
    loop {
        let at = i.min(n - V::LANES);
        V::splat(0.0).store(&mut dst[at..]);
        if at == n - V::LANES {
            break;
        }
        i += V::LANES;
    }
}

/// Zeros `dst[lo..hi]`, in whole vectors that may also cover some of `dst[hi − 8..lo]` or
/// `dst[lo..lo + 8]` (never outside `dst`): for the padding around a row written afterwards.
#[inline(always)]
fn zero_span<V: Vector>(dst: &mut [f32], lo: usize, hi: usize) {
    if lo >= hi {
        return;
    }
    if hi - lo >= V::LANES {
        zero_row::<V>(&mut dst[lo..hi]);
    } else if hi >= V::LANES {
        V::splat(0.0).store(&mut dst[hi - V::LANES..]);
    } else if dst.len() >= V::LANES {
        V::splat(0.0).store(dst);
    } else {
        dst[lo..hi].fill(0.0);
    }
}

/// `len` floats of `buf` (grown as needed) from a 64-byte boundary: rows that are whole
/// vectors wide then start on one, and whole-vector loads at them do not straddle cache lines.
fn aligned(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    const ALIGN_FLOATS: usize = 16;
    if buf.len() < len + ALIGN_FLOATS {
        buf.resize(len + ALIGN_FLOATS, 0.0);
    }
    let skip = buf
        .as_ptr()
        .align_offset(4 * ALIGN_FLOATS)
        .min(ALIGN_FLOATS);
    &mut buf[skip..skip + len]
}

/// The weights of the output channels of `group` as `wt[((ci·kh + ky)·kw + kx)·len + co]`
/// (channel `c0 + co`), so that a tap's weights are adjacent.
///
/// # Shapes
/// `weight [C_out, C_in, kh, kw]` → `[C_in, kh, kw, len]`
fn taps_major(g: &Conv2dGeometry, weight: &[f32], group: Group) -> Vec<f32> {
    let k = g.k();
    let mut wt = vec![0.0f32; group.len * k];
    for co in 0..group.len {
        for kk in 0..k {
            wt[kk * group.len + co] = weight[(group.c0 + co) * k + kk];
        }
    }
    wt
}

/// The convolution `out = conv(x, weight) + bias` for at most [`MAX_C_OUT`] output channels
/// (or the grouped layers of [`applies`], in groups of [`MAX_C_OUT`]).
///
/// # Shapes
/// `x [N, C_in, H, W]`, `weight [C_out, C_in, kh, kw]`, `bias [C_out]` → `[N, C_out, H_out, W_out]`
///
/// # Panics
/// When the slice lengths do not match `g`, or [`applies`] is false for `g`.
pub fn forward(g: &Conv2dGeometry, x: &[f32], weight: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_on(Path::best(), g, x, weight, bias)
}

/// [`forward`] of an input given in parts ([`ChannelParts`]), read in place (the pointwise
/// layers, which read a contiguous input as their rows, get the parts written out first). The
/// same sums in the same order as [`forward`] of the parts written out: the same numbers, bit
/// for bit.
///
/// # Shapes
/// As [`forward`], `x` in parts.
///
/// # Panics
/// As [`forward`].
pub fn forward_parts(
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    forward_parts_on(Path::best(), g, x, weight, bias)
}

/// [`forward`] on the vector code `path`.
///
/// # Shapes
/// As [`forward`].
pub fn forward_on(
    path: Path,
    g: &Conv2dGeometry,
    x: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert_eq!(
        x.len(),
        g.batch * g.c_in * g.height * g.width,
        "narrow conv: x"
    );
    let parts = [(x, g.c_in)];
    let Some(x) = ChannelParts::new(g, &parts) else {
        unreachable!("narrow conv: one part of the input's length");
    };
    forward_parts_on(path, g, x, weight, bias)
}

/// [`forward_parts`] on the vector code `path`.
///
/// # Shapes
/// As [`forward_parts`].
fn forward_parts_on(
    path: Path,
    g: &Conv2dGeometry,
    x: ChannelParts<'_>,
    weight: &[f32],
    bias: Option<&[f32]>,
) -> Vec<f32> {
    assert!(applies(g), "narrow conv kernel: unsupported geometry {g:?}");
    if g.is_pointwise() && x.contiguous().is_none() {
        let whole = x.concat(g.batch);
        return forward_on(path, g, &whole, weight, bias);
    }
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    assert_eq!(weight.len(), g.c_out * g.k(), "narrow conv: weight");
    if let Some(bias) = bias {
        assert_eq!(bias.len(), g.c_out, "narrow conv: bias");
    }
    let len = g.batch * g.c_out * h_out * w_out;
    // Not zeroed: every tile writes every pixel of its rows in every output channel of its
    // group, and the groups cover the channels (the tests compare every element with the
    // definition).
    let mut out: Vec<f32> = Vec::with_capacity(len);
    let dst = SharedMut(out.as_mut_ptr());
    let tiles = tiles(g, TILE_PX);
    for c0 in (0..g.c_out).step_by(MAX_C_OUT) {
        let len = MAX_C_OUT.min(g.c_out - c0);
        let mut group = Group {
            c0,
            len,
            bias: [0.0; MAX_C_OUT],
        };
        if let Some(bias) = bias {
            group.bias[..len].copy_from_slice(&bias[c0..c0 + len]);
        }
        let wt = taps_major(g, weight, group);
        tiles.par_iter().for_each(|&t| {
            SCRATCH.with(|s| forward_tile(path, g, &x, &wt, group, t, &mut s.borrow_mut().x, dst));
        });
    }
    // SAFETY: every one of the `len` elements was written above (see the comment there).
    unsafe { out.set_len(len) };
    out
}

dispatch_vector! {
    fn forward_tile => forward_tile_body(
        g: &Conv2dGeometry,
        x: &ChannelParts<'_>,
        wt: &[f32],
        group: Group,
        t: Tile,
        buf: &mut Vec<f32>,
        dst: SharedMut,
    )
}

/// One tile of the forward pass: pad its input rows, then every strip of every output row.
#[inline(always)]
fn forward_tile_body<V: Vector>(
    g: &Conv2dGeometry,
    x: &ChannelParts<'_>,
    wt: &[f32],
    group: Group,
    t: Tile,
    buf: &mut Vec<f32>,
    dst: SharedMut,
) {
    // Strip widths by output channels: `C·S` accumulators, at most 16 of AVX-512's 32
    // registers...
    if V::LANES > LANES_8 {
        match group.len {
            1 => forward_tile_c::<V, 1, 8>(g, x, wt, group, t, buf, dst),
            2 => forward_tile_c::<V, 2, 4>(g, x, wt, group, t, buf, dst),
            3 => forward_tile_c::<V, 3, 4>(g, x, wt, group, t, buf, dst),
            4 => forward_tile_c::<V, 4, 4>(g, x, wt, group, t, buf, dst),
            5 => forward_tile_c::<V, 5, 3>(g, x, wt, group, t, buf, dst),
            6 => forward_tile_c::<V, 6, 2>(g, x, wt, group, t, buf, dst),
            7 => forward_tile_c::<V, 7, 2>(g, x, wt, group, t, buf, dst),
            _ => forward_tile_c::<V, 8, 2>(g, x, wt, group, t, buf, dst),
        }
        return;
    }
    // ... and at most 12 of AVX2's 16.
    match group.len {
        1 => forward_tile_c::<V, 1, 8>(g, x, wt, group, t, buf, dst),
        2 => forward_tile_c::<V, 2, 3>(g, x, wt, group, t, buf, dst),
        3 => forward_tile_c::<V, 3, 2>(g, x, wt, group, t, buf, dst),
        4 => forward_tile_c::<V, 4, 2>(g, x, wt, group, t, buf, dst),
        5 => forward_tile_c::<V, 5, 2>(g, x, wt, group, t, buf, dst),
        6 => forward_tile_c::<V, 6, 2>(g, x, wt, group, t, buf, dst),
        7 => forward_tile_c::<V, 7, 1>(g, x, wt, group, t, buf, dst),
        _ => forward_tile_c::<V, 8, 1>(g, x, wt, group, t, buf, dst),
    }
}

/// One tile with `C` output channels. Pointwise layers (1x1, no padding) read the input in
/// place, the tile's pixels as one row; others pad the tile's input rows first. Either way the
/// tile's output is a sequence of vectors (each row's pixels in runs of `L`, the last run of a
/// row partial) that runs in strips of `S` vectors, across row ends: so a row that is not a
/// multiple of `L·S` wide leaves no narrow strips behind (a strip of one vector has too few
/// independent accumulators to keep the multiply-adds busy).
#[inline(always)]
fn forward_tile_c<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    x: &ChannelParts<'_>,
    wt: &[f32],
    group: Group,
    t: Tile,
    buf: &mut Vec<f32>,
    dst: SharedMut,
) {
    let (h_out, w_out) = (g.h_out().unwrap_or(0), g.w_out().unwrap_or(0));
    let hw_out = h_out * w_out;
    assert!(
        C == group.len && group.c0 + C <= g.c_out,
        "narrow conv: group"
    );
    let b: [f32; C] = std::array::from_fn(|c| group.bias[c]);
    // SAFETY: output plane `c0 + c < C_out` of image n, `H_out·W_out` floats inside the output
    // of `N·C_out·H_out·W_out`; only the tile's rows y0..y1 are written, which belong to it
    // alone (and the groups run one after another).
    let mut planes: [&mut [f32]; C] = std::array::from_fn(|c| unsafe {
        std::slice::from_raw_parts_mut(
            dst.ptr().add((t.n * g.c_out + group.c0 + c) * hw_out),
            hw_out,
        )
    });
    // The tile's image's input planes, looked up once.
    let x_n: Vec<&[f32]> = (0..g.c_in).map(|ci| x.plane(t.n, ci)).collect();
    if in_place::applies::<V>(g) {
        match C {
            1 => in_place::forward_tile::<V, 1>(g, &x_n, wt, &group.bias, t, &mut planes),
            _ => in_place::forward_tile::<V, 2>(g, &x_n, wt, &group.bias, t, &mut planes),
        }
        return;
    }
    if g.is_pointwise() {
        // `forward_parts_on` wrote parts out: the input is one block.
        let Some(whole) = x.contiguous() else {
            unreachable!("narrow conv: a pointwise input in parts");
        };
        let plane = g.c_in * g.height * g.width;
        let src = Rows {
            buf: &whole[t.n * plane..(t.n + 1) * plane],
            rows: 1,
            wp: hw_out,
        };
        let run = Runs {
            rows: 1,
            len: (t.y1 - t.y0) * w_out,
            src0: t.y0 * w_out,
            out0: t.y0 * w_out,
        };
        forward_runs::<V, C, S, 1>(g, &src, wt, &b, run, &mut planes);
        return;
    }
    let rows = (t.y1 - t.y0) + g.dilation[0] * (g.kh - 1);
    // Room for a whole vector past the last one of the row: for the kernel's reach and the
    // shifted strips' one vector further (`forward_runs`).
    let extra = (g.dilation[1] * (g.kw - 1)).max(if V::SHIFTS { V::LANES } else { 0 });
    let wp = w_out.next_multiple_of(V::LANES) + extra;
    let buf = aligned(buf, g.c_in * rows * wp);
    pad_rows::<V>(g, |ci| x_n[ci], t.y0, rows, wp, buf);
    let src = Rows { buf, rows, wp };
    let run = Runs {
        rows: t.y1 - t.y0,
        len: w_out,
        src0: 0,
        out0: t.y0 * w_out,
    };
    if g.kw == 3 {
        forward_runs::<V, C, S, 3>(g, &src, wt, &b, run, &mut planes);
    } else {
        forward_runs::<V, C, S, 0>(g, &src, wt, &b, run, &mut planes);
    }
}

/// The output pixels of one tile: `rows` rows of `len` pixels; row `r`'s pixel `x` reads the
/// source rows from offset `src0 + r·wp + x` of each channel (its first tap) and is written at
/// `out0 + r·len + x` of each output plane.
#[derive(Clone, Copy)]
struct Runs {
    rows: usize,
    len: usize,
    src0: usize,
    out0: usize,
}

/// One vector of output pixels: `n ≤ L` pixels from source offset `src` and output index `out`.
#[derive(Clone, Copy, Default)]
struct Spot {
    src: usize,
    out: usize,
    n: usize,
}

/// Every pixel of `run` in every channel, in strips of `S` vectors: each row's whole strips of
/// consecutive vectors first, then its last vectors gathered with the next rows' into strips,
/// the last fewer than `S` of the tile one vector at a time; a vector that would read past the
/// source (only the pointwise layers' last one, which reads in place) runs one pixel at a time.
#[inline(always)]
fn forward_runs<V: Vector, const C: usize, const S: usize, const KW: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    b: &[f32; C],
    run: Runs,
    planes: &mut [&mut [f32]; C],
) {
    // `KW` is the kernel width where it is known at compile time (3), 0 where it is not.
    let kw = if KW > 0 { KW } else { g.kw };
    // A vector at source offset `o` reads up to `o + reach + L` of its channel; shifted
    // strips (below) read one vector further.
    let reach = g.dilation[0] * (g.kh - 1) * src.wp + g.dilation[1] * (kw - 1);
    let plane = src.rows * src.wp;
    assert!(src.buf.len() >= g.c_in * plane, "narrow conv: rows");
    let whole = |o: usize| o + reach + V::LANES <= plane;
    // Few output channels load one input vector per multiply-add or two: there the three
    // taps of a kernel row come from two loads and two lane shifts (AVX-512), where the
    // padded rows leave room for the extra vector.
    let shift = V::SHIFTS && KW == 3 && g.dilation[1] == 1 && C <= 2;
    let mut pending = [Spot::default(); S];
    let mut k = 0;
    for r in 0..run.rows {
        let (src_r, out_r) = (run.src0 + r * src.wp, run.out0 + r * run.len);
        let mut x = 0;
        while x + S * V::LANES <= run.len && whole(src_r + x + (S - 1) * V::LANES) {
            let acc = if shift && whole(src_r + x + S * V::LANES) {
                forward_strip_shifted::<V, C, S>(g, src, wt, b, src_r + x)
            } else {
                let off: [usize; S] = std::array::from_fn(|s| src_r + x + s * V::LANES);
                forward_strip::<V, C, S, KW>(g, src, wt, b, &off)
            };
            for s in 0..S {
                let spot = Spot {
                    src: 0,
                    out: out_r + x + s * V::LANES,
                    n: V::LANES,
                };
                store_vector(acc, s, spot, planes);
            }
            x += S * V::LANES;
        }
        while x < run.len {
            let spot = Spot {
                src: src_r + x,
                out: out_r + x,
                n: V::LANES.min(run.len - x),
            };
            x += V::LANES;
            if !whole(spot.src) {
                forward_pixels(g, src, wt, b, kw, spot, planes);
                continue;
            }
            pending[k] = spot;
            k += 1;
            if k == S {
                let off: [usize; S] = std::array::from_fn(|s| pending[s].src);
                let acc = forward_strip::<V, C, S, KW>(g, src, wt, b, &off);
                for s in 0..S {
                    store_vector(acc, s, pending[s], planes);
                }
                k = 0;
            }
        }
    }
    for spot in &pending[..k] {
        let acc = forward_strip::<V, C, 1, KW>(g, src, wt, b, &[spot.src]);
        store_vector(acc, 0, *spot, planes);
    }
}

/// Stores vector `s` of a strip's outputs: `planes[c][spot.out..][..spot.n] = acc[c][s]`.
#[inline(always)]
fn store_vector<V: Vector, const C: usize, const S: usize>(
    acc: [[V; S]; C],
    s: usize,
    spot: Spot,
    planes: &mut [&mut [f32]; C],
) {
    // Index loops, fully unrolled (see `add_lane_sums`).
    for c in 0..C {
        if spot.n == V::LANES {
            acc[c][s].store(&mut planes[c][spot.out..]);
        } else {
            acc[c][s].store_first(&mut planes[c][spot.out..], spot.n);
        }
    }
}

/// The pixels of `spot` one at a time (where a whole vector would read past the source).
#[inline(never)]
fn forward_pixels<const C: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    b: &[f32; C],
    kw: usize,
    spot: Spot,
    planes: &mut [&mut [f32]; C],
) {
    let plane = src.rows * src.wp;
    for i in 0..spot.n {
        let mut sum = *b;
        for ci in 0..g.c_in {
            for ky in 0..g.kh {
                let row = &src.buf[ci * plane + ky * g.dilation[0] * src.wp..];
                for kx in 0..kw {
                    let v = row[spot.src + i + kx * g.dilation[1]];
                    let w = &wt[((ci * g.kh + ky) * kw + kx) * C..][..C];
                    for (s, &wc) in sum.iter_mut().zip(w) {
                        *s += wc * v;
                    }
                }
            }
        }
        for (plane, s) in planes.iter_mut().zip(sum) {
            plane[spot.out + i] = s;
        }
    }
}

/// The outputs of `S` vectors of output pixels in every channel, vector `s` at source offset
/// `off[s]`: `acc[c][s][l] = bias[c] + Σ_{ci, ky, kx} w[c, ci, ky, kx] · src[ci][off[s] + l + ky·d_h·wp + kx·d_w]`.
///
/// # Shapes
/// `wt [C_in, kh, kw, C]` → `[C, S, L]`
#[inline(always)]
fn forward_strip<V: Vector, const C: usize, const S: usize, const KW: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    bias: &[f32; C],
    off: &[usize; S],
) -> [[V; S]; C] {
    let kw = if KW > 0 { KW } else { g.kw };
    // Every load below reads L floats at `off[s] + ky·d_h·wp + kx·d_w` of a channel.
    let reach = g.dilation[0] * (g.kh - 1) * src.wp + g.dilation[1] * (kw - 1);
    let plane = src.rows * src.wp;
    assert!(
        off.iter().all(|&o| o + reach + V::LANES <= plane) && src.buf.len() >= g.c_in * plane,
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
        forward_taps::<V, C, S>(g, src, wt, kw, off, ci, &mut acc);
        if split && ci + 1 < g.c_in {
            forward_taps::<V, C, S>(g, src, wt, kw, off, ci + 1, &mut odd);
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

/// `acc[c][s] += Σ_{ky, kx} w[c, ci, ky, kx] · src[ci][off[s] + ky·d_h·wp + kx·d_w ..][..L]`
/// (the taps of one input channel; bounds checked by the caller).
#[inline(always)]
fn forward_taps<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    kw: usize,
    off: &[usize; S],
    ci: usize,
    acc: &mut [[V; S]; C],
) {
    let kh = g.kh;
    let [dh, dw] = g.dilation;
    for ky in 0..kh {
        let row = src.buf[(ci * src.rows + ky * dh) * src.wp..].as_ptr();
        let taps = &wt[(ci * kh + ky) * kw * C..][..kw * C];
        for kx in 0..kw {
            // SAFETY: inside channel `ci` of `src` (`forward_strip`'s assert).
            let mut xv = [V::splat(0.0); S];
            for (s, v) in xv.iter_mut().enumerate() {
                *v = unsafe { V::load_ptr(row.add(off[s] + kx * dw)) };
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

/// [`forward_strip`] for `S` consecutive vectors from source offset `o` and a kernel 3 wide,
/// undilated across: per input channel and kernel row, `S + 1` loads, and the taps `kx = 1, 2`
/// shifted out of them.
#[inline(always)]
fn forward_strip_shifted<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    wt: &[f32],
    bias: &[f32; C],
    o: usize,
) -> [[V; S]; C] {
    let (kh, dh) = (g.kh, g.dilation[0]);
    let plane = src.rows * src.wp;
    // Every load below reads L floats at `o + ky·d_h·wp + L·s`, s ≤ S, of a channel.
    assert!(
        o + (kh - 1) * dh * src.wp + (S + 1) * V::LANES <= plane
            && src.buf.len() >= g.c_in * plane
            && g.kw == 3
            && g.dilation[1] == 1,
        "narrow conv: shifted strip"
    );
    let mut acc = [[V::splat(0.0); S]; C];
    for c in 0..C {
        acc[c] = [V::splat(bias[c]); S];
    }
    for ci in 0..g.c_in {
        for ky in 0..kh {
            let row = src.buf[(ci * src.rows + ky * dh) * src.wp + o..].as_ptr();
            let taps = &wt[(ci * kh + ky) * 3 * C..][..3 * C];
            let mut xv = [V::splat(0.0); S];
            for (s, v) in xv.iter_mut().enumerate() {
                // SAFETY: inside channel `ci` of `src` (the assert above).
                *v = unsafe { V::load_ptr(row.add(s * V::LANES)) };
            }
            // SAFETY: as above (s = S).
            let last = unsafe { V::load_ptr(row.add(S * V::LANES)) };
            for c in 0..C {
                let w0 = V::splat(taps[c]);
                let w1 = V::splat(taps[C + c]);
                let w2 = V::splat(taps[2 * C + c]);
                for s in 0..S {
                    let hi = if s + 1 < S { xv[s + 1] } else { last };
                    acc[c][s] = V::mul_add(w0, xv[s], acc[c][s]);
                    acc[c][s] = V::mul_add(w1, V::shifted::<1>(xv[s], hi), acc[c][s]);
                    acc[c][s] = V::mul_add(w2, V::shifted::<2>(xv[s], hi), acc[c][s]);
                }
            }
        }
    }
    acc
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
    weight_grad_on(Path::best(), g, x, dy)
}

/// [`weight_grad`] on the vector code `path`.
///
/// # Shapes
/// As [`weight_grad`].
pub fn weight_grad_on(path: Path, g: &Conv2dGeometry, x: &[f32], dy: &[f32]) -> Vec<f32> {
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
        SCRATCH.with(|s| weight_grad_tile(path, g, x, dy, t, &mut s.borrow_mut(), &mut partial));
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
/// few inputs, by input channels): strips of `L·S` pixels with `3·C·S` accumulators.
#[inline(always)]
fn weight_grad_tile_body<V: Vector>(
    g: &Conv2dGeometry,
    x: &[f32],
    dy: &[f32],
    t: Tile,
    scratch: &mut Scratch,
    partial: &mut [f32],
) {
    // `3·C·S` accumulators: at most 24 of AVX-512's 32 registers...
    if in_place::applies::<V>(g) {
        let (h, w) = (g.height, g.width);
        let x_n = &x[t.n * g.c_in * h * w..][..g.c_in * h * w];
        let dy_n = &dy[t.n * g.c_out * h * w..][..g.c_out * h * w];
        match g.c_out {
            1 => in_place::weight_grad_tile::<V, 1>(g, x_n, dy_n, t, partial),
            _ => in_place::weight_grad_tile::<V, 2>(g, x_n, dy_n, t, partial),
        }
        return;
    }
    if V::LANES > LANES_8 {
        match (g.c_out, g.c_in) {
            (1, _) => weight_grad_strips::<V, 1, 3, 8, false>(g, x, dy, t, scratch, partial),
            (2, _) => weight_grad_strips::<V, 2, 3, 4, false>(g, x, dy, t, scratch, partial),
            (3, _) => weight_grad_strips::<V, 3, 3, 2, false>(g, x, dy, t, scratch, partial),
            (4, _) => weight_grad_strips::<V, 4, 3, 2, false>(g, x, dy, t, scratch, partial),
            (_, 1) => weight_grad_strips::<V, 1, 3, 8, true>(g, x, dy, t, scratch, partial),
            (_, 2) => weight_grad_strips::<V, 2, 3, 4, true>(g, x, dy, t, scratch, partial),
            (_, 3) => weight_grad_strips::<V, 3, 3, 2, true>(g, x, dy, t, scratch, partial),
            _ => weight_grad_strips::<V, 4, 3, 2, true>(g, x, dy, t, scratch, partial),
        }
        return;
    }
    // ... and at most 12 of AVX2's 16.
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

/// Pads the tile's input rows and its `dy` rows (zero past the row's end, so that whole
/// vectors run to the padded end), then accumulates into `partial`.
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
    let wq = w_out.next_multiple_of(V::LANES);
    let rows_out = t.y1 - t.y0;
    let rows = rows_out + g.dilation[0] * (g.kh - 1);
    // The taps `kx = 1, 2` come from lane shifts of two loads where that is one instruction
    // (AVX-512) and the kernel is undilated across; the rows then hold one more vector.
    let shift = V::SHIFTS && KW == 3 && g.dilation[1] == 1 && (BY_INPUT || C <= 2);
    let wp = wq
        + if shift {
            V::LANES
        } else {
            g.dilation[1] * (KW - 1)
        };
    let x_n = &x[t.n * g.c_in * g.height * g.width..(t.n + 1) * g.c_in * g.height * g.width];
    let xs = aligned(&mut scratch.x, g.c_in * rows * wp);
    let plane = |ci: usize| &x_n[ci * g.height * g.width..][..g.height * g.width];
    pad_rows::<V>(g, plane, t.y0, rows, wp, xs);
    let ds = aligned(&mut scratch.dy, g.c_out * rows_out * wq);
    for c in 0..g.c_out {
        for r in 0..rows_out {
            let from = ((t.n * g.c_out + c) * h_out + t.y0 + r) * w_out;
            let to = &mut ds[(c * rows_out + r) * wq..(c * rows_out + r + 1) * wq];
            copy_row::<V>(&dy[from..from + w_out], &mut to[..w_out]);
            zero_row::<V>(&mut to[w_out..]);
        }
    }
    let src = Rows { buf: xs, rows, wp };
    let d = Rows {
        buf: ds,
        rows: rows_out,
        wp: wq,
    };
    match (BY_INPUT, shift) {
        (true, true) => weight_grad_rows_by_input::<V, C, KW, S, true>(g, &src, &d, partial),
        (true, false) => weight_grad_rows_by_input::<V, C, KW, S, false>(g, &src, &d, partial),
        (false, true) => weight_grad_rows::<V, C, KW, S, true>(g, &src, &d, partial),
        (false, false) => weight_grad_rows::<V, C, KW, S, false>(g, &src, &d, partial),
    }
}

/// `partial[c, ci, ky, kx] += Σ_{r, x} dy[c, r, x] · rows[ci, r + ky·d_h][x + kx·d_w]` over the
/// tile's rows `r` and padded columns `x` (in strips of `L·S`, then single vectors; `dy` is
/// zero past the row).
///
/// # Shapes
/// `src [C_in, rows, wp]`, `d [C, rows_out, wq]` → `partial [C, C_in, kh, KW]`
#[inline(always)]
fn weight_grad_rows<
    V: Vector,
    const C: usize,
    const KW: usize,
    const S: usize,
    const SHIFT: bool,
>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    d: &Rows<'_>,
    partial: &mut [f32],
) {
    let [dh, dw] = g.dilation;
    let kh = g.kh;
    assert!(
        d.wp.is_multiple_of(V::LANES)
            && d.wp + (KW - 1) * dw <= src.wp
            && (!SHIFT || (KW == 3 && dw == 1 && d.wp + V::LANES <= src.wp)),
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
                // Strips of `S` vectors, then single vectors into the first accumulators.
                // SAFETY (every call): `i + LANES ≤ d.wp` (`d.wp` is a multiple of LANES) and
                // so `i + (KW − 1)·d_w + LANES ≤ src.wp`, and with `SHIFT` `i + 2·LANES ≤
                // src.wp` (the assert above).
                let mut carry = if SHIFT {
                    // SAFETY: `LANES ≤ d.wp + LANES ≤ src.wp` floats of the row.
                    unsafe { V::load_ptr(row) }
                } else {
                    V::splat(0.0)
                };
                let mut x0 = 0;
                while x0 + S * V::LANES <= d.wp {
                    for s in 0..S {
                        let i = x0 + s * V::LANES;
                        let xv = unsafe { row_taps::<V, KW, SHIFT>(row, i, dw, &mut carry) };
                        unsafe { weight_grad_vector(&xv, &dys, i, s, &mut acc) };
                    }
                    x0 += S * V::LANES;
                }
                // (With `S = 1` there is no tail: left out at compile time.)
                while S > 1 && x0 < d.wp {
                    let xv = unsafe { row_taps::<V, KW, SHIFT>(row, x0, dw, &mut carry) };
                    unsafe { weight_grad_vector(&xv, &dys, x0, 0, &mut acc) };
                    x0 += V::LANES;
                }
            }
            add_lane_sums(&acc, partial, |c, kx| {
                ((c * g.c_in + ci) * kh + ky) * KW + kx
            });
        }
    }
}

/// The `KW` input vectors `row[i + kx·d_w..][..LANES]` of the vector at `i`: loaded, or with
/// `SHIFT` (then `KW = 3`, `d_w = 1`, and the vectors run from 0 in steps of `LANES`) shifted
/// out of `carry` (the vector at `i`) and the vector at `i + LANES`, which becomes `carry`.
///
/// # Safety
/// `LANES` floats must be readable at `row + i + kx·d_w` for `kx < KW`, and with `SHIFT` at
/// `row + i + LANES`.
#[inline(always)]
unsafe fn row_taps<V: Vector, const KW: usize, const SHIFT: bool>(
    row: *const f32,
    i: usize,
    dw: usize,
    carry: &mut V,
) -> [V; KW] {
    let mut xv = [V::splat(0.0); KW];
    if SHIFT {
        // SAFETY: the caller's contract.
        let hi = unsafe { V::load_ptr(row.add(i + V::LANES)) };
        let lo = std::mem::replace(carry, hi);
        for (kx, v) in xv.iter_mut().enumerate() {
            *v = match kx {
                0 => lo,
                1 => V::shifted::<1>(lo, hi),
                _ => V::shifted::<2>(lo, hi),
            };
        }
        return xv;
    }
    for (kx, v) in xv.iter_mut().enumerate() {
        // SAFETY: the caller's contract.
        *v = unsafe { V::load_ptr(row.add(i + kx * dw)) };
    }
    xv
}

/// One vector of [`weight_grad_rows`]: `acc[kx][c][s] += dy[c][i..][..LANES] · xv[kx]`.
///
/// # Safety
/// `LANES` floats must be readable at `dys[c] + i`.
#[inline(always)]
unsafe fn weight_grad_vector<V: Vector, const C: usize, const KW: usize, const S: usize>(
    xv: &[V; KW],
    dys: &[*const f32; C],
    i: usize,
    s: usize,
    acc: &mut [[[V; S]; C]; KW],
) {
    for c in 0..C {
        // SAFETY: the caller's contract.
        let dv = unsafe { V::load_ptr(dys[c].add(i)) };
        for kx in 0..KW {
            acc[kx][c][s] = V::mul_add(dv, xv[kx], acc[kx][c][s]);
        }
    }
}

/// `partial[index(a, kx)] += Σ_{lane} Σ_{s} acc[kx][a][s][lane]`: the `S` vectors added
/// first (vector adds, in order of `s`), then the lanes (in a fixed order: the result does not
/// depend on which caller ran). Summing each vector's lanes alone cost as much as a third of
/// the multiply-adds of a 1-channel layer at 16 lanes.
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
            let mut sum = acc[kx][a][0];
            for s in 1..S {
                sum = V::add(sum, acc[kx][a][s]);
            }
            partial[index(a, kx)] += sum.lane_sum();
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
fn weight_grad_rows_by_input<
    V: Vector,
    const C: usize,
    const KW: usize,
    const S: usize,
    const SHIFT: bool,
>(
    g: &Conv2dGeometry,
    src: &Rows<'_>,
    d: &Rows<'_>,
    partial: &mut [f32],
) {
    let [dh, dw] = g.dilation;
    let kh = g.kh;
    assert!(
        g.c_in == C
            && d.wp.is_multiple_of(V::LANES)
            && d.wp + (KW - 1) * dw <= src.wp
            && (!SHIFT || (KW == 3 && dw == 1 && d.wp + V::LANES <= src.wp)),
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
                // As in `weight_grad_rows` (and its SAFETY note for every call), with one
                // carried vector per input channel.
                let mut carry = [V::splat(0.0); C];
                if SHIFT {
                    for ci in 0..C {
                        // SAFETY: `LANES ≤ d.wp + LANES ≤ src.wp` floats of the row.
                        carry[ci] = unsafe { V::load_ptr(xr[ci]) };
                    }
                }
                let mut x0 = 0;
                while x0 + S * V::LANES <= d.wp {
                    for s in 0..S {
                        let i = x0 + s * V::LANES;
                        unsafe {
                            weight_grad_vector_by_input::<V, C, KW, S, SHIFT>(
                                dyr, &xr, i, dw, s, &mut carry, &mut acc,
                            )
                        };
                    }
                    x0 += S * V::LANES;
                }
                // (With `S = 1` there is no tail: left out at compile time.)
                while S > 1 && x0 < d.wp {
                    unsafe {
                        weight_grad_vector_by_input::<V, C, KW, S, SHIFT>(
                            dyr, &xr, x0, dw, 0, &mut carry, &mut acc,
                        )
                    };
                    x0 += V::LANES;
                }
            }
            add_lane_sums(&acc, partial, |ci, kx| ((co * C + ci) * kh + ky) * KW + kx);
        }
    }
}

/// One vector of [`weight_grad_rows_by_input`]:
/// `acc[kx][ci][s] += dy[i..][..LANES] · xr[ci][i + kx·d_w..][..LANES]` (the input vectors
/// as [`row_taps`] gives them, `carry[ci]` for channel `ci`).
///
/// # Safety
/// `LANES` floats must be readable at `dyr + i` and as [`row_taps`] needs at each `xr[ci]`.
#[inline(always)]
unsafe fn weight_grad_vector_by_input<
    V: Vector,
    const C: usize,
    const KW: usize,
    const S: usize,
    const SHIFT: bool,
>(
    dyr: *const f32,
    xr: &[*const f32; C],
    i: usize,
    dw: usize,
    s: usize,
    carry: &mut [V; C],
    acc: &mut [[[V; S]; C]; KW],
) {
    // SAFETY: the caller's contract.
    let dv = unsafe { V::load_ptr(dyr.add(i)) };
    for ci in 0..C {
        // SAFETY: the caller's contract.
        let xv = unsafe { row_taps::<V, KW, SHIFT>(xr[ci], i, dw, &mut carry[ci]) };
        for kx in 0..KW {
            acc[kx][ci][s] = V::mul_add(dv, xv[kx], acc[kx][ci][s]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::conv2d;
    use super::*;

    pub(super) fn values(len: usize, seed: u32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 777, -0.5, 0.5)
    }

    /// `a` equals `b` within 1e-5 of `b`'s largest magnitude, element by element.
    pub(super) fn close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-5 * scale, "{what}[{i}]: {x} vs {y}");
        }
    }

    /// On every vector path: an input given as parts, stacked (interleaved) or concatenated,
    /// gives the same bits as the parts written out (padded rows, in place, pointwise).
    #[test]
    fn parts_read_in_place_give_the_written_out_input_bit_for_bit() {
        for path in Path::available() {
            for (i, &(k, p, c_part, c_out, interleaved)) in [
                (3, 1, 8, 8, true),
                (3, 1, 8, 1, true),
                (3, 1, 5, 2, false),
                (3, 0, 3, 4, false),
                (1, 0, 4, 3, true),
            ]
            .iter()
            .enumerate()
            {
                let (batch, height, width) = (2, 11, 37);
                let g = Conv2dGeometry {
                    batch,
                    c_in: 3 * c_part,
                    c_out,
                    height,
                    width,
                    kh: k,
                    kw: k,
                    dilation: [1, 1],
                    padding: [p, p],
                };
                let part_len = batch * c_part * height * width;
                let held: Vec<Vec<f32>> = (0..3)
                    .map(|j| values(part_len, 50 + 3 * i as u32 + j))
                    .collect();
                let slices: Vec<(&[f32], usize)> = held.iter().map(|v| (&v[..], c_part)).collect();
                let x = if interleaved {
                    ChannelParts::interleaved(&g, &slices)
                } else {
                    ChannelParts::new(&g, &slices)
                }
                .expect("parts");
                let whole = x.concat(batch);
                // The written-out input is what the parts stand for: channel `ci` of image `n`.
                for n in 0..batch {
                    for ci in 0..g.c_in {
                        let (part, c) = if interleaved {
                            (ci % 3, ci / 3)
                        } else {
                            (ci / c_part, ci % c_part)
                        };
                        let plane = height * width;
                        let want = &held[part][(n * c_part + c) * plane..][..plane];
                        assert_eq!(
                            &whole[(n * g.c_in + ci) * plane..][..plane],
                            want,
                            "case {i}: plane ({n}, {ci})"
                        );
                    }
                }
                let weight = values(c_out * g.k(), 60 + i as u32);
                let bias = values(c_out, 70 + i as u32);
                let ours = forward_parts_on(path, &g, x, &weight, Some(&bias));
                let want = forward_on(path, &g, &whole, &weight, Some(&bias));
                assert!(
                    ours == want,
                    "{} case {i}: parts against the written-out input",
                    path.name()
                );
            }
        }
    }

    /// On every vector path this CPU has: every output width from 1 to past two strips (the
    /// strip, tail and part-strip paths), every channel count 1–8, dilations 1–3, paddings 0 to the kernel's extent, batch 2, and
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
                (3, 1, 1, 300 + 7 * c_out, 5, 2, 1),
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
                let want = conv2d::forward_direct(&g, &x, &w, Some(&b));
                let n_out = batch * c_out * g.h_out().unwrap() * g.w_out().unwrap();
                let dy = values(n_out, 300 + case);
                let want_dw = conv2d::weight_grad_direct(&g, &x, &dy);
                for path in Path::available() {
                    let what = format!("{path:?} {g:?}");
                    close(
                        &forward_on(path, &g, &x, &w, Some(&b)),
                        &want,
                        &format!("forward {what}"),
                    );
                    if applies_weight_grad(&g) {
                        close(
                            &weight_grad_on(path, &g, &x, &dy),
                            &want_dw,
                            &format!("weight grad {what}"),
                        );
                    }
                }
            }
        }
    }

    /// The grouped forward (9–16 outputs of a 3x3 kernel on 1–3 inputs, as DRENet's 3→16):
    /// the groups' planes land in their places, on every path.
    #[test]
    fn grouped_forward_matches_the_gemm_kernel() {
        for (c_out, c_in, d, width, height, batch) in [
            (9, 1, 1, 21, 6, 1),
            (12, 3, 2, 40, 9, 2),
            (16, 3, 1, 37, 11, 3),
        ] {
            let g = Conv2dGeometry {
                batch,
                c_in,
                c_out,
                height,
                width,
                kh: 3,
                kw: 3,
                dilation: [d, d],
                padding: [d, d],
            };
            if !applies(&g) {
                // Grouped layers run here only on the 16-lane path.
                assert!(Path::best().lanes() == LANES_8, "{g:?}");
                continue;
            }
            let x = values(batch * c_in * height * width, c_out as u32);
            let w = values(c_out * g.k(), 40 + c_out as u32);
            let b = values(c_out, 80 + c_out as u32);
            let want = conv2d::forward_direct(&g, &x, &w, Some(&b));
            for path in Path::available() {
                close(
                    &forward_on(path, &g, &x, &w, Some(&b)),
                    &want,
                    &format!("grouped forward {path:?} {g:?}"),
                );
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
                let want = conv2d::weight_grad_direct(&g, &x, &dy);
                for path in Path::available() {
                    close(
                        &weight_grad_on(path, &g, &x, &dy),
                        &want,
                        &format!("weight grad {path:?} {g:?}"),
                    );
                }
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
