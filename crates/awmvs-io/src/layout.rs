//! Scene layouts: where the images, cameras, pair list and ground-truth depths of a scene live,
//! for the generic MVSNet layout, the DTU training set and BlendedMVS; and a validator that
//! checks a scene before hours of training or inference are spent on it.

use crate::image::image_dims;
use crate::pair::entry_lines;
use crate::{CamFormat, IoError, MvsCam, PairList, pfm_dims, read_cam, read_depth_pfm, read_pair};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

/// Planes assumed for a 2-value MVSNet depth line when a range is needed without a config
/// (MVSNet/D²HC train with 192; `max = min + interval·191`).
pub const DEFAULT_DEPTH_NUM: usize = 192;

/// Which dataset layout a scene directory follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutKind {
    /// `images/%08d.{png,jpg}`, `cams/%08d_cam.txt`, `pair.txt` (or `cams/pair.txt`),
    /// optional `depths/%08d.pfm`. MVSNet's DTU test set, Tanks and Temples, our generator.
    Mvsnet,
    /// The MVSNet-preprocessed DTU training set: one scan and one light condition (0–6).
    DtuTraining { scan: u32, light: u8 },
    /// `blended_images/%08d.jpg`, `cams/%08d_cam.txt`, `cams/pair.txt`,
    /// `rendered_depth_maps/%08d.pfm`.
    BlendedMvs,
}

impl LayoutKind {
    /// How much smaller than the image files the image is that the cameras' K describes:
    /// 4 for DTU training (cams and depths are for 160x128, images are 640x512), else 1.
    pub fn cam_downscale(&self) -> usize {
        match self {
            Self::DtuTraining { .. } => 4,
            _ => 1,
        }
    }
}

impl fmt::Display for LayoutKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Mvsnet => f.write_str("MVSNet"),
            Self::DtuTraining { scan, light } => {
                write!(f, "DTU training (scan {scan}, light {light})")
            }
            Self::BlendedMvs => f.write_str("BlendedMVS"),
        }
    }
}

/// The files of one view.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneView {
    pub id: usize,
    pub image: PathBuf,
    pub cam: PathBuf,
    /// Ground-truth depth, where the layout has a depth directory (the file may still be
    /// missing; [`validate`] says so).
    pub depth: Option<PathBuf>,
}

/// Where everything of a scene is, before anything is parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SceneFiles {
    pub root: PathBuf,
    pub kind: LayoutKind,
    pub pair: PathBuf,
    /// Views in increasing id order (ids come from the camera file names).
    pub views: Vec<SceneView>,
    /// Choices made while locating (e.g. which DTU scan auto-detection picked), for the user.
    pub notes: Vec<String>,
}

/// A scene with its cameras and pair list loaded, and image/depth sizes from file headers.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub files: SceneFiles,
    /// One per view, in `files.views` order.
    pub cams: Vec<MvsCam>,
    pub pairs: PairList,
    /// `(width, height)` of each image file.
    pub image_sizes: Vec<(usize, usize)>,
    /// `(width, height)` of each GT depth map from its header; `None` where there is no GT
    /// depth or its header is unreadable ([`validate`] reports why).
    pub depth_sizes: Vec<Option<(usize, usize)>>,
}

impl Scene {
    /// Index into `files.views`/`cams` of view `id`.
    pub fn view_index(&self, id: usize) -> Option<usize> {
        self.files.views.iter().position(|v| v.id == id)
    }

    /// The image size the cameras' K is for, at view index `i` (the image size divided by
    /// [`LayoutKind::cam_downscale`]).
    pub fn cam_image_size(&self, i: usize) -> Option<(usize, usize)> {
        let s = self.files.kind.cam_downscale();
        self.image_sizes.get(i).map(|&(w, h)| (w / s, h / s))
    }
}

/// `root/images/%08d.{ext}` (`ext` without the dot, e.g. `"png"`).
pub fn mvsnet_image_path(root: &Path, id: usize, ext: &str) -> PathBuf {
    root.join("images")
        .join(format!("{id:08}.{}", ext.trim_start_matches('.')))
}

