//! The narrow kernel's 3x3 layers with one or two output channels (the depth logit's 8→1),
//! reading the input and `dy` in place instead of copying padded rows first.
//!
//! A 1-channel layer does 9 multiply-adds per input float and channel, so copying its
//! input rows costs as much as a third of the arithmetic and more once the input is not in
//! cache (the copy was 57% of the logit's forward at 640x512, `docs/performance.md`). Here
//! every input vector is loaded where it lies, aligned to the row, and the taps `kx = 0, 2`
//! come from lane shifts (`valignd`) of sums or inputs; the image border is a zero neighbour
//! (left, right, and a part vector loaded with a mask at the row's end), and input rows
//! outside the image are skipped (they would add zeros).
//!
//! - **forward:** a block of `S` vectors of one output row; per input channel and kernel row,
//!   `3 · C` weight broadcasts and `S + 2` loads feed `C · (3 · S + 2)` multiply-adds into
//!   one sum per tap `kx` and vector, unshifted; the three sums are shifted and added once at
//!   the end.
//! - **weight gradient:** per input channel, `9 · C · S` accumulators (one per weight and
//!   vector of the strip), summed over the input's columns; per `dy` row and strip,
//!   `C · (S + 2)` gradient loads and `2 · C · S` shifts (the gradient one column either
//!   side), and for each of the three input rows `S` loads, feed `9 · C · S` multiply-adds.
//!
//! The sums run in a fixed order (input channel, `ky`; in the forward pass one sum per `kx`,
//! added at the end), and the tiling depends on the geometry only: results are bit-identical
//! at any thread count. Only 16-lane vectors with one-instruction shifts run here
//! ([`Vector::SHIFTS`]; the shifts are by 1 and by 15 lanes). Every function is
//! `#[inline(always)]`: it must compile into its caller's `target_feature` code.
//!
//! # Shapes
//! As [`super`]: `x_n [C_in, H, W]`, `wt [C_in, 3, 3, C]`, `dy_n [C, H, W]` (the output has the
//! input's size).

use super::{LANES_16, MAX_C_OUT, Tile, Vector, add_lane_sums};
use crate::kernels::conv2d::Conv2dGeometry;

/// Most output channels run here: the forward block's `C · (3·S + 2)` sums must fit the
/// registers.
const MAX_C: usize = 2;
/// Vectors per weight-gradient strip: `9 · C · S` accumulators.
const WEIGHT_GRAD_S: usize = 2;
/// How far ahead in a row the weight gradient's loads prefetch, in vectors (the forward
/// prefetches a whole output row ahead instead: `forward_block`).
const PREFETCH_VECTORS: usize = 24;

/// Whether the in-place code runs `g` on vectors `V`: a 3x3 kernel, undilated, padded by 1
/// (output size = input size), at most [`MAX_C`] output channels, and 16 lanes with
/// one-instruction lane shifts.
#[inline(always)]
pub(super) fn applies<V: Vector>(g: &Conv2dGeometry) -> bool {
    V::SHIFTS
        && V::LANES == LANES_16
        && g.kh == 3
        && g.kw == 3
        && g.dilation == [1, 1]
        && g.padding == [1, 1]
        && g.c_out <= MAX_C
}

/// The lanes that lie inside a row `w` floats long of the vectors of a strip `v0..v0 + N`
/// (`v0 + N ≤ ⌈w / L⌉`) that may reach past it: the last one (part of it where the row ends
/// inside it), the one before (none before the row) and the one after (part, or none past
/// the row). The vectors before the last are inside the row. The same for every row:
/// computed once per strip, the loads need no branches.
struct ColumnMasks<V: Vector> {
    last: V::Mask,
    before: V::Mask,
    after: V::Mask,
    /// Whether the loads also prefetch ahead (the input is larger than the caches).
    prefetch: bool,
}

