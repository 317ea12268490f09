//! Writing scenes in the MVSNet layout with awmvs-io (every file is written atomically).

use crate::config::SynthConfig;
use crate::{SynthError, SynthScene, generate_with, load_photos, scene_seed};
use awmvs_io::layout::{mvsnet_cam_path, mvsnet_depth_path, mvsnet_image_path, mvsnet_pair_path};
use awmvs_io::{
    DepthLine, MvsCam, PairEntry, PairList, PlyFormat, PointCloud, write_atomic, write_cam,
    write_pfm, write_ply, write_png_rgb8,
};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// File name of the effective config saved beside the outputs.
pub const CONFIG_FILE: &str = "synth.toml";
/// File name of the GT point cloud.
pub const GT_POINTS_FILE: &str = "gt_points.ply";
/// File name of the scene list of a training set.
pub const SCENE_LIST_FILE: &str = "scenes.txt";

/// The cam.txt depth line of a range: `DEPTH_MIN DEPTH_INTERVAL DEPTH_NUM DEPTH_MAX` with
/// `interval = (max − min) / (num − 1)`.
pub fn depth_line(min: f64, max: f64, num: usize) -> DepthLine {
    DepthLine::Full {
        min,
        interval: (max - min) / (num.max(2) - 1) as f64,
        num,
        max,
    }
}

/// Writes `scene` under `root`: `images/%08d.png`, `cams/%08d_cam.txt`, `depths/%08d.pfm`,
/// `pair.txt`, `gt_points.ply` (binary, with colours) and last `synth.toml` (`cfg`), so that a
/// config file marks a complete scene.
pub fn write_scene(scene: &SynthScene, root: &Path, cfg: &SynthConfig) -> Result<(), SynthError> {
    cfg.validate()?;
    let n = scene.cameras.len();
    if scene.images.len() != n
        || scene.depths.len() != n
        || scene.depth_ranges.len() != n
        || scene.pairs.len() != n
    {
        return Err(SynthError::InconsistentScene(format!(
            "{n} cameras but {} images, {} depth maps, {} depth ranges, {} pair entries",
            scene.images.len(),
            scene.depths.len(),
            scene.depth_ranges.len(),
            scene.pairs.len()
        )));
    }
    (0..n)
        .into_par_iter()
        .try_for_each(|i| -> Result<(), SynthError> {
            write_png_rgb8(&mvsnet_image_path(root, i, "png"), &scene.images[i])?;
            let r = scene.depth_ranges[i];
            let cam = MvsCam {
                camera: scene.cameras[i],
                depth: depth_line(r.min(), r.max(), cfg.depth_num),
            };
            write_cam(&mvsnet_cam_path(root, i), &cam)?;
            write_pfm(&mvsnet_depth_path(root, i), &scene.depths[i])?;
            Ok(())
        })?;
    let pairs = PairList {
        entries: scene
            .pairs
            .iter()
            .enumerate()
            .map(|(ref_id, sources)| PairEntry {
                ref_id,
                sources: sources.clone(),
            })
            .collect(),
    };
    awmvs_io::write_pair(&mvsnet_pair_path(root), &pairs)?;
    let cloud = PointCloud {
        positions: scene.gt_points.clone(),
        colors: Some(scene.gt_colors.clone()),
        normals: None,
        scalars: Vec::new(),
    };
    write_ply(
        &root.join(GT_POINTS_FILE),
        &cloud,
        PlyFormat::BinaryLittleEndian,
    )?;
    write_text(&root.join(CONFIG_FILE), &cfg.to_toml()?)?;
    Ok(())
}

fn write_text(path: &Path, text: &str) -> Result<(), SynthError> {
    write_atomic(path, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}

/// Directory name of scene `k` of a training set.
pub fn scene_dir_name(k: usize) -> String {
    format!("scene_{k:04}")
}

/// The config of scene `k` of a training set: `cfg` with the seed [`scene_seed`]`(cfg.seed, k)`.
pub fn training_scene_config(cfg: &SynthConfig, k: usize) -> SynthConfig {
    SynthConfig {
        seed: scene_seed(cfg.seed, k),
        ..cfg.clone()
    }
}

/// Writes `num_scenes` scenes to `root/scene_{k:04}/`, each with its own derived seed (so a
/// different arrangement of primitives, textures, light and cameras), then `root/scenes.txt`
/// (one directory name per line) and `root/synth.toml` (the base config). `progress` is called
/// with the number of scenes finished after each one.
pub fn write_training_set(
    cfg: &SynthConfig,
    num_scenes: usize,
    root: &Path,
    progress: &dyn Fn(usize),
) -> Result<(), SynthError> {
    cfg.validate()?;
    // Read once: the scenes differ only in their seeds.
    let photos = load_photos(cfg)?;
    let mut names = String::new();
    for k in 0..num_scenes {
        let scene_cfg = training_scene_config(cfg, k);
        let scene = generate_with(&scene_cfg, &photos)?;
        let name = scene_dir_name(k);
        let dir: PathBuf = root.join(&name);
        write_scene(&scene, &dir, &scene_cfg)?;
        names.push_str(&name);
        names.push('\n');
        progress(k + 1);
    }
    write_text(&root.join(SCENE_LIST_FILE), &names)?;
    write_text(&root.join(CONFIG_FILE), &cfg.to_toml()?)?;
    Ok(())
}
