//! Bilinear `grid_sample` with zeros outside and `align_corners = true` on f32 slices: the
//! forward and both gradients (source and grid).
//!
//! The taps of each output pixel (four indices and weights) are computed once and shared by
//! every channel. The forward and the grid gradient run in parallel over output rows, the
//! source gradient over (batch, channel) planes, so no two jobs write one element.
//!
//! Conventions (PyTorch's): `grid[..., 0]` is x (columns), `grid[..., 1]` is y; with
//! `align_corners = true`, x = −1 is the centre of column 0 and +1 the centre of column
//! `W_in − 1`, so the pixel coordinate is `(x + 1)/2 · (W_in − 1)`. Taps outside the source
//! read zero and receive no gradient. A non-finite coordinate samples nothing.
//!
//! # Shapes
//! `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `out [N, C, H, W]`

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

/// The taps at normalised `(gx, gy)`.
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

/// The taps of output row `y` of batch item `n`.
fn row_taps(g: &GridSampleGeometry, grid: &[f32], n: usize, y: usize) -> Vec<Taps> {
    let base = (n * g.h_out + y) * g.w_out * 2;
    (0..g.w_out)
        .map(|x| taps(g, grid[base + 2 * x], grid[base + 2 * x + 1]))
        .collect()
}

/// Samples `src` at `grid`.
///
/// # Shapes
/// `src [N, C, H_in, W_in]`, `grid [N, H, W, 2]` → `[N, C, H, W]`
pub fn forward(g: &GridSampleGeometry, src: &[f32], grid: &[f32]) -> Vec<f32> {
    check(g, src, grid);
    let plane_in = g.h_in * g.w_in;
    let plane_out = g.h_out * g.w_out;
    let mut out = vec![0.0f32; g.batch * g.channels * plane_out];
    // Rows of the output, every channel: out viewed as [N, C, H, W] is written per (n, y) at
    // c·H·W + y·W, which `chunks` cannot express, so each job fills a local row block.
    let rows: Vec<(usize, usize, Vec<f32>)> = (0..g.batch * g.h_out)
        .into_par_iter()
        .map(|ny| {
            let (n, y) = (ny / g.h_out, ny % g.h_out);
            let taps = row_taps(g, grid, n, y);
            let mut block = vec![0.0f32; g.channels * g.w_out];
            for c in 0..g.channels {
                let plane =
                    &src[(n * g.channels + c) * plane_in..(n * g.channels + c + 1) * plane_in];
                let dst = &mut block[c * g.w_out..(c + 1) * g.w_out];
                for (d, t) in dst.iter_mut().zip(&taps) {
                    *d = t.w[0] * plane[t.idx[0]]
                        + t.w[1] * plane[t.idx[1]]
                        + t.w[2] * plane[t.idx[2]]
                        + t.w[3] * plane[t.idx[3]];
                }
            }
            (n, y, block)
        })
        .collect();
    for (n, y, block) in rows {
        for c in 0..g.channels {
            let at = (n * g.channels + c) * plane_out + y * g.w_out;
            out[at..at + g.w_out].copy_from_slice(&block[c * g.w_out..(c + 1) * g.w_out]);
        }
    }
    out
}

/// The gradient with respect to `src`, given `dout` (the gradient of the output).
///
/// # Shapes
/// `grid [N, H, W, 2]`, `dout [N, C, H, W]` → `[N, C, H_in, W_in]`
pub fn src_grad(g: &GridSampleGeometry, grid: &[f32], dout: &[f32]) -> Vec<f32> {
    assert_eq!(
        grid.len(),
        g.batch * g.h_out * g.w_out * 2,
        "grid_sample: grid"
    );
    let plane_in = g.h_in * g.w_in;
    let plane_out = g.h_out * g.w_out;
    assert_eq!(
        dout.len(),
        g.batch * g.channels * plane_out,
        "grid_sample: dout"
    );
    // The taps of every batch item, once (shared by its channels).
    let all_taps: Vec<Vec<Taps>> = (0..g.batch)
        .into_par_iter()
        .map(|n| (0..g.h_out).flat_map(|y| row_taps(g, grid, n, y)).collect())
        .collect();
    let mut dsrc = vec![0.0f32; g.batch * g.channels * plane_in];
    dsrc.par_chunks_mut(plane_in)
        .enumerate()
        .for_each(|(nc, plane)| {
            let n = nc / g.channels;
            let d = &dout[nc * plane_out..(nc + 1) * plane_out];
            for (t, &v) in all_taps[n].iter().zip(d) {
                for i in 0..4 {
                    plane[t.idx[i]] += t.w[i] * v;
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
    fn forward_and_gradients_match_the_definition() {
        let g = GridSampleGeometry {
            batch: 2,
            channels: 3,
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