/// `root/cams/%08d_cam.txt`.
pub fn mvsnet_cam_path(root: &Path, id: usize) -> PathBuf {
    root.join("cams").join(format!("{id:08}_cam.txt"))
}

/// `root/depths/%08d.pfm` (ground truth).
pub fn mvsnet_depth_path(root: &Path, id: usize) -> PathBuf {
    root.join("depths").join(format!("{id:08}.pfm"))
}

/// `root/pair.txt`.
pub fn mvsnet_pair_path(root: &Path) -> PathBuf {
    root.join("pair.txt")
}

const IMAGE_EXTS: [&str; 6] = ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"];

fn require_dir(path: PathBuf, what: &str) -> Result<PathBuf, IoError> {
    if path.is_dir() {
        Ok(path)
    } else {
        Err(IoError::invalid(
            &path,
            format!("expected the {what} directory, found none"),
        ))
    }
}

fn require_file(path: PathBuf, what: &str) -> Result<PathBuf, IoError> {
    if path.is_file() {
        Ok(path)
    } else {
        Err(IoError::invalid(
            &path,
            format!("expected the {what}, found none"),
        ))
    }
}

/// The files `dir/<digits><suffix>` (e.g. `00000003.pfm`, `3_cam.txt`), sorted by id, with the
/// id parsed (`None` when the digits overflow `usize`). Every numbered per-view folder of the
/// layouts (cams, depth maps, predictions) is listed by it; each caller decides what a
/// duplicate id or an overflow means.
pub fn numbered_files(dir: &Path, suffix: &str) -> Result<Vec<(Option<usize>, PathBuf)>, IoError> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| IoError::io(dir, e))? {
        let entry = entry.map_err(|e| IoError::io(dir, e))?;
        let name = entry.file_name();
        let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(suffix)) else {
            continue;
        };
        if stem.is_empty() || !stem.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        out.push((stem.parse::<usize>().ok(), entry.path()));
    }
    out.sort();
    Ok(out)
}

/// The `NNN_cam.txt` files of a directory, by id.
fn cam_files(dir: &Path) -> Result<Vec<(usize, PathBuf)>, IoError> {
    let mut by_id: BTreeMap<usize, PathBuf> = BTreeMap::new();
    for (id, path) in numbered_files(dir, "_cam.txt")? {
        let id = id.ok_or_else(|| IoError::invalid(&path, "camera id is too large"))?;
        if let Some(other) = by_id.insert(id, path.clone()) {
            return Err(IoError::invalid(
                &path,
                format!("view {id} has two camera files (also {})", other.display()),
            ));
        }
    }
    if by_id.is_empty() {
        return Err(IoError::invalid(
            dir,
            "expected camera files named NNNNNNNN_cam.txt, found none",
        ));
    }
    Ok(by_id.into_iter().collect())
}

/// Fails with the first missing image and how many others are missing, so one run shows the
/// extent of the problem.
fn check_images(views: &[SceneView], expected: &str) -> Result<(), IoError> {
    let missing: Vec<&SceneView> = views.iter().filter(|v| !v.image.is_file()).collect();
    match missing.first() {
        None => Ok(()),
        Some(v) => {
            let more = match missing.len() - 1 {
                0 => String::new(),
                n => format!(" ({n} other views lack images too)"),
            };
            Err(IoError::invalid(
                &v.image,
                format!(
                    "view {} has a camera but no image: expected {expected}{more}",
                    v.id
                ),
            ))
        }
    }
}

fn first_existing(candidates: impl IntoIterator<Item = PathBuf>) -> Option<PathBuf> {
    candidates.into_iter().find(|p| p.is_file())
}

fn locate_mvsnet(root: &Path) -> Result<SceneFiles, IoError> {
    let cams = require_dir(root.join("cams"), "cams/")?;
    let images = require_dir(root.join("images"), "images/")?;
    let pair =
        first_existing([mvsnet_pair_path(root), cams.join("pair.txt")]).ok_or_else(|| {
            IoError::invalid(
                mvsnet_pair_path(root),
                "expected pair.txt here or in cams/, found neither",
            )
        })?;
    let has_depths = root.join("depths").is_dir();
    let views: Vec<SceneView> = cam_files(&cams)?
        .into_iter()
        .map(|(id, cam)| SceneView {
            id,
            image: first_existing(IMAGE_EXTS.iter().map(|e| mvsnet_image_path(root, id, e)))
                .unwrap_or_else(|| images.join(format!("{id:08}.png"))),
            cam,
            depth: has_depths.then(|| mvsnet_depth_path(root, id)),
        })
        .collect();
    check_images(&views, "images/NNNNNNNN.png, .jpg or .jpeg")?;
    Ok(SceneFiles {
        root: root.to_path_buf(),
        kind: LayoutKind::Mvsnet,
        pair,
        views,
        notes: Vec::new(),
    })
}

