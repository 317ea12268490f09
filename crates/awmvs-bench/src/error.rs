//! The errors of the benchmark.

use std::path::Path;

/// What can go wrong in a benchmark. Where a message names a file or a child process, the
/// underlying error is its [`source`](std::error::Error::source).
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// An option out of range (the message names the flag).
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Net(#[from] awmvs_net::NetError),
    #[error(transparent)]
    Geometry(#[from] awmvs_core::GeometryError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// Reading or writing a file, starting a child.
    #[error("{context}")]
    File {
        context: String,
        #[source]
        source: std::io::Error,
    },
    /// A JSON that does not parse.
    #[error("{context}")]
    Parse {
        context: String,
        #[source]
        source: serde_json::Error,
    },
    /// Another error, with what was being done.
    #[error("{context}")]
    Context {
        context: String,
        #[source]
        source: Box<BenchError>,
    },
    /// A case key that is not `kind_WxH_dD_vV`.
    #[error("bad case key {0:?} (expected e.g. train_160x128_d48_v3)")]
    BadKey(String),
    /// A report without a result for some cases.
    #[error("no result for {0}")]
    Incomplete(String),
    #[error("building the thread pool")]
    Pool(#[source] rayon::ThreadPoolBuildError),
    /// A measurement or a child process that failed.
    #[error("{0}")]
    Failed(String),
}

impl BenchError {
    pub(crate) fn file(context: impl Into<String>, path: &Path, source: std::io::Error) -> Self {
        BenchError::File {
            context: format!("{} {}", context.into(), path.display()),
            source,
        }
    }

    pub(crate) fn context(self, context: impl Into<String>) -> Self {
        BenchError::Context {
            context: context.into(),
            source: Box::new(self),
        }
    }
}