impl<V: Vector> ColumnMasks<V> {
    #[inline(always)]
    fn new<const N: usize>(w: usize, v0: usize, prefetch: bool) -> Self {
        assert!(
            N >= 1 && v0 + N <= w.div_ceil(V::LANES),
            "narrow conv: strip"
        );
        let lanes = |v: usize| V::first_lanes(w.saturating_sub(v * V::LANES).min(V::LANES));
        ColumnMasks {
            last: lanes(v0 + N - 1),
            before: V::first_lanes(if v0 == 0 { 0 } else { V::LANES }),
            after: lanes(v0 + N),
            prefetch,
        }
    }
}

/// Inputs larger than this many bytes are prefetched ahead as they are read: the hardware
/// prefetchers lose track of the many short row streams (measured at 1600x1200, 8 channels,
/// in `docs/performance.md`).
const PREFETCH_ABOVE_BYTES: usize = 2 << 20;

/// Whether an input of `floats` values is read with prefetches ([`PREFETCH_ABOVE_BYTES`]).
#[inline(always)]
fn prefetch_for(floats: usize) -> bool {
    4 * floats > PREFETCH_ABOVE_BYTES
}

/// The taps `kx = 0, 1, 2` of vector `s` of a strip (`xv`, vectors `v0..v0 + N` of an input
/// row) for the output vector at the same columns: the input one column left, at, and one
/// column right, with `before` / `after` the row's vectors `v0 − 1` and `v0 + N`.
#[inline(always)]
fn taps<V: Vector, const N: usize>(xv: &[V; N], before: V, after: V, s: usize) -> [V; 3] {
    let prev = if s == 0 { before } else { xv[s - 1] };
    let next = if s + 1 < N { xv[s + 1] } else { after };
    [
        V::shifted::<15>(prev, xv[s]),
        xv[s],
        V::shifted::<1>(xv[s], next),
    ]
}

/// Vectors `v0..v0 + N` of the row at `row`, and its vectors `v0 − 1` and `v0 + N`, zero
/// outside the row.
///
/// # Safety
/// `row` must point to a row of the length `masks` was made for (`ColumnMasks::new`).
#[inline(always)]
unsafe fn strip_at<V: Vector, const N: usize>(
    row: *const f32,
    v0: usize,
    masks: &ColumnMasks<V>,
) -> ([V; N], V, V) {
    let at = row.wrapping_add(v0 * V::LANES);
    // SAFETY (each load): vectors `v0..v0 + N − 1` lie inside the row (`ColumnMasks`); of the
    // others the masks select the lanes inside it, and the rest are not read. (`wrapping_*`:
    // a vector with no lanes may start outside the row.)
    let mut xv = [V::splat(0.0); N];
    for (s, v) in xv.iter_mut().enumerate().take(N - 1) {
        *v = unsafe { V::load_ptr(at.add(s * V::LANES)) };
    }
    xv[N - 1] = unsafe { V::load_masked(at.wrapping_add((N - 1) * V::LANES), masks.last) };
    let before = unsafe { V::load_masked(at.wrapping_sub(V::LANES), masks.before) };
    let after = unsafe { V::load_masked(at.wrapping_add(N * V::LANES), masks.after) };
    if masks.prefetch {
        for s in 0..N {
            V::prefetch(at.wrapping_add((PREFETCH_VECTORS + s) * V::LANES));
        }
    }
    (xv, before, after)
}

