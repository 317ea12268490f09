//! Random scene layout: textured primitives on a ground disc inside a backdrop wall, lit by
//! one point or area light. Optional extra geometry is added by [`crate::extras`].

use crate::config::SynthConfig;
use crate::light::area_light_points;
use crate::photo::PhotoSet;
use crate::shapes::{Hit, Mound, Shape, T_MIN, Wave};
use crate::texture::Texture;
use awmvs_core::{DMat3, DVec2, DVec3};
use rand::Rng;

/// Surface appearance: solid texture plus Blinn–Phong specular lobe.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub texture: Texture,
    /// Specular strength (times the light colour).
    pub specular: f64,
    /// Blinn–Phong exponent.
    pub shininess: f64,
}

/// A primitive with its material.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    pub shape: Shape,
    pub material: Material,
    /// The backdrop (ground, wall) casts no shadows: its one-sided wall would otherwise
    /// shade the scene from outside.
    pub casts_shadow: bool,
}

/// The whole scene: objects and light.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub objects: Vec<Object>,
    /// Point light position (the centre of an area light).
    pub light: DVec3,
    /// Sample points of an area light; empty for a point light (then `light` alone).
    pub light_points: Vec<DVec3>,
    /// Light colour and intensity (linear RGB).
    pub light_color: DVec3,
    /// The point the cameras aim at.
    pub center: DVec3,
}

/// A hit and the object it belongs to.
#[derive(Debug, Clone, Copy)]
pub struct SceneHit {
    pub hit: Hit,
    pub object: usize,
}

impl World {
    /// Nearest hit along the unit ray `o + t·d` with `t < t_max`.
    pub fn trace(&self, o: DVec3, d: DVec3, t_max: f64) -> Option<SceneHit> {
        let mut best: Option<SceneHit> = None;
        let mut limit = t_max;
        for (i, obj) in self.objects.iter().enumerate() {
            if let Some(hit) = obj.shape.intersect(o, d, limit) {
                limit = hit.t;
                best = Some(SceneHit { hit, object: i });
            }
        }
        best
    }

