//! Errors of file I/O. Every error names the file; text formats also name the 1-based line,
//! so that a user can jump straight to the culprit in an editor.

use std::fmt;
use std::path::{Path, PathBuf};

/// An error of an in-memory parser, before it is tied to a file (see [`IoError::parse`]).
///
/// Parsers take `&str`/`&[u8]` so that they can be fuzzed and unit-tested without files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// 1-based line for text formats (and text headers); `None` for binary data.
    pub line: Option<usize>,
    /// What was expected and what was found.
    pub message: String,
}

impl ParseError {
    /// An error at a 1-based line of a text format.
    pub fn at(line: usize, message: impl Into<String>) -> Self {
        Self {
            line: Some(line),
            message: message.into(),
        }
    }

    /// An error without a line (binary data).
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            line: None,
            message: message.into(),
        }
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for ParseError {}

/// Why reading, writing or validating a file failed.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The operating system refused (missing file, permissions, disk full).
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A text file (or a text header) does not follow its format.
    #[error("{}:{line}: {message}", path.display())]
    Text {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// Binary data that does not follow its format (truncated, wrong sizes).
    #[error("{}: {message}", path.display())]
    Binary { path: PathBuf, message: String },
    /// An image the `image` crate could not decode or encode.
    #[error("{}: {source}", path.display())]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A file that parses but is wrong for its role (a missing view, a size that disagrees
    /// with the other views, an invalid depth range, a missing directory).
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
}

impl IoError {
    /// Ties an in-memory parse error to the file it came from.
    pub fn parse(path: impl Into<PathBuf>, error: ParseError) -> Self {
        let path = path.into();
        match error.line {
            Some(line) => Self::Text {
                path,
                line,
                message: error.message,
            },
            None => Self::Binary {
                path,
                message: error.message,
            },
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }

    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. }
            | Self::Text { path, .. }
            | Self::Binary { path, .. }
            | Self::Image { path, .. }
            | Self::Invalid { path, .. } => path,
        }
    }

    /// The 1-based line, for errors in text.
    pub fn line(&self) -> Option<usize> {
        match self {
            Self::Text { line, .. } => Some(*line),
            _ => None,
        }
    }
}

/// Reads a whole file, naming it on failure.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>, IoError> {
    std::fs::read(path).map_err(|e| IoError::io(path, e))
}

/// Reads a whole text file; invalid UTF-8 is reported with its line.
pub(crate) fn read_text(path: &Path) -> Result<String, IoError> {
    let bytes = read_bytes(path)?;
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        let line = 1 + e.as_bytes()[..valid]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        IoError::Text {
            path: path.to_path_buf(),
            line,
            message: "expected UTF-8 text, found invalid bytes".into(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_names_file_and_line() {
        let e = IoError::parse(
            "cams/00000003_cam.txt",
            ParseError::at(12, "expected 2 or 4 numbers, found 3"),
        );
        assert_eq!(
            e.to_string(),
            "cams/00000003_cam.txt:12: expected 2 or 4 numbers, found 3"
        );
        assert_eq!(e.line(), Some(12));
        let e = IoError::parse("d.pfm", ParseError::new("truncated"));
        assert_eq!(e.to_string(), "d.pfm: truncated");
        assert_eq!(e.line(), None);
        assert_eq!(e.path(), Path::new("d.pfm"));
    }

    #[test]
    fn invalid_utf8_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.txt");
        std::fs::write(&p, b"ok\nok\n\xff\n").unwrap();
        let e = read_text(&p).unwrap_err();
        assert_eq!(e.line(), Some(3), "{e}");
    }
}