/// The forward pass of one tile: each output row in blocks of up to 8 vectors (1 output
/// channel) or 4 (2 channels), as even as possible.
///
/// # Shapes
/// `x_n`: `C_in` input planes `[H, W]`, `wt [C_in, 3, 3, C]` → `planes`: `C` output planes
/// `[H, W]`, the tile's rows written
#[inline(always)]
pub(super) fn forward_tile<V: Vector, const C: usize>(
    g: &Conv2dGeometry,
    x_n: &[&[f32]],
    wt: &[f32],
    bias: &[f32; MAX_C_OUT],
    t: Tile,
    planes: &mut [&mut [f32]],
) {
    assert!(
        applies::<V>(g) && planes.len() == C && C == g.c_out && t.y1 <= g.height,
        "narrow conv: in-place tile"
    );
    assert!(
        x_n.len() == g.c_in && x_n.iter().all(|p| p.len() == g.height * g.width),
        "narrow conv: in-place input planes"
    );
    let b: [f32; C] = std::array::from_fn(|c| bias[c]);
    let vectors = g.width.div_ceil(V::LANES);
    // Blocks of at most 8 vectors (4 with 2 channels: `C · (3·S + 2)` sums), as even as
    // possible: a 10-vector row runs as 5 + 5, not 8 + 2 (a narrow block spends more of its
    // time outside the multiply-adds).
    let most = if C == 1 { 8 } else { 4 };
    for y in t.y0..t.y1 {
        let mut v0 = 0;
        while v0 < vectors {
            let left = vectors - v0;
            let n = left.div_ceil(left.div_ceil(most));
            v0 += match n {
                1 => forward_block::<V, C, 1>(g, x_n, wt, &b, y, v0, planes),
                2 => forward_block::<V, C, 2>(g, x_n, wt, &b, y, v0, planes),
                3 => forward_block::<V, C, 3>(g, x_n, wt, &b, y, v0, planes),
                4 => forward_block::<V, C, 4>(g, x_n, wt, &b, y, v0, planes),
                _ if C > 1 => unreachable!("narrow conv: at most 4 vectors with 2 channels"),
                5 => forward_block::<V, C, 5>(g, x_n, wt, &b, y, v0, planes),
                6 => forward_block::<V, C, 6>(g, x_n, wt, &b, y, v0, planes),
                7 => forward_block::<V, C, 7>(g, x_n, wt, &b, y, v0, planes),
                _ => forward_block::<V, C, 8>(g, x_n, wt, &b, y, v0, planes),
            };
        }
    }
}

