//! awmvs-colmap: COLMAP sparse models (`cameras`, `images`, `points3D` in `.bin` or `.txt`) and
//! their import as MVSNet scenes (cams with depth ranges, pair.txt, images).
//!
//! Conventions: COLMAP's pose `(qvec, tvec)` is world-to-camera, `X_cam = R(q) X_world + t`, as
//! ours; COLMAP puts the top-left pixel's centre at (0.5, 0.5) and we put it at (0, 0), so the
//! principal point moves by −½ px on import. Only pinhole cameras are imported: MVS needs
//! undistorted images (`colmap image_undistorter`).
//!
//! Where colmap2mvsnet.py breaks, this does not: image ids need not be contiguous nor follow
//! the file names (view ids follow the sorted names), images without 3-D points are skipped
//! with a warning, each image may have its own camera, and garbled files are errors naming the
//! file and line.

pub mod config;
pub mod error;
pub mod import;
pub mod model;

pub use config::{CONFIG_FILE, DepthNum, ImportConfig, RangePoints};
pub use error::{ColmapError, UNDISTORT_HINT};
pub use import::{
    ImportPlan, ImportSummary, ImportedView, NAMES_FILE, import_colmap, plan_import, range_depths,
    write_scene,
};
pub use model::{
    CameraModel, ColmapCamera, ColmapImage, ColmapPoint3D, ModelFiles, ModelFormat, SparseModel,
    read_model,
};
