//! The fuzz targets' bodies, kept in a library so that the plain regression test
//! (`crates/awmvs-io/tests/fuzz_regressions.rs`) runs exactly the same checks.
mod checks;
pub use checks::{check_cam, check_pair, check_pfm, check_ply};