/// Output row `y`, vectors `v0..v0 + S` (all inside the row), every channel:
/// `out[c][y][x] = b[c] + Σ_{ci, ky, kx} w[c, ci, ky, kx] · x[ci][y + ky − 1][x + kx − 1]`
/// (zero outside the image); returns `S`.
///
/// The input vectors are not shifted: each feeds the three taps' sums at its own columns,
/// `a_kx[x] = Σ_{ci, ky} w[c, ci, ky, kx] · x[ci][y + ky − 1][x]` (`a_0` also for the vector
/// before the block, `a_2` for the one after it), and only the sums are shifted, once, at
/// the end: `out[x] = b + a_0[x − 1] + a_1[x] + a_2[x + 1]`. That is `3·S + 2` multiply-adds
/// and `S + 2` loads per input row and channel, and no shifts.
#[inline(always)]
fn forward_block<V: Vector, const C: usize, const S: usize>(
    g: &Conv2dGeometry,
    x_n: &[&[f32]],
    wt: &[f32],
    b: &[f32; C],
    y: usize,
    v0: usize,
    planes: &mut [&mut [f32]],
) -> usize {
    let (h, w) = (g.height, g.width);
    // Large inputs: rows `y − 1` and `y` were read for the output rows before and come from
    // the L2; only row `y + 1` comes from memory, and it was prefetched a whole output row
    // ahead (below), not in the loads.
    let far = prefetch_for(g.c_in * h * w);
    let masks = ColumnMasks::<V>::new::<S>(w, v0, false);
    let zero = V::splat(0.0);
    // `a0_before[c]`: `a_0` of vector `v0 − 1`; `a2_after[c]`: `a_2` of vector `v0 + S`.
    let (mut a0_before, mut a2_after) = ([zero; C], [zero; C]);
    let (mut a0, mut a1, mut a2) = ([[zero; S]; C], [[zero; S]; C], [[zero; S]; C]);
    assert!(
        x_n.len() == g.c_in && wt.len() == g.c_in * 9 * C && y < h,
        "narrow conv: in-place block"
    );
    // The offsets of the input rows `y − 1..=y + 1` in a plane (`None` outside the image): the
    // same in every channel, checked once.
    let rows: [Option<usize>; 3] = std::array::from_fn(|ky| {
        (y + ky)
            .checked_sub(1)
            .filter(|&iy| iy < h)
            .map(|iy| iy * w)
    });
    for (ci, &plane) in x_n.iter().enumerate() {
        // Each plane is `H·W` floats (asserted once a tile, in `forward_tile`).
        let plane = &plane[..h * w];
        // Input row `y + 2` at this block's columns, the one row output row `y + 1` reads
        // first from memory. (`wrapping_add`: a prefetch never faults.)
        if far && y + 2 < h {
            let p = plane.as_ptr().wrapping_add((y + 2) * w + v0 * V::LANES);
            for s in 0..S {
                V::prefetch(p.wrapping_add(s * V::LANES));
            }
        }
        for ky in 0..3 {
            let Some(row) = rows[ky] else {
                continue;
            };
            let wk: [[V; C]; 3] = std::array::from_fn(|kx| {
                std::array::from_fn(|c| V::splat(wt[((ci * 3 + ky) * 3 + kx) * C + c]))
            });
            // SAFETY: input row `row / w < h` of channel `ci`, `w` floats inside `plane` (`H·W`
            // floats).
            let (xv, before, after) =
                unsafe { strip_at::<V, S>(plane.as_ptr().add(row), v0, &masks) };
            // Index loops, fully unrolled: the sums stay in registers.
            for c in 0..C {
                a0_before[c] = V::mul_add(wk[0][c], before, a0_before[c]);
                for s in 0..S {
                    a0[c][s] = V::mul_add(wk[0][c], xv[s], a0[c][s]);
                    a1[c][s] = V::mul_add(wk[1][c], xv[s], a1[c][s]);
                    a2[c][s] = V::mul_add(wk[2][c], xv[s], a2[c][s]);
                }
                a2_after[c] = V::mul_add(wk[2][c], after, a2_after[c]);
            }
        }
    }
    for c in 0..C {
        let out = &mut planes[c][y * w..][..w];
        for s in 0..S {
            let left = if s == 0 { a0_before[c] } else { a0[c][s - 1] };
            let right = if s + 1 < S { a2[c][s + 1] } else { a2_after[c] };
            let sum = V::add(
                V::add(
                    V::add(V::splat(b[c]), V::shifted::<15>(left, a0[c][s])),
                    a1[c][s],
                ),
                V::shifted::<1>(a2[c][s], right),
            );
            let at = (v0 + s) * V::LANES;
            let n = (w - at).min(V::LANES);
            if n == V::LANES {
                sum.store(&mut out[at..]);
            } else {
                sum.store_first(&mut out[at..], n);
            }
        }
    }
    S
}

