//! Camera rigs: views spread over a hemisphere arc around the scene centre, or along a
//! hand-held walk; each view has its own focal length, aspect and principal point, so that
//! code cannot silently assume a shared K.

use crate::SynthError;
use crate::config::{RigKind, SynthConfig};
use crate::noise::hash_words;
use awmvs_core::camera::mat3_from_rows;
use awmvs_core::{Camera, DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hash domain of the walk rig's rng ("walk").
const DOMAIN_WALK: u64 = 0x7761_6c6b;

fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

fn sym(rng: &mut impl Rng, a: f64) -> f64 {
    uniform(rng, -a, a)
}

/// Intrinsics of one view: focal length from the hfov range, aspect and principal point
/// jitter (four draws, in this order).
fn intrinsics(rng: &mut impl Rng, cfg: &SynthConfig) -> DMat3 {
    let rig = &cfg.rig;
    let (w, h) = (cfg.width as f64, cfg.height as f64);
    let hfov = uniform(rng, rig.hfov_deg[0], rig.hfov_deg[1]).to_radians();
    let fx = 0.5 * w / (0.5 * hfov).tan();
    let fy = fx * (1.0 + sym(rng, rig.aspect_jitter));
    let cx = 0.5 * (w - 1.0) + sym(rng, rig.principal_jitter) * w;
    let cy = 0.5 * (h - 1.0) + sym(rng, rig.principal_jitter) * h;
    mat3_from_rows([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
}

/// A camera at `eye` looking at `target` (world z up), rolled by `roll` radians.
fn aimed(k: DMat3, eye: DVec3, target: DVec3, roll: f64) -> Result<Camera, SynthError> {
    let base = Camera::look_at(k, eye, target, -DVec3::Z)?;
    // Roll about the optical axis: rotate the camera frame's x and y rows.
    let r = DMat3::from_rotation_z(roll) * base.rotation();
    Ok(Camera::new(k, r, -(r * eye))?)
}

/// The cameras of `cfg.rig.kind`: the arc draws from the scene's `rng`; the walk draws from
/// an rng of its own (seeded by a hash), leaving `rng` untouched.
pub fn build_cameras(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    center: DVec3,
) -> Result<Vec<Camera>, SynthError> {
    match cfg.rig.kind {
        RigKind::Arc => build_rig(rng, cfg, center),
        RigKind::Walk => build_walk(cfg, center),
    }
}

/// The hand-held walk: `num_views` views along a smooth path that ends at its point nearest
/// the scene (distance from `rig.distance`, height from `rig.elevation_deg`), walking at a
/// heading from `rig.walk.heading_deg` (0° sideways, 90° towards the scene), with a sideways
/// sway, a vertical bob and jittered spacing. Each view looks at the scene centre (plus
/// `rig.target_jitter`), turned by up to `look_jitter_deg` in yaw and pitch and rolled by up
/// to `roll_jitter_deg`.
pub fn build_walk(cfg: &SynthConfig, center: DVec3) -> Result<Vec<Camera>, SynthError> {
    let rig = &cfg.rig;
    let wk = &rig.walk;
    let mut rng = ChaCha8Rng::seed_from_u64(hash_words(&[cfg.seed, DOMAIN_WALK]));
    let rng = &mut rng;
    let n = cfg.num_views;
    let az = uniform(rng, 0.0, std::f64::consts::TAU);
    let el = uniform(rng, rig.elevation_deg[0], rig.elevation_deg[1]).to_radians();
    let dist = uniform(rng, rig.distance[0], rig.distance[1]);
    let heading = uniform(rng, wk.heading_deg[0], wk.heading_deg[1]).to_radians();
    // Nearest point, and the horizontal frame there: inward (towards the centre) and tangent.
    let end = center + DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * dist;
    let inward = -DVec3::new(az.cos(), az.sin(), 0.0);
    let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let tangent = DVec3::new(-az.sin(), az.cos(), 0.0) * side;
    let walk_dir = tangent * heading.cos() + inward * heading.sin();
    let across = DVec3::Z.cross(walk_dir);
    let sway_phase = uniform(rng, 0.0, std::f64::consts::TAU);
    let bob_phase = uniform(rng, 0.0, std::f64::consts::TAU);
    // About one step per 0.35 units (a bob per step).
    let steps = (wk.path_length / 0.35).max(1.0);
    let mut cams = Vec::with_capacity(n);
    for i in 0..n {
        let frac = if n == 1 {
            1.0
        } else {
            (i as f64 + sym(rng, wk.spacing_jitter)) / (n - 1) as f64
        };
        let frac = frac.clamp(0.0, 1.0);
        // Distance still to walk: the path runs from `path_length` before `end` up to `end`.
        let u = wk.path_length * (1.0 - frac);
        let sway = wk.sway * (std::f64::consts::PI * frac + sway_phase).sin();
        let bob = wk.bob * (std::f64::consts::TAU * steps * frac + bob_phase).sin();
        let eye = end - walk_dir * u + across * sway + DVec3::Z * bob;
        let jitter = DVec3::new(sym(rng, 1.0), sym(rng, 1.0), sym(rng, 1.0)) * rig.target_jitter;
        let to_target = center + jitter - eye;
        let yaw = sym(rng, wk.look_jitter_deg).to_radians();
        let pitch = sym(rng, wk.look_jitter_deg).to_radians();
        let look = DMat3::from_rotation_z(yaw)
            * DMat3::from_axis_angle(DVec3::Z.cross(to_target).normalize_or(DVec3::X), pitch)
            * to_target;
        let k = intrinsics(rng, cfg);
        let roll = sym(rng, rig.roll_jitter_deg).to_radians();
        cams.push(aimed(k, eye, eye + look, roll)?);
    }
    Ok(cams)
}

/// Builds `cfg.num_views` cameras on the arc, aimed at `center` (world z up).
pub fn build_rig(
    rng: &mut impl Rng,
    cfg: &SynthConfig,
    center: DVec3,
) -> Result<Vec<Camera>, SynthError> {
    let rig = &cfg.rig;
    let n = cfg.num_views;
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

        let k = intrinsics(rng, cfg);
        let roll = sym(rng, rig.roll_jitter_deg).to_radians();
        cams.push(aimed(k, eye, target, roll)?);
    }
    Ok(cams)
}
