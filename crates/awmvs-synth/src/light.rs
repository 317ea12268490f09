//! Area lights: a disc or a square facing the scene centre, represented by a fixed set of
//! sample points (the same for every pixel and view, so soft shadows are view-consistent,
//! as a real penumbra is). The points are stratified and rotated by a hash of the seed.

use crate::config::{LightConfig, LightKind};
use crate::noise::{hash_words, unit};
use awmvs_core::DVec3;

/// Hash domain of the area-light sample pattern ("alit").
const DOMAIN_AREA_LIGHT: u64 = 0x616c_6974;

/// A unit vector orthogonal to `n` (unit) and another completing a right-handed frame.
fn frame(n: DVec3) -> (DVec3, DVec3) {
    let helper = if n.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
    let a = n.cross(helper).normalize();
    (a, n.cross(a))
}

/// Sample points of the light centred at `center_of_light`, facing `target`. Empty for a
/// point light (the caller then uses the centre alone, exactly as before area lights).
///
/// Disc: a Vogel (golden-angle) spiral of `samples` points, `r_k = size·√((k + ½)/N)`.
/// Square: a `⌈√N⌉`-per-side stratified grid, one hashed-jittered point per cell, the first
/// `N` cells in row order.
pub fn area_light_points(
    light: &LightConfig,
    seed: u64,
    center_of_light: DVec3,
    target: DVec3,
) -> Vec<DVec3> {
    if light.kind == LightKind::Point {
        return Vec::new();
    }
    let n = light.samples.max(1);
    let normal = (target - center_of_light)
        .try_normalize()
        .unwrap_or(DVec3::Z);
    let (a, b) = frame(normal);
    let rnd = |k: u64, axis: u64| unit(hash_words(&[seed, DOMAIN_AREA_LIGHT, k, axis]));
    let rotation = std::f64::consts::TAU * rnd(u64::MAX, 0);
    (0..n)
        .map(|k| {
            let (x, y) = match light.kind {
                LightKind::Disc => {
                    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
                    let r = light.size * ((k as f64 + 0.5) / n as f64).sqrt();
                    let phi = rotation + golden * k as f64;
                    (r * phi.cos(), r * phi.sin())
                }
                _ => {
                    let side = (n as f64).sqrt().ceil() as usize;
                    let (i, j) = (k % side, k / side);
                    let cell = 2.0 * light.size / side as f64;
                    (
                        -light.size + cell * (i as f64 + rnd(k as u64, 1)),
                        -light.size + cell * (j as f64 + rnd(k as u64, 2)),
                    )
                }
            };
            center_of_light + a * x + b * y
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_the_light_and_face_the_target() {
        let c = DVec3::new(3.0, -2.0, 6.0);
        let t = DVec3::new(0.0, 0.0, 0.3);
        let n = (t - c).normalize();
        for kind in [LightKind::Disc, LightKind::Rect] {
            let cfg = LightConfig {
                kind,
                size: 0.5,
                samples: 16,
            };
            let pts = area_light_points(&cfg, 9, c, t);
            assert_eq!(pts.len(), 16);
            let mean = pts.iter().copied().sum::<DVec3>() / 16.0;
            assert!((mean - c).length() < 0.2, "{kind:?}: {mean}");
            for p in &pts {
                assert!((p - c).dot(n).abs() < 1e-12, "not in the light's plane");
                let r = (p - c).length();
                let max = if kind == LightKind::Disc {
                    0.5
                } else {
                    0.5 * 2f64.sqrt()
                };
                assert!(r <= max + 1e-12, "{kind:?}: {r}");
            }
            assert_eq!(pts, area_light_points(&cfg, 9, c, t), "deterministic");
        }
        let point = LightConfig::default();
        assert!(area_light_points(&point, 9, c, t).is_empty());
    }
}