/// The weight gradient of one tile into `partial`:
/// `partial[c, ci, ky, kx] += Σ_{r, x} dy[c][r][x] · x[ci][r + ky − 1][x + kx − 1]` over the
/// tile's rows `r` (zero outside the image).
///
/// # Shapes
/// `x_n [C_in, H, W]`, `dy_n [C, H, W]` → `partial [C, C_in, 3, 3]`
#[inline(always)]
pub(super) fn weight_grad_tile<V: Vector, const C: usize>(
    g: &Conv2dGeometry,
    x_n: &[f32],
    dy_n: &[f32],
    t: Tile,
    partial: &mut [f32],
) {
    const S: usize = WEIGHT_GRAD_S;
    let (h, w) = (g.height, g.width);
    assert!(
        applies::<V>(g)
            && C == g.c_out
            && t.y1 <= h
            && dy_n.len() == C * h * w
            && partial.len() == C * g.c_in * 9,
        "narrow conv: in-place weight-gradient tile"
    );
    let vectors = w.div_ceil(V::LANES);
    for ci in 0..g.c_in {
        let plane = &x_n[ci * h * w..][..h * w];
        let mut acc = [[[[V::splat(0.0); S]; C]; 3]; 3];
        // Strips of `S` vectors down the tile's rows, then single vectors into the first
        // accumulators.
        let mut v0 = 0;
        while v0 + S <= vectors {
            weight_grad_column::<V, C, S, S>(g, plane, dy_n, t, v0, &mut acc);
            v0 += S;
        }
        while v0 < vectors {
            weight_grad_column::<V, C, S, 1>(g, plane, dy_n, t, v0, &mut acc);
            v0 += 1;
        }
        for (ky, acc_ky) in acc.iter().enumerate() {
            add_lane_sums(acc_ky, partial, |c, kx| {
                ((c * g.c_in + ci) * 3 + ky) * 3 + kx
            });
        }
    }
}

/// Vectors `v0..v0 + N` of the tile's `dy` rows (every channel) against the input rows each
/// reads (those inside the image), into the first `N` vectors of the accumulators:
/// `acc[ky][kx][c][s] += Σ_r x[r + ky − 1][v0 + s] · dy[c][r][(v0 + s) + 1 − kx]` (`plane`:
/// one input channel; lanes are columns).
///
/// # Shapes
/// `plane [H, W]`, `dy_n [C, H, W]` → `acc [3, 3, C, S]`
#[inline(always)]
fn weight_grad_column<V: Vector, const C: usize, const S: usize, const N: usize>(
    g: &Conv2dGeometry,
    plane: &[f32],
    dy_n: &[f32],
    t: Tile,
    v0: usize,
    acc: &mut [[[[V; S]; C]; 3]; 3],
) {
    let (h, w) = (g.height, g.width);
    assert!(
        plane.len() == h * w && dy_n.len() == C * h * w && t.y1 <= h,
        "narrow conv: in-place column"
    );
    let masks = ColumnMasks::<V>::new::<N>(w, v0, prefetch_for(plane.len() * g.c_in));
    // Rows whose three input rows are all inside the image run without checks; the image's
    // first and last rows skip the row outside it.
    let (inner0, inner1) = (t.y0.max(1), t.y1.min(h.saturating_sub(1)).max(t.y0.max(1)));
    for r in (t.y0..inner0).chain(inner1..t.y1) {
        let rows: [Option<*const f32>; 3] = std::array::from_fn(|ky| {
            (r + ky)
                .checked_sub(1)
                .filter(|&iy| iy < h)
                .map(|iy| plane[iy * w..][..w].as_ptr())
        });
        let dys: [*const f32; C] = std::array::from_fn(|c| dy_n[(c * h + r) * w..][..w].as_ptr());
        // SAFETY: rows of `plane` and `dy_n`, `w` long (sliced just above).
        unsafe { weight_grad_row::<V, C, S, N>(&dys, &rows, v0, &masks, acc) };
    }
    for r in inner0..inner1 {
        // SAFETY: `1 ≤ r` and `r + 1 < h`: the input rows `r − 1..=r + 1` and the `dy` rows
        // `r` are inside `plane` and `dy_n` (the assert above).
        let rows: [Option<*const f32>; 3] =
            std::array::from_fn(|ky| Some(unsafe { plane.as_ptr().add((r + ky - 1) * w) }));
        let dys: [*const f32; C] =
            std::array::from_fn(|c| unsafe { dy_n.as_ptr().add((c * h + r) * w) });
        // SAFETY: as above.
        unsafe { weight_grad_row::<V, C, S, N>(&dys, &rows, v0, &masks, acc) };
    }
}

