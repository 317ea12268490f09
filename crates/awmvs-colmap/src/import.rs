//! COLMAP sparse model + undistorted images → an MVSNet scene folder.
//!
//! Output (`SCENE/`):
//! - `images/%08d.{jpg,png}`: the image files, copied byte for byte (`.jpeg` is written `.jpg`);
//! - `cams/%08d_cam.txt`: K, `[R|t]` and `DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX`;
//! - `pair.txt`: the colmap2mvsnet pair score over the 3-D points two views share;
//! - [`NAMES_FILE`]: which COLMAP image each view is;
//! - [`CONFIG_FILE`](crate::CONFIG_FILE): the effective [`ImportConfig`].
//!
//! View ids follow the byte-wise order of the COLMAP image names (not COLMAP's image ids, which
//! need be neither contiguous nor in file order). Images that observe no 3-D point in front of
//! them get no depth range; they are skipped with a warning. Everything is written into a
//! hidden folder beside `SCENE` and renamed at the end, so `SCENE` is either complete or absent.

use crate::ColmapError;
use crate::config::{CONFIG_FILE, DepthNum, ImportConfig, RangePoints};
use crate::model::{ModelFiles, SparseModel, quaternion_to_rotation, read_model};
use awmvs_core::view_selection::select_sources;
use awmvs_core::{Camera, DMat3, DVec2, DVec3, DepthRange};
use awmvs_io::layout::{mvsnet_cam_path, mvsnet_image_path, mvsnet_pair_path};
use awmvs_io::{DepthLine, IoError, MvsCam, PairEntry, PairList, write_atomic, write_cam};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// File name of the view ↔ COLMAP image map. After a `#` comment line, one line per view:
/// `VIEW_ID COLMAP_IMAGE_ID NAME`, space-separated, where NAME is the rest of the line (it may
/// contain spaces) and VIEW_ID is the `%08d` of `images/` and `cams/`.
pub const NAMES_FILE: &str = "image_names.txt";

/// One imported view.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportedView {
    /// The new id (index in name order, after skipping).
    pub id: usize,
    pub colmap_id: u32,
    pub name: String,
    /// The image file read.
    pub source: PathBuf,
    /// Extension written (`jpg` or `png`).
    pub ext: &'static str,
    /// `(width, height)` of the image file (equal to its COLMAP camera's).
    pub image_size: (usize, usize),
    /// Our convention: pixel centres at integers.
    pub camera: Camera,
    pub depth: DepthLine,
    /// Distinct 3-D points the image observes (in front of it).
    pub num_points: usize,
}

/// Everything to write, computed before any file is touched.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportPlan {
    pub views: Vec<ImportedView>,
    pub pairs: PairList,
    /// `(COLMAP id, name, why)` of images left out.
    pub skipped: Vec<(u32, String, String)>,
}

/// The intrinsics in our convention: COLMAP puts the top-left pixel's centre at (0.5, 0.5),
/// we put it at (0, 0), so the principal point moves by −½ px in both axes.
fn intrinsics(
    model_files: &ModelFiles,
    model: &SparseModel,
    camera_id: u32,
) -> Result<DMat3, ColmapError> {
    let Some(cam) = model.cameras.get(&camera_id) else {
        return Err(ColmapError::Model {
            path: model_files.images.clone(),
            message: format!(
                "an image uses camera {camera_id}, which {} does not list",
                model_files.cameras.display()
            ),
        });
    };
    let Some(p) = cam.pinhole() else {
        return Err(ColmapError::DistortedCamera {
            path: model_files.cameras.clone(),
            camera_id,
            model: cam.model.name().to_string(),
            params: cam.params.clone(),
        });
    };
    Ok(awmvs_core::camera::mat3_from_rows([
        [p.fx, 0.0, p.cx - 0.5],
        [0.0, p.fy, p.cy - 0.5],
        [0.0, 0.0, 1.0],
    ]))
}

