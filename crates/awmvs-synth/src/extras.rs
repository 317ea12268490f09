//! Optional hard geometry for photo-like training data: thin rods, large occluders near the
//! cameras and background panels at other depths. Added after the cameras are placed (the
//! occluders stand in front of chosen cameras, the background on the far side) from an rng
//! of their own, seeded by a hash: with every count at 0 nothing is drawn and the scene is
//! exactly the plain one. All are analytic primitives, so GT depth stays exact.

use crate::config::SynthConfig;
use crate::noise::hash_words;
use crate::photo::PhotoSet;
use crate::scene::{Object, World, fine_frequency, in_disc, material, pixel_footprint, uniform};
use crate::shapes::{Shape, frame_to_local};
use awmvs_core::{Camera, DMat3, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hash domain of the extra geometry's rng ("extr").
const DOMAIN_EXTRAS: u64 = 0x6578_7472;

/// Tries per object to find a placement clear of every camera.
const PLACEMENT_TRIES: usize = 16;

/// Whether the config asks for any extra geometry.
pub fn any_extras(cfg: &SynthConfig) -> bool {
    let sc = &cfg.scene;
    sc.num_rods[1] > 0 || sc.num_occluders[1] > 0 || sc.num_background[1] > 0
}

fn count(rng: &mut impl Rng, r: [usize; 2]) -> usize {
    rng.random_range(r[0]..=r[1])
}

/// Whether a bounding sphere at `c` of `radius` keeps `margin` from every camera centre.
fn clear_of(cameras: &[Camera], c: DVec3, radius: f64, margin: f64) -> bool {
    cameras
        .iter()
        .all(|cam| (cam.center() - c).length() > radius + margin)
}

/// Adds the configured rods, occluders and background panels to `world` (after the ground and
/// wall, before the rest, so that the costly mounds stay last).
pub fn add_extras(world: &mut World, cfg: &SynthConfig, cameras: &[Camera], photos: &PhotoSet) {
    if !any_extras(cfg) {
        return;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(hash_words(&[cfg.seed, DOMAIN_EXTRAS]));
    let fine = fine_frequency(cfg);
    let mut extra = Vec::new();
    let obj = |rng: &mut ChaCha8Rng, shape: Shape| Object {
        shape,
        material: material(rng, cfg, photos, fine, None),
        casts_shadow: true,
    };
    for shape in rods(&mut rng, cfg, cameras) {
        extra.push(obj(&mut rng, shape));
    }
    for shape in occluders(&mut rng, cfg, cameras, world.center) {
        extra.push(obj(&mut rng, shape));
    }
    for shape in background(&mut rng, cfg, cameras, world.center) {
        extra.push(obj(&mut rng, shape));
    }
    let at = world.objects.len().min(2);
    world.objects.splice(at..at, extra);
}

/// Thin rods among the objects: upright poles and leaning sticks (tilt up to 50° from
/// vertical), radius `rod_radius_px` pixels at the mean distance, rooted slightly below ground.
fn rods(rng: &mut impl Rng, cfg: &SynthConfig, cameras: &[Camera]) -> Vec<Shape> {
    let sc = &cfg.scene;
    let px = pixel_footprint(cfg);
    let n = count(rng, sc.num_rods);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        for _ in 0..PLACEMENT_TRIES {
            let xy = in_disc(rng, sc.layout_radius * 1.1);
            let radius = uniform(rng, sc.rod_radius_px[0], sc.rod_radius_px[1]) * px;
            let length = uniform(rng, 0.8, 2.2);
            let tilt = uniform(rng, 0.0, 50f64.to_radians()) * rng.random::<f64>();
            let az = uniform(rng, 0.0, std::f64::consts::TAU);
            let axis = DVec3::new(tilt.sin() * az.cos(), tilt.sin() * az.sin(), tilt.cos());
            let base = xy.extend(-2.0 * radius);
            let mid = base + axis * (0.5 * length);
            if clear_of(cameras, mid, 0.5 * length + radius, 0.2) {
                out.push(Shape::Rod {
                    base,
                    to_local: frame_to_local(axis),
                    radius,
                    length,
                });
                break;
            }
        }
    }
    out
}

/// Large occluders in front of randomly chosen cameras: 15–40 % of the way to the scene
/// centre, 0–70 % of the half field of view off the optical axis, subtending 4–10° of radius:
/// a sphere, a box or a post from the ground.
fn occluders(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    cameras: &[Camera],
    center: DVec3,
) -> Vec<Shape> {
    let n = count(rng, cfg.scene.num_occluders);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        for _ in 0..PLACEMENT_TRIES {
            let cam = &cameras[rng.random_range(0..cameras.len())];
            let eye = cam.center();
            let rot = cam.rotation();
            // Camera axes in the world: rows of the world-to-camera rotation.
            let (right, down) = (rot.row(0), rot.row(1));
            let fwd = (center - eye).normalize();
            let dist = (center - eye).length() * uniform(rng, 0.15, 0.4);
            let half_fov = (0.5 * cfg.width as f64 / cam.k_rows()[0][0]).atan();
            let off = uniform(rng, 0.0, 0.7) * half_fov;
            let psi = uniform(rng, 0.0, std::f64::consts::TAU);
            let dir =
                (fwd * off.cos() + (right * psi.cos() + down * psi.sin()) * off.sin()).normalize();
            let c = eye + dir * dist;
            let radius = dist * uniform(rng, 4f64.to_radians(), 10f64.to_radians()).tan();
            let kind = rng.random_range(0..3);
            let (shape, bound_center, bound) = match kind {
                0 => (Shape::Sphere { center: c, radius }, c, radius),
                1 => {
                    let half = DVec3::new(
                        radius * uniform(rng, 0.6, 1.0),
                        radius * uniform(rng, 0.6, 1.0),
                        radius * uniform(rng, 0.6, 1.0),
                    );
                    let yaw = DMat3::from_rotation_z(uniform(rng, 0.0, std::f64::consts::TAU));
                    (
                        Shape::Box {
                            center: c,
                            half,
                            to_local: yaw.transpose(),
                        },
                        c,
                        half.length(),
                    )
                }
                _ => {
                    // A post: a vertical cylinder from the ground to above the line of sight.
                    let r = 0.6 * radius;
                    let height = (c.z + radius * uniform(rng, 1.0, 4.0)).max(0.1);
                    let base = DVec2::new(c.x, c.y).extend(0.0);
                    let mid = base + DVec3::Z * (0.5 * height);
                    (
                        Shape::Cylinder {
                            base,
                            radius: r,
                            height,
                        },
                        mid,
                        DVec2::new(r, 0.5 * height).length(),
                    )
                }
            };
            if clear_of(cameras, bound_center, bound, 0.05) {
                out.push(shape);
                break;
            }
        }
    }
    out
}

