//! Bilinear `grid_sample` with zeros outside and `align_corners = true` on f32 slices: the
//! forward and both gradients (source and grid).
//!
//! The taps of each output pixel (four indices and weights) are computed once and shared by
//! every channel. The forward and the source gradient work channel-last (copies of the source
//! and of the output gradient), so that a tap is a run of `C` adjacent values; the forward and
//! the grid gradient run in parallel over output rows, the source gradient over (batch,
//! 16-channel block), so no two jobs write one element. The sums are the ones of a plane at a
//! time in the same order (bit-identical to a scalar loop).
//!
//! Conventions (PyTorch's): `grid[..., 0]` is x (columns), `grid[..., 1]` is y; with
//! `align_corners = true`, x = −1 is the centre of column 0 and +1 the centre of column
//! `W_in − 1`, so the pixel coordinate is `(x + 1)/2 · (W_in − 1)`. Taps outside the source
//! read zero and receive no gradient. A non-finite coordinate samples nothing.
//!
//! # Shapes
//! `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `out [N, C, H, W]`

use super::conv2d::{SharedMut, to_channels_last};
use super::cost_terms::sq_diff_chunk;
use rayon::prelude::*;

/// Sizes of one grid sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GridSampleGeometry {
    pub batch: usize,
    pub channels: usize,
    /// Source height and width.
    pub h_in: usize,
    pub w_in: usize,
    /// Grid (output) height and width.
    pub h_out: usize,
    pub w_out: usize,
}

/// The four taps of one output pixel: flat source indices (within a plane) and weights; a tap
/// outside the source has weight 0 and index 0.
#[derive(Debug, Clone, Copy, Default)]
struct Taps {
    idx: [usize; 4],
    w: [f32; 4],
    /// Pixel coordinates and the fractional parts, for the grid gradient.
    fx: f32,
    fy: f32,
    /// Whether each tap is inside (x0,y0), (x1,y0), (x0,y1), (x1,y1).
    inside: [bool; 4],
}

/// The taps at normalised `(gx, gy)`. Inlined into [`row_taps`], so that it is compiled for
/// the CPU's vector extensions there (`floor` one instruction, not a call into libm).
#[inline(always)]
fn taps(g: &GridSampleGeometry, gx: f32, gy: f32) -> Taps {
    let x = (gx + 1.0) * 0.5 * (g.w_in as f32 - 1.0);
    let y = (gy + 1.0) * 0.5 * (g.h_in as f32 - 1.0);
    if !x.is_finite() || !y.is_finite() {
        return Taps::default();
    }
    let x0f = x.floor();
    let y0f = y.floor();
    let fx = x - x0f;
    let fy = y - y0f;
    let mut t = Taps {
        fx,
        fy,
        ..Taps::default()
    };
    let corners = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)];
    for (i, (dx, dy)) in corners.into_iter().enumerate() {
        let cx = x0f + dx;
        let cy = y0f + dy;
        if cx >= 0.0 && cy >= 0.0 && cx < g.w_in as f32 && cy < g.h_in as f32 {
            let wx = if dx == 0.0 { 1.0 - fx } else { fx };
            let wy = if dy == 0.0 { 1.0 - fy } else { fy };
            t.idx[i] = cy as usize * g.w_in + cx as usize;
            t.w[i] = wx * wy;
            t.inside[i] = true;
        }
    }
    t
}

fn check(g: &GridSampleGeometry, src: &[f32], grid: &[f32]) {
    assert_eq!(
        src.len(),
        g.batch * g.channels * g.h_in * g.w_in,
        "grid_sample: src"
    );
    assert_eq!(
        grid.len(),
        g.batch * g.h_out * g.w_out * 2,
        "grid_sample: grid"
    );
}

simd_fn! {
    /// The taps of output row `y` of batch item `n`. The same operations in the same order on
    /// every path (no fused multiply-adds: Rust does not contract them), so the same bits.
    fn row_taps(g: &GridSampleGeometry, grid: &[f32], n: usize, y: usize) -> Vec<Taps> {
        let row = &grid[(n * g.h_out + y) * g.w_out * 2..][..g.w_out * 2];
        // A plain loop, not an iterator's closure: `taps` is then inlined here, in the code
        // compiled for the vector extensions.
        let mut out = Vec::with_capacity(g.w_out);
        for xy in row.chunks_exact(2) {
            out.push(taps(g, xy[0], xy[1]));
        }
        out
    }
}

