//! Procedural solid textures: functions of the 3-D surface point, so a surface looks the same
//! from every view (only shading changes) and stereo matching has something to lock onto.

use crate::config::TextureConfig;
use crate::noise::{fbm, hash_words, mix64, unit};
use crate::photo::{PhotoMap, PhotoSet};
use awmvs_core::{DVec2, DVec3};
use rand::Rng;

/// Hash domain of the texture-kind choice ("txkd").
const DOMAIN_TEXTURE_KIND: u64 = 0x7478_6b64;

/// The large-scale structure a texture lays over its noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// Multi-octave value noise through a three-colour palette.
    Noise,
    /// A 3-D checkerboard of cell size `1 / freq`, blended with the noise.
    Checker { freq: f64 },
    /// Noise-warped stripes across `dir`, `freq` per unit.
    Stripes { dir: DVec3, freq: f64, warp: f64 },
    /// Weak texture: one colour, brightness varying by `±contrast/2` (fine noise only).
    Uniform { contrast: f64 },
    /// Strictly periodic square tiles of side `period` (scene units) with darker grout lines, laid on the
    /// two world axes most across the surface normal (tri-planar).
    Tiles { period: f64, contrast: f64 },
    /// Strictly periodic hard-edged two-colour stripes across `dir`: one cycle (a stripe of
    /// each colour) per `period` scene units.
    HardStripes {
        dir: DVec3,
        period: f64,
        contrast: f64,
    },
    /// A strictly periodic two-colour 3-D checker of cell size `period`.
    TwoTone { period: f64, contrast: f64 },
}

/// A solid texture: palette, pattern, and two noise layers (coarse colour, fine brightness).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pattern: Pattern,
    palette: [DVec3; 3],
    /// Colour of the second checker/stripe phase.
    alt: DVec3,
    /// Lattice frequency of the coarse colour noise, per unit.
    base_freq: f64,
    /// Octaves of the colour noise (down to the fine detail scale).
    octaves: u32,
    /// Lattice frequency of the fine brightness noise (set by the pixel footprint).
    fine_freq: f64,
    offset: DVec3,
    seed: u64,
    /// A photograph laid over the surface instead of the pattern (`scene.textures.photo_prob`).
    photo: Option<PhotoMap>,
}

/// A saturated-ish random colour in linear RGB (HSV with moderate saturation).
fn random_color(rng: &mut impl Rng) -> DVec3 {
    let h = rng.random::<f64>() * 6.0;
    let s = rng.random_range(0.3..0.9);
    let v = rng.random_range(0.35..1.0);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    // sRGB-ish to linear so that colours read as chosen after the display gamma.
    DVec3::new(r + m, g + m, b + m).powf(2.2)
}

fn random_unit(rng: &mut impl Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let l = v.length();
        if l > 0.1 && l <= 1.0 {
            return v / l;
        }
    }
}

#[inline]
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

impl Texture {
    /// A random texture whose finest detail has lattice frequency `fine_freq` (per unit).
    ///
    /// `pattern_bias` picks the pattern when `Some` (0 noise, 1 checker, 2 stripes).
    pub fn random(rng: &mut impl Rng, fine_freq: f64, pattern_bias: Option<u32>) -> Self {
        let kind = pattern_bias.unwrap_or_else(|| rng.random_range(0..3));
        let pattern = match kind {
            0 => Pattern::Noise,
            1 => Pattern::Checker {
                freq: rng.random_range(1.5..5.0),
            },
            _ => Pattern::Stripes {
                dir: random_unit(rng),
                freq: rng.random_range(2.0..8.0),
                warp: rng.random_range(0.2..1.5),
            },
        };
        let base_freq: f64 = rng.random_range(1.5..5.0);
        let ratio = (fine_freq / base_freq).max(1.0);
        let octaves = (ratio.log2().ceil() as u32).clamp(1, 8);
        Self {
            pattern,
            palette: [random_color(rng), random_color(rng), random_color(rng)],
            alt: random_color(rng),
            base_freq,
            octaves,
            fine_freq,
            offset: DVec3::new(
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
                rng.random_range(-100.0..100.0),
            ),
            seed: rng.random(),
            photo: None,
        }
    }

