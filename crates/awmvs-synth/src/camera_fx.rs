//! Per-view camera effects: from the rendered linear radiance to the 8-bit image a camera
//! would store. Optics (vignetting, blur) act on the linear image, then the sensor (shot and
//! read noise), the ISP (white balance, gamma, the Gaussian `noise_std`, 8-bit rounding) and
//! last a JPEG-like block-DCT quantiser. Every random value is a hash of (seed, view, pixel,
//! domain), so the result does not depend on the order of work. With every effect off the
//! output is exactly the plain render (gamma, Gaussian noise, rounding).

use crate::config::{CameraFxConfig, SynthConfig};
use crate::noise::{gaussian, hash_words, unit};
use awmvs_core::{DVec3, RgbImage};
use rayon::prelude::*;

/// Hash domain of the per-view white-balance gains ("wbal").
const DOMAIN_WHITE_BALANCE: u64 = 0x7762_616c;
/// Hash domain of the per-view blur sigma ("blur").
const DOMAIN_BLUR: u64 = 0x626c_7572;
/// Hash domain of the shot and read noise ("shot").
const DOMAIN_SENSOR: u64 = 0x7368_6f74;

/// The effect parameters drawn for one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewFx {
    /// Per-channel white-balance gains (R, G, B).
    pub white_balance_gain: DVec3,
    /// Gaussian blur standard deviation, pixels (0: no blur).
    pub blur_sigma_px: f64,
}

/// The per-view effect parameters of view `view` (pure function of seed, view and config).
pub fn view_fx(cfg: &SynthConfig, view: usize) -> ViewFx {
    let fx = &cfg.render.camera;
    let key = |domain: u64, k: u64| unit(hash_words(&[cfg.seed, view as u64, domain, k]));
    let j = fx.white_balance_jitter;
    let gain = |ch: u64| 1.0 + j * (2.0 * key(DOMAIN_WHITE_BALANCE, ch) - 1.0);
    let [s0, s1] = fx.blur_sigma_px;
    ViewFx {
        white_balance_gain: if j > 0.0 {
            DVec3::new(gain(0), gain(1), gain(2))
        } else {
            DVec3::ONE
        },
        blur_sigma_px: s0 + (s1 - s0) * key(DOMAIN_BLUR, 0),
    }
}

/// Vignetting gain at pixel `(c, r)` of a `width`x`height` image for corner loss `strength`:
/// the cos⁴ law `(1 + a²ρ²)⁻²`, ρ the distance from the image centre over the half-diagonal,
/// with `(1 + a²)⁻² = 1 − strength` so that the corner pixels get exactly `1 − strength`.
pub fn vignetting_gain(strength: f64, width: usize, height: usize, c: usize, r: usize) -> f64 {
    if strength <= 0.0 {
        return 1.0;
    }
    let (cx, cy) = (0.5 * (width as f64 - 1.0), 0.5 * (height as f64 - 1.0));
    let half_diag_sq = (cx * cx + cy * cy).max(1e-12);
    let rho_sq = ((c as f64 - cx).powi(2) + (r as f64 - cy).powi(2)) / half_diag_sq;
    let a_sq = (1.0 - strength).powf(-0.5) - 1.0;
    (1.0 + a_sq * rho_sq).powi(-2)
}

/// Normalised 1-D Gaussian weights for `sigma_px`, taps `−R..=R` with `R = ⌈3σ⌉`.
pub fn gaussian_kernel(sigma_px: f64) -> Vec<f64> {
    if sigma_px <= 0.0 {
        return vec![1.0];
    }
    let radius = (3.0 * sigma_px).ceil() as i64;
    let w: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma_px * sigma_px)).exp())
        .collect();
    let sum: f64 = w.iter().sum();
    w.into_iter().map(|x| x / sum).collect()
}

/// Separable Gaussian blur of a row-major `width`x`height` image, edges clamped.
pub fn blur(image: &[DVec3], width: usize, height: usize, sigma_px: f64) -> Vec<DVec3> {
    let k = gaussian_kernel(sigma_px);
    if k.len() == 1 || image.is_empty() {
        return image.to_vec();
    }
    let radius = (k.len() / 2) as i64;
    let clamp = |i: i64, n: usize| i.clamp(0, n as i64 - 1) as usize;
    let mut tmp = vec![DVec3::ZERO; image.len()];
    tmp.par_chunks_mut(width).enumerate().for_each(|(r, row)| {
        for (c, out) in row.iter_mut().enumerate() {
            *out = k.iter().enumerate().fold(DVec3::ZERO, |acc, (t, &wt)| {
                let cc = clamp(c as i64 + t as i64 - radius, width);
                acc + image[r * width + cc] * wt
            });
        }
    });
    let mut out = vec![DVec3::ZERO; image.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(r, row)| {
        for (c, o) in row.iter_mut().enumerate() {
            *o = k.iter().enumerate().fold(DVec3::ZERO, |acc, (t, &wt)| {
                let rr = clamp(r as i64 + t as i64 - radius, height);
                acc + tmp[rr * width + c] * wt
            });
        }
    });
    out
}

