//! awmvs-io: file formats and scene layouts.
//!
//! Parsers work on in-memory text/bytes and return [`ParseError`] (line numbers for text), so
//! they can be fuzzed; the `read_*` functions attach the file path ([`IoError`]). Writers go
//! through [`write_atomic`], so a crash never leaves a truncated file under its final name.
//! No function panics on bad input.

pub mod atomic;
pub mod cam;
pub mod error;
pub mod pair;
pub mod pfm;
pub mod prediction;
pub mod prepare;

pub use atomic::{remove_stale_temps, write_atomic};
pub use cam::{CamFormat, DepthLine, MvsCam, format_cam, parse_cam, read_cam, write_cam};
pub use error::{IoError, ParseError};
pub use pair::{PairEntry, PairList, format_pair, parse_pair, read_pair, write_pair};
pub use pfm::{PfmImage, encode_pfm, parse_pfm, pfm_dims, read_depth_pfm, read_pfm, write_pfm};
pub use prediction::PredictionFolder;
pub use prepare::{InputGeometry, PrepareError, crop_view, fit_input, prepare_view};
pub mod ply;
pub use ply::{PlyFormat, PointCloud, encode_ply, parse_ply, read_ply, write_ply};
pub mod image;
pub use image::{
    image_dims, read_gray16, read_rgb8, resize_rgb8, write_jpeg_rgb8, write_png_gray8,
    write_png_rgb8,
};
pub mod layout;
pub use layout::{
    DEFAULT_DEPTH_NUM, LayoutKind, Scene, SceneFiles, SceneSummary, SceneView, load_scene, locate,
    mvsnet_cam_path, mvsnet_depth_path, mvsnet_image_path, mvsnet_pair_path, numbered_files,
    validate,
};