fn locate_blended(root: &Path) -> Result<SceneFiles, IoError> {
    let cams = require_dir(root.join("cams"), "cams/")?;
    let images = require_dir(root.join("blended_images"), "blended_images/")?;
    let pair = require_file(cams.join("pair.txt"), "pair list cams/pair.txt")?;
    let depths = root.join("rendered_depth_maps");
    let has_depths = depths.is_dir();
    let views: Vec<SceneView> = cam_files(&cams)?
        .into_iter()
        .map(|(id, cam)| SceneView {
            id,
            image: first_existing(
                IMAGE_EXTS
                    .iter()
                    .map(|e| images.join(format!("{id:08}.{e}"))),
            )
            .unwrap_or_else(|| images.join(format!("{id:08}.jpg"))),
            cam,
            depth: has_depths.then(|| depths.join(format!("{id:08}.pfm"))),
        })
        .collect();
    check_images(&views, "blended_images/NNNNNNNN.jpg")?;
    Ok(SceneFiles {
        root: root.to_path_buf(),
        kind: LayoutKind::BlendedMvs,
        pair,
        views,
        notes: Vec::new(),
    })
}

/// Scan numbers with a `Rectified/scan{N}_train` directory, ascending.
fn dtu_scans(root: &Path) -> Result<Vec<u32>, IoError> {
    let dir = root.join("Rectified");
    let mut scans = Vec::new();
    for entry in std::fs::read_dir(&dir).map_err(|e| IoError::io(&dir, e))? {
        let entry = entry.map_err(|e| IoError::io(&dir, e))?;
        let name = entry.file_name();
        if let Some(n) = name
            .to_str()
            .and_then(|n| n.strip_prefix("scan"))
            .and_then(|n| n.strip_suffix("_train"))
            .and_then(|n| n.parse::<u32>().ok())
            && entry.path().is_dir()
        {
            scans.push(n);
        }
    }
    scans.sort_unstable();
    Ok(scans)
}

fn locate_dtu(
    root: &Path,
    scan: u32,
    light: u8,
    notes: Vec<String>,
) -> Result<SceneFiles, IoError> {
    let cams = require_dir(root.join("Cameras").join("train"), "Cameras/train/")?;
    let pair = require_file(
        root.join("Cameras").join("pair.txt"),
        "pair list Cameras/pair.txt",
    )?;
    let rect = root.join("Rectified").join(format!("scan{scan}_train"));
    if !rect.is_dir() {
        let scans = dtu_scans(root).unwrap_or_default();
        return Err(IoError::invalid(
            &rect,
            format!(
                "expected the images of scan {scan}, found no such directory (scans present: {scans:?})"
            ),
        ));
    }
    let depths = root.join("Depths").join(format!("scan{scan}_train"));
    let has_depths = depths.is_dir();
    let views: Vec<SceneView> = cam_files(&cams)?
        .into_iter()
        .map(|(id, cam)| SceneView {
            id,
            // DTU image names are 1-based: view 0 is rect_001.
            image: rect.join(format!("rect_{:03}_{light}_r5000.png", id + 1)),
            cam,
            depth: has_depths.then(|| depths.join(format!("depth_map_{id:04}.pfm"))),
        })
        .collect();
    check_images(
        &views,
        &format!(
            "Rectified/scan{scan}_train/rect_VVV_{light}_r5000.png with VVV = view + 1 (is light {light} in 0..=6?)"
        ),
    )?;
    Ok(SceneFiles {
        root: root.to_path_buf(),
        kind: LayoutKind::DtuTraining { scan, light },
        pair,
        views,
        notes,
    })
}

