//! Procedural solid textures: functions of the 3-D surface point, so a surface looks the same
//! from every view (only shading changes) and stereo matching has something to lock onto.

use crate::noise::{fbm, mix64};
use awmvs_core::DVec3;
use rand::Rng;

/// The large-scale structure a texture lays over its noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    /// Multi-octave value noise through a three-colour palette.
    Noise,
    /// A 3-D checkerboard of cell size `1 / freq`, blended with the noise.
    Checker { freq: f64 },
    /// Noise-warped stripes across `dir`, `freq` per unit.
    Stripes { dir: DVec3, freq: f64, warp: f64 },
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
        }
    }

    /// Linear-RGB albedo at world point `p`, in `(0, 1]`.
    pub fn albedo(&self, p: DVec3) -> DVec3 {
        let q = p + self.offset;
        let n = fbm(self.seed, q * self.base_freq, self.octaves);
        let [c0, c1, c2] = self.palette;
        let base = if n < 0.5 {
            c0.lerp(c1, n * 2.0)
        } else {
            c1.lerp(c2, n * 2.0 - 1.0)
        };
        let col = match self.pattern {
            Pattern::Noise => base,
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
        };
        // Fine brightness noise near the pixel scale: every patch is distinctive.
        let b = fbm(mix64(self.seed), q * self.fine_freq, 2);
        (col * (0.55 + 0.9 * b)).clamp(DVec3::splat(0.01), DVec3::ONE)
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
                let a = t.albedo(p);
                assert!(a.min_element() > 0.0 && a.max_element() <= 1.0);
                lo = lo.min(a.element_sum());
                hi = hi.max(a.element_sum());
            }
            assert!(hi - lo > 0.2, "texture {kind} is too flat: {lo}..{hi}");
        }
    }
}