    /// The texture with the extra kinds of `tc` applied: by a hash of its seed it becomes
    /// weak, repetitive or a photo from `photos` with the configured probabilities, and its
    /// pattern sizes are scaled by a log-uniform factor. Unchanged when `tc` is the default.
    /// `pixel_size` is one image pixel at the mean camera distance, scene units.
    pub fn restyle(mut self, tc: &TextureConfig, photos: &PhotoSet, pixel_size: f64) -> Self {
        let rnd = |k: u64| unit(hash_words(&[self.seed, DOMAIN_TEXTURE_KIND, k]));
        let pick = rnd(0);
        let contrast = tc.weak_contrast;
        if pick < tc.weak_prob {
            self.pattern = Pattern::Uniform { contrast };
            return self;
        }
        if pick < tc.weak_prob + tc.repetitive_prob {
            let [p0, p1] = tc.repetitive_period;
            let period = p0 * (p1 / p0).powf(rnd(1));
            self.pattern = match (rnd(2) * 3.0) as u32 {
                0 => Pattern::Tiles { period, contrast },
                1 => Pattern::HardStripes {
                    dir: [
                        DVec3::X,
                        DVec3::Y,
                        DVec3::Z,
                        DVec3::new(1.0, 1.0, 0.0).normalize(),
                    ][((rnd(3) * 4.0) as usize).min(3)],
                    period,
                    contrast,
                },
                _ => Pattern::TwoTone { period, contrast },
            };
            return self;
        }
        if pick < tc.weak_prob + tc.repetitive_prob + tc.photo_prob
            && let Some(photo) = photos.pick(hash_words(&[self.seed, DOMAIN_TEXTURE_KIND, 5]))
        {
            let [t0, t1] = tc.photo_texel_px;
            let texel = pixel_size * t0 * (t1 / t0).powf(rnd(6));
            let angle = std::f64::consts::TAU * rnd(7);
            let span = DVec2::new(photo.width() as f64, photo.height() as f64);
            let offsets = [8, 9, 10].map(|k| DVec2::new(rnd(k), rnd(k + 10)) * span * 2.0);
            let tint = if photo.gray {
                // A hue for grey photos: the palette colour, brightest channel at 1.
                let c = self.palette[0];
                c / c.max_element().max(1e-6)
            } else {
                DVec3::ONE
            } * (0.7 + 0.4 * rnd(11));
            self.photo = Some(PhotoMap {
                photo,
                texel,
                rotation: DVec2::new(angle.cos(), angle.sin()),
                offsets,
                tint,
            });
            return self;
        }
        let [f0, f1] = tc.size_factor;
        if f0 != 1.0 || f1 != 1.0 {
            let factor = f0 * (f1 / f0).powf(rnd(4));
            self.base_freq /= factor;
            let ratio = (self.fine_freq / self.base_freq).max(1.0);
            self.octaves = (ratio.log2().ceil() as u32).clamp(1, 8);
            match &mut self.pattern {
                Pattern::Checker { freq } | Pattern::Stripes { freq, .. } => *freq /= factor,
                _ => {}
            }
        }
        self
    }

    /// The pattern (for tests and docs).
    pub fn pattern(&self) -> Pattern {
        self.pattern
    }

    /// The photo laid on the surface, if any.
    pub fn photo(&self) -> Option<&PhotoMap> {
        self.photo.as_ref()
    }

    /// Linear-RGB albedo at world point `p` on a surface with unit normal `n`, in `(0, 1]`.
    pub fn albedo(&self, p: DVec3, n: DVec3) -> DVec3 {
        let q = p + self.offset;
        if let Some(map) = &self.photo {
            return map.albedo(q, n).clamp(DVec3::splat(0.01), DVec3::ONE);
        }
        if let Some(col) = self.periodic_albedo(q, n) {
            return col;
        }
        let n = fbm(self.seed, q * self.base_freq, self.octaves);
        let [c0, c1, c2] = self.palette;
        let base = if n < 0.5 {
            c0.lerp(c1, n * 2.0)
        } else {
            c1.lerp(c2, n * 2.0 - 1.0)
        };
        let col = match self.pattern {
            Pattern::Checker { freq } => {
                let c = (q * freq).floor();
                let odd = (c.x as i64 + c.y as i64 + c.z as i64).rem_euclid(2) == 1;
                if odd {
                    base.lerp(self.alt * (0.6 + 0.4 * n), 0.7)
                } else {
                    base
                }
            }
            Pattern::Stripes { dir, freq, warp } => {
                let s = 0.5 + 0.5 * (std::f64::consts::TAU * (q.dot(dir) * freq + warp * n)).sin();
                base.lerp(self.alt, smoothstep((s - 0.3) / 0.4))
            }
            // Noise (the periodic kinds returned above).
            _ => base,
        };
        // Fine brightness noise near the pixel scale: every patch is distinctive.
        let b = fbm(mix64(self.seed), q * self.fine_freq, 2);
        (col * (0.55 + 0.9 * b)).clamp(DVec3::splat(0.01), DVec3::ONE)
    }