/// The range of sorted depths: the percentile bounds, trimmed of isolated outliers, widened by
/// the margin (see [`ImportConfig`]).
pub fn depth_range_of(sorted_z: &[f64], cfg: &ImportConfig) -> Option<(f64, f64)> {
    let n = sorted_z.len();
    if n == 0 {
        return None;
    }
    let z = sorted_z;
    let index = |pct: f64| ((n as f64 * pct / 100.0) as usize).min(n - 1);
    let (mut lo, mut hi) = (
        index(cfg.depth_percentiles_pct[0]),
        index(cfg.depth_percentiles_pct[1]),
    );
    let gap = cfg.depth_outlier_gap;
    if gap > 0.0 {
        let c0 = index(cfg.depth_outlier_core_pct[0]).clamp(lo, hi);
        let c1 = index(cfg.depth_outlier_core_pct[1]).clamp(c0, hi);
        let limit = gap * (z[c1] - z[c0]);
        let mut h = c1;
        while h < hi && z[h + 1] - z[h] <= limit {
            h += 1;
        }
        let mut l = c0;
        while l > lo && z[l] - z[l - 1] <= limit {
            l -= 1;
        }
        (lo, hi) = (l, h);
    }
    let (lo, hi) = (z[lo], z[hi]);
    let span = hi - lo;
    Some((
        (lo - cfg.depth_margin * span).max(0.5 * lo),
        hi + cfg.depth_margin * span,
    ))
}

/// The sorted z-depths that bound the range of a view with `camera` and an image of `size`
/// (width, height) pixels under `which` (see [`RangePoints`]): of `positions[i]` for `i` in
/// `visible` (the points it observes, all in front of it), or of every position in front of it
/// whose projection lies inside the image (pixel centres at integers, so the image spans
/// −½ .. size − ½).
pub fn range_depths(
    camera: &Camera,
    size: (u64, u64),
    visible: &[u32],
    positions: &[DVec3],
    which: RangePoints,
) -> Vec<f64> {
    let mut z: Vec<f64> = match which {
        RangePoints::Observed => visible
            .iter()
            .map(|&i| camera.cam_from_world(positions[i as usize]).z)
            .collect(),
        RangePoints::Frustum => {
            let (w, h) = (size.0 as f64 - 0.5, size.1 as f64 - 0.5);
            positions
                .iter()
                .filter_map(|&p| camera.project(p))
                .filter(|(px, _)| (-0.5..=w).contains(&px.x) && (-0.5..=h).contains(&px.y))
                .map(|(_, z)| z)
                .collect()
        }
    };
    z.sort_by(f64::total_cmp);
    z
}

/// colmap2mvsnet's inverse-depth plane count (see [`DepthNum::Auto`]), rounded up and capped.
pub fn auto_depth_num(camera: &Camera, range: DepthRange, cap: usize) -> usize {
    let k = camera.k_rows();
    let (cx, cy) = (k[0][2], k[1][2]);
    let (dmin, dmax) = (range.min(), range.max());
    let p1 = camera.back_project_camera(DVec2::new(cx, cy), dmin);
    let p2 = camera.back_project_camera(DVec2::new(cx + 1.0, cy), dmin);
    let step = (p2 - p1).length();
    let n = (1.0 / dmin - 1.0 / dmax) / (1.0 / dmin - 1.0 / (dmin + step));
    if n.is_finite() {
        (n.ceil() as usize).clamp(2, cap.max(2))
    } else {
        cap.max(2)
    }
}

fn output_ext(path: &Path) -> Result<&'static str, ColmapError> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "jpg" | "jpeg" => Ok("jpg"),
        "png" => Ok("png"),
        _ => Err(ColmapError::UnsupportedImage {
            path: path.to_path_buf(),
            ext: if ext.is_empty() {
                "(none)".into()
            } else {
                format!(".{ext}")
            },
        }),
    }
}

