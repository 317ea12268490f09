//! Hash-based noise: a pure function of its inputs, so the order in which pixels are rendered
//! (and how rayon schedules them) cannot change a single bit of the output.

use awmvs_core::DVec3;

/// The splitmix64 finaliser: a fast, well-mixed 64-bit bijection.
#[inline]
pub fn mix64(mut x: u64) -> u64 {
    x ^= x >> 30;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 27;
    x = x.wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Hashes a sequence of words into one (order matters).
#[inline]
pub fn hash_words(words: &[u64]) -> u64 {
    words.iter().fold(0x243f_6a88_85a3_08d3, |h, &w| {
        mix64(h ^ w.wrapping_add(0x9e37_79b9_7f4a_7c15))
    })
}

/// A uniform value in `[0, 1)` from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal value from a hash (Box–Muller on two derived uniforms).
pub fn gaussian(h: u64) -> f64 {
    let u1 = unit(mix64(h ^ 0x5851_f42d_4c95_7f2d)).max(1e-300);
    let u2 = unit(mix64(h ^ 0x1405_7b7e_f767_814f));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The lattice value at integer point `(x, y, z)` for noise stream `seed`, in `[0, 1)`.
#[inline]
fn lattice(seed: u64, x: i64, y: i64, z: i64) -> f64 {
    let k = (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
        ^ (z as u64).wrapping_mul(0x1656_67b1_9e37_79f9);
    unit(mix64(k ^ seed))
}

/// `floor` as an integer without a libm call (baseline x86-64 has no SSE4.1 `roundsd`).
#[inline]
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    if (i as f64) > x { i - 1 } else { i }
}

/// Quintic fade: C² continuity, so shading of noise-derived values has no creases.
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Smooth 3-D value noise in `[0, 1)`, one feature per lattice cell.
pub fn value_noise(seed: u64, p: DVec3) -> f64 {
    let (x, y, z) = (floor_i64(p.x), floor_i64(p.y), floor_i64(p.z));
    let (fx, fy, fz) = (x as f64, y as f64, z as f64);
    let (tx, ty, tz) = (fade(p.x - fx), fade(p.y - fy), fade(p.z - fz));
    let c = |dx: i64, dy: i64, dz: i64| lattice(seed, x + dx, y + dy, z + dz);
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), tx);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), tx);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), tx);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Fractal sum of `octaves` value-noise layers (lacunarity 2, gain ½), normalised to `[0, 1]`
/// and contrast-stretched (sums of layers cluster around ½).
pub fn fbm(seed: u64, p: DVec3, octaves: u32) -> f64 {
    let (mut sum, mut norm, mut amp, mut q) = (0.0, 0.0, 1.0, p);
    for o in 0..octaves.max(1) {
        sum += amp * value_noise(mix64(seed.wrapping_add(u64::from(o))), q);
        norm += amp;
        amp *= 0.5;
        // An irrational-ish shift decorrelates the lattices of successive octaves.
        q = q * 2.0 + DVec3::new(17.31, -9.73, 5.19);
    }
    ((sum / norm - 0.5) * 2.2 + 0.5).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_continuous_and_bounded() {
        let seed = 42;
        for i in 0..1000 {
            let p = DVec3::new(
                i as f64 * 0.0137,
                -(i as f64) * 0.0071,
                0.3 + i as f64 * 0.003,
            );
            let a = value_noise(seed, p);
            let b = value_noise(seed, p + DVec3::splat(1e-7));
            assert!((0.0..1.0).contains(&a));
            assert!((a - b).abs() < 1e-5);
            let f = fbm(seed, p, 5);
            assert!((0.0..=1.0).contains(&f));
        }
    }

    #[test]
    fn gaussian_has_unit_spread() {
        let n = 20000;
        let xs: Vec<f64> = (0..n).map(|i| gaussian(mix64(i))).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