    /// Albedo of the weak and repetitive kinds (`None` for the others): no colour noise,
    /// only a faint fine brightness noise of relative amplitude `contrast`.
    fn periodic_albedo(&self, q: DVec3, n: DVec3) -> Option<DVec3> {
        let (col, contrast) = match self.pattern {
            Pattern::Noise | Pattern::Checker { .. } | Pattern::Stripes { .. } => return None,
            Pattern::Uniform { contrast } => (self.palette[1], contrast),
            Pattern::Tiles { period, contrast } => {
                // Tri-planar: the two axes most across the normal.
                let a = n.abs();
                let (u, v) = if a.x >= a.y && a.x >= a.z {
                    (q.y, q.z)
                } else if a.y >= a.z {
                    (q.x, q.z)
                } else {
                    (q.x, q.y)
                };
                let grout = |x: f64| {
                    let f = (x / period).rem_euclid(1.0);
                    f.min(1.0 - f) < 0.06
                };
                let c = if grout(u) || grout(v) {
                    self.alt * 0.35
                } else {
                    self.palette[0]
                };
                (c, contrast)
            }
            Pattern::HardStripes {
                dir,
                period,
                contrast,
            } => {
                let c = if (q.dot(dir) / period).rem_euclid(1.0) < 0.5 {
                    self.palette[0]
                } else {
                    self.alt
                };
                (c, contrast)
            }
            Pattern::TwoTone { period, contrast } => {
                let c = (q / period).floor();
                let odd = (c.x as i64 + c.y as i64 + c.z as i64).rem_euclid(2) == 1;
                (if odd { self.alt } else { self.palette[0] }, contrast)
            }
        };
        let b = fbm(mix64(self.seed), q * self.fine_freq, 2);
        Some((col * (1.0 + contrast * (b - 0.5))).clamp(DVec3::splat(0.01), DVec3::ONE))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn textures_vary_and_stay_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kind in 0..3 {
            let t = Texture::random(&mut rng, 60.0, Some(kind));
            let mut lo = f64::MAX;
            let mut hi = f64::MIN;
            for i in 0..2000 {
                let p = DVec3::new(i as f64 * 0.011, (i % 37) as f64 * 0.05, 0.2);
                let a = t.albedo(p, DVec3::Z);
                assert!(a.min_element() > 0.0 && a.max_element() <= 1.0);
                lo = lo.min(a.element_sum());
                hi = hi.max(a.element_sum());
            }
            assert!(hi - lo > 0.2, "texture {kind} is too flat: {lo}..{hi}");
        }
    }

    fn sample_along(t: &Texture, step: f64, n: usize) -> Vec<DVec3> {
        (0..n)
            .map(|i| t.albedo(DVec3::new(i as f64 * step, 0.37, 0.0), DVec3::Z))
            .collect()
    }

