//! Training data: scenes held in memory, the samples drawn from them and their collation into
//! network batches.
//!
//! A scene ([`SceneData`]) is a set of views (image, camera at the image's resolution, optional
//! GT depth, depth range) with a ranked source list per view (pair.txt). It comes from an
//! awmvs-io [`Scene`] of any layout ([`SceneData::from_scene`]) or from any other
//! [`SceneSource`] (the CLI plugs in synthetic scenes generated on the fly).
//!
//! A sample ([`SampleKey`]) is a reference view with GT depth, its first `V − 1` sources in
//! pair order (references with fewer are skipped) and a sweep direction: every reference is
//! used twice, once with the depth order reversed (D²HC's `both`), so that the recurrent
//! regulariser learns both directions. [`SampleSet::load`] crops all views of a sample with the
//! same window (random or centred; K shifted with [`Camera::cropped`]), builds `depth_num`
//! hypotheses over the reference's depth range, and [`collate`] stacks samples into an
//! [`MvsBatch`] with per-image standardised images and a `[B, H, W]` GT tensor.
//!
//! Everything random is a pure function of a seed and the step (ChaCha8 seeded by a hash of
//! both), so a run that resumes at step `n` draws exactly what an uninterrupted run draws.

use awmvs_core::{Camera, DepthHypotheses, DepthMap, DepthRange, DepthSampling, RgbImage};
use awmvs_io::{IoError, LayoutKind, Scene};
use awmvs_net::MvsBatch;
use awmvs_net::batch::{Sample, collate};
use awmvs_net::predict::RangeOptions;
use burn::tensor::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Why training data could not be loaded or sampled.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file of a scene could not be read.
    #[error(transparent)]
    Io(#[from] IoError),
    /// A scene whose views disagree with each other or with its pair list.
    #[error("scene {scene}: {message}")]
    Scene { scene: String, message: String },
    /// A sample or batch that cannot be built with the sample config.
    #[error("{0}")]
    Sample(String),
    /// A camera or range could not be built.
    #[error(transparent)]
    Geometry(#[from] awmvs_core::GeometryError),
    /// The batch was rejected by the network's checks.
    #[error(transparent)]
    Net(#[from] awmvs_net::NetError),
}

/// One view of a scene, in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewData {
    /// The image, at the resolution `camera` is for.
    pub image: RgbImage,
    /// Camera for `image` (OpenCV convention, pixel centres at integers).
    pub camera: Camera,
    /// Ground-truth z-depth at `image`'s resolution (0 or non-finite = unknown). Views without
    /// one can be sources but not references.
    pub depth: Option<DepthMap>,
    /// Depth range the hypotheses of this view span when it is the reference.
    pub range: DepthRange,
}

/// A scene in memory: views and, per view, its source views ranked best first (pair.txt).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneData {
    /// A name for messages (the folder, or `synthetic #k`).
    pub name: String,
    pub views: Vec<ViewData>,
    /// `sources[i]`: indices into `views` of the sources of view `i`, best first.
    pub sources: Vec<Vec<usize>>,
}

impl SceneData {
    /// A scene whose every view has GT depth (a synthetic one: `awmvs_synth::SynthScene`'s
    /// fields), with pair lists of `(source, score)` best first; the scores are dropped.
    pub fn with_gt(
        name: String,
        cameras: &[Camera],
        images: Vec<RgbImage>,
        depths: Vec<DepthMap>,
        ranges: &[DepthRange],
        pairs: &[Vec<(usize, f64)>],
    ) -> Self {
        let views = cameras
            .iter()
            .zip(images)
            .zip(depths)
            .zip(ranges)
            .map(|(((camera, image), depth), range)| ViewData {
                image,
                camera: *camera,
                depth: Some(depth),
                range: *range,
            })
            .collect();
        let sources = pairs
            .iter()
            .map(|p| p.iter().map(|(v, _)| *v).collect())
            .collect();
        Self {
            name,
            views,
            sources,
        }
    }
}

