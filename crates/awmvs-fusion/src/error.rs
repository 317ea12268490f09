//! Why a fusion run could not produce a cloud. Every variant says what to do about it.

use std::path::PathBuf;

/// Why fusion failed.
#[derive(Debug, thiserror::Error)]
pub enum FusionError {
    /// A config value out of its domain.
    #[error("invalid fusion config: {field}: {why}")]
    InvalidConfig { field: &'static str, why: String },
    /// The config could not be (de)serialised as TOML.
    #[error("fusion config TOML: {0}")]
    Toml(String),
    /// Reading or writing a file failed (the error names the file).
    #[error(transparent)]
    Io(#[from] awmvs_io::IoError),
    /// A file the layout requires is not there.
    #[error("{}: missing: {what}", path.display())]
    Missing { path: PathBuf, what: String },
    /// Fewer than two views: nothing to check a depth map against.
    #[error(
        "fusion needs at least 2 views with depth maps, found {found}{}: the consistency check compares each depth map with other views",
        dir.as_ref().map(|d| format!(" in {}", d.display())).unwrap_or_default()
    )]
    TooFewViews { found: usize, dir: Option<PathBuf> },
    /// Two views with the same id.
    #[error("view id {id} is given twice")]
    DuplicateView { id: usize },
    /// A per-view raster whose size differs from the view's depth map.
    #[error("{what} of view {id} is {found_w}x{found_h} but its depth map is {w}x{h}{}", path.as_ref().map(|p| format!(" ({})", p.display())).unwrap_or_default())]
    SizeMismatch {
        id: usize,
        what: &'static str,
        found_w: usize,
        found_h: usize,
        w: usize,
        h: usize,
        path: Option<PathBuf>,
    },
    /// No reference view has a usable source view, so no pixel can be checked.
    #[error(
        "no view has enough source views with depth maps (a pixel needs at least {needed} agreeing sources; max_sources = {max_sources}): check pair.txt and that the source views' depth maps exist"
    )]
    NoSources { needed: usize, max_sources: usize },
    /// Too many source views for one reference view (counts are 8-bit).
    #[error("{} has {count} source views; at most {max} are supported (lower max_sources)", id.map(|i| format!("view {i}")).unwrap_or_else(|| "the reference view".into()))]
    TooManySources {
        id: Option<usize>,
        count: usize,
        max: usize,
    },
    /// Every pixel was filtered out.
    #[error("nothing left after filtering: {0}")]
    NothingLeft(String),
}