/// Computes the scene from a model: cameras, depth lines, pairs, and checks the image files
/// (present, a copyable type, the size of their camera).
pub fn plan_import(
    model: &SparseModel,
    model_files: &ModelFiles,
    images_dir: &Path,
    cfg: &ImportConfig,
) -> Result<ImportPlan, ColmapError> {
    cfg.validate()?;
    let mut by_name: BTreeMap<&str, u32> = BTreeMap::new();
    for (id, image) in &model.images {
        if let Some(other) = by_name.insert(image.name.as_str(), *id) {
            return Err(ColmapError::Model {
                path: model_files.images.clone(),
                message: format!(
                    "images {other} and {id} have the same name '{}'",
                    image.name
                ),
            });
        }
    }
    // Dense point indices for view selection.
    let mut point_ids: Vec<u64> = model.points.keys().copied().collect();
    point_ids.sort_unstable();
    let index: HashMap<u64, u32> = point_ids
        .iter()
        .enumerate()
        .map(|(i, &id)| (id, i as u32))
        .collect();
    let positions: Vec<DVec3> = point_ids
        .iter()
        .map(|id| model.points[id].position())
        .collect();

    struct Kept {
        colmap_id: u32,
        camera: Camera,
        range: DepthRange,
        visible: Vec<u32>,
    }
    let mut kept: Vec<Kept> = Vec::new();
    let mut skipped = Vec::new();
    let (mut dangling, mut behind) = (0usize, 0usize);
    for (&name, &colmap_id) in &by_name {
        let image = &model.images[&colmap_id];
        let k = intrinsics(model_files, model, image.camera_id)?;
        let bad_camera = |source| ColmapError::BadCamera {
            path: model_files.images.clone(),
            image_id: colmap_id,
            name: name.to_string(),
            source,
        };
        let r = quaternion_to_rotation(image.qvec).ok_or_else(|| ColmapError::Model {
            path: model_files.images.clone(),
            message: format!(
                "image {colmap_id} ('{name}'): qvec {:?} is not a rotation: expected a non-zero quaternion",
                image.qvec
            ),
        })?;
        // Camera::new checks that R is a proper rotation and K invertible.
        let camera = Camera::new(k, r, DVec3::from_array(image.tvec)).map_err(bad_camera)?;
        let mut visible: Vec<u32> = image
            .point3d_ids
            .iter()
            .filter_map(|id| {
                let i = index.get(id).copied();
                dangling += usize::from(i.is_none());
                i
            })
            .collect();
        visible.sort_unstable();
        visible.dedup();
        visible.retain(|&i| {
            let front = camera.cam_from_world(positions[i as usize]).z > 0.0;
            behind += usize::from(!front);
            front
        });
        // Observed points in front of the view are also inside its image (a model whose
        // keypoints lie outside is broken, and the observed rule would still use them).
        let size = model
            .cameras
            .get(&image.camera_id)
            .map_or((0, 0), |c| (c.width, c.height));
        let which = if visible.is_empty() {
            // No observation: the view is not reconstructed, whatever lies in its frustum.
            RangePoints::Observed
        } else {
            cfg.depth_range_points
        };
        let z = range_depths(&camera, size, &visible, &positions, which);
        let range = depth_range_of(&z, cfg).map(|(lo, hi)| DepthRange::new(lo, hi));
        match range {
            Some(Ok(range)) => kept.push(Kept {
                colmap_id,
                camera,
                range,
                visible,
            }),
            other => {
                let why = match other {
                    None => "it observes no 3-D point in front of it".to_string(),
                    _ => format!(
                        "its {} 3-D point{} give an empty depth range",
                        z.len(),
                        if z.len() == 1 { "" } else { "s" }
                    ),
                };
                tracing::warn!("skipping COLMAP image {colmap_id} ('{name}'): {why}");
                skipped.push((colmap_id, name.to_string(), why));
            }
        }
    }
    if dangling > 0 {
        tracing::warn!(
            "{}: {dangling} observations name 3-D points that {} does not list; ignored",
            model_files.images.display(),
            model_files.points3d.display()
        );
    }
    if behind > 0 {
        tracing::warn!("{behind} observations of 3-D points behind their camera; ignored");
    }
    if kept.is_empty() {
        return Err(ColmapError::NothingToImport {
            path: model_files.images.clone(),
            message: format!(
                "none of the {} images observes a 3-D point in front of it: nothing to import",
                model.images.len()
            ),
        });
    }

    let mut views = Vec::with_capacity(kept.len());
    for (id, v) in kept.iter().enumerate() {
        let image = &model.images[&v.colmap_id];
        let source = images_dir.join(&image.name);
        if !source.is_file() {
            return Err(ColmapError::MissingImage {
                path: source,
                image_id: v.colmap_id,
                name: image.name.clone(),
            });
        }
        let ext = output_ext(&source)?;
        let (w, h) = awmvs_io::image_dims(&source)?;
        let cam = &model.cameras[&image.camera_id];
        if (w as u64, h as u64) != (cam.width, cam.height) {
            return Err(ColmapError::ImageSize {
                path: source,
                camera_id: image.camera_id,
                width: cam.width,
                height: cam.height,
                actual_w: w,
                actual_h: h,
            });
        }
        let num = match cfg.depth_num {
            DepthNum::Fixed(n) => n,
            DepthNum::Auto => auto_depth_num(&v.camera, v.range, cfg.max_auto_depth_num),
        };
        let (min, max) = (v.range.min(), v.range.max());
        views.push(ImportedView {
            id,
            colmap_id: v.colmap_id,
            name: image.name.clone(),
            source,
            ext,
            image_size: (w, h),
            camera: v.camera,
            depth: DepthLine::Full {
                min,
                interval: (max - min) / (num - 1) as f64 / cfg.interval_scale,
                num,
                max,
            },
            num_points: v.visible.len(),
        });
    }

    let centers: Vec<DVec3> = kept.iter().map(|v| v.camera.center()).collect();
    let visible: Vec<Vec<u32>> = kept.iter().map(|v| v.visible.clone()).collect();
    let sources = select_sources(&centers, &visible, &positions, &cfg.view_selection);
    for (v, s) in views.iter().zip(&sources) {
        if s.is_empty() {
            tracing::warn!(
                "view {} ('{}') shares no 3-D point with another view: it has no source views",
                v.id,
                v.name
            );
        }
    }
    let pairs = PairList {
        entries: sources
            .into_iter()
            .enumerate()
            .map(|(ref_id, sources)| PairEntry { ref_id, sources })
            .collect(),
    };
    Ok(ImportPlan {
        views,
        pairs,
        skipped,
    })
}