/// A `s`-times smaller image for cameras of the smaller size: [`awmvs_io::resize_rgb8`], the
/// resampler prediction uses too, which for an integer factor is the rounded mean of each
/// `s`x`s` block.
///
/// With pixel centres at integers the mean of block `(c, r)` sits at `s·c + (s − 1)/2`, exactly
/// where [`Camera::resized`] puts the new pixel centre, so a camera for the small image is
/// consistent with this image (DTU training cams are for 160x128, the images 640x512).
pub fn shrink_by(image: &RgbImage, s: usize) -> Result<RgbImage, DataError> {
    let (w, h) = image.dims();
    if s == 0 || !w.is_multiple_of(s) || !h.is_multiple_of(s) {
        return Err(DataError::Sample(format!(
            "cannot shrink a {w}x{h} image by {s}: the size must be a multiple of the factor"
        )));
    }
    awmvs_io::resize_rgb8(image, w / s, h / s)
        .ok_or_else(|| DataError::Sample(format!("cannot shrink a {w}x{h} image by {s}")))
}

/// Crops every view whose image is larger than the smallest width or height among `views` to
/// that common size, centred (origin `((w − W)/2, (h − H)/2)`, rounded down), with its GT depth
/// and K (principal point minus the origin) alike: training samples need one size per scene, and
/// COLMAP's undistorter gives each image its own. Logs one line when it crops anything.
pub fn crop_to_common_size(scene: &str, views: &mut [ViewData]) {
    let w = views.iter().map(|v| v.image.width()).min().unwrap_or(0);
    let h = views.iter().map(|v| v.image.height()).min().unwrap_or(0);
    let mut cropped = 0;
    for v in views.iter_mut() {
        let (vw, vh) = v.image.dims();
        if (vw, vh) == (w, h) {
            continue;
        }
        let (x0, y0) = ((vw - w) / 2, (vh - h) / 2);
        // The window fits: w, h are the smallest sizes among the views.
        let Ok((image, camera)) = awmvs_io::crop_view(&v.image, &v.camera, (x0, y0), (w, h)) else {
            continue;
        };
        if let Some(d) = &v.depth
            && d.dims() == (vw, vh)
        {
            v.depth = d.crop(x0, y0, w, h);
        }
        (v.image, v.camera) = (image, camera);
        cropped += 1;
    }
    if cropped > 0 {
        tracing::info!(
            "{scene}: {cropped} of {} views centre-cropped to the common {w}x{h} (K shifted), as training needs one size per scene",
            views.len()
        );
    }
}

impl SceneData {
    /// Checks that every view's image, camera and GT agree in size, ranges are usable and
    /// source lists name other existing views.
    pub fn validate(&self) -> Result<(), DataError> {
        let bad = |message: String| DataError::Scene {
            scene: self.name.clone(),
            message,
        };
        if self.views.is_empty() {
            return Err(bad("no views".into()));
        }
        if self.sources.len() != self.views.len() {
            return Err(bad(format!(
                "{} source lists for {} views",
                self.sources.len(),
                self.views.len()
            )));
        }
        let size = self.views[0].image.dims();
        for (i, v) in self.views.iter().enumerate() {
            if v.image.dims() != size {
                return Err(bad(format!(
                    "view {i} is {}x{} but view 0 is {}x{}: all images of a scene must have one size",
                    v.image.width(),
                    v.image.height(),
                    size.0,
                    size.1
                )));
            }
            if let Some(d) = &v.depth
                && d.dims() != size
            {
                return Err(bad(format!(
                    "view {i}: GT depth is {}x{} but its image is {}x{}",
                    d.width(),
                    d.height(),
                    size.0,
                    size.1
                )));
            }
            for &s in &self.sources[i] {
                if s >= self.views.len() || s == i {
                    return Err(bad(format!(
                        "view {i} lists source {s}: expected another view below {}",
                        self.views.len()
                    )));
                }
            }
        }
        Ok(())
    }