    /// Distance-like residual of `p` to the nearest surface of any object (0 on a surface;
    /// see [`Shape::surface_residual`]).
    pub fn surface_residual(&self, p: DVec3) -> f64 {
        self.objects
            .iter()
            .map(|o| o.shape.surface_residual(p))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the segment from `p` (on a surface with normal `n`) to the light is free.
    pub fn lit(&self, p: DVec3, n: DVec3) -> bool {
        self.lit_from(p, n, self.light)
    }

    /// Whether the segment from `p` (on a surface with normal `n`) to the light point `q`
    /// is free.
    pub fn lit_from(&self, p: DVec3, n: DVec3, q: DVec3) -> bool {
        let start = p + n * (1e-6 * (1.0 + p.length()));
        let to_light = q - start;
        let dist = to_light.length();
        if dist <= T_MIN {
            return true;
        }
        let d = to_light / dist;
        !self
            .objects
            .iter()
            .any(|obj| obj.casts_shadow && obj.shape.occludes(start, d, dist))
    }
}

/// A random material; the texture kinds of `scene.textures` are applied by a hash of the
/// texture's seed, so they draw nothing more from `rng`.
pub(crate) fn material(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    photos: &PhotoSet,
    fine_freq: f64,
    pattern: Option<u32>,
) -> Material {
    let [s0, s1] = cfg.render.specular;
    let [h0, h1] = cfg.render.shininess;
    Material {
        texture: Texture::random(rng, fine_freq, pattern).restyle(
            &cfg.scene.textures,
            photos,
            pixel_footprint(cfg),
        ),
        specular: s0 + (s1 - s0) * rng.random::<f64>(),
        shininess: h0 + (h1 - h0) * rng.random::<f64>(),
    }
}

pub(crate) fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

pub(crate) fn in_disc(rng: &mut impl Rng, radius: f64) -> DVec2 {
    let r = radius * rng.random::<f64>().sqrt();
    let a = std::f64::consts::TAU * rng.random::<f64>();
    DVec2::new(r * a.cos(), r * a.sin())
}

/// Size of one pixel at the mean camera distance and mean field of view, scene units.
pub fn pixel_footprint(cfg: &SynthConfig) -> f64 {
    let dist = 0.5 * (cfg.rig.distance[0] + cfg.rig.distance[1]);
    let hfov = 0.5 * (cfg.rig.hfov_deg[0] + cfg.rig.hfov_deg[1]);
    2.0 * dist * (0.5 * hfov.to_radians()).tan() / cfg.width as f64
}

/// Lattice frequency of the finest texture detail: `detail_px` pixels at the mean distance.
pub fn fine_frequency(cfg: &SynthConfig) -> f64 {
    1.0 / (cfg.scene.detail_px * pixel_footprint(cfg))
}

/// Builds a random scene. Every draw comes from `rng` in a fixed order.
pub fn build_world(rng: &mut impl Rng, cfg: &SynthConfig, photos: &PhotoSet) -> World {
    let sc = &cfg.scene;
    let fine = fine_frequency(cfg);
    let mut objects = vec![
        Object {
            shape: Shape::Ground {
                radius: sc.ground_radius,
            },
            material: Material {
                specular: 0.05,
                ..material(rng, cfg, photos, fine, Some(1))
            },
            casts_shadow: false,
        },
        Object {
            shape: Shape::Wall {
                radius: sc.wall_radius,
                height: sc.wall_height,
            },
            material: Material {
                specular: 0.05,
                ..material(rng, cfg, photos, fine, None)
            },
            casts_shadow: false,
        },
    ];
    let num_mounds = rng.random_range(sc.num_mounds[0]..=sc.num_mounds[1]);
    // Mounds are the costly test: they go last, so nearer analytic hits shorten their march.
    let mut mounds = Vec::with_capacity(num_mounds);
    for _ in 0..num_mounds {
        let radius = uniform(rng, 0.7, 1.3);
        let center = in_disc(rng, sc.layout_radius * 0.8);
        let height = uniform(rng, 0.25, 0.6);
        let amp_total = uniform(rng, 0.35, 0.6);
        let mut waves: Vec<Wave> = (0..5)
            .map(|_| {
                let a = std::f64::consts::TAU * rng.random::<f64>();
                let k = uniform(rng, 3.0, 12.0) / radius;
                Wave {
                    k: DVec2::new(a.cos(), a.sin()) * k,
                    amp: uniform(rng, 0.2, 1.0),
                    phase: std::f64::consts::TAU * rng.random::<f64>(),
                }
            })
            .collect();
        let sum: f64 = waves.iter().map(|w| w.amp).sum();
        for w in &mut waves {
            w.amp *= amp_total / sum;
        }
        mounds.push(Object {
            shape: Shape::Mound(Mound::new(center, radius, height, waves)),
            material: material(rng, cfg, photos, fine, None),
            casts_shadow: true,
        });
    }
    let num_objects = rng.random_range(sc.num_objects[0]..=sc.num_objects[1]);
    for _ in 0..num_objects {
        let xy = in_disc(rng, sc.layout_radius);
        let shape = match rng.random_range(0..3) {
            0 => {
                let radius = uniform(rng, 0.2, 0.55);
                Shape::Sphere {
                    center: xy.extend(radius * uniform(rng, 0.7, 1.6)),
                    radius,
                }
            }
            1 => {
                let half = DVec3::new(
                    uniform(rng, 0.12, 0.5),
                    uniform(rng, 0.12, 0.5),
                    uniform(rng, 0.12, 0.45),
                );
                let yaw = DMat3::from_rotation_z(uniform(rng, 0.0, std::f64::consts::TAU));
                let tilt = DMat3::from_rotation_x(uniform(rng, -0.25, 0.25));
                Shape::Box {
                    center: xy.extend(half.z * uniform(rng, 0.9, 1.8)),
                    half,
                    // Local-from-world is the inverse (transpose) of the box's orientation.
                    to_local: (yaw * tilt).transpose(),
                }
            }
            _ => Shape::Cylinder {
                base: xy.extend(0.0),
                radius: uniform(rng, 0.12, 0.35),
                height: uniform(rng, 0.4, 1.3),
            },
        };
        objects.push(Object {
            shape,
            material: material(rng, cfg, photos, fine, None),
            casts_shadow: true,
        });
    }
    objects.extend(mounds);
    let az = uniform(rng, 0.0, std::f64::consts::TAU);
    let el = uniform(rng, 35f64.to_radians(), 75f64.to_radians());
    let light =
        DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * uniform(rng, 5.0, 8.0);
    let tint = DVec3::new(
        uniform(rng, 0.9, 1.1),
        uniform(rng, 0.9, 1.1),
        uniform(rng, 0.9, 1.1),
    );
    let center = DVec3::new(0.0, 0.0, 0.3);
    World {
        objects,
        light,
        light_points: area_light_points(&cfg.render.light, cfg.seed, light, center),
        light_color: tint * uniform(rng, 0.9, 1.2),
        center,
    }
}
