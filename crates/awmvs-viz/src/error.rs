//! The errors of `awmvs viz`.

/// What can go wrong while writing a recording. Where a message names a file, the underlying
/// error is its [`source`](std::error::Error::source).
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// Nothing usable at the given paths (the message says what was expected).
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
    /// Listing, reading or writing a file.
    #[error("{context}")]
    File {
        context: String,
        #[source]
        source: std::io::Error,
    },
    /// Reading one of the folder's files.
    #[error("{context}")]
    Read {
        context: String,
        #[source]
        source: awmvs_io::IoError,
    },
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Rerun(#[from] rerun::RecordingStreamError),
    /// Starting the recording or sending the viewer's layout.
    #[cfg(feature = "rerun")]
    #[error("{context}")]
    Recording {
        context: String,
        #[source]
        source: rerun::RecordingStreamError,
    },
    /// Encoding the `.rrd`.
    #[cfg(feature = "rerun")]
    #[error("{context}")]
    Encode {
        context: String,
        #[source]
        source: rerun::external::re_log_encoding::EncodeError,
    },
    /// Writing the recording failed (the message names the file).
    #[error("{0}")]
    Write(String),
}

impl VizError {
    pub(crate) fn file(context: String, source: std::io::Error) -> Self {
        VizError::File { context, source }
    }
}