/// One `dy` row of [`weight_grad_column`]: `dys` its channels, `rows` the three input rows it
/// meets (`None` outside the image).
///
/// # Safety
/// Every pointer must point to a row `w` floats long, the length `masks` was made for.
#[inline(always)]
unsafe fn weight_grad_row<V: Vector, const C: usize, const S: usize, const N: usize>(
    dys: &[*const f32; C],
    rows: &[Option<*const f32>; 3],
    v0: usize,
    masks: &ColumnMasks<V>,
    acc: &mut [[[[V; S]; C]; 3]; 3],
) {
    // The `dy` values that meet input column `x` in tap `kx`: `dy[x + 1 − kx]`, shifted once
    // per row here rather than the inputs once per kernel row.
    let mut dt = [[[V::splat(0.0); N]; 3]; C];
    for c in 0..C {
        // SAFETY: the caller's contract.
        let (dv, before, after) = unsafe { strip_at::<V, N>(dys[c], v0, masks) };
        for s in 0..N {
            let t = taps(&dv, before, after, s);
            for kx in 0..3 {
                dt[c][kx][s] = t[2 - kx];
            }
        }
    }
    for ky in 0..3 {
        let Some(row) = rows[ky] else {
            continue;
        };
        // SAFETY: the caller's contract.
        let (xv, _, _) = unsafe { strip_at::<V, N>(row, v0, masks) };
        for s in 0..N {
            for kx in 0..3 {
                for c in 0..C {
                    acc[ky][kx][c][s] = V::mul_add(xv[s], dt[c][kx][s], acc[ky][kx][c][s]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{close, values};
    use super::super::{Path, forward_on, weight_grad_on};
    use super::*;
    use crate::kernels::conv2d;

    /// Widths around every vector count (whole, part and single vectors; forward blocks of
    /// 1–8 vectors, weight-gradient strips and their single-vector tail), tiles of one to many
    /// rows and images of 1–2 rows: forward and weight gradient against the direct
    /// convolution, on every path, and the same bits at 1 and 3 threads.
    #[test]
    fn matches_the_direct_convolution_at_the_borders_and_any_thread_count() {
        let mut case = 0u32;
        for c_out in 1..=MAX_C {
            for (width, height, c_in, batch) in [
                (1, 1, 1, 1),
                (15, 2, 3, 2),
                (16, 9, 2, 1),
                (17, 5, 1, 1),
                (33, 26, 3, 1),
                (48, 7, 2, 2),
                (65, 3, 8, 1),
                (97, 11, 1, 1),
                (160, 6, 2, 1),
            ] {
                case += 1;
                let g = Conv2dGeometry {
                    batch,
                    c_in,
                    c_out,
                    height,
                    width,
                    kh: 3,
                    kw: 3,
                    dilation: [1, 1],
                    padding: [1, 1],
                };
                let x = values(batch * c_in * height * width, case);
                let w = values(c_out * g.k(), 100 + case);
                let b = values(c_out, 200 + case);
                let dy = values(batch * c_out * height * width, 300 + case);
                let want = conv2d::forward_direct(&g, &x, &w, Some(&b));
                let want_dw = conv2d::weight_grad_direct(&g, &x, &dy);
                for path in Path::available() {
                    let what = format!("{path:?} {g:?}");
                    let run = |threads: usize| {
                        let pool = rayon::ThreadPoolBuilder::new()
                            .num_threads(threads)
                            .build()
                            .unwrap();
                        pool.install(|| {
                            (
                                forward_on(path, &g, &x, &w, Some(&b)),
                                weight_grad_on(path, &g, &x, &dy),
                            )
                        })
                    };
                    let (out, dw) = run(1);
                    close(&out, &want, &format!("forward {what}"));
                    close(&dw, &want_dw, &format!("weight grad {what}"));
                    assert!(run(3) == (out, dw), "{what}: 3 threads differ from 1");
                }
            }
        }
    }
}
