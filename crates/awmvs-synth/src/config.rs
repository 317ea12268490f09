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

/// Whether a value equals its type's default (new fields are not written when default, so that
/// the `synth.toml` of a config that does not use them is unchanged).
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// How the cameras are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RigKind {
    /// Views on a hemisphere arc around the scene, looking at its centre (like DTU).
    #[default]
    Arc,
    /// A hand-held walk: views along a smooth path with forward and sideways motion, looking
    /// roughly at the scene (see [`WalkConfig`]).
    Walk,
}

/// The hand-held walk rig (`rig.kind = "walk"`). The path ends at the point nearest the scene,
/// at a distance drawn from `rig.distance` and a height from `rig.elevation_deg`; the camera
/// walks towards it, so no view is nearer the scene centre than `rig.distance[0] − sway`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WalkConfig {
    /// Length of the path covered by the views, scene units.
    pub path_length: f64,
    /// Range of the walking direction, degrees: 0 walks sideways (across the line of sight),
    /// 90 walks straight at the scene. Each scene draws one heading from it.
    pub heading_deg: [f64; 2],
    /// Amplitude of the smooth sideways sway of the path, scene units.
    pub sway: f64,
    /// Amplitude of the vertical bob of the hand-held camera, scene units.
    pub bob: f64,
    /// Random displacement of each view along the path, as a fraction of the view spacing.
    pub spacing_jitter: f64,
    /// Random yaw and pitch of each view away from the look-at point, degrees.
    pub look_jitter_deg: f64,
}

impl Default for WalkConfig {
    fn default() -> Self {
        Self {
            path_length: 2.5,
            heading_deg: [0.0, 60.0],
            sway: 0.08,
            bob: 0.03,
            spacing_jitter: 0.2,
            look_jitter_deg: 2.0,
        }
    }
}

/// Camera placement and intrinsics: a hemisphere arc around the scene (default) or a walk.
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
    /// Camera layout: `"arc"` (default) or `"walk"`.
    #[serde(skip_serializing_if = "is_default")]
    pub kind: RigKind,
    /// Parameters of the walk rig (used when `kind = "walk"`).
    #[serde(skip_serializing_if = "is_default")]
    pub walk: WalkConfig,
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
            kind: RigKind::Arc,
            walk: WalkConfig::default(),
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
    /// Inclusive range of the number of thin rods (poles and leaning sticks, finite cylinders
    /// of any orientation), placed among the objects.
    #[serde(skip_serializing_if = "is_default")]
    pub num_rods: [usize; 2],
    /// Range of rod radii, in pixels at the mean camera distance (so that "thin" follows the
    /// resolution).
    #[serde(skip_serializing_if = "is_default_rod_radius")]
    pub rod_radius_px: [f64; 2],
    /// Inclusive range of the number of large occluders (boxes, spheres, posts) standing
    /// between a camera and the scene, near that camera.
    #[serde(skip_serializing_if = "is_default")]
    pub num_occluders: [usize; 2],
    /// Inclusive range of the number of background panels at other depths than the wall:
    /// tall boards near the wall and lower panels between the objects and the wall, on the
    /// far side as seen from the cameras.
    #[serde(skip_serializing_if = "is_default")]
    pub num_background: [usize; 2],
    /// Texture kinds beyond the default noise/checker/stripes mix.
    #[serde(skip_serializing_if = "is_default")]
    pub textures: TextureConfig,
}

fn is_default_rod_radius(v: &[f64; 2]) -> bool {
    *v == SceneConfig::default().rod_radius_px
}

/// Extra texture kinds, drawn per surface with the given probabilities (by a hash of the
/// texture's seed, so the layout is the same as without them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextureConfig {
    /// Probability that a surface is weakly textured: a near-uniform albedo.
    pub weak_prob: f64,
    /// Relative brightness variation of weakly textured surfaces (0.02 ⇒ ±1 %).
    pub weak_contrast: f64,
    /// Probability that a surface carries a strictly periodic pattern (tiles with grout,
    /// hard stripes or a two-colour checker), the classic stereo ambiguity.
    pub repetitive_prob: f64,
    /// Range of the period of repetitive patterns, scene units.
    pub repetitive_period: [f64; 2],
    /// Range of a log-uniform factor on the size of every other texture's pattern (checker
    /// cells, stripe period, colour blobs), so textures come at several scales. The fine
    /// brightness noise stays at `detail_px`.
    pub size_factor: [f64; 2],
    /// Probability that a surface carries a photograph from `photo_dir` instead of a
    /// procedural texture (`docs/synth.md`): real edges, gradients and clutter.
    pub photo_prob: f64,
    /// Folder of PNG/JPEG photos for `photo_prob`. A relative path is relative to the synth
    /// config file (`awmvs synth --config`), else to the working directory.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub photo_dir: Option<std::path::PathBuf>,
    /// Range of the size of one photo pixel on a surface, in image pixels at the mean camera
    /// distance (log-uniform per surface).
    pub photo_texel_px: [f64; 2],
}