    /// Reads every image and GT depth of a located and loaded awmvs-io scene.
    ///
    /// Images larger than the cameras' resolution by the layout's
    /// [`cam_downscale`](LayoutKind::cam_downscale) (DTU training: 640x512 for cams of 160x128)
    /// are shrunk to it ([`shrink_by`]). Pair entries become view indices; pair
    /// entries naming unknown views are an error (run `awmvs info` on the scene).
    pub fn from_scene(scene: &Scene, ranges: &RangeOptions) -> Result<Self, DataError> {
        let files = &scene.files;
        let name = match files.kind {
            LayoutKind::DtuTraining { scan, light } => {
                format!("{} (scan {scan}, light {light})", files.root.display())
            }
            _ => files.root.display().to_string(),
        };
        let down = files.kind.cam_downscale();
        let mut views = Vec::with_capacity(files.views.len());
        for (v, cam) in files.views.iter().zip(&scene.cams) {
            let image =
                shrink_by(&awmvs_io::read_rgb8(&v.image)?, down).map_err(|e| DataError::Scene {
                    scene: name.clone(),
                    message: format!("{}: {e}", v.image.display()),
                })?;
            let depth = match &v.depth {
                Some(p) => Some(awmvs_io::read_depth_pfm(p)?),
                None => None,
            };
            let range = ranges.range(&cam.depth).map_err(|e| DataError::Scene {
                scene: name.clone(),
                message: format!("{}: {e}", v.cam.display()),
            })?;
            views.push(ViewData {
                image,
                camera: cam.camera,
                depth,
                range,
            });
        }
        crop_to_common_size(&name, &mut views);
        let index_of = |id: usize| files.views.iter().position(|v| v.id == id);
        let mut sources = vec![Vec::new(); views.len()];
        for e in &scene.pairs.entries {
            let Some(r) = index_of(e.ref_id) else {
                return Err(DataError::Scene {
                    scene: name,
                    message: format!(
                        "{} names reference view {} without a camera",
                        files.pair.display(),
                        e.ref_id
                    ),
                });
            };
            let mut list = Vec::with_capacity(e.sources.len());
            for &(id, _) in &e.sources {
                match index_of(id) {
                    Some(s) => list.push(s),
                    None => {
                        return Err(DataError::Scene {
                            scene: name,
                            message: format!(
                                "{} lists source view {id} of view {} without a camera",
                                files.pair.display(),
                                e.ref_id
                            ),
                        });
                    }
                }
            }
            sources[r] = list;
        }
        let data = Self {
            name,
            views,
            sources,
        };
        data.validate()?;
        Ok(data)
    }
}

/// Scenes by index, loaded on demand. Implementations cache: `scene(k)` is called every time a
/// sample of scene `k` is drawn.
pub trait SceneSource: Send + Sync {
    /// Number of scenes.
    fn len(&self) -> usize;
    /// Whether there are no scenes.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Scene `k < len()`.
    fn scene(&self, k: usize) -> Result<Arc<SceneData>, DataError>;
}

/// Scenes already in memory.
#[derive(Debug, Clone, Default)]
pub struct MemorySource(pub Vec<Arc<SceneData>>);

impl SceneSource for MemorySource {
    fn len(&self) -> usize {
        self.0.len()
    }

    fn scene(&self, k: usize) -> Result<Arc<SceneData>, DataError> {
        self.0
            .get(k)
            .cloned()
            .ok_or_else(|| DataError::Sample(format!("scene {k} of {}", self.0.len())))
    }
}

type Loader = dyn Fn(usize) -> Result<SceneData, DataError> + Send + Sync;

/// Scenes made by a function on first use and kept in memory (synthetic scenes, folders).
pub struct CachedSource {
    len: usize,
    load: Box<Loader>,
    cache: Mutex<Vec<Option<Arc<SceneData>>>>,
}

