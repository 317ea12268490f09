//! Which folders a recording shows: a result folder itself, or the result sub-folders of a
//! demo folder (`network/`, `plane_sweep/`, then the others by name; the demo's `scene/`, its
//! ground truth, has no results and is skipped). Only file names are read here.

use crate::VizError;
use awmvs_io::PredictionFolder;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Result sub-folders of a demo folder, logged in this order (others follow alphabetically).
const DEMO_METHODS: [&str; 2] = ["network", "plane_sweep"];

/// What one folder holds (by file names; nothing is read yet).
#[derive(Debug, Default)]
pub struct Contents {
    /// Ids of `depth/%08d.pfm`.
    pub depth_ids: BTreeSet<usize>,
    /// Ids of `cams/%08d_cam.txt`.
    pub cam_ids: BTreeSet<usize>,
    /// `points.ply` exists.
    pub points: bool,
}

impl Contents {
    pub fn scan(dir: &Path) -> Result<Self, VizError> {
        Ok(Self {
            depth_ids: ids_in(&dir.join("depth"), ".pfm")?,
            cam_ids: ids_in(&dir.join("cams"), "_cam.txt")?,
            points: PredictionFolder::new(dir).points().is_file(),
        })
    }

    /// Results of predict or fuse (not only a scene's cameras).
    pub fn has_results(&self) -> bool {
        !self.depth_ids.is_empty() || self.points
    }

    pub fn is_empty(&self) -> bool {
        self.depth_ids.is_empty() && self.cam_ids.is_empty() && !self.points
    }

    /// Every view with a depth map or a camera.
    pub fn view_ids(&self) -> BTreeSet<usize> {
        self.depth_ids.union(&self.cam_ids).copied().collect()
    }
}

/// Ids `N` of the files `dir/<digits><suffix>`, sorted; an absent folder has none.
fn ids_in(dir: &Path, suffix: &str) -> Result<BTreeSet<usize>, VizError> {
    let mut ids = BTreeSet::new();
    if !dir.is_dir() {
        return Ok(ids);
    }
    ids.extend(
        awmvs_io::numbered_files(dir, suffix)?
            .into_iter()
            .filter_map(|(id, _)| id),
    );
    Ok(ids)
}

/// One folder to log and the entity path its data goes under.
#[derive(Debug)]
pub struct Folder {
    pub dir: PathBuf,
    /// The sub-folder's name in a demo folder, shown in the viewer's tab titles.
    pub name: Option<String>,
    /// Entity path parts of its spatial data: `["world"]` or `["world", name]`.
    pub prefix: Vec<String>,
    /// Entity path parts of its text documents: `["config"]` or `["config", name]`.
    pub config: Vec<String>,
    pub contents: Contents,
}

/// `out` itself when it holds results or cameras; otherwise its result sub-folders (a demo
/// folder). An error names the folder and what was expected when there is nothing to show.
pub fn find_folders(out: &Path) -> Result<Vec<Folder>, VizError> {
    if !out.is_dir() {
        return Err(VizError::Input(format!(
            "{} is not a folder: expected the output folder of `awmvs predict`, `fuse`, \
             `reconstruct` or `demo`",
            out.display()
        )));
    }
    let contents = Contents::scan(out)?;
    if !contents.is_empty() {
        return Ok(vec![Folder {
            dir: out.to_path_buf(),
            name: None,
            prefix: vec!["world".into()],
            config: vec!["config".into()],
            contents,
        }]);
    }
    let mut names = Vec::new();
    let listing = |e| VizError::file(format!("listing {}", out.display()), e);
    let entries = std::fs::read_dir(out).map_err(listing)?;
    for entry in entries {
        let entry = entry.map_err(listing)?;
        if entry.path().is_dir()
            && let Some(name) = entry.file_name().to_str()
        {
            names.push(name.to_string());
        }
    }
    names.sort_by_key(|n| {
        let rank = DEMO_METHODS.iter().position(|m| m == n);
        (rank.unwrap_or(DEMO_METHODS.len()), n.clone())
    });
    let mut folders = Vec::new();
    for name in names {
        let dir = out.join(&name);
        let contents = Contents::scan(&dir)?;
        // A demo's scene/ has cams but no results: its ground truth is not logged.
        if contents.has_results() {
            folders.push(Folder {
                dir,
                name: Some(name.clone()),
                prefix: vec!["world".into(), name.clone()],
                config: vec!["config".into(), name],
                contents,
            });
        }
    }
    if folders.is_empty() {
        return Err(VizError::Input(format!(
            "nothing to show in {}: expected depth maps (depth/%08d.pfm with cams/%08d_cam.txt), \
             cameras (cams/%08d_cam.txt) or a fused cloud (points.ply), as `awmvs predict`, \
             `fuse` and `reconstruct` write, or sub-folders holding them, as `awmvs demo` writes",
            out.display()
        )));
    }
    Ok(folders)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, b"").unwrap();
    }

    #[test]
    fn a_result_folder_is_shown_alone_under_world() {
        let dir = tempfile::tempdir().unwrap();
        touch(&dir.path().join("depth/00000001.pfm"));
        touch(&dir.path().join("cams/00000000_cam.txt"));
        touch(&dir.path().join("cams/00000001_cam.txt"));
        let folders = find_folders(dir.path()).unwrap();
        assert_eq!(folders.len(), 1);
        let f = &folders[0];
        assert_eq!(
            (f.name.as_deref(), f.prefix.as_slice()),
            (None, &["world".to_string()][..])
        );
        assert_eq!(f.config, ["config"]);
        assert!(f.contents.has_results() && !f.contents.points);
        assert_eq!(
            f.contents.view_ids().into_iter().collect::<Vec<_>>(),
            [0, 1]
        );
    }

    #[test]
    fn a_demo_folder_shows_its_methods_first_and_skips_the_scene() {
        let dir = tempfile::tempdir().unwrap();
        for sub in ["zeta", "plane_sweep", "alpha", "network"] {
            touch(&dir.path().join(sub).join("points.ply"));
        }
        touch(&dir.path().join("scene/cams/00000000_cam.txt"));
        touch(&dir.path().join("summary.txt"));
        let folders = find_folders(dir.path()).unwrap();
        let names: Vec<_> = folders.iter().filter_map(|f| f.name.as_deref()).collect();
        assert_eq!(names, ["network", "plane_sweep", "alpha", "zeta"]);
        assert_eq!(folders[1].prefix, ["world", "plane_sweep"]);
        assert_eq!(folders[1].config, ["config", "plane_sweep"]);
    }

    #[test]
    fn nothing_to_show_is_an_error_naming_the_folder() {
        let dir = tempfile::tempdir().unwrap();
        let e = find_folders(dir.path()).unwrap_err().to_string();
        assert!(e.starts_with("nothing to show in "), "{e}");
        let file = dir.path().join("f");
        touch(&file);
        let e = find_folders(&file).unwrap_err().to_string();
        assert!(e.contains("is not a folder"), "{e}");
    }
}