/// Channels per job of [`src_grad`]: one AVX-512 vector of f32.
const SRC_GRAD_CHANNELS: usize = 16;

simd_fn! {
    /// One output row, channel-last: `block[x·C + c] = Σ_i w_i(x) · src_t[idx_i(x)·C + c]`,
    /// summed in tap order (as a scalar loop would).
    fn sample_row(block: &mut [f32], src_t: &[f32], taps: &[Taps], channels: usize) {
        for (t, out) in taps.iter().zip(block.chunks_exact_mut(channels)) {
            let row = |i: usize| &src_t[t.idx[i] * channels..][..channels];
            let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
            let [w0, w1, w2, w3] = t.w;
            for ((((o, &a), &b), &c), &d) in out.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
                *o = w0 * a + w1 * b + w2 * c + w3 * d;
            }
        }
    }
}

simd_fn! {
    /// Scatters one batch item's output gradient, channel-last, into its source gradient,
    /// channel-last: `acc[idx_i(p)·C + c] += w_i(p) · d_t[p·C + c]`, points and taps in order.
    fn scatter_points(acc: &mut [f32], d_t: &[f32], taps: &[Taps], channels: usize) {
        for (t, d) in taps.iter().zip(d_t.chunks_exact(channels)) {
            for i in 0..4 {
                let w = t.w[i];
                let dst = &mut acc[t.idx[i] * channels..][..channels];
                for (a, &v) in dst.iter_mut().zip(d) {
                    *a += w * v;
                }
            }
        }
    }
}

/// Pixels per job of [`channels_last`].
const CHANNELS_LAST_PX: usize = 1 << 14;

/// `src` copied channel-last, in parallel over runs of pixels: what [`forward`] does first,
/// for callers that sample one source many times (the sweep's source features, once per pass
/// instead of once per slice).
///
/// # Shapes
/// `src [N, C, H_in, W_in]` → `[N, H_in, W_in, C]`
pub fn channels_last(g: &GridSampleGeometry, src: &[f32]) -> Vec<f32> {
    let (plane_in, c) = (g.h_in * g.w_in, g.channels);
    assert_eq!(src.len(), g.batch * c * plane_in, "grid_sample: src");
    let mut src_t = vec![0.0f32; src.len()];
    if c == 0 || plane_in == 0 {
        return src_t;
    }
    src_t
        .par_chunks_mut(c * CHANNELS_LAST_PX)
        .enumerate()
        .for_each(|(job, dst)| {
            // A job's run of pixels may pass the end of a batch item's planes: it is cut
            // there and goes on at the next item's first pixel.
            let mut p = job * CHANNELS_LAST_PX;
            let mut out = dst;
            while !out.is_empty() {
                let (n, start) = (p / plane_in, p % plane_in);
                let len = (out.len() / c).min(plane_in - start);
                let s = &src[n * c * plane_in..(n + 1) * c * plane_in];
                let (head, rest) = out.split_at_mut(len * c);
                to_channels_last(s, c, plane_in, start, len, head);
                out = rest;
                p += len;
            }
        });
    src_t
}

/// Samples `src` at `grid`. The source is first copied channel-last ([`channels_last`]), so
/// that each tap of a point reads its `C` values in a row; each output row is then computed
/// channel-last in a buffer and written into the `C` planes ([`forward_channels_last`]).
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
pub fn forward(g: &GridSampleGeometry, src: &[f32], grid: &[f32]) -> Vec<f32> {
    check(g, src, grid);
    forward_channels_last(g, &channels_last(g, src), grid)
}

/// [`forward`] on a source already copied channel-last ([`channels_last`]); the same values,
/// bit for bit.
///
/// # Shapes
/// `src_t [N, H_in, W_in, C]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
pub fn forward_channels_last(g: &GridSampleGeometry, src_t: &[f32], grid: &[f32]) -> Vec<f32> {
    sample_channels_last(g, src_t, grid, None)
}

/// `(sample − reference)²` of [`forward_channels_last`]'s samples, in the same pass (the gated
/// cost's squared difference, `cost_terms::sq_diff`, without the samples written out first).
/// The same values, bit for bit.
///
/// # Shapes
/// `src_t [N, H_in, W_in, C]`, `grid [N, H, W, 2]`, `reference [N, C, H, W]` → `[N, C, H, W]`
pub fn sq_diff_channels_last(
    g: &GridSampleGeometry,
    src_t: &[f32],
    grid: &[f32],
    reference: &[f32],
) -> Vec<f32> {
    assert_eq!(
        reference.len(),
        g.batch * g.channels * g.h_out * g.w_out,
        "grid_sample: reference"
    );
    sample_channels_last(g, src_t, grid, Some(reference))
}