impl std::fmt::Debug for CachedSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CachedSource")
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl CachedSource {
    /// `len` scenes, scene `k` made by `load(k)` (validated) the first time it is asked for.
    pub fn new(
        len: usize,
        load: impl Fn(usize) -> Result<SceneData, DataError> + Send + Sync + 'static,
    ) -> Self {
        Self {
            len,
            load: Box::new(load),
            cache: Mutex::new(vec![None; len]),
        }
    }

    /// Scene folders of one layout (`None`: detected), read with `ranges`.
    pub fn folders(
        scenes: Vec<(PathBuf, Option<LayoutKind>)>,
        cam_format: awmvs_io::CamFormat,
        ranges: RangeOptions,
    ) -> Self {
        Self::new(scenes.len(), move |k| {
            let (root, kind) = &scenes[k];
            let files = awmvs_io::locate(root, *kind)?;
            let scene = awmvs_io::load_scene(&files, cam_format)?;
            SceneData::from_scene(&scene, &ranges)
        })
    }
}

impl SceneSource for CachedSource {
    fn len(&self) -> usize {
        self.len
    }

    fn scene(&self, k: usize) -> Result<Arc<SceneData>, DataError> {
        if k >= self.len {
            return Err(DataError::Sample(format!("scene {k} of {}", self.len)));
        }
        {
            let cache = self
                .cache
                .lock()
                .map_err(|_| DataError::Sample("scene cache poisoned".into()))?;
            if let Some(s) = &cache[k] {
                return Ok(s.clone());
            }
        }
        // Load outside the lock: loading is slow and only this thread asks for scene k here.
        let scene = (self.load)(k)?;
        scene.validate()?;
        let scene = Arc::new(scene);
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| DataError::Sample("scene cache poisoned".into()))?;
        cache[k] = Some(scene.clone());
        Ok(scene)
    }
}

/// What a sample looks like. Defaults are the paper's (DTU at 160x128, 7 views).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SampleConfig {
    /// Views per sample: the reference and its first `views − 1` sources from pair.txt
    /// (paper: 7). References with fewer sources are skipped.
    pub views: usize,
    /// Crop width in pixels, a multiple of 4 (paper: 160, the whole DTU training image).
    pub crop_width: usize,
    /// Crop height in pixels, a multiple of 4 (paper: 128).
    pub crop_height: usize,
    /// Training crops at a random position (true) or centred (false). Validation always
    /// crops centred, so that its samples are the same at every evaluation.
    pub random_crop: bool,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            views: 7,
            crop_width: 160,
            crop_height: 128,
            random_crop: true,
        }
    }
}

impl SampleConfig {
    /// Rejects values no sample can have.
    pub fn validate(&self) -> Result<(), DataError> {
        if self.views < 2 {
            return Err(DataError::Sample(format!(
                "sample.views = {}: a sample needs the reference and at least one source",
                self.views
            )));
        }
        if self.crop_width == 0
            || self.crop_height == 0
            || !self.crop_width.is_multiple_of(4)
            || !self.crop_height.is_multiple_of(4)
        {
            return Err(DataError::Sample(format!(
                "sample crop {}x{}: width and height must be positive multiples of 4 (the regulariser pools twice)",
                self.crop_width, self.crop_height
            )));
        }
        Ok(())
    }
}

/// The hypotheses of every sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HypothesisSpec {
    /// Planes per sample (paper: 192 for training).
    pub depth_num: usize,
    /// Uniform in depth or in inverse depth over the reference's range.
    pub sampling: DepthSampling,
}

/// Which reference of which scene, swept in which order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SampleKey {
    /// Index into the [`SceneSource`].
    pub scene: usize,
    /// Index into the scene's views.
    pub reference: usize,
    /// Sweep far to near instead of near to far.
    pub reversed: bool,
}

/// How validation samples are held out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "by", rename_all = "snake_case", deny_unknown_fields)]
pub enum ValSplit {
    /// The last `count` scenes are for validation only (nothing of them is trained on).
    Scenes { count: usize },
    /// In every scene, reference views `every − 1, 2·every − 1, …` are validation references
    /// (their images still serve as sources of training samples).
    Views { every: usize },
    /// No validation.
    None,
}

impl Default for ValSplit {
    fn default() -> Self {
        ValSplit::Scenes { count: 1 }
    }
}

