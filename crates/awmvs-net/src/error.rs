//! Errors of the network crate: bad inputs, unavailable devices and checkpoint problems.

use std::path::PathBuf;

/// Why the network could not be built, run, loaded or saved.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The requested backend was not compiled in.
    #[error(
        "the {backend} device is not available in this build: rebuild with `--features {feature}` (e.g. `cargo build --release -p awmvs-cli --features awmvs-net/{feature}`)"
    )]
    BackendNotCompiled {
        backend: &'static str,
        feature: &'static str,
    },
    /// An unknown device name (from a config file or the command line).
    #[error("unknown device `{0}`: expected one of cpu, wgpu, cuda")]
    UnknownDevice(String),
    /// Image height or width that the U-shaped regulariser cannot pool twice.
    #[error(
        "image size {width}x{height} is not a multiple of 4 in both dimensions: resize or crop the images (and adjust K accordingly, e.g. with Camera::resized / Camera::cropped) to a multiple of 4"
    )]
    SizeNotMultipleOf4 { height: usize, width: usize },
    /// A tensor or list with the wrong shape or length.
    #[error("bad input shape for {what}: expected {expected}, got {got}")]
    Shape {
        what: &'static str,
        expected: String,
        got: String,
    },
    /// An invalid value (empty hypotheses, non-positive depth, ...).
    #[error("invalid input: {0}")]
    Invalid(String),
    /// A geometric construction failed (camera, depth range, hypotheses).
    #[error(transparent)]
    Geometry(#[from] awmvs_core::GeometryError),
    /// A config value out of range.
    #[error("invalid network config: {0}")]
    Config(String),
    /// The checkpoint lacks parameters or has some of the wrong shape.
    #[error(
        "checkpoint {path} does not fit the network:{}{}",
        list("missing keys", missing),
        list("mis-shaped keys", mismatched)
    )]
    CheckpointMismatch {
        path: PathBuf,
        missing: Vec<String>,
        mismatched: Vec<String>,
    },
    /// The checkpoint file could not be read or written.
    #[error("checkpoint {path}: {message}")]
    Checkpoint { path: PathBuf, message: String },
    /// Reading a tensor back from the device failed.
    #[error("reading a tensor from the device failed: {0}")]
    Readback(String),
}

fn list(title: &str, items: &[String]) -> String {
    if items.is_empty() {
        String::new()
    } else {
        format!(
            "\n  {title} ({}):\n    {}",
            items.len(),
            items.join("\n    ")
        )
    }
}

impl From<awmvs_io::PrepareError> for NetError {
    /// An image that cannot be fitted to the network's input: invalid input.
    fn from(e: awmvs_io::PrepareError) -> Self {
        NetError::Invalid(e.to_string())
    }
}