    #[test]
    fn weak_textures_are_near_uniform() {
        let tc = TextureConfig {
            weak_prob: 1.0,
            weak_contrast: 0.02,
            ..TextureConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..5 {
            let t = Texture::random(&mut rng, 60.0, None).restyle(&tc, &PhotoSet::default(), 0.01);
            assert!(matches!(t.pattern(), Pattern::Uniform { .. }));
            let v: Vec<f64> = sample_along(&t, 0.013, 2000)
                .iter()
                .map(|a| a.element_sum())
                .collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
            // Relative spread at most the contrast (2 %), against > 20 % for normal textures.
            assert!(hi / lo - 1.0 <= 0.0205 && hi > lo, "{lo}..{hi}");
        }
    }

    #[test]
    fn repetitive_textures_repeat_with_their_period() {
        let tc = TextureConfig {
            repetitive_prob: 1.0,
            weak_contrast: 0.0,
            repetitive_period: [0.1, 0.3],
            ..TextureConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut kinds = [0; 3];
        for _ in 0..30 {
            let t = Texture::random(&mut rng, 60.0, None).restyle(&tc, &PhotoSet::default(), 0.01);
            // (nominal period, shift that repeats the pattern, its direction)
            let (nominal, period, dir) = match t.pattern() {
                Pattern::Tiles { period, .. } => {
                    kinds[0] += 1;
                    (period, period, DVec3::X)
                }
                Pattern::HardStripes { period, dir, .. } => {
                    kinds[1] += 1;
                    (period, period, dir)
                }
                Pattern::TwoTone { period, .. } => {
                    kinds[2] += 1;
                    // Two cells along an axis: the same parity.
                    (period, 2.0 * period, DVec3::X)
                }
                other => panic!("{other:?}"),
            };
            assert!((0.1..=0.3).contains(&nominal), "{nominal}");
            let mut differs = false;
            for i in 0..200 {
                let p = DVec3::new(i as f64 * 0.0173, 0.41 + i as f64 * 0.0071, 0.0);
                let a = t.albedo(p, DVec3::Z);
                let b = t.albedo(p + dir * period, DVec3::Z);
                assert!((a - b).length() < 1e-6, "not periodic: {a} vs {b}");
                differs |= (a - t.albedo(p + dir * 0.5 * period, DVec3::Z)).length() > 0.01;
            }
            assert!(
                differs,
                "a periodic pattern should not be flat: {:?}",
                t.pattern()
            );
        }
        assert!(kinds.iter().all(|&k| k > 0), "{kinds:?}");
    }

    #[test]
    fn default_texture_config_changes_nothing_and_size_factor_scales() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let t = Texture::random(&mut rng, 60.0, Some(1));
        assert_eq!(
            t.clone()
                .restyle(&TextureConfig::default(), &PhotoSet::default(), 0.01),
            t
        );
        let big = t.clone().restyle(
            &TextureConfig {
                size_factor: [3.0, 3.0],
                ..TextureConfig::default()
            },
            &PhotoSet::default(),
            0.01,
        );
        let (Pattern::Checker { freq: f0 }, Pattern::Checker { freq: f1 }) =
            (t.pattern(), big.pattern())
        else {
            panic!("checker expected");
        };
        assert!((f0 / f1 - 3.0).abs() < 1e-12);
    }

    #[test]
    fn photos_replace_the_pattern_with_their_probability_and_texel_range() {
        let px: Vec<[u8; 3]> = (0..32 * 32)
            .map(|i| [(i * 37 % 256) as u8, (i * 11 % 256) as u8, 90])
            .collect();
        let photos =
            PhotoSet::from_photos(vec![crate::photo::Photo::from_srgb8(32, 32, &px).unwrap()]);
        let tc = TextureConfig {
            weak_prob: 0.3,
            photo_prob: 0.4,
            photo_texel_px: [1.0, 2.0],
            ..TextureConfig::default()
        };
        let weak_only = TextureConfig {
            weak_prob: 0.3,
            ..TextureConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut with_photo, n) = (0, 400);
        for _ in 0..n {
            let t = Texture::random(&mut rng, 60.0, None);
            let a = t.clone().restyle(&tc, &photos, 0.01);
            let b = t.clone().restyle(&weak_only, &photos, 0.01);
            // The weak draw is the same with or without photos.
            assert_eq!(
                matches!(a.pattern(), Pattern::Uniform { .. }),
                matches!(b.pattern(), Pattern::Uniform { .. })
            );
            if let Some(map) = a.photo() {
                with_photo += 1;
                assert!(!matches!(a.pattern(), Pattern::Uniform { .. }));
                assert!(
                    (0.01 - 1e-12..=0.02 + 1e-12).contains(&map.texel),
                    "{}",
                    map.texel
                );
                let p = DVec3::new(0.3, -0.2, 0.1);
                let want = map
                    .albedo(p + a.offset, DVec3::Y)
                    .clamp(DVec3::splat(0.01), DVec3::ONE);
                assert!((a.albedo(p, DVec3::Y) - want).length() < 1e-12);
            }
            // Without photos to pick, the texture stays procedural.
            assert!(t.restyle(&tc, &PhotoSet::default(), 0.01).photo().is_none());
        }
        let share = with_photo as f64 / n as f64;
        assert!((share - 0.4).abs() < 0.08, "{share}");
    }
}