/// Background panels (thin boxes facing the centre, ±20°) on the side away from the cameras,
/// within ±60° of azimuth, so that the background has other depths than the wall alone:
/// alternately tall boards near the wall (radius 0.75–0.95 of it, 40–90 % of its height)
/// and lower panels between the objects and the wall.
fn background(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    cameras: &[Camera],
    center: DVec3,
) -> Vec<Shape> {
    let sc = &cfg.scene;
    let mean = cameras
        .iter()
        .map(|c| {
            let v = c.center() - center;
            DVec2::new(v.x, v.y).normalize_or_zero()
        })
        .sum::<DVec2>();
    let far = if mean.length() > 1e-9 {
        -mean.normalize()
    } else {
        DVec2::X
    };
    let far_az = far.y.atan2(far.x);
    let n = count(rng, sc.num_background);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        for _ in 0..PLACEMENT_TRIES {
            let az = far_az + uniform(rng, -60f64.to_radians(), 60f64.to_radians());
            let lo = sc.layout_radius + 0.4;
            let (radius, height) = if i % 2 == 0 {
                (
                    sc.wall_radius * uniform(rng, 0.75, 0.95),
                    sc.wall_height * uniform(rng, 0.4, 0.9),
                )
            } else {
                let hi = (sc.wall_radius - 0.3).max(lo);
                (uniform(rng, lo, hi), uniform(rng, 0.5, 1.6))
            };
            // Never inside the objects' layout, whatever the wall radius.
            let radius = radius.max(lo);
            let half = DVec3::new(
                uniform(rng, 0.4, 1.2),
                uniform(rng, 0.03, 0.08),
                0.5 * height,
            );
            let xy = DVec2::new(az.cos(), az.sin()) * radius;
            let c = xy.extend(0.5 * height);
            // The panel's thin y axis points at the centre, turned by up to ±20°.
            let yaw = az + std::f64::consts::FRAC_PI_2 + uniform(rng, -0.35, 0.35);
            if clear_of(cameras, c, half.length(), 0.1) {
                out.push(Shape::Box {
                    center: c,
                    half,
                    to_local: DMat3::from_rotation_z(yaw).transpose(),
                });
                break;
            }
        }
    }
    out
}