impl Default for TextureConfig {
    fn default() -> Self {
        Self {
            weak_prob: 0.0,
            weak_contrast: 0.02,
            repetitive_prob: 0.0,
            repetitive_period: [0.08, 0.4],
            size_factor: [1.0, 1.0],
            photo_prob: 0.0,
            photo_dir: None,
            photo_texel_px: [0.7, 2.5],
        }
    }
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
            num_rods: [0, 0],
            rod_radius_px: [1.0, 3.0],
            num_occluders: [0, 0],
            num_background: [0, 0],
            textures: TextureConfig::default(),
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
    /// The light: a point (default) or an area light with soft shadows.
    #[serde(skip_serializing_if = "is_default")]
    pub light: LightConfig,
    /// Per-view camera effects applied to the rendered image (all off by default).
    #[serde(skip_serializing_if = "is_default")]
    pub camera: CameraFxConfig,
}

/// Shape of the light.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightKind {
    /// A point light: hard shadows.
    #[default]
    Point,
    /// A disc of radius `size` facing the scene centre.
    Disc,
    /// A square of half-side `size` facing the scene centre.
    Rect,
}

/// The light source. An area light is sampled at `samples` fixed points (the same for every
/// pixel and view, so shadows are view-consistent), each carrying `1/samples` of the power.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightConfig {
    /// `"point"`, `"disc"` or `"rect"`.
    pub kind: LightKind,
    /// Disc radius or square half-side, scene units (the light stands 5–8 units away).
    pub size: f64,
    /// Number of points sampled on an area light (shadow rays per shading point).
    pub samples: usize,
}

impl Default for LightConfig {
    fn default() -> Self {
        Self {
            kind: LightKind::Point,
            size: 0.6,
            samples: 16,
        }
    }
}

/// Per-view camera effects, applied in this order: vignetting and blur (optics) on the linear
/// image, shot and read noise (sensor), white balance, gamma with the Gaussian `noise_std`
/// and 8-bit rounding, then JPEG-like block-DCT quantisation. They never change GT depth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraFxConfig {
    /// Per-view white balance: each channel's gain is `1 + e` with `e` uniform in
    /// `±white_balance_jitter` (a colour cast that differs between views).
    pub white_balance_jitter: f64,
    /// Brightness lost in the image corners, in `[0, 1)`: a cos⁴-law falloff
    /// `(1 + a²ρ²)⁻²` in the distance ρ from the centre (1 at the corners), with `a` chosen
    /// so that the corners get `1 − vignetting`.
    pub vignetting: f64,
    /// Range of the per-view Gaussian blur standard deviation, pixels (defocus and lens
    /// softness; `[0, 0]` is off).
    pub blur_sigma_px: [f64; 2],
    /// Sensor full-well capacity in electrons at linear full scale (shot noise has variance
    /// `signal` electrons); 0 turns shot and read noise off.
    pub full_well_electrons: f64,
    /// Read noise standard deviation, electrons (needs `full_well_electrons > 0`).
    pub read_noise_electrons: f64,
    /// JPEG-like compression quality, 1–100 (IJG scaling of the standard luma and chroma
    /// tables, 8x8 DCT on YCbCr, no chroma subsampling); 0 is off.
    pub jpeg_quality: u32,
}

impl Default for CameraFxConfig {
    fn default() -> Self {
        Self {
            white_balance_jitter: 0.0,
            vignetting: 0.0,
            blur_sigma_px: [0.0, 0.0],
            full_well_electrons: 0.0,
            read_noise_electrons: 0.0,
            jpeg_quality: 0,
        }
    }
}

