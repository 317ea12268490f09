//! Errors of evaluation. Each names the file (or the config field) at fault and what was
//! expected, because an evaluation is usually run long after the files were written.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// Reading a depth map, camera, point cloud or writing a report failed.
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
    /// A MAT file that does not follow MAT v5, or lacks the variable we need.
    #[error("{}: {message}", path.display())]
    Mat { path: PathBuf, message: String },
    /// A config value out of range (names the field).
    #[error("invalid evaluation config: {0}")]
    Config(String),
    /// A predicted depth map whose size differs from its ground truth.
    #[error(
        "view {view}: prediction {} is {}x{} but ground truth {} is {}x{}, and no camera of the prediction maps one onto the other: expected the same size, or the prediction's cameras as cams/%08d_cam.txt beside its depth folder (what `awmvs predict` writes)",
        pred.display(), pred_size.0, pred_size.1, gt.display(), gt_size.0, gt_size.1
    )]
    SizeMismatch {
        view: usize,
        pred: PathBuf,
        gt: PathBuf,
        pred_size: (usize, usize),
        gt_size: (usize, usize),
    },
    /// A prediction camera whose pose differs from the scene's: its pixels cannot be mapped
    /// onto the GT by the intrinsics alone.
    #[error(
        "view {view}: the prediction's camera {} has another pose than the scene's {}: expected the same R and t (only K may differ)",
        pred_cam.display(), scene_cam.display()
    )]
    PoseMismatch {
        view: usize,
        pred_cam: PathBuf,
        scene_cam: PathBuf,
    },
    /// Inputs that leave nothing to evaluate (no GT depth maps, an empty cloud).
    #[error("nothing to evaluate: {0}")]
    Empty(String),
    /// The k-d tree could not be built (more than 2^32 points).
    #[error("building the k-d tree over {points} points failed: {message}")]
    KdTree { points: usize, message: String },
}

impl EvalError {
    pub(crate) fn mat(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Mat {
            path: path.into(),
            message: message.into(),
        }
    }
}