/// Finds the files of the scene at `root`. With `kind == None` the layout is detected from
/// the directory names: `images/`+`cams/` (+`pair.txt` or `cams/pair.txt`) → MVSNet,
/// `blended_images/`+`cams/` → BlendedMVS, `Cameras/`+`Rectified/` → DTU training, where the
/// lowest-numbered scan and light 3 are picked (recorded in [`SceneFiles::notes`]).
pub fn locate(root: &Path, kind: Option<LayoutKind>) -> Result<SceneFiles, IoError> {
    if !root.is_dir() {
        return Err(IoError::invalid(
            root,
            "expected a scene directory, found none",
        ));
    }
    match kind {
        Some(LayoutKind::Mvsnet) => locate_mvsnet(root),
        Some(LayoutKind::BlendedMvs) => locate_blended(root),
        Some(LayoutKind::DtuTraining { scan, light }) => locate_dtu(root, scan, light, Vec::new()),
        None => {
            let d = |n: &str| root.join(n).is_dir();
            // images/ + cams/ without a pair list is still MVSNet: say the pair list is missing.
            if d("images") && d("cams") {
                locate_mvsnet(root)
            } else if d("blended_images") && d("cams") {
                locate_blended(root)
            } else if d("Cameras") && d("Rectified") {
                let scans = dtu_scans(root)?;
                let Some(&scan) = scans.first() else {
                    return Err(IoError::invalid(
                        root.join("Rectified"),
                        "expected scan directories named scan{N}_train, found none",
                    ));
                };
                let note = format!(
                    "DTU training layout detected: using scan {scan} (the first of {} scans) and light 3; pass the layout explicitly to choose others",
                    scans.len()
                );
                locate_dtu(root, scan, 3, vec![note])
            } else {
                Err(IoError::invalid(
                    root,
                    "not a recognised scene layout: expected images/ + cams/ + pair.txt (MVSNet), blended_images/ + cams/ (BlendedMVS) or Cameras/ + Rectified/ (DTU training)",
                ))
            }
        }
    }
}

/// Reads every camera and the pair list, and the image (and GT depth) sizes from the file
/// headers. Stops at the first unreadable file; [`validate`] does the cross-checks.
pub fn load_scene(files: &SceneFiles, cam_format: CamFormat) -> Result<Scene, IoError> {
    let cams = files
        .views
        .iter()
        .map(|v| read_cam(&v.cam, cam_format))
        .collect::<Result<Vec<_>, _>>()?;
    let pairs = read_pair(&files.pair)?;
    let image_sizes = files
        .views
        .iter()
        .map(|v| image_dims(&v.image))
        .collect::<Result<Vec<_>, _>>()?;
    let depth_sizes = files
        .views
        .iter()
        .map(|v| v.depth.as_deref().and_then(|p| pfm_dims(p).ok()))
        .collect();
    Ok(Scene {
        files: files.clone(),
        cams,
        pairs,
        image_sizes,
        depth_sizes,
    })
}

/// What [`validate`] found in a good scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSummary {
    pub root: PathBuf,
    pub kind: LayoutKind,
    pub num_views: usize,
    /// The most common size of the image files (views may differ: see `image_sizes`).
    pub image_size: (usize, usize),
    /// Every distinct image size with its number of views, by size.
    pub image_sizes: Vec<((usize, usize), usize)>,
    /// The image size the cameras' K is for (image size / [`LayoutKind::cam_downscale`]).
    pub cam_image_size: (usize, usize),
    /// `(view id, depth min, depth max)`; 2-value MVSNet lines use [`DEFAULT_DEPTH_NUM`] planes.
    pub depth_ranges: Vec<(usize, f64, f64)>,
    pub sources_min: usize,
    pub sources_mean: f64,
    pub sources_max: usize,
    /// Number of views with a readable GT depth map of the right size.
    pub num_gt_depths: usize,
    /// Things worth knowing that are not errors (auto-detected choices, views without sources).
    pub notes: Vec<String>,
}

