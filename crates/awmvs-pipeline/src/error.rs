//! Errors of the pipeline: the stages' own, plus what the pipeline itself checks.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Net(#[from] awmvs_net::NetError),
    #[error(transparent)]
    Fusion(#[from] awmvs_fusion::FusionError),
    #[error(transparent)]
    Train(#[from] awmvs_train::TrainError),
    #[error(transparent)]
    Data(#[from] awmvs_train::data::DataError),
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
    #[error(transparent)]
    Eval(#[from] awmvs_eval::EvalError),
    #[error(transparent)]
    Synth(#[from] awmvs_synth::SynthError),
    #[error(transparent)]
    TomlDe(#[from] toml::de::Error),
    #[error(transparent)]
    TomlSer(#[from] toml::ser::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    #[error(transparent)]
    StdIo(#[from] std::io::Error),
    /// Weights that could not be loaded (names the file and why).
    #[error("loading the weights {weights}: {source}")]
    Weights {
        weights: String,
        source: awmvs_net::NetError,
    },
    /// A config that is inconsistent (names what).
    #[error("invalid pipeline config: {0}")]
    Config(String),
    /// A value a run cannot use, or a request it cannot do (the message names the field).
    #[error("{0}")]
    Invalid(String),
    /// Nothing to do or nothing could be done (names the scene and why).
    #[error("{scene}: {message}")]
    Scene { scene: PathBuf, message: String },
    /// A scene folder that fails validation: every problem found.
    #[error(
        "{} is not a valid scene ({} problem{}):\n{}",
        root.display(),
        problems.len(),
        if problems.len() == 1 { "" } else { "s" },
        problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n")
    )]
    InvalidScene {
        root: PathBuf,
        problems: Vec<String>,
    },
    /// What was being done when `source` happened (shown before it, as `context: source`).
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Box<PipelineError>,
    },
}

impl PipelineError {
    /// A scene that fails validation, with its problems.
    pub fn invalid_scene(root: &Path, problems: &[impl std::fmt::Display]) -> Self {
        Self::InvalidScene {
            root: root.to_path_buf(),
            problems: problems.iter().map(ToString::to_string).collect(),
        }
    }

    /// This error and its sources, `a: b: c` (how the command line prints errors).
    pub fn chain(&self) -> String {
        let mut s = self.to_string();
        let mut next = std::error::Error::source(self);
        while let Some(e) = next {
            s.push_str(": ");
            s.push_str(&e.to_string());
            next = e.source();
        }
        s
    }
}

/// Says what was being done when an error happened.
pub trait Context<T> {
    fn context(self, context: impl Into<String>) -> Result<T, PipelineError>;
    fn with_context(self, context: impl FnOnce() -> String) -> Result<T, PipelineError>;
}

impl<T, E: Into<PipelineError>> Context<T> for Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T, PipelineError> {
        self.map_err(|e| PipelineError::Context {
            context: context.into(),
            source: Box::new(e.into()),
        })
    }

    fn with_context(self, context: impl FnOnce() -> String) -> Result<T, PipelineError> {
        self.map_err(|e| PipelineError::Context {
            context: context(),
            source: Box::new(e.into()),
        })
    }
}

/// `Err(PipelineError::Invalid(message))` unless `ok`.
pub(crate) fn ensure(ok: bool, message: impl FnOnce() -> String) -> Result<(), PipelineError> {
    if ok {
        Ok(())
    } else {
        Err(PipelineError::Invalid(message()))
    }
}
