//! The folder `awmvs fuse OUT` reads (what `awmvs predict` writes) and the files it writes,
//! through [`PredictionFolder`], which owns the layout.

use crate::FusionError;
use crate::config::{FusionConfig, PlyEncoding};
use crate::fuse::{FusionResult, FusionView, MASK_FINAL, MASK_GEO, MASK_PHOTO};
use awmvs_core::Grid;
use awmvs_io::{
    CamFormat, DepthLine, PlyFormat, PredictionFolder, read_cam, read_depth_pfm, read_pair,
    read_rgb8, write_atomic, write_ply, write_png_gray8,
};
use rayon::prelude::*;
use std::path::Path;

/// The views of a folder, read and checked, and notes about optional files that are absent.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedViews {
    /// Views in increasing id order.
    pub views: Vec<FusionView>,
    pub notes: Vec<String>,
}

/// Ids of the folder's depth maps, sorted; a missing `depth/` is an error saying what it is.
fn list_depth_ids(folder: &PredictionFolder) -> Result<Vec<usize>, FusionError> {
    let dir = folder.root().join("depth");
    if !dir.is_dir() {
        return Err(FusionError::Missing {
            path: dir,
            what: "the depth maps folder (depth/%08d.pfm, written by `awmvs predict`)".into(),
        });
    }
    Ok(folder.ids()?)
}

fn load_view(
    out: &PredictionFolder,
    id: usize,
    sources: Vec<usize>,
) -> Result<FusionView, FusionError> {
    let dpath = out.depth(id);
    let depth = read_depth_pfm(&dpath)?;
    let (w, h) = depth.dims();
    let cpath = out.cam(id);
    if !cpath.is_file() {
        return Err(FusionError::Missing {
            path: cpath,
            what: format!(
                "the camera of view {id} (every depth map needs its cam.txt, at the depth map's resolution)"
            ),
        });
    }
    let cam = read_cam(&cpath, CamFormat::Mvsnet)?;
    let camera = cam.camera;
    let depth_interval = depth_interval(&cam.depth);
    let depth_planes = match cam.depth {
        DepthLine::Full { num, .. } if num >= 2 => Some(num),
        _ => None,
    };
    let qpath = out.confidence(id);
    let confidence = if qpath.is_file() {
        let conf = read_depth_pfm(&qpath)?;
        if conf.dims() != (w, h) {
            return Err(FusionError::SizeMismatch {
                id,
                what: "the confidence map",
                found_w: conf.width(),
                found_h: conf.height(),
                w,
                h,
                path: Some(qpath),
            });
        }
        Some(conf)
    } else {
        None
    };
    let image = match out.image_candidates(id).into_iter().find(|p| p.is_file()) {
        Some(p) => Some(read_rgb8(&p)?),
        None => None,
    };
    Ok(FusionView {
        id,
        camera,
        depth,
        confidence,
        image,
        sources,
        depth_interval,
        depth_planes,
    })
}

/// The hypothesis spacing of a cam.txt depth line (what `awmvs predict` writes: the mean
/// spacing of the planes swept, `(max − min) / (num − 1)`); `None` when the line does not
/// give one or it is not a positive number.
pub fn depth_interval(line: &DepthLine) -> Option<f64> {
    let iv = match *line {
        DepthLine::MinInterval { interval, .. } => interval,
        DepthLine::Full {
            min,
            interval,
            num,
            max,
        } => {
            if num >= 2 && max > min {
                (max - min) / (num - 1) as f64
            } else {
                interval
            }
        }
        DepthLine::MinMax { .. } => return None,
    };
    (iv.is_finite() && iv > 0.0).then_some(iv)
}

/// Reads every view of `out` (see the crate docs for the layout): the views are the ids of
/// `depth/*.pfm`; each needs its `cams/` file; `confidence/` and `images/` are optional;
/// `pair.txt` gives the sources. Views load in parallel.
pub fn load_views(out: &Path) -> Result<LoadedViews, FusionError> {
    let folder = PredictionFolder::new(out);
    let ids = list_depth_ids(&folder)?;
    if ids.len() < 2 {
        return Err(FusionError::TooFewViews {
            found: ids.len(),
            dir: Some(out.join("depth")),
        });
    }
    let ppath = folder.pair();
    if !ppath.is_file() {
        return Err(FusionError::Missing {
            path: ppath,
            what: "pair.txt (the source views of every reference view)".into(),
        });
    }
    let pairs = read_pair(&ppath)?;
    let views = ids
        .par_iter()
        .map(|&id| {
            let sources = pairs
                .get(id)
                .map(|e| e.sources.iter().map(|&(s, _)| s).collect())
                .unwrap_or_default();
            load_view(&folder, id, sources)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut notes = Vec::new();
    let no_pair: Vec<String> = ids
        .iter()
        .filter(|&&id| pairs.get(id).is_none())
        .map(|id| id.to_string())
        .collect();
    if !no_pair.is_empty() {
        notes.push(format!(
            "view(s) {} have no entry in {}: they serve only as sources",
            no_pair.join(", "),
            ppath.display()
        ));
    }
    let unpredicted = pairs
        .entries
        .iter()
        .filter(|e| ids.binary_search(&e.ref_id).is_err())
        .count();
    if unpredicted > 0 {
        notes.push(format!(
            "{unpredicted} of the {} views in pair.txt have no depth map in {}: only the {} that do are fused",
            pairs.entries.len(),
            out.join("depth").display(),
            ids.len()
        ));
    }
    if views.iter().all(|v| v.confidence.is_none()) {
        notes.push(format!(
            "no confidence maps in {}: the photometric filter is skipped",
            out.join("confidence").display()
        ));
    }
    if views.iter().all(|v| v.image.is_none()) {
        notes.push(format!(
            "no images in {}: points are written without colour",
            out.join("images").display()
        ));
    }
    Ok(LoadedViews { views, notes })
}

fn mask_image(mask: &Grid<u8>, bit: u8) -> Grid<u8> {
    mask.map(|&m| if m & bit != 0 { 255 } else { 0 })
}

/// Writes `points.ply`, the masks (if `cfg.write_masks`) and `fusion.toml` under `out`,
/// each atomically; the config goes last, so its presence marks a complete run.
pub fn write_outputs(
    out: &Path,
    result: &FusionResult,
    cfg: &FusionConfig,
) -> Result<(), FusionError> {
    let format = match cfg.ply_encoding {
        PlyEncoding::Binary => PlyFormat::BinaryLittleEndian,
        PlyEncoding::Ascii => PlyFormat::Ascii,
    };
    let folder = PredictionFolder::new(out);
    write_ply(&folder.points(), &result.cloud, format)?;
    if cfg.write_masks {
        result.views.par_iter().zip(&result.masks).try_for_each(
            |(v, m)| -> Result<(), FusionError> {
                for (kind, bit) in [
                    ("photo", MASK_PHOTO),
                    ("geo", MASK_GEO),
                    ("final", MASK_FINAL),
                ] {
                    write_png_gray8(&folder.mask(v.id, kind), &mask_image(m, bit))?;
                }
                Ok(())
            },
        )?;
    }
    let text = cfg.to_toml()?;
    let cpath = folder.fusion_config();
    write_atomic(&cpath, |w| w.write_all(text.as_bytes()))?;
    Ok(())
}