/// The samples, or their squared differences from `reference`.
fn sample_channels_last(
    g: &GridSampleGeometry,
    src_t: &[f32],
    grid: &[f32],
    reference: Option<&[f32]>,
) -> Vec<f32> {
    check(g, src_t, grid);
    let (plane_in, plane_out, c) = (g.h_in * g.w_in, g.h_out * g.w_out, g.channels);
    let mut out = vec![0.0f32; g.batch * c * plane_out];
    if out.is_empty() || plane_in == 0 {
        return out;
    }
    let dst = SharedMut(out.as_mut_ptr());
    (0..g.batch * g.h_out).into_par_iter().for_each_init(
        || (vec![0.0f32; c * g.w_out], vec![0.0f32; c * g.w_out]),
        |(block, planar), ny| {
            let (n, y) = (ny / g.h_out, ny % g.h_out);
            let taps = row_taps(g, grid, n, y);
            sample_row(
                block,
                &src_t[n * c * plane_in..(n + 1) * c * plane_in],
                &taps,
                c,
            );
            // The row's `[W, C]` samples as `C` rows of `W` (the same transpose as the
            // source's, with pixels and channels swapped): `planar[ch·W + x] = block[x·C + ch]`.
            to_channels_last(block, g.w_out, c, 0, c, planar);
            for (ch, samples) in planar.chunks_exact(g.w_out).enumerate() {
                let at = (n * c + ch) * plane_out + y * g.w_out;
                // SAFETY: row y of plane (n, ch) of the `N·C·H·W` output; each job writes the
                // rows of its own (n, y) only.
                let row = unsafe { std::slice::from_raw_parts_mut(dst.ptr().add(at), g.w_out) };
                match reference {
                    None => row.copy_from_slice(samples),
                    Some(r) => sq_diff_chunk(row, samples, &r[at..at + g.w_out]),
                }
            }
        },
    );
    out
}

/// The gradient with respect to `src`, given `dout` (the gradient of the output). Each job
/// takes one batch item and up to [`SRC_GRAD_CHANNELS`] channels: it copies their `dout`
/// channel-last, scatters every point into a channel-last accumulator (points and taps in
/// order, so the same sums as a plane at a time) and writes it back into the planes.
///
/// # Shapes
/// `grid [N, H, W, 2]`, `dout [N, C, H, W]` → `[N, C, H_in, W_in]`
pub fn src_grad(g: &GridSampleGeometry, grid: &[f32], dout: &[f32]) -> Vec<f32> {
    assert_eq!(
        grid.len(),
        g.batch * g.h_out * g.w_out * 2,
        "grid_sample: grid"
    );
    let (plane_in, plane_out, c) = (g.h_in * g.w_in, g.h_out * g.w_out, g.channels);
    assert_eq!(dout.len(), g.batch * c * plane_out, "grid_sample: dout");
    let mut dsrc = vec![0.0f32; g.batch * c * plane_in];
    if dsrc.is_empty() {
        return dsrc;
    }
    // The taps of every batch item, once (shared by its channels).
    let all_taps: Vec<Vec<Taps>> = (0..g.batch)
        .into_par_iter()
        .map(|n| (0..g.h_out).flat_map(|y| row_taps(g, grid, n, y)).collect())
        .collect();
    // Jobs (n, first channel, its planes): channel blocks are contiguous planes.
    let jobs: Vec<(usize, usize, &mut [f32])> = dsrc
        .chunks_mut(c * plane_in)
        .enumerate()
        .flat_map(|(n, item)| {
            item.chunks_mut(SRC_GRAD_CHANNELS * plane_in)
                .enumerate()
                .map(move |(b, planes)| (n, b * SRC_GRAD_CHANNELS, planes))
        })
        .collect();
    jobs.into_par_iter().for_each(|(n, c0, planes)| {
        let cb = planes.len() / plane_in;
        let mut d_t = vec![0.0f32; plane_out * cb];
        to_channels_last(
            &dout[(n * c + c0) * plane_out..(n * c + c0 + cb) * plane_out],
            cb,
            plane_out,
            0,
            plane_out,
            &mut d_t,
        );
        let mut acc = vec![0.0f32; plane_in * cb];
        scatter_points(&mut acc, &d_t, &all_taps[n], cb);
        for (ch, plane) in planes.chunks_mut(plane_in).enumerate() {
            for (o, v) in plane.iter_mut().zip(acc[ch..].iter().step_by(cb)) {
                *o = *v;
            }
        }
    });
    dsrc
}

