//! [`PredictionFolder`]: the one owner of the prediction folder's layout, which `predict`
//! writes and `fuse`, `eval`, `viz` and `ablate` read (the role of COLMAP's `mvs::Workspace`).
//!
//! ```text
//! OUT/depth/%08d.pfm            z-depth per view (0 = none); the views are the ids found here
//! OUT/confidence/%08d.pfm       confidence of each depth, same size
//! OUT/cams/%08d_cam.txt         MVSNet cam.txt at the depth map's resolution
//! OUT/images/%08d.{png,jpg}     the image at that resolution
//! OUT/previews/{depth,confidence}_%08d.png
//! OUT/pair.txt, OUT/predict.toml
//! OUT/points.ply, OUT/masks/%08d_{photo,geo,final}.png, OUT/fusion.toml   (fusion's outputs)
//! ```

use crate::IoError;
use std::path::{Path, PathBuf};

/// A prediction folder at `root` (nothing is read or created by constructing one).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PredictionFolder {
    root: PathBuf,
}

impl PredictionFolder {
    /// The sub-folders holding per-view files.
    pub const VIEW_DIRS: [&'static str; 5] = ["depth", "confidence", "cams", "images", "previews"];

    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `depth/%08d.pfm`.
    pub fn depth(&self, id: usize) -> PathBuf {
        self.root.join("depth").join(format!("{id:08}.pfm"))
    }

    /// `confidence/%08d.pfm`.
    pub fn confidence(&self, id: usize) -> PathBuf {
        self.root.join("confidence").join(format!("{id:08}.pfm"))
    }

    /// `cams/%08d_cam.txt`: the camera at the depth map's resolution.
    pub fn cam(&self, id: usize) -> PathBuf {
        self.root.join("cams").join(format!("{id:08}_cam.txt"))
    }

    /// `images/%08d.png`: the image at the depth map's resolution, as `predict` writes it.
    pub fn image(&self, id: usize) -> PathBuf {
        self.root.join("images").join(format!("{id:08}.png"))
    }

    /// The image files a reader accepts, in order of preference (`.png`, then `.jpg`).
    pub fn image_candidates(&self, id: usize) -> [PathBuf; 2] {
        let dir = self.root.join("images");
        [
            dir.join(format!("{id:08}.png")),
            dir.join(format!("{id:08}.jpg")),
        ]
    }

    /// `previews/depth_%08d.png`.
    pub fn depth_preview(&self, id: usize) -> PathBuf {
        self.root
            .join("previews")
            .join(format!("depth_{id:08}.png"))
    }

    /// `previews/confidence_%08d.png`.
    pub fn confidence_preview(&self, id: usize) -> PathBuf {
        self.root
            .join("previews")
            .join(format!("confidence_{id:08}.png"))
    }

    /// Every file `predict` writes for view `id`, the depth map last (it is written last, so a
    /// view with a depth map is complete).
    pub fn view_files(&self, id: usize) -> [PathBuf; 6] {
        [
            self.confidence(id),
            self.cam(id),
            self.image(id),
            self.depth_preview(id),
            self.confidence_preview(id),
            self.depth(id),
        ]
    }

    /// `pair.txt`.
    pub fn pair(&self) -> PathBuf {
        self.root.join("pair.txt")
    }

    /// `predict.toml`: the config the views were predicted with.
    pub fn predict_config(&self) -> PathBuf {
        self.root.join("predict.toml")
    }

    /// `points.ply`: the fused cloud.
    pub fn points(&self) -> PathBuf {
        self.root.join("points.ply")
    }

    /// `masks/%08d_{kind}.png`, `kind` one of `photo`, `geo`, `final`.
    pub fn mask(&self, id: usize, kind: &str) -> PathBuf {
        self.root.join("masks").join(format!("{id:08}_{kind}.png"))
    }

    /// `fusion.toml`: the fusion's effective config.
    pub fn fusion_config(&self) -> PathBuf {
        self.root.join("fusion.toml")
    }

    /// The view ids with a depth map, sorted (an error when `depth/` is missing).
    pub fn ids(&self) -> Result<Vec<usize>, IoError> {
        let dir = self.root.join("depth");
        let mut ids: Vec<usize> = crate::numbered_files(&dir, ".pfm")?
            .into_iter()
            .filter_map(|(id, _)| id)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        Ok(ids)
    }

    /// Removes the temp files a killed writer left in the folder and its per-view sub-folders;
    /// returns how many.
    pub fn remove_stale_temps(&self) -> Result<usize, IoError> {
        let mut n = crate::remove_stale_temps(&self.root)?;
        for d in Self::VIEW_DIRS {
            n += crate::remove_stale_temps(&self.root.join(d))?;
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_follow_the_layout_and_ids_come_from_depth_maps() {
        let dir = tempfile::tempdir().unwrap();
        let f = PredictionFolder::new(dir.path());
        let rel = |p: PathBuf| p.strip_prefix(dir.path()).unwrap().display().to_string();
        assert_eq!(rel(f.depth(3)), "depth/00000003.pfm");
        assert_eq!(rel(f.cam(3)), "cams/00000003_cam.txt");
        assert_eq!(
            rel(f.confidence_preview(12)),
            "previews/confidence_00000012.png"
        );
        assert_eq!(rel(f.mask(1, "geo")), "masks/00000001_geo.png");
        let [.., last] = f.view_files(7);
        assert_eq!(rel(last), "depth/00000007.pfm");
        assert!(f.ids().is_err());
        for id in [4, 1, 10] {
            std::fs::create_dir_all(dir.path().join("depth")).unwrap();
            std::fs::write(f.depth(id), b"x").unwrap();
        }
        std::fs::write(dir.path().join("depth/notes.txt"), b"x").unwrap();
        std::fs::write(dir.path().join("depth/.00000002.pfm.1.0.tmp"), b"x").unwrap();
        assert_eq!(f.ids().unwrap(), vec![1, 4, 10]);
        assert_eq!(f.remove_stale_temps().unwrap(), 1);
    }
}