/// Linear value plus noise in 8-bit levels, through the display gamma, rounded.
fn to_u8(linear: f64, noise: f64) -> u8 {
    let v = linear.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + noise;
    v.round().clamp(0.0, 255.0) as u8
}

/// Shot and read noise on a linear value in `[0, 1]` of full scale: Poisson-like
/// (Gaussian with variance equal to the signal in electrons) plus Gaussian read noise.
fn sensor_noise(linear: f64, fx: &CameraFxConfig, h: u64) -> f64 {
    let electrons = linear.max(0.0) * fx.full_well_electrons;
    let std = (electrons + fx.read_noise_electrons * fx.read_noise_electrons).sqrt();
    (electrons + std * gaussian(h)) / fx.full_well_electrons
}

/// Turns the linear image of view `view` (row-major, already times its exposure) into the
/// stored 8-bit image.
pub fn develop(linear: Vec<DVec3>, cfg: &SynthConfig, view: usize) -> RgbImage {
    let (w, h) = (cfg.width, cfg.height);
    let fx = &cfg.render.camera;
    let vf = view_fx(cfg, view);
    let mut img = linear;
    if fx.vignetting > 0.0 {
        img.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            for (c, p) in row.iter_mut().enumerate() {
                *p *= vignetting_gain(fx.vignetting, w, h, c, r);
            }
        });
    }
    if vf.blur_sigma_px > 0.0 {
        img = blur(&img, w, h, vf.blur_sigma_px);
    }
    let std = cfg.render.noise_std;
    let pixels: Vec<[u8; 3]> = img
        .par_iter()
        .enumerate()
        .map(|(pixel, &p)| {
            let key = |s: u64| hash_words(&[cfg.seed, view as u64, pixel as u64, s]);
            let mut p = p;
            if fx.full_well_electrons > 0.0 {
                let sk = key(DOMAIN_SENSOR);
                p = DVec3::new(
                    sensor_noise(p.x, fx, sk),
                    sensor_noise(p.y, fx, sk ^ 1),
                    sensor_noise(p.z, fx, sk ^ 2),
                );
            }
            if fx.white_balance_jitter > 0.0 {
                p *= vf.white_balance_gain;
            }
            // The same key as the plain render: with the effects off, the same bytes.
            let nk = key(u64::MAX);
            [
                to_u8(p.x, std * gaussian(nk)),
                to_u8(p.y, std * gaussian(nk ^ 1)),
                to_u8(p.z, std * gaussian(nk ^ 2)),
            ]
        })
        .collect();
    let mut image = RgbImage::from_fn(w, h, |c, r| pixels[r * w + c]);
    if fx.jpeg_quality > 0 {
        jpeg_quantise(&mut image, fx.jpeg_quality);
    }
    image
}

/// The standard JPEG (ITU T.81 Annex K) luminance quantisation table, row-major.
const LUMA_TABLE: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
    92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];

/// The standard JPEG chrominance quantisation table, row-major.
const CHROMA_TABLE: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99,
    47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
];

/// The luma and chroma quantisation steps for `quality` (1–100) with the IJG scaling:
/// `scale = 5000/q` below 50, `200 − 2q` above; steps `(base·scale + 50)/100` in `1..=255`.
pub fn jpeg_tables(quality: u32) -> ([f64; 64], [f64; 64]) {
    let q = quality.clamp(1, 100);
    let scale = if q < 50 { 5000 / q } else { 200 - 2 * q };
    let step = |base: u16| ((u32::from(base) * scale + 50) / 100).clamp(1, 255) as f64;
    (LUMA_TABLE.map(step), CHROMA_TABLE.map(step))
}

/// `cos((2x + 1)uπ/16)·C(u)/2`: the orthonormal 8-point DCT-II basis, `[u][x]`.
fn dct_basis() -> [[f64; 8]; 8] {
    let mut b = [[0.0; 8]; 8];
    for (u, row) in b.iter_mut().enumerate() {
        let cu = if u == 0 {
            std::f64::consts::FRAC_1_SQRT_2
        } else {
            1.0
        };
        for (x, v) in row.iter_mut().enumerate() {
            *v = 0.5 * cu * ((2 * x + 1) as f64 * u as f64 * std::f64::consts::PI / 16.0).cos();
        }
    }
    b
}

