//! Why a training run could not start, continue or finish.

use std::path::PathBuf;

/// Errors of training: config, data, checkpoints, numerics.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A config value no run can use (the message names the field).
    #[error("invalid training config: {0}")]
    Config(String),
    /// Scenes or samples could not be loaded.
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// The network or the loss refused its input.
    #[error(transparent)]
    Net(#[from] awmvs_net::NetError),
    /// A checkpoint that is missing, truncated, corrupt or does not fit this run.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint { path: PathBuf, message: String },
    /// The loss or the gradient became NaN or infinite.
    #[error(
        "training stopped at step {step}: the {what} is {value} (not finite). {}",
        match last_good {
            Some(p) => format!("The last good checkpoint is {}; resume from it with a lower optim.lr or with optim.grad_clip_norm set.", p.display()),
            None => "No checkpoint had been written yet; lower optim.lr or set optim.grad_clip_norm.".to_string(),
        }
    )]
    NonFinite {
        step: u64,
        what: &'static str,
        value: f64,
        last_good: Option<PathBuf>,
    },
    /// A file of the run directory could not be read or written.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
}

impl TrainError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, e: impl std::fmt::Display) -> Self {
        TrainError::Io {
            path: path.into(),
            message: e.to_string(),
        }
    }

    /// A checkpoint problem at `path`.
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        TrainError::Checkpoint {
            path: path.into(),
            message: message.into(),
        }
    }
}