/// The text of [`NAMES_FILE`].
pub fn format_names(views: &[ImportedView]) -> String {
    let mut s = String::from(
        "# VIEW_ID COLMAP_IMAGE_ID NAME (awmvs import-colmap; NAME is the rest of the line)\n",
    );
    for v in views {
        s.push_str(&format!("{} {} {}\n", v.id, v.colmap_id, v.name));
    }
    s
}

/// What [`import_colmap`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    pub model_files: ModelFiles,
    pub plan: ImportPlan,
    pub out: PathBuf,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> ColmapError + '_ {
    move |e| ColmapError::Io(IoError::io(path, e))
}

fn is_nonempty_dir_or_file(path: &Path) -> bool {
    match std::fs::read_dir(path) {
        Ok(mut entries) => entries.next().is_some(),
        Err(_) => path.exists(),
    }
}

/// A hidden sibling of `out`: `.NAME.TAG-PID`.
fn sibling(out: &Path, tag: &str) -> Result<PathBuf, ColmapError> {
    let name = out.file_name().ok_or_else(|| ColmapError::InvalidConfig {
        field: "out",
        why: format!("{}: expected a folder path ending in a name", out.display()),
    })?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut n = std::ffi::OsString::from(".");
    n.push(name);
    n.push(format!(".{tag}-{}", std::process::id()));
    Ok(parent.join(n))
}

fn write_files(plan: &ImportPlan, dir: &Path, config_text: &str) -> Result<(), ColmapError> {
    for v in &plan.views {
        let dst = mvsnet_image_path(dir, v.id, v.ext);
        if let Some(parent) = dst.parent() {
            std::fs::create_dir_all(parent).map_err(io(parent))?;
        }
        std::fs::copy(&v.source, &dst).map_err(io(&v.source))?;
        std::fs::File::open(&dst)
            .and_then(|f| f.sync_all())
            .map_err(io(&dst))?;
        write_cam(
            &mvsnet_cam_path(dir, v.id),
            &MvsCam {
                camera: v.camera,
                depth: v.depth,
            },
        )?;
    }
    awmvs_io::write_pair(&mvsnet_pair_path(dir), &plan.pairs)?;
    let names = format_names(&plan.views);
    write_atomic(&dir.join(NAMES_FILE), |w| w.write_all(names.as_bytes()))?;
    write_atomic(&dir.join(CONFIG_FILE), |w| {
        w.write_all(config_text.as_bytes())
    })?;
    Ok(())
}