/// Builds sample `key` of `scene` with the crop window's top-left corner at `origin`.
pub fn make_sample(
    scene: &SceneData,
    key: SampleKey,
    cfg: &SampleConfig,
    hyp: &HypothesisSpec,
    origin: (usize, usize),
) -> Result<Sample, DataError> {
    let bad = |m: String| DataError::Scene {
        scene: scene.name.clone(),
        message: m,
    };
    let r = key.reference;
    let reference = scene
        .views
        .get(r)
        .ok_or_else(|| bad(format!("no view {r}")))?;
    let sources = scene.sources.get(r).map(Vec::as_slice).unwrap_or_default();
    if sources.len() + 1 < cfg.views {
        return Err(bad(format!(
            "view {r} has {} sources, the sample config wants {}",
            sources.len(),
            cfg.views - 1
        )));
    }
    let gt_full = reference
        .depth
        .as_ref()
        .ok_or_else(|| bad(format!("view {r} has no GT depth")))?;
    let (w, h) = reference.image.dims();
    let (cw, ch) = (cfg.crop_width, cfg.crop_height);
    let (x0, y0) = origin;
    if x0 + cw > w || y0 + ch > h {
        return Err(bad(format!(
            "a {cw}x{ch} crop at ({x0}, {y0}) does not fit the {w}x{h} images: lower sample.crop_width/crop_height"
        )));
    }
    let ids = std::iter::once(r).chain(sources.iter().copied().take(cfg.views - 1));
    let (mut images, mut cameras) = (Vec::new(), Vec::new());
    for i in ids {
        let v = &scene.views[i];
        let (image, camera) = awmvs_io::crop_view(&v.image, &v.camera, (x0, y0), (cw, ch))
            .map_err(|e| bad(format!("view {i}: {e}")))?;
        images.push(image);
        cameras.push(camera);
    }
    let gt = gt_full
        .crop(x0, y0, cw, ch)
        .ok_or_else(|| {
            let (gw, gh) = gt_full.dims();
            bad(format!(
                "view {r}: its {gw}x{gh} GT depth does not hold the {cw}x{ch} crop at ({x0}, {y0})"
            ))
        })?
        .map(|d| {
            if DepthMap::is_valid_depth(*d) {
                *d
            } else {
                0.0
            }
        });
    let hypotheses =
        DepthHypotheses::new(reference.range, hyp.depth_num, hyp.sampling, key.reversed)?;
    Ok(Sample {
        images,
        cameras,
        hypotheses,
        gt,
    })
}

/// A stateless 64-bit mix of words (SplitMix64 finaliser), for per-step RNG seeds.
pub fn mix_seed(words: &[u64]) -> u64 {
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    for &w in words {
        x ^= w;
        x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
        x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        x ^= x >> 31;
    }
    x
}

/// Tags separating the RNG streams derived from one seed.
const STREAM_ORDER: u64 = 0x006f_7264_6572;
const STREAM_CROP: u64 = 0x6372_6f70;

/// The samples of one split of a source, and how to draw them.
pub struct SampleSet {
    source: Arc<dyn SceneSource>,
    keys: Vec<SampleKey>,
    cfg: SampleConfig,
    hyp: HypothesisSpec,
}

impl std::fmt::Debug for SampleSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SampleSet")
            .field("samples", &self.keys.len())
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

/// Whether view `r` can be the reference of a sample of `views` views.
fn usable(scene: &SceneData, r: usize, views: usize) -> bool {
    scene.views[r].depth.is_some() && scene.sources[r].len() + 1 >= views
}

