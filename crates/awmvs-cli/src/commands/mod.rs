//! One module per subcommand; each parses its flags and calls library functions.

pub mod ablate;
pub mod adapt;
pub mod average_weights;
pub mod bench;
pub mod demo;
pub mod eval;
pub mod fuse;
pub mod import_colmap;
pub mod info;
pub mod predict;
pub mod reconstruct;
pub mod synth;
pub mod train;
#[cfg(feature = "viz")]
pub mod viz;
