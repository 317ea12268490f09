//! The ray caster: one exact ray through each pixel centre (colour and GT depth) plus jittered
//! rays for anti-aliased colour. Every random choice is a hash of (seed, view, pixel, sample), so rows can
//! be rendered in parallel in any order with identical results.

use crate::camera_fx;
use crate::config::SynthConfig;
use crate::noise::{hash_words, unit};
use crate::scene::World;
use awmvs_core::{Camera, DVec3, DepthMap, RgbImage};
use rayon::prelude::*;

/// Per-view rendering parameters not in the config.
#[derive(Debug, Clone, Copy)]
pub struct ViewParams {
    /// Index of the view (a hash input).
    pub view: usize,
    /// Exposure gain of this view.
    pub exposure: f64,
}

/// Unit world ray direction through pixel `(u, v)`.
fn ray_dir(cam: &Camera, u: f64, v: f64) -> DVec3 {
    let d_cam = cam.k_inv() * DVec3::new(u, v, 1.0);
    (cam.rotation().transpose() * d_cam).normalize()
}

fn sky(d: DVec3) -> DVec3 {
    let t = 0.5 * (d.z + 1.0);
    DVec3::new(0.55, 0.7, 0.95).lerp(DVec3::new(0.25, 0.4, 0.8), t)
}

/// Linear radiance along the unit ray `o + t·d`, and the first hit's parameter (if any).
fn shade(world: &World, cfg: &SynthConfig, o: DVec3, d: DVec3) -> (DVec3, Option<f64>) {
    let Some(sh) = world.trace(o, d, f64::INFINITY) else {
        return (sky(d), None);
    };
    let obj = &world.objects[sh.object];
    let p = o + d * sh.hit.t;
    let n = if sh.hit.normal.dot(d) > 0.0 {
        -sh.hit.normal
    } else {
        sh.hit.normal
    };
    let albedo = obj.material.texture.albedo(p, n);
    let ambient = cfg.render.ambient.min(1.0);
    let mut rad = albedo * ambient;
    if world.light_points.is_empty() {
        let l = (world.light - p).normalize();
        let ndl = n.dot(l);
        if ndl > 0.0 && (!cfg.render.shadows || world.lit(p, n)) {
            let half = (l - d).normalize();
            let spec = obj.material.specular * n.dot(half).max(0.0).powf(obj.material.shininess);
            rad += (albedo * ((1.0 - ambient) * ndl) + DVec3::splat(spec)) * world.light_color;
        }
    } else {
        // Area light: each sample point carries 1/N of the power; the fraction of points
        // visible from `p` makes the penumbra.
        let (mut diffuse, mut spec) = (0.0, 0.0);
        for &q in &world.light_points {
            let l = (q - p).normalize();
            let ndl = n.dot(l);
            if ndl > 0.0 && (!cfg.render.shadows || world.lit_from(p, n, q)) {
                let half = (l - d).normalize();
                diffuse += ndl;
                spec += obj.material.specular * n.dot(half).max(0.0).powf(obj.material.shininess);
            }
        }
        let inv = 1.0 / world.light_points.len() as f64;
        rad += (albedo * ((1.0 - ambient) * diffuse * inv) + DVec3::splat(spec * inv))
            * world.light_color;
    }
    (rad, Some(sh.hit.t))
}

/// Renders one view: image (through [`camera_fx::develop`]) and GT depth.
pub fn render_view(
    world: &World,
    cfg: &SynthConfig,
    cam: &Camera,
    vp: ViewParams,
) -> (RgbImage, DepthMap) {
    let (w, h) = (cfg.width, cfg.height);
    let spp = cfg.render.samples_per_pixel.max(1);
    let o = cam.center();
    let rows: Vec<(Vec<DVec3>, Vec<f32>)> = (0..h)
        .into_par_iter()
        .map(|r| {
            let mut colors = Vec::with_capacity(w);
            let mut depths = Vec::with_capacity(w);
            for c in 0..w {
                let pixel = (r * w + c) as u64;
                let key = |s: u64| hash_words(&[cfg.seed, vp.view as u64, pixel, s]);
                // Sample 0: the pixel centre, whose hit is the GT depth.
                let d0 = ray_dir(cam, c as f64, r as f64);
                let (mut acc, t0) = shade(world, cfg, o, d0);
                let depth = t0.map_or(0.0, |t| {
                    let z = cam.cam_from_world(o + d0 * t).z;
                    if z > 0.0 { z as f32 } else { 0.0 }
                });
                for s in 1..spp {
                    let hk = key(s as u64);
                    let u = c as f64 - 0.5 + unit(hk);
                    let v = r as f64 - 0.5 + unit(hk.rotate_left(32));
                    acc += shade(world, cfg, o, ray_dir(cam, u, v)).0;
                }
                acc /= spp as f64;
                acc *= vp.exposure;
                colors.push(acc);
                depths.push(depth);
            }
            (colors, depths)
        })
        .collect();
    let mut image = Vec::with_capacity(w * h);
    let mut depth = Vec::with_capacity(w * h);
    for (c, d) in rows {
        image.extend(c);
        depth.extend(d);
    }
    (
        camera_fx::develop(image, cfg, vp.view),
        DepthMap::from_fn(w, h, |c, r| depth[r * w + c]),
    )
}