impl CameraFxConfig {
    /// Whether every effect is off (the image is then exactly the plain render).
    pub fn is_off(&self) -> bool {
        self.white_balance_jitter == 0.0
            && self.vignetting == 0.0
            && self.blur_sigma_px[1] == 0.0
            && self.full_well_electrons == 0.0
            && self.jpeg_quality == 0
    }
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
            light: LightConfig::default(),
            camera: CameraFxConfig::default(),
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
        let wk = &rig.walk;
        if rig.kind == RigKind::Walk {
            check_range("rig.walk.heading_deg", wk.heading_deg, 0.0, 90.0)?;
            check_nonneg("rig.walk.path_length", wk.path_length)?;
            check_nonneg("rig.walk.sway", wk.sway)?;
            check_nonneg("rig.walk.bob", wk.bob)?;
            check_nonneg("rig.walk.look_jitter_deg", wk.look_jitter_deg)?;
            if !(wk.spacing_jitter.is_finite() && (0.0..0.5).contains(&wk.spacing_jitter)) {
                return Err(bad("rig.walk.spacing_jitter", "must be in [0, 0.5)".into()));
            }
            if wk.sway >= 0.5 * rig.distance[0] {
                return Err(bad(
                    "rig.walk.sway",
                    format!(
                        "{} must be below half of rig.distance[0] ({})",
                        wk.sway, rig.distance[0]
                    ),
                ));
            }
        }
        let sc = &self.scene;
        for (field, r) in [
            ("scene.num_objects", sc.num_objects),
            ("scene.num_mounds", sc.num_mounds),
            ("scene.num_rods", sc.num_rods),
            ("scene.num_occluders", sc.num_occluders),
            ("scene.num_background", sc.num_background),
        ] {
            if r[0] > r[1] {
                return Err(bad(field, format!("[{}, {}] must be ordered", r[0], r[1])));
            }
            if r[1] > 64 {
                return Err(bad(field, format!("{} objects at most 64", r[1])));
            }
        }
        check_range("scene.rod_radius_px", sc.rod_radius_px, 0.05, 1e3)?;
        let tx = &sc.textures;
        for (field, v) in [
            ("scene.textures.weak_prob", tx.weak_prob),
            ("scene.textures.repetitive_prob", tx.repetitive_prob),
            ("scene.textures.photo_prob", tx.photo_prob),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(bad(field, format!("{v} must be in [0, 1]")));
            }
        }
        if tx.weak_prob + tx.repetitive_prob + tx.photo_prob > 1.0 {
            return Err(bad(
                "scene.textures.weak_prob/repetitive_prob/photo_prob",
                format!(
                    "{} + {} + {} must not exceed 1",
                    tx.weak_prob, tx.repetitive_prob, tx.photo_prob
                ),
            ));
        }
        if tx.photo_prob > 0.0 && tx.photo_dir.is_none() {
            return Err(bad(
                "scene.textures.photo_dir",
                format!("photo_prob = {} needs a folder of photos", tx.photo_prob),
            ));
        }
        check_range(
            "scene.textures.photo_texel_px",
            tx.photo_texel_px,
            1e-2,
            1e3,
        )?;
        if !(tx.weak_contrast.is_finite() && (0.0..=1.0).contains(&tx.weak_contrast)) {
            return Err(bad(
                "scene.textures.weak_contrast",
                "must be in [0, 1]".into(),
            ));
        }
        check_range(
            "scene.textures.repetitive_period",
            tx.repetitive_period,
            1e-4,
            1e3,
        )?;
        check_range("scene.textures.size_factor", tx.size_factor, 1e-2, 1e2)?;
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
        if r.light.kind != LightKind::Point {
            if !(r.light.size.is_finite() && r.light.size > 0.0) {
                return Err(bad(
                    "render.light.size",
                    format!("{} must be finite and > 0", r.light.size),
                ));
            }
            if r.light.samples == 0 || r.light.samples > 256 {
                return Err(bad("render.light.samples", "must be in 1..=256".into()));
            }
        }
        let fx = &r.camera;
        if !(fx.white_balance_jitter.is_finite() && (0.0..0.5).contains(&fx.white_balance_jitter)) {
            return Err(bad(
                "render.camera.white_balance_jitter",
                format!("{} must be in [0, 0.5)", fx.white_balance_jitter),
            ));
        }
        if !(fx.vignetting.is_finite() && (0.0..1.0).contains(&fx.vignetting)) {
            return Err(bad(
                "render.camera.vignetting",
                format!("{} must be in [0, 1)", fx.vignetting),
            ));
        }
        check_range("render.camera.blur_sigma_px", fx.blur_sigma_px, 0.0, 20.0)?;
        check_nonneg("render.camera.full_well_electrons", fx.full_well_electrons)?;
        check_nonneg(
            "render.camera.read_noise_electrons",
            fx.read_noise_electrons,
        )?;
        if fx.read_noise_electrons > 0.0 && fx.full_well_electrons == 0.0 {
            return Err(bad(
                "render.camera.read_noise_electrons",
                "needs render.camera.full_well_electrons > 0".into(),
            ));
        }
        if fx.jpeg_quality > 100 {
            return Err(bad(
                "render.camera.jpeg_quality",
                format!("{} must be 0 (off) or in 1..=100", fx.jpeg_quality),
            ));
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

    /// Makes a relative `scene.textures.photo_dir` relative to `base` (the config file's
    /// folder), as an absolute path, so that the `synth.toml` saved beside a scene names the
    /// same folder from anywhere.
    pub fn resolve_paths(&mut self, base: &std::path::Path) {
        if let Some(dir) = &mut self.scene.textures.photo_dir
            && dir.is_relative()
        {
            let joined = base.join(&*dir);
            *dir = std::path::absolute(&joined).unwrap_or(joined);
        }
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