/// The gradient with respect to `grid`.
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]`, `dout [N, C, H, W]` → `[N, H, W, 2]`
pub fn grid_grad(g: &GridSampleGeometry, src: &[f32], grid: &[f32], dout: &[f32]) -> Vec<f32> {
    check(g, src, grid);
    let plane_in = g.h_in * g.w_in;
    let plane_out = g.h_out * g.w_out;
    assert_eq!(
        dout.len(),
        g.batch * g.channels * plane_out,
        "grid_sample: dout"
    );
    // d(pixel x)/d(grid x) and likewise y.
    let sx = 0.5 * (g.w_in as f32 - 1.0);
    let sy = 0.5 * (g.h_in as f32 - 1.0);
    let mut dgrid = vec![0.0f32; grid.len()];
    dgrid
        .par_chunks_mut(g.w_out * 2)
        .enumerate()
        .for_each(|(ny, row)| {
            let (n, y) = (ny / g.h_out, ny % g.h_out);
            let taps = row_taps(g, grid, n, y);
            for c in 0..g.channels {
                let plane =
                    &src[(n * g.channels + c) * plane_in..(n * g.channels + c + 1) * plane_in];
                let d = &dout[(n * g.channels + c) * plane_out + y * g.w_out..][..g.w_out];
                for (x, t) in taps.iter().enumerate() {
                    let v = |i: usize| if t.inside[i] { plane[t.idx[i]] } else { 0.0 };
                    let (v00, v10, v01, v11) = (v(0), v(1), v(2), v(3));
                    let dvdx = (1.0 - t.fy) * (v10 - v00) + t.fy * (v11 - v01);
                    let dvdy = (1.0 - t.fx) * (v01 - v00) + t.fx * (v11 - v10);
                    row[2 * x] += d[x] * dvdx * sx;
                    row[2 * x + 1] += d[x] * dvdy * sy;
                }
            }
        });
    dgrid
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: u32, lo: f32, hi: f32) -> Vec<f32> {
        crate::kernels::test_values(len, seed, 777, lo, hi)
    }

    /// Bilinear sampling of one plane at pixel (x, y), zeros outside, in f64.
    fn sample(plane: &[f32], h: usize, w: usize, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let mut s = 0.0;
        for (cx, cy) in [
            (x0, y0),
            (x0 + 1.0, y0),
            (x0, y0 + 1.0),
            (x0 + 1.0, y0 + 1.0),
        ] {
            if cx < 0.0 || cy < 0.0 || cx >= w as f64 || cy >= h as f64 {
                continue;
            }
            let wgt = (1.0 - (x - cx).abs()) * (1.0 - (y - cy).abs());
            s += wgt * plane[cy as usize * w + cx as usize] as f64;
        }
        s
    }

    #[test]
    fn squared_differences_come_out_of_the_sampling_pass_bit_for_bit() {
        let g = GridSampleGeometry {
            batch: 2,
            channels: 5,
            h_in: 7,
            w_in: 9,
            h_out: 4,
            w_out: 6,
        };
        let src = values(2 * 5 * 7 * 9, 1, -1.0, 1.0);
        let grid = values(2 * 4 * 6 * 2, 2, -1.2, 1.2);
        let reference = values(2 * 5 * 4 * 6, 3, -1.0, 1.0);
        let src_t = channels_last(&g, &src);
        let sq = sq_diff_channels_last(&g, &src_t, &grid, &reference);
        let warped = forward(&g, &src, &grid);
        assert!(sq == crate::kernels::cost_terms::sq_diff(&warped, &reference));
    }

    #[test]
    fn channels_last_copies_match_the_definition_across_jobs_and_items() {
        // 130x129 = 16,770 pixels: more than one job's run, which then passes the end of
        // batch item 0 and goes on in item 1; 1, 8 and 11 channels (full 8x8 blocks, a
        // remainder, none).
        let (h, w) = (130, 129);
        for channels in [1, 8, 11] {
            let g = GridSampleGeometry {
                batch: 2,
                channels,
                h_in: h,
                w_in: w,
                h_out: 1,
                w_out: 1,
            };
            let plane = h * w;
            let src = values(2 * channels * plane, channels as u32, -1.0, 1.0);
            let t = channels_last(&g, &src);
            for n in 0..2 {
                for p in 0..plane {
                    for c in 0..channels {
                        assert_eq!(
                            t[(n * plane + p) * channels + c],
                            src[(n * channels + c) * plane + p],
                            "C = {channels}, item {n}, pixel {p}, channel {c}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn forward_and_gradients_match_the_definition() {
        // 3 channels, and 37: two full 16-channel blocks of the source gradient and a partial one.
        for channels in [3, 37] {
            check_against_the_definition(channels);
        }
    }

    fn check_against_the_definition(channels: usize) {
        let g = GridSampleGeometry {
            batch: 2,
            channels,
            h_in: 7,
            w_in: 9,
            h_out: 5,
            w_out: 6,
        };
        let src = values(g.batch * g.channels * g.h_in * g.w_in, 1, -1.0, 1.0);
        // Coordinates a little beyond [-1, 1] so that some taps fall outside.
        let mut grid = values(g.batch * g.h_out * g.w_out * 2, 2, -1.2, 1.2);
        grid[0] = 1.0; // exactly the last column's centre
        grid[1] = -1.0;
        let dout = values(g.batch * g.channels * g.h_out * g.w_out, 3, -1.0, 1.0);
        let out = forward(&g, &src, &grid);
        let (pi, po) = (g.h_in * g.w_in, g.h_out * g.w_out);
        let px = |n: usize, p: usize| {
            let gx = grid[(n * po + p) * 2] as f64;
            let gy = grid[(n * po + p) * 2 + 1] as f64;
            (
                (gx + 1.0) * 0.5 * (g.w_in - 1) as f64,
                (gy + 1.0) * 0.5 * (g.h_in - 1) as f64,
            )
        };
        for n in 0..g.batch {
            for c in 0..g.channels {
                let plane = &src[(n * g.channels + c) * pi..][..pi];
                for p in 0..po {
                    let (x, y) = px(n, p);
                    let want = sample(plane, g.h_in, g.w_in, x, y);
                    let got = out[(n * g.channels + c) * po + p] as f64;
                    assert!(
                        (got - want).abs() < 1e-5,
                        "forward n{n} c{c} p{p}: {got} vs {want}"
                    );
                }
            }
        }
        // The source gradient is linear in dout: check it as <dsrc, src'> = <dout, sample(src')>
        // for a random src' (the adjoint identity), which tests every tap's index and weight.
        let src2 = values(src.len(), 4, -1.0, 1.0);
        let lhs: f64 = src_grad(&g, &grid, &dout)
            .iter()
            .zip(&src2)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum();
        let rhs: f64 = forward(&g, &src2, &grid)
            .iter()
            .zip(&dout)
            .map(|(a, b)| *a as f64 * *b as f64)
            .sum();
        assert!(
            (lhs - rhs).abs() < 1e-4 * rhs.abs().max(1.0),
            "adjoint: {lhs} vs {rhs}"
        );
        // The grid gradient against central differences of the f64 loss <dout, out(grid)>.
        let dgrid = grid_grad(&g, &src, &grid, &dout);
        let loss = |grid: &[f32]| -> f64 {
            forward(&g, &src, grid)
                .iter()
                .zip(&dout)
                .map(|(a, b)| *a as f64 * *b as f64)
                .sum()
        };
        let eps = 1e-3f32;
        for i in (0..grid.len()).step_by(7) {
            let (mut up, mut down) = (grid.clone(), grid.clone());
            up[i] += eps;
            down[i] -= eps;
            let fd = (loss(&up) - loss(&down)) / (2.0 * eps as f64);
            // Skip coordinates within eps of a pixel boundary (the loss has a kink there).
            let (n, rest) = (i / (po * 2), i % (po * 2));
            let (x, y) = px(n, rest / 2);
            let coord = if i % 2 == 0 { x } else { y };
            let scale = if i % 2 == 0 { g.w_in - 1 } else { g.h_in - 1 } as f64 * 0.5;
            if (coord - coord.round()).abs() < 2.0 * eps as f64 * scale {
                continue;
            }
            assert!(
                (dgrid[i] as f64 - fd).abs() < 2e-2 * fd.abs().max(0.1),
                "grid grad {i}: {} vs {fd}",
                dgrid[i]
            );
        }
    }
}
