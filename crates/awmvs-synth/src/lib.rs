//! awmvs-synth: procedural multi-view scenes with exact ground truth.
//!
//! A small ray caster renders textured spheres, boxes, cylinders and bumpy height-field mounds
//! on a ground disc inside a backdrop wall, lit by a point light (Lambert + Blinn–Phong, shadows),
//! from calibrated views on a hemisphere arc. Ground truth is exact: the z-depth of the first hit
//! through every pixel centre. Everything derives from the config's seed, so the same config
//! gives byte-identical files; training sets derive one seed per scene.
//!
//! Optional photo-like effects (all off by default, see `docs/synth.md`): per-view camera
//! effects ([`camera_fx`]), an area light ([`light`]), weak and repetitive textures
//! ([`texture`]), photographs as textures ([`photo`]), thin rods, occluders and background panels ([`extras`]) and a hand-held
//! walk rig ([`rig`]).

pub mod camera_fx;
pub mod config;
pub mod extras;
pub mod gt;
pub mod light;
pub mod noise;
pub mod photo;
pub mod render;
pub mod rig;
pub mod scene;
pub mod shapes;
pub mod texture;
pub mod write;

pub use config::{
    CameraFxConfig, LightConfig, LightKind, RenderConfig, RigConfig, RigKind, SceneConfig,
    SynthConfig, TextureConfig, WalkConfig,
};
pub use write::{write_scene, write_training_set};

use awmvs_core::{Camera, DepthMap, DepthRange, GeometryError, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Why a scene could not be generated or written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A config value out of its domain.
    #[error("invalid synth config: {field}: {why}")]
    InvalidConfig { field: &'static str, why: String },
    /// A camera or range could not be built (a config producing degenerate geometry).
    #[error("synthetic geometry is invalid: {0}")]
    Geometry(#[from] GeometryError),
    /// A view sees no surface at all, so it has no depth range.
    #[error(
        "view {view} sees no surface (all pixels are background); widen the wall or move the cameras"
    )]
    NoDepth { view: usize },
    /// The config could not be (de)serialised as TOML.
    #[error("synth config TOML: {0}")]
    Toml(String),
    /// The photo folder of `scene.textures.photo_dir` could not be read or holds no image.
    #[error("photo textures: {0}")]
    Photos(String),
    /// A scene whose per-view vectors disagree in length (built by hand, not by `generate`).
    #[error("inconsistent scene: {0}")]
    InconsistentScene(String),
    /// Writing an output file failed.
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
}

/// A generated scene, in memory. Index `i` of every per-view vector is view `i`.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthScene {
    /// Calibrated cameras (OpenCV convention, world z up).
    pub cameras: Vec<Camera>,
    /// Per view: contains all its GT depths with `depth_margin` to spare.
    pub depth_ranges: Vec<DepthRange>,
    /// Rendered images.
    pub images: Vec<RgbImage>,
    /// Exact GT z-depth at pixel centres; 0 where the ray escapes (a hole).
    pub depths: Vec<DepthMap>,
    /// Per reference view: source views by descending pair score.
    pub pairs: Vec<Vec<(usize, f64)>>,
    /// Points on the true surfaces, seen by at least one view.
    pub gt_points: Vec<[f32; 3]>,
    /// Colour of each GT point (from the view that sampled it).
    pub gt_colors: Vec<[u8; 3]>,
}

/// The photos `cfg` lays on its surfaces: those of `scene.textures.photo_dir` where
/// `photo_prob > 0`, none otherwise.
pub fn load_photos(cfg: &SynthConfig) -> Result<photo::PhotoSet, SynthError> {
    match &cfg.scene.textures.photo_dir {
        Some(dir) if cfg.scene.textures.photo_prob > 0.0 => photo::PhotoSet::load(dir),
        _ => Ok(photo::PhotoSet::default()),
    }
}

/// The world, cameras and per-view exposures of `cfg` (validated first), before rendering.
pub fn build_scene(cfg: &SynthConfig) -> Result<(scene::World, Vec<Camera>, Vec<f64>), SynthError> {
    cfg.validate()?;
    build_scene_with(cfg, &load_photos(cfg)?)
}

/// [`build_scene`] with the photos already loaded ([`load_photos`]; `cfg` validated).
fn build_scene_with(
    cfg: &SynthConfig,
    photos: &photo::PhotoSet,
) -> Result<(scene::World, Vec<Camera>, Vec<f64>), SynthError> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut world = scene::build_world(&mut rng, cfg, photos);
    let cameras = rig::build_cameras(&mut rng, cfg, world.center)?;
    let exposures: Vec<f64> = (0..cfg.num_views)
        .map(|_| 1.0 + cfg.render.exposure_jitter * (2.0 * rng.random::<f64>() - 1.0))
        .collect();
    extras::add_extras(&mut world, cfg, &cameras, photos);
    Ok((world, cameras, exposures))
}

/// Generates a scene from `cfg` (validated first).
pub fn generate(cfg: &SynthConfig) -> Result<SynthScene, SynthError> {
    cfg.validate()?;
    generate_with(cfg, &load_photos(cfg)?)
}

/// [`generate`] with the photos already loaded ([`load_photos`]), for many scenes of one
/// config; `cfg` is validated here too.
pub fn generate_with(
    cfg: &SynthConfig,
    photos: &photo::PhotoSet,
) -> Result<SynthScene, SynthError> {
    cfg.validate()?;
    let (world, cameras, exposures) = build_scene_with(cfg, photos)?;
    let mut images = Vec::with_capacity(cfg.num_views);
    let mut depths = Vec::with_capacity(cfg.num_views);
    for (view, (cam, &exposure)) in cameras.iter().zip(&exposures).enumerate() {
        let (img, dep) =
            render::render_view(&world, cfg, cam, render::ViewParams { view, exposure });
        images.push(img);
        depths.push(dep);
    }
    let depth_ranges = depths
        .iter()
        .enumerate()
        .map(|(v, d)| gt::depth_range(d, cfg.depth_margin, v))
        .collect::<Result<Vec<_>, _>>()?;
    let pairs = gt::pairs(&cameras, &depths, cfg);
    let (gt_points, gt_colors) = gt::gt_cloud(
        &cameras,
        &depths,
        &images,
        cfg.gt_point_stride,
        cfg.visibility_tolerance,
    );
    Ok(SynthScene {
        cameras,
        depth_ranges,
        images,
        depths,
        pairs,
        gt_points,
        gt_colors,
    })
}

/// Seed of scene `k` of a training set: a hash of the base seed and the index, so scenes are
/// independent and adding scenes never changes earlier ones.
pub fn scene_seed(base: u64, k: usize) -> u64 {
    noise::hash_words(&[base, k as u64, 0x7363_656e_6573])
}