impl fmt::Display for SceneSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (w, h) = self.image_size;
        write!(
            f,
            "{} scene at {}: {} views, images {w}x{h}",
            self.kind,
            self.root.display(),
            self.num_views
        )?;
        if self.image_sizes.len() > 1 {
            write!(f, " and {} other sizes", self.image_sizes.len() - 1)?;
        }
        if self.cam_image_size != self.image_size {
            write!(
                f,
                " (cameras for {}x{})",
                self.cam_image_size.0, self.cam_image_size.1
            )?;
        }
        writeln!(f, ", {} GT depth maps", self.num_gt_depths)?;
        let lo = self
            .depth_ranges
            .iter()
            .map(|r| r.1)
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .depth_ranges
            .iter()
            .map(|r| r.2)
            .fold(f64::NEG_INFINITY, f64::max);
        writeln!(f, "  depth range {lo} .. {hi} over all views")?;
        write!(
            f,
            "  source views per reference: min {}, mean {:.1}, max {}",
            self.sources_min, self.sources_mean, self.sources_max
        )?;
        for n in &self.notes {
            write!(f, "\n  note: {n}")?;
        }
        Ok(())
    }
}

fn size_str((w, h): (usize, usize)) -> String {
    format!("{w}x{h}")
}

/// Checks a loaded scene and summarises it, or returns every problem found: GT depth maps that
/// are missing, unreadable or not the size of their own view's image (DTU: a quarter of it), a
/// principal point outside the image its camera is for, invalid depth ranges, and pair entries
/// that are missing or name views without cameras. Views may have images of different sizes
/// (each is checked against its own); that is a note, not an error.
pub fn validate(scene: &Scene) -> Result<SceneSummary, Vec<IoError>> {
    let files = &scene.files;
    let views = &files.views;
    let mut errors = Vec::new();
    let mut notes = files.notes.clone();
    if views.is_empty() || scene.cams.len() != views.len() || scene.image_sizes.len() != views.len()
    {
        return Err(vec![IoError::invalid(
            &files.root,
            format!(
                "expected at least one view with one camera and one image size each, found {} views, {} cameras, {} image sizes",
                views.len(),
                scene.cams.len(),
                scene.image_sizes.len()
            ),
        )]);
    }

    // Image sizes: views may differ (COLMAP's undistorter gives each image its own size; every
    // stage maps each view through its own camera). The most common size is the summary's
    // (ties: the lowest view id); the others are a note.
    let mut counts: HashMap<(usize, usize), usize> = HashMap::new();
    for s in &scene.image_sizes {
        *counts.entry(*s).or_default() += 1;
    }
    let image_size = scene
        .image_sizes
        .iter()
        .copied()
        .max_by_key(|s| {
            (
                counts[s],
                std::cmp::Reverse(scene.image_sizes.iter().position(|x| x == s)),
            )
        })
        .unwrap_or_default();
    let mut distinct: Vec<((usize, usize), usize)> = counts.into_iter().collect();
    distinct.sort_unstable();
    if distinct.len() > 1 {
        let list: Vec<String> = distinct
            .iter()
            .map(|&(s, n)| format!("{} ({n})", size_str(s)))
            .collect();
        notes.push(format!(
            "the images have {} sizes: {}; each view is used at its own size with its own camera",
            distinct.len(),
            list.join(", ")
        ));
    }
    let down = files.kind.cam_downscale();
    let cam_size = |s: (usize, usize)| (s.0 / down, s.1 / down);
    let cam_image_size = cam_size(image_size);
    if down > 1 {
        for (v, &s) in views.iter().zip(&scene.image_sizes) {
            if s.0 % down != 0 || s.1 % down != 0 {
                errors.push(IoError::invalid(
                    &v.image,
                    format!(
                        "image is {} but {} cameras are for images {down}x smaller: expected sizes divisible by {down}",
                        size_str(s),
                        files.kind
                    ),
                ));
            }
        }
    }

    // Cameras: depth ranges and a principal point inside the image K is for.
    let mut depth_ranges = Vec::with_capacity(views.len());
    for ((v, cam), &size) in views.iter().zip(&scene.cams).zip(&scene.image_sizes) {
        let cam_image_size = cam_size(size);
        match cam.depth.range(DEFAULT_DEPTH_NUM) {
            Ok(r) => depth_ranges.push((v.id, r.min(), r.max())),
            Err(e) => errors.push(IoError::Text {
                path: v.cam.clone(),
                line: crate::cam::DEPTH_LINE,
                message: e.to_string(),
            }),
        }
        let k = cam.camera.k_rows();
        let (cx, cy) = (k[0][2] / k[2][2], k[1][2] / k[2][2]);
        let (w, h) = (cam_image_size.0 as f64, cam_image_size.1 as f64);
        if !(0.0..=w).contains(&cx) || !(0.0..=h).contains(&cy) {
            errors.push(IoError::Text {
                path: v.cam.clone(),
                line: 8,
                message: format!(
                    "principal point ({cx}, {cy}) lies outside the {} image the camera is for: is K for another resolution?",
                    size_str(cam_image_size)
                ),
            });
        }
    }

    // Ground-truth depth: present, fully readable, of the size the cameras are for.
    let mut num_gt_depths = 0;
    for (i, v) in views.iter().enumerate() {
        let Some(path) = &v.depth else { continue };
        if !path.is_file() {
            errors.push(IoError::invalid(
                path,
                format!(
                    "view {} has no ground-truth depth map (the layout's depth directory exists)",
                    v.id
                ),
            ));
            continue;
        }
        let expected = cam_size(scene.image_sizes[i]);
        match read_depth_pfm(path) {
            Err(e) => errors.push(e),
            Ok(d) if d.dims() != expected => errors.push(IoError::invalid(
                path,
                format!(
                    "depth map is {} but expected {} (image {} is {}{})",
                    size_str(d.dims()),
                    size_str(expected),
                    v.image.display(),
                    size_str(scene.image_sizes[i]),
                    if down > 1 {
                        format!(", GT depth at 1/{down}")
                    } else {
                        String::new()
                    }
                ),
            )),
            Ok(_) => num_gt_depths += 1,
        }
    }

    // Pairs: every view has an entry; every id names a view with a camera.
    let lines = std::fs::read_to_string(&files.pair)
        .map(|t| entry_lines(&t))
        .unwrap_or_default();
    let pair_err = |entry: usize, source_line: bool, message: String| match lines.get(entry) {
        Some(&(r, s)) => IoError::Text {
            path: files.pair.clone(),
            line: if source_line { s } else { r },
            message,
        },
        None => IoError::invalid(&files.pair, message),
    };
    let ids: HashSet<usize> = views.iter().map(|v| v.id).collect();
    let cam_dir = views[0]
        .cam
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let mut listed = HashSet::new();
    let mut counts = Vec::new();
    for (i, e) in scene.pairs.entries.iter().enumerate() {
        if !ids.contains(&e.ref_id) {
            errors.push(pair_err(
                i,
                false,
                format!(
                    "reference view {} has no camera file in {}",
                    e.ref_id,
                    cam_dir.display()
                ),
            ));
            continue;
        }
        listed.insert(e.ref_id);
        counts.push(e.sources.len());
        if e.sources.is_empty() {
            notes.push(format!(
                "view {} has no source views and cannot be reconstructed",
                e.ref_id
            ));
        }
        for &(s, _) in &e.sources {
            if !ids.contains(&s) {
                errors.push(pair_err(
                    i,
                    true,
                    format!(
                        "view {} lists source view {s}, which has no camera file in {}",
                        e.ref_id,
                        cam_dir.display()
                    ),
                ));
            }
        }
    }
    for v in views {
        if !listed.contains(&v.id) {
            errors.push(IoError::invalid(
                &files.pair,
                format!(
                    "view {} ({}) has no entry in the pair list",
                    v.id,
                    v.cam.display()
                ),
            ));
        }
    }

    if !errors.is_empty() {
        return Err(errors);
    }
    let n = counts.len().max(1);
    Ok(SceneSummary {
        root: files.root.clone(),
        kind: files.kind,
        num_views: views.len(),
        image_size,
        image_sizes: distinct,
        cam_image_size,
        depth_ranges,
        sources_min: counts.iter().copied().min().unwrap_or(0),
        sources_mean: counts.iter().sum::<usize>() as f64 / n as f64,
        sources_max: counts.iter().copied().max().unwrap_or(0),
        num_gt_depths,
        notes,
    })
}

#[cfg(test)]
mod tests;