impl SampleSet {
    /// Splits `source` into training and validation sets.
    ///
    /// Training samples come in both sweep directions when `both_directions` (D²HC); validation
    /// samples sweep near to far only, as at test time. Loads every scene (to read its pair
    /// list), so the cache is warm afterwards.
    pub fn split(
        source: Arc<dyn SceneSource>,
        split: ValSplit,
        cfg: &SampleConfig,
        hyp: HypothesisSpec,
        both_directions: bool,
    ) -> Result<(Self, Self), DataError> {
        cfg.validate()?;
        let n = source.len();
        if let ValSplit::Scenes { count } = split
            && count >= n
        {
            return Err(DataError::Sample(format!(
                "the validation split holds out {count} scenes but there are only {n}: nothing is left to train on"
            )));
        }
        if let ValSplit::Views { every } = split
            && every < 2
        {
            return Err(DataError::Sample(format!(
                "val split by views every {every}: must be at least 2 (1 would leave nothing to train on)"
            )));
        }
        let (mut train, mut val) = (Vec::new(), Vec::new());
        for k in 0..n {
            let scene = source.scene(k)?;
            for r in 0..scene.views.len() {
                if !usable(&scene, r, cfg.views) {
                    continue;
                }
                let is_val = match split {
                    ValSplit::Scenes { count } => k >= n - count,
                    ValSplit::Views { every } => r % every == every - 1,
                    ValSplit::None => false,
                };
                let key = |reversed| SampleKey {
                    scene: k,
                    reference: r,
                    reversed,
                };
                if is_val {
                    val.push(key(false));
                } else {
                    train.push(key(false));
                    if both_directions {
                        train.push(key(true));
                    }
                }
            }
        }
        if train.is_empty() {
            return Err(DataError::Sample(format!(
                "no training samples: no reference view with GT depth and at least {} sources (sample.views = {}) outside the validation split",
                cfg.views - 1,
                cfg.views
            )));
        }
        let make = |keys| Self {
            source: source.clone(),
            keys,
            cfg: cfg.clone(),
            hyp,
        };
        Ok((make(train), make(val)))
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// All sample keys, in enumeration order.
    pub fn keys(&self) -> &[SampleKey] {
        &self.keys
    }

    /// The sample order of epoch `epoch`: a permutation of `0..len()` drawn from `seed`.
    pub fn epoch_order(&self, seed: u64, epoch: u64) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.keys.len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(&[seed, STREAM_ORDER, epoch]));
        order.shuffle(&mut rng);
        order
    }

    /// Sample `index`, cropped at random (if configured) from the stream of `(seed, step, slot)`,
    /// else centred.
    pub fn sample(
        &self,
        index: usize,
        random: Option<(u64, u64, usize)>,
    ) -> Result<Sample, DataError> {
        let key = *self
            .keys
            .get(index)
            .ok_or_else(|| DataError::Sample(format!("sample {index} of {}", self.keys.len())))?;
        let scene = self.source.scene(key.scene)?;
        let (w, h) = scene.views[key.reference].image.dims();
        let (cw, ch) = (self.cfg.crop_width, self.cfg.crop_height);
        if cw > w || ch > h {
            return Err(DataError::Scene {
                scene: scene.name.clone(),
                message: format!(
                    "images are {w}x{h}, smaller than the {cw}x{ch} crop: lower sample.crop_width/crop_height"
                ),
            });
        }
        let origin = match random {
            Some((seed, step, slot)) if self.cfg.random_crop => {
                let mut rng =
                    ChaCha8Rng::seed_from_u64(mix_seed(&[seed, STREAM_CROP, step, slot as u64]));
                (rng.random_range(0..=w - cw), rng.random_range(0..=h - ch))
            }
            _ => ((w - cw) / 2, (h - ch) / 2),
        };
        make_sample(&scene, key, &self.cfg, &self.hyp, origin)
    }

    /// Samples `indices` collated into a batch on `device`; `random` as in [`SampleSet::sample`]
    /// with the slot being the position in `indices`.
    ///
    /// # Shapes
    /// see [`collate`]
    pub fn batch(
        &self,
        indices: &[usize],
        random: Option<(u64, u64)>,
        device: &Device,
    ) -> Result<(MvsBatch, Tensor<3>), DataError> {
        let samples = indices
            .iter()
            .enumerate()
            .map(|(slot, &i)| self.sample(i, random.map(|(seed, step)| (seed, step, slot))))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(collate(&samples, device)?)
    }
}
