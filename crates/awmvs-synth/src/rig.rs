//! Camera rig: views spread over a hemisphere arc around the scene centre, each with its own
//! focal length, aspect and principal point, so that code cannot silently assume a shared K.

use crate::SynthError;
use crate::config::SynthConfig;
use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DMat3, DVec3};
use rand::Rng;

fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn sym(rng: &mut impl Rng, a: f64) -> f64 {
    uniform(rng, -a, a)
}

/// Builds `cfg.num_views` cameras aimed at `center` (world z up).
pub fn build_rig(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    center: DVec3,
) -> Result<Vec<Camera>, SynthError> {
    let rig = &cfg.rig;
    let n = cfg.num_views;
    let (w, h) = (cfg.width as f64, cfg.height as f64);
    let az0 = uniform(rng, 0.0, std::f64::consts::TAU);
    let closed = rig.azimuth_span_deg >= 360.0;
    let e_phase = rng.random::<f64>();
    let mut cams = Vec::with_capacity(n);
    for i in 0..n {
        // Even spread along the arc; a full circle must not put the last view on the first.
        let frac = if closed {
            i as f64 / n as f64
        } else if n == 1 {
            0.5
        } else {
            i as f64 / (n - 1) as f64
        };
        let az = az0
            + (rig.azimuth_span_deg * (frac - 0.5) + sym(rng, rig.azimuth_jitter_deg)).to_radians();
        // Golden-ratio sequence: elevations interleave instead of climbing with azimuth.
        let e_frac = (e_phase + i as f64 * 0.618_033_988_75).fract();
        let el = (rig.elevation_deg[0] + (rig.elevation_deg[1] - rig.elevation_deg[0]) * e_frac)
            .to_radians();
        let dist = uniform(rng, rig.distance[0], rig.distance[1]);
        let dir = DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let eye = center + dir * dist;
        let jitter = DVec3::new(sym(rng, 1.0), sym(rng, 1.0), sym(rng, 1.0)) * rig.target_jitter;
        let target = center + jitter;

        let hfov = uniform(rng, rig.hfov_deg[0], rig.hfov_deg[1]).to_radians();
        let fx = 0.5 * w / (0.5 * hfov).tan();
        let fy = fx * (1.0 + sym(rng, rig.aspect_jitter));
        let cx = 0.5 * (w - 1.0) + sym(rng, rig.principal_jitter) * w;
        let cy = 0.5 * (h - 1.0) + sym(rng, rig.principal_jitter) * h;
        let k = mat3_from_rows([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]);

        let roll = sym(rng, rig.roll_jitter_deg).to_radians();
        let base = Camera::look_at(k, eye, target, -DVec3::Z)?;
        // Roll about the optical axis: rotate the camera frame's x and y rows.
        let r = DMat3::from_rotation_z(roll) * base.rotation();
        cams.push(Camera::new(k, r, -(r * eye))?);
    }
    Ok(cams)
}
