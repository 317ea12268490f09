//! The generator's configuration: loaded from TOML by the CLI and saved beside every scene,
//! so that a scene directory says exactly how to regenerate it.

use crate::SynthError;
use awmvs_core::view_selection::ViewSelectionConfig;
use serde::{Deserialize, Serialize};

/// Everything that defines a synthetic scene. Same config ⇒ byte-identical output.
///
/// World frame: z up, ground plane z = 0, scene centre above the origin. Lengths are in
/// arbitrary "scene units" (the objects span about 3 units; cameras stand 4–5 units away).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SynthConfig {
    /// Seed of every random choice (layout, textures, light, cameras, jitter, noise).
    pub seed: u64,
    /// Number of views rendered.
    pub num_views: usize,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// `DEPTH_NUM` written on line 11 of every cam.txt (the interval follows from it).
    pub depth_num: usize,
    /// Relative margin added below and above each view's GT depth extent for its depth range
    /// (0.03 ⇒ `[0.97·min, 1.03·max]`), so every GT depth lies strictly inside.
    pub depth_margin: f64,
    /// GT point cloud: one point per `gt_point_stride` pixels in each direction of each view.
    pub gt_point_stride: usize,
    /// View selection: surface samples every `pair_point_stride` pixels of each view are the
    /// "shared 3-D points" of the pair score.
    pub pair_point_stride: usize,
    /// A point counts as seen by another view when that view's GT depth at its projection
    /// matches the point's depth within this relative tolerance (occlusion test).
    pub visibility_tolerance: f64,
    /// Camera placement and intrinsics.
    pub rig: RigConfig,
    /// Scene content.
    pub scene: SceneConfig,
    /// Shading and sampling.
    pub render: RenderConfig,
    /// Pair score parameters (colmap2mvsnet defaults).
    pub view_selection: ViewSelectionConfig,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            num_views: 7,
            width: 640,
            height: 512,
            depth_num: 192,
            depth_margin: 0.03,
            gt_point_stride: 4,
            pair_point_stride: 8,
            visibility_tolerance: 0.01,
            rig: RigConfig::default(),
            scene: SceneConfig::default(),
            render: RenderConfig::default(),
            view_selection: ViewSelectionConfig::default(),
        }
    }
}

/// Cameras on a hemisphere arc around the scene, looking at its centre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// Range of camera distances to the look-at point.
    pub distance: [f64; 2],
    /// Range of elevations above the ground plane, degrees; views alternate over it.
    pub elevation_deg: [f64; 2],
    /// Azimuth arc the views are spread evenly over, degrees (360 closes the circle).
    pub azimuth_span_deg: f64,
    /// Random azimuth offset per view, degrees.
    pub azimuth_jitter_deg: f64,
    /// Random offset of each view's look-at point, scene units.
    pub target_jitter: f64,
    /// Random roll about the optical axis, degrees.
    pub roll_jitter_deg: f64,
    /// Range of horizontal fields of view, degrees: each view draws its focal length from it.
    pub hfov_deg: [f64; 2],
    /// `fy = fx·(1 + a)` with `a` uniform in `±aspect_jitter` (non-square pixels).
    pub aspect_jitter: f64,
    /// Principal point offset from the image centre, uniform within this fraction of the size.
    pub principal_jitter: f64,
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            distance: [4.0, 5.0],
            elevation_deg: [15.0, 45.0],
            azimuth_span_deg: 100.0,
            azimuth_jitter_deg: 3.0,
            target_jitter: 0.1,
            roll_jitter_deg: 3.0,
            hfov_deg: [45.0, 60.0],
            aspect_jitter: 0.01,
            principal_jitter: 0.03,
        }
    }
}

