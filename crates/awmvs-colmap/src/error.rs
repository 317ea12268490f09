//! Why an import failed. Every variant names the file (or folder) to look at.

use awmvs_core::GeometryError;
use awmvs_io::IoError;
use std::path::PathBuf;

/// The command users need when their model still has distorted cameras.
pub const UNDISTORT_HINT: &str = "undistort first: `colmap image_undistorter --image_path IMAGES --input_path SPARSE --output_path dense --output_type COLMAP`, then import dense/sparse with dense/images";

#[derive(Debug, thiserror::Error)]
pub enum ColmapError {
    /// Reading or parsing a file (the message names the file, and the line for text).
    #[error(transparent)]
    Io(#[from] IoError),
    /// The sparse folder lacks the model files.
    #[error("{}: {message}", dir.display())]
    NoModel { dir: PathBuf, message: String },
    /// A camera with lens distortion (the images were not undistorted) or a fisheye model.
    #[error(
        "{}: camera {camera_id} ({model}, params {params:?}) is not a pinhole camera: the images were not undistorted (awmvs needs PINHOLE or SIMPLE_PINHOLE); {UNDISTORT_HINT}",
        path.display()
    )]
    DistortedCamera {
        path: PathBuf,
        camera_id: u32,
        model: String,
        params: Vec<f64>,
    },
    /// Inconsistent model files (an image naming a camera that does not exist, duplicate names).
    #[error("{}: {message}", path.display())]
    Model { path: PathBuf, message: String },
    /// A pose or intrinsics that do not make a valid camera.
    #[error("{}: image {image_id} ('{name}'): {source}", path.display())]
    BadCamera {
        path: PathBuf,
        image_id: u32,
        name: String,
        #[source]
        source: GeometryError,
    },
    /// The image folder lacks a file the model names.
    #[error(
        "{}: image file of COLMAP image {image_id} ('{name}') not found: IMAGES_DIR must hold the images the model names (for an undistorted model: dense/images)",
        path.display()
    )]
    MissingImage {
        path: PathBuf,
        image_id: u32,
        name: String,
    },
    /// An image whose size disagrees with its camera (usually the distorted originals were given).
    #[error(
        "{}: image is {actual_w}x{actual_h} but its COLMAP camera {camera_id} is {width}x{height}: are these the images of this model (after undistortion: dense/images)?",
        path.display()
    )]
    ImageSize {
        path: PathBuf,
        camera_id: u32,
        width: u64,
        height: u64,
        actual_w: usize,
        actual_h: usize,
    },
    /// An image format the MVSNet layout cannot hold by copying.
    #[error(
        "{}: unsupported image type '{ext}': expected .jpg, .jpeg or .png (convert the images, e.g. with `colmap image_undistorter` which writes the input type)",
        path.display()
    )]
    UnsupportedImage { path: PathBuf, ext: String },
    /// Nothing usable in the model.
    #[error("{}: {message}", path.display())]
    NothingToImport { path: PathBuf, message: String },
    /// The output folder exists and is not empty.
    #[error(
        "{}: the output folder exists and is not empty; remove it or pass --overwrite",
        path.display()
    )]
    OutputExists { path: PathBuf },
    /// A config value out of its domain, or an unreadable config file.
    #[error("invalid import config: {field}: {why}")]
    InvalidConfig { field: &'static str, why: String },
}