/// Writes `plan` as the scene folder `out`, atomically: into a hidden sibling first, renamed at
/// the end. An existing non-empty `out` is replaced only with `overwrite`.
pub fn write_scene(
    plan: &ImportPlan,
    out: &Path,
    config_text: &str,
    overwrite: bool,
) -> Result<(), ColmapError> {
    if !overwrite && is_nonempty_dir_or_file(out) {
        return Err(ColmapError::OutputExists {
            path: out.to_path_buf(),
        });
    }
    let tmp = sibling(out, "import")?;
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    if let Err(e) = write_files(plan, &tmp, config_text) {
        // Best effort: the partial folder is garbage; the original error matters more.
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let old = if out.exists() {
        if is_nonempty_dir_or_file(out) {
            let old = sibling(out, "replaced")?;
            std::fs::rename(out, &old).map_err(io(out))?;
            Some(old)
        } else {
            std::fs::remove_dir(out).map_err(io(out))?;
            None
        }
    } else {
        None
    };
    std::fs::rename(&tmp, out).map_err(io(out))?;
    if let Some(old) = old {
        std::fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Reads the model in `sparse_dir`, checks the images in `images_dir` and writes the scene
/// `out` (see the module docs), with `out/import.toml` holding `cfg`.
pub fn import_colmap(
    sparse_dir: &Path,
    images_dir: &Path,
    out: &Path,
    cfg: &ImportConfig,
    overwrite: bool,
) -> Result<ImportSummary, ColmapError> {
    cfg.validate()?;
    if !overwrite && is_nonempty_dir_or_file(out) {
        return Err(ColmapError::OutputExists {
            path: out.to_path_buf(),
        });
    }
    if !images_dir.is_dir() {
        return Err(ColmapError::Io(IoError::invalid(
            images_dir,
            "expected the folder of (undistorted) images, found no folder",
        )));
    }
    let (model, model_files) = read_model(sparse_dir, cfg.format)?;
    let plan = plan_import(&model, &model_files, images_dir, cfg)?;
    let one_line = |p: &Path| p.display().to_string().replace(['\n', '\r'], " ");
    let config_text = format!(
        "# awmvs import-colmap: the effective config.\n# model: {} ({})\n# images: {}\n{}",
        one_line(sparse_dir),
        if model_files.binary { "bin" } else { "txt" },
        one_line(images_dir),
        cfg.to_toml()?
    );
    write_scene(&plan, out, &config_text, overwrite)?;
    Ok(ImportSummary {
        model_files,
        plan,
        out: out.to_path_buf(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_range_follows_colmap2mvsnet_indexing_and_margin() {
        let z: Vec<f64> = (1..=200).map(f64::from).collect();
        let cfg = ImportConfig::colmap2mvsnet();
        // n = 200: indices ⌊2⌋ and ⌊198⌋ → depths 3 and 199.
        assert_eq!(depth_range_of(&z, &cfg), Some((3.0, 199.0)));
        let cfg = ImportConfig {
            depth_margin: 0.05,
            ..ImportConfig::colmap2mvsnet()
        };
        let z: Vec<f64> = (100..300).map(f64::from).collect();
        let (lo, hi) = depth_range_of(&z, &cfg).unwrap();
        // Percentiles 102 and 298, widened by 5% of 196 each side.
        assert!((lo - (102.0 - 0.05 * 196.0)).abs() < 1e-12, "{lo}");
        assert!((hi - (298.0 + 0.05 * 196.0)).abs() < 1e-12, "{hi}");
        // The minimum never falls below half the percentile minimum.
        let (lo, _) = depth_range_of(&[1.0, 100.0], &cfg).unwrap();
        assert_eq!(lo, 0.5);
        assert_eq!(depth_range_of(&[], &cfg), None);
        assert_eq!(depth_range_of(&[2.0], &cfg), Some((2.0, 2.0)));
    }

    #[test]
    fn isolated_depths_are_trimmed_from_the_core_outwards() {
        let cfg = ImportConfig {
            depth_margin: 0.0,
            ..ImportConfig::default()
        };
        // 100 depths 10.0, 10.1, .., 19.9: core (5%..95%) = [10.5, 19.5], width 9, limit 4.5.
        let mut z: Vec<f64> = (0..100).map(|i| 10.0 + 0.1 * f64::from(i)).collect();
        assert_eq!(depth_range_of(&z, &cfg), Some((10.0, 19.9)));
        // Core now [10.4, 19.8] (limit 4.7). A sparse tail with gaps of 4 stays; a pair of
        // outliers behind a gap of 30 goes, even
        // though they are close to each other; so does a lone point at 1.0 (gap 9).
        z.extend([23.9, 27.9, 57.9, 58.0]);
        z.insert(0, 1.0);
        assert_eq!(depth_range_of(&z, &cfg), Some((10.0, 27.9)));
        let all = ImportConfig {
            depth_outlier_gap: 0.0,
            ..cfg.clone()
        };
        assert_eq!(depth_range_of(&z, &all), Some((1.0, 58.0)));
        // Equal depths: a zero-width core keeps exactly them.
        assert_eq!(depth_range_of(&[5.0; 10], &cfg), Some((5.0, 5.0)));
    }

    #[test]
    fn auto_depth_num_matches_the_formula() {
        let k = awmvs_core::camera::mat3_from_rows([
            [500.0, 0.0, 320.0],
            [0.0, 500.0, 240.0],
            [0.0, 0.0, 1.0],
        ]);
        let cam = Camera::new(k, DMat3::IDENTITY, DVec3::ZERO).unwrap();
        let range = DepthRange::new(2.0, 10.0).unwrap();
        // ‖P2 − P1‖ = dmin / fx = 0.004.
        let n: f64 = (0.5 - 0.1) / (0.5 - 1.0 / 2.004);
        assert_eq!(auto_depth_num(&cam, range, 100_000), n.ceil() as usize);
        assert_eq!(n.ceil() as usize, 401);
        assert_eq!(auto_depth_num(&cam, range, 64), 64);
    }
}
