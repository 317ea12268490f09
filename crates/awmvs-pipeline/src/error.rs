//! Errors of the pipeline: the stages' own, plus what the pipeline itself checks.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Net(#[from] awmvs_net::NetError),
    #[error(transparent)]
    Fusion(#[from] awmvs_fusion::FusionError),
    #[error(transparent)]
    Train(#[from] awmvs_net::train::TrainError),
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
    /// Weights that could not be loaded (names the file and why).
    #[error("loading the weights {weights}: {source}")]
    Weights {
        weights: String,
        source: awmvs_net::NetError,
    },
    /// A config that is inconsistent (names what).
    #[error("invalid pipeline config: {0}")]
    Config(String),
    /// Nothing to do or nothing could be done (names the scene and why).
    #[error("{scene}: {message}")]
    Scene { scene: PathBuf, message: String },
}