/// Quantises one 8x8 block in place: forward DCT, rounding to multiples of `table`, inverse.
// Index loops read as the DCT formulas do.
#[allow(clippy::needless_range_loop)]
fn quantise_block(block: &mut [[f64; 8]; 8], table: &[f64; 64], basis: &[[f64; 8]; 8]) {
    let mut tmp = [[0.0; 8]; 8];
    // Rows then columns: F = B f Bᵀ.
    for y in 0..8 {
        for u in 0..8 {
            tmp[y][u] = (0..8).map(|x| basis[u][x] * block[y][x]).sum();
        }
    }
    let mut coef = [[0.0; 8]; 8];
    for v in 0..8 {
        for u in 0..8 {
            let f: f64 = (0..8).map(|y| basis[v][y] * tmp[y][u]).sum();
            let q = table[v * 8 + u];
            coef[v][u] = (f / q).round() * q;
        }
    }
    // Inverse: f = Bᵀ F B.
    for v in 0..8 {
        for x in 0..8 {
            tmp[v][x] = (0..8).map(|u| basis[u][x] * coef[v][u]).sum();
        }
    }
    for y in 0..8 {
        for x in 0..8 {
            block[y][x] = (0..8).map(|v| basis[v][y] * tmp[v][x]).sum();
        }
    }
}

