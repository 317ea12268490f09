//! A rerun recording (`.rrd`) of a result folder, to look at in the rerun viewer (`awmvs viz`).
//!
//! The recording itself needs the `rerun` feature (awmvs-cli's `viz` feature turns it on):
//! rerun's dependency tree (arrow, gRPC, protobuf) takes longer to compile than the rest of
//! awmvs, and the workspace build (CI) does not need it. Without it the crate holds only the
//! discovery of the folders to show ([`find_folders`]).
//!
//! Everything is logged as static data (one moment, no timeline): a result folder is one
//! state, and the viewer shows every camera at once. Per view `<id>` of a folder:
//! `<prefix>/cams/<id>` holds the camera pose (`Transform3D`, world from camera) and intrinsics
//! (`Pinhole`, RDF = our OpenCV axes), and under it `image`, `depth` (`DepthImage`, 1 unit =
//! 1 scene unit, so the viewer can back-project it into the 3D view; the layout leaves it out
//! there by default) and `confidence` (a grey
//! float image in [0, 1]); `<prefix>/points` is the fused cloud. `<prefix>` is `world` for one
//! result folder and `world/<name>` for each result sub-folder of a demo folder. The configs
//! (`predict.toml`, `fusion.toml`) and a demo's `summary.txt` become text documents under
//! `config/`.
//!
//! The recording goes to a temporary file next to the target, renamed when complete, through a
//! sink of our own so that write errors reach the caller.

#[cfg(feature = "rerun")]
mod archetypes;
mod error;
mod folders;
#[cfg(feature = "rerun")]
mod layout;
#[cfg(feature = "rerun")]
mod record;
#[cfg(feature = "rerun")]
mod rrd;

pub use error::VizError;
pub use folders::{Contents, Folder, find_folders};
#[cfg(feature = "rerun")]
pub use record::{VizEvent, VizSummary, write_recording};
/// The rerun SDK this crate writes with (the CLI's tests decode recordings with it).
#[cfg(feature = "rerun")]
pub use rerun;