/// What stands in the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Inclusive range of the number of random spheres, boxes and cylinders.
    pub num_objects: [usize; 2],
    /// Inclusive range of the number of bumpy height-field mounds (displaced surfaces).
    pub num_mounds: [usize; 2],
    /// Objects are placed within this horizontal radius of the scene centre.
    pub layout_radius: f64,
    /// Radius of the backdrop: a one-sided cylindrical wall facing inwards, so that cameras
    /// outside it see through its near side and its far side closes the background.
    pub wall_radius: f64,
    /// Height of the backdrop wall; rays passing over it are holes (depth 0).
    pub wall_height: f64,
    /// Radius of the ground disc (z = 0).
    pub ground_radius: f64,
    /// Finest texture detail, in pixels at the mean camera distance: textures follow the
    /// resolution so that they are neither aliased nor blank.
    pub detail_px: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            num_objects: [4, 8],
            num_mounds: [1, 2],
            layout_radius: 1.6,
            wall_radius: 3.5,
            wall_height: 4.0,
            ground_radius: 9.0,
            detail_px: 2.5,
        }
    }
}

/// Shading and sampling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Rays per pixel for colour: the first through the pixel centre (it also gives the GT
    /// depth), the others at hashed random offsets within the pixel (anti-aliasing).
    pub samples_per_pixel: usize,
    /// Ambient light fraction (lights surfaces in shadow).
    pub ambient: f64,
    /// Range of per-object Blinn–Phong specular strengths (view-dependent appearance).
    pub specular: [f64; 2],
    /// Range of per-object Blinn–Phong exponents.
    pub shininess: [f64; 2],
    /// Whether objects cast shadows from the point light.
    pub shadows: bool,
    /// Per-view exposure gain is `1 + e` with `e` uniform in `±exposure_jitter`.
    pub exposure_jitter: f64,
    /// Standard deviation of Gaussian sensor noise, in 8-bit levels.
    pub noise_std: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            samples_per_pixel: 4,
            ambient: 0.2,
            specular: [0.05, 0.4],
            shininess: [8.0, 64.0],
            shadows: true,
            exposure_jitter: 0.03,
            noise_std: 1.0,
        }
    }
}

fn bad(field: &'static str, why: String) -> SynthError {
    SynthError::InvalidConfig { field, why }
}

fn check_range(field: &'static str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), SynthError> {
    if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] && r[0] >= lo && r[1] <= hi) {
        return Err(bad(
            field,
            format!(
                "[{}, {}] must be finite, ordered and within [{lo}, {hi}]",
                r[0], r[1]
            ),
        ));
    }
    Ok(())
}

fn check_nonneg(field: &'static str, v: f64) -> Result<(), SynthError> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(bad(field, format!("{v} must be finite and >= 0")));
    }
    Ok(())
}