/// JPEG-like compression artefacts: the image is converted to full-range YCbCr (JFIF), each
/// 8x8 block of each channel is DCT-quantised with the tables of `quality`, and the result is
/// converted back and rounded. Blocks past the image edge are padded by replication. What a
/// JPEG encoder and decoder would do, without chroma subsampling and entropy coding.
// Block coordinates index several arrays at once; index loops read as the formulas do.
#[allow(clippy::needless_range_loop)]
pub fn jpeg_quantise(image: &mut RgbImage, quality: u32) {
    let (w, h) = image.dims();
    let (luma, chroma) = jpeg_tables(quality);
    let basis = dct_basis();
    let bw = w.div_ceil(8);
    let src = image.clone();
    let rows: Vec<Vec<[u8; 3]>> = (0..h.div_ceil(8))
        .into_par_iter()
        .map(|by| {
            let mut out = vec![[0u8; 3]; 8 * bw * 8];
            for bx in 0..bw {
                let mut ch = [[[0.0; 8]; 8]; 3];
                for y in 0..8 {
                    for x in 0..8 {
                        let c = (bx * 8 + x).min(w - 1);
                        let r = (by * 8 + y).min(h - 1);
                        let [rr, gg, bb] = src.at(c, r).map(f64::from);
                        ch[0][y][x] = 0.299 * rr + 0.587 * gg + 0.114 * bb - 128.0;
                        ch[1][y][x] = -0.168_736 * rr - 0.331_264 * gg + 0.5 * bb;
                        ch[2][y][x] = 0.5 * rr - 0.418_688 * gg - 0.081_312 * bb;
                    }
                }
                quantise_block(&mut ch[0], &luma, &basis);
                quantise_block(&mut ch[1], &chroma, &basis);
                quantise_block(&mut ch[2], &chroma, &basis);
                for y in 0..8 {
                    for x in 0..8 {
                        let (yy, cb, cr) = (ch[0][y][x] + 128.0, ch[1][y][x], ch[2][y][x]);
                        let px = [
                            yy + 1.402 * cr,
                            yy - 0.344_136 * cb - 0.714_136 * cr,
                            yy + 1.772 * cb,
                        ];
                        out[y * bw * 8 + bx * 8 + x] =
                            px.map(|v| v.round().clamp(0.0, 255.0) as u8);
                    }
                }
            }
            out
        })
        .collect();
    for (by, block_row) in rows.iter().enumerate() {
        for y in 0..8 {
            let r = by * 8 + y;
            if r >= h {
                break;
            }
            for c in 0..w {
                *image.at_mut(c, r) = block_row[y * bw * 8 + c];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vignetting_gives_the_configured_corner_loss() {
        let (w, h) = (160, 128);
        for s in [0.1, 0.3, 0.6] {
            for (c, r) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
                let g = vignetting_gain(s, w, h, c, r);
                assert!((g - (1.0 - s)).abs() < 1e-12, "{s}: {g}");
            }
            // Monotone along the diagonal from centre to corner, 1 in the middle.
            let mut last = 1.0 + 1e-12;
            for i in 0..=64 {
                let g = vignetting_gain(s, w, h, 79 + i * 80 / 64, 63 + i * 64 / 64);
                assert!(g <= last && g <= 1.0, "{i}: {g} > {last}");
                last = g;
            }
        }
        assert_eq!(vignetting_gain(0.0, w, h, 0, 0), 1.0);
    }

    #[test]
    fn blur_of_an_impulse_is_the_gaussian() {
        let (w, h) = (41, 41);
        let sigma = 1.3;
        let mut img = vec![DVec3::ZERO; w * h];
        img[20 * w + 20] = DVec3::ONE;
        let out = blur(&img, w, h, sigma);
        let norm: f64 = (-4..=4)
            .map(|i: i32| (-(f64::from(i * i)) / (2.0 * sigma * sigma)).exp())
            .sum();
        let g = |i: i32| (-(f64::from(i * i)) / (2.0 * sigma * sigma)).exp() / norm;
        for dy in -4..=4 {
            for dx in -4..=4 {
                let v = out[(20 + dy) as usize * w + (20 + dx) as usize];
                let want = g(dx) * g(dy);
                assert!(
                    (v.x - want).abs() < 1e-12,
                    "({dx}, {dy}): {} vs {want}",
                    v.x
                );
            }
        }
        // Nothing beyond the 3σ radius, and the energy is kept.
        assert_eq!(out[20 * w + 25].x, 0.0);
        let total: f64 = out.iter().map(|p| p.x).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    fn textured(w: usize, h: usize) -> RgbImage {
        RgbImage::from_fn(w, h, |c, r| {
            let v = |k: u64| (hash_words(&[c as u64 / 3, r as u64 / 2, k]) % 200) as u8 + 20;
            [v(0), v(1), v(2)]
        })
    }

    fn mean_abs_diff(a: &RgbImage, b: &RgbImage) -> f64 {
        let n = a.data().len() as f64 * 3.0;
        a.data()
            .iter()
            .zip(b.data())
            .flat_map(|(p, q)| (0..3).map(move |i| (f64::from(p[i]) - f64::from(q[i])).abs()))
            .sum::<f64>()
            / n
    }

    #[test]
    fn jpeg_leaves_constant_blocks_and_is_nearly_idempotent() {
        for color in [[128, 128, 128], [200, 40, 90], [10, 240, 30], [255, 255, 0]] {
            let mut img = RgbImage::filled(16, 8, color);
            jpeg_quantise(&mut img, 95);
            assert!(img.data().iter().all(|&p| p == color), "{color:?}");
            // At a low quality a constant block stays constant (only its DC term moves).
            let mut img = RgbImage::filled(8, 8, color);
            jpeg_quantise(&mut img, 30);
            let first = img.data()[0];
            assert!(img.data().iter().all(|&p| p == first));
            assert!((0..3).all(|i| (i32::from(first[i]) - i32::from(color[i])).abs() <= 6));
        }
        let orig = textured(40, 24);
        let mut once = orig.clone();
        jpeg_quantise(&mut once, 50);
        let mut twice = once.clone();
        jpeg_quantise(&mut twice, 50);
        let (d1, d2) = (mean_abs_diff(&orig, &once), mean_abs_diff(&once, &twice));
        assert!(
            d1 > 3.0,
            "quality 50 should visibly change a noisy image: {d1}"
        );
        assert!(
            d2 < 0.25 * d1,
            "recompression should change much less: {d2} vs {d1}"
        );
        // Higher quality changes less.
        let mut hq = orig.clone();
        jpeg_quantise(&mut hq, 90);
        assert!(mean_abs_diff(&orig, &hq) < 0.5 * d1);
    }

    #[test]
    fn jpeg_tables_follow_the_ijg_scaling() {
        let (l, c) = jpeg_tables(50);
        assert_eq!((l[0], l[63], c[0]), (16.0, 99.0, 17.0));
        let (l, _) = jpeg_tables(100);
        assert!(l.iter().all(|&q| q == 1.0));
        let (l, _) = jpeg_tables(1);
        assert_eq!(l[0], 255.0);
        let (l, _) = jpeg_tables(75);
        assert_eq!(l[0], 8.0);
    }

    #[test]
    fn sensor_noise_grows_with_the_signal() {
        let fx = CameraFxConfig {
            full_well_electrons: 1000.0,
            read_noise_electrons: 5.0,
            ..CameraFxConfig::default()
        };
        let spread = |x: f64| {
            let n = 20000;
            let v: Vec<f64> = (0..n).map(|i| sensor_noise(x, &fx, i)).collect();
            let m = v.iter().sum::<f64>() / n as f64;
            let var = v.iter().map(|y| (y - m).powi(2)).sum::<f64>() / n as f64;
            (m, var.sqrt())
        };
        let (m0, s0) = spread(0.0);
        let (m1, s1) = spread(0.5);
        // Read noise alone at black: 5 e⁻ of 1000; shot + read at half scale: √(500 + 25).
        assert!(m0.abs() < 1e-3 && (s0 - 0.005).abs() < 3e-4, "{m0} {s0}");
        assert!((m1 - 0.5).abs() < 1e-3, "{m1}");
        assert!((s1 - 525f64.sqrt() / 1000.0).abs() < 1e-3, "{s1}");
    }
}