impl SynthConfig {
    /// Rejects configurations that cannot produce a valid scene, naming the field.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.num_views == 0 {
            return Err(bad("num_views", "must be at least 1".into()));
        }
        if self.width < 2 || self.height < 2 {
            return Err(bad(
                "width/height",
                format!(
                    "{}x{} is too small: need at least 2x2",
                    self.width, self.height
                ),
            ));
        }
        if self.depth_num < 2 {
            return Err(bad(
                "depth_num",
                format!("{} must be at least 2", self.depth_num),
            ));
        }
        if !(self.depth_margin.is_finite() && (0.0..0.5).contains(&self.depth_margin)) {
            return Err(bad(
                "depth_margin",
                format!("{} must be in [0, 0.5)", self.depth_margin),
            ));
        }
        if self.gt_point_stride == 0 || self.pair_point_stride == 0 {
            return Err(bad(
                "gt_point_stride/pair_point_stride",
                "must be at least 1".into(),
            ));
        }
        if !(self.visibility_tolerance.is_finite() && self.visibility_tolerance > 0.0) {
            return Err(bad("visibility_tolerance", "must be > 0".into()));
        }
        let rig = &self.rig;
        check_range("rig.distance", rig.distance, 1e-6, f64::MAX)?;
        check_range("rig.elevation_deg", rig.elevation_deg, -89.0, 89.0)?;
        check_range("rig.hfov_deg", rig.hfov_deg, 1.0, 170.0)?;
        check_nonneg("rig.azimuth_span_deg", rig.azimuth_span_deg)?;
        check_nonneg("rig.azimuth_jitter_deg", rig.azimuth_jitter_deg)?;
        check_nonneg("rig.target_jitter", rig.target_jitter)?;
        check_nonneg("rig.roll_jitter_deg", rig.roll_jitter_deg)?;
        if !(rig.aspect_jitter.is_finite() && (0.0..0.5).contains(&rig.aspect_jitter)) {
            return Err(bad("rig.aspect_jitter", "must be in [0, 0.5)".into()));
        }
        if !(rig.principal_jitter.is_finite() && (0.0..0.5).contains(&rig.principal_jitter)) {
            return Err(bad("rig.principal_jitter", "must be in [0, 0.5)".into()));
        }
        let sc = &self.scene;
        if sc.num_objects[0] > sc.num_objects[1] || sc.num_mounds[0] > sc.num_mounds[1] {
            return Err(bad(
                "scene.num_objects/num_mounds",
                "ranges must be ordered".into(),
            ));
        }
        for (field, v) in [
            ("scene.layout_radius", sc.layout_radius),
            ("scene.wall_radius", sc.wall_radius),
            ("scene.wall_height", sc.wall_height),
            ("scene.ground_radius", sc.ground_radius),
            ("scene.detail_px", sc.detail_px),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("{v} must be finite and > 0")));
            }
        }
        let r = &self.render;
        if r.samples_per_pixel == 0 || r.samples_per_pixel > 256 {
            return Err(bad("render.samples_per_pixel", "must be in 1..=256".into()));
        }
        check_range("render.specular", r.specular, 0.0, 10.0)?;
        check_range("render.shininess", r.shininess, 1.0, 1e4)?;
        check_nonneg("render.ambient", r.ambient)?;
        check_nonneg("render.noise_std", r.noise_std)?;
        if !(r.exposure_jitter.is_finite() && (0.0..1.0).contains(&r.exposure_jitter)) {
            return Err(bad("render.exposure_jitter", "must be in [0, 1)".into()));
        }
        let vs = &self.view_selection;
        if !(vs.sigma1_deg > 0.0 && vs.sigma2_deg > 0.0 && vs.theta0_deg.is_finite()) {
            return Err(bad(
                "view_selection",
                "sigmas must be > 0 and theta0 finite".into(),
            ));
        }
        Ok(())
    }

    /// Serialises to TOML (what `synth.toml` holds).
    pub fn to_toml(&self) -> Result<String, SynthError> {
        toml::to_string(self).map_err(|e| SynthError::Toml(e.to_string()))
    }

    /// Parses TOML; missing fields take their defaults, unknown fields are errors.
    pub fn from_toml(text: &str) -> Result<Self, SynthError> {
        toml::from_str(text).map_err(|e| SynthError::Toml(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml() {
        let cfg = SynthConfig::default();
        cfg.validate().unwrap();
        let text = cfg.to_toml().unwrap();
        assert_eq!(SynthConfig::from_toml(&text).unwrap(), cfg);
    }

    #[test]
    fn partial_toml_takes_defaults_and_unknown_fields_fail() {
        let cfg = SynthConfig::from_toml("seed = 5\n[rig]\nhfov_deg = [40.0, 50.0]\n").unwrap();
        assert_eq!(cfg.seed, 5);
        assert_eq!(cfg.rig.hfov_deg, [40.0, 50.0]);
        assert_eq!(cfg.rig.distance, RigConfig::default().distance);
        assert!(SynthConfig::from_toml("sede = 5\n").is_err());
        assert!(SynthConfig::from_toml("[render]\nfoo = 1\n").is_err());
    }

    #[test]
    fn bad_values_are_named() {
        let mut cfg = SynthConfig {
            depth_num: 1,
            ..SynthConfig::default()
        };
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("depth_num"), "{e}");
        cfg.depth_num = 192;
        cfg.rig.hfov_deg = [60.0, 40.0];
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("rig.hfov_deg"), "{e}");
    }
}
