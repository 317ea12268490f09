//! The fuzz targets' bodies, kept in a library so that the plain regression tests
//! (`crates/awmvs-io/tests/fuzz_regressions.rs`, `crates/awmvs-colmap/tests/fuzz_regressions.rs`)
//! run exactly the same checks.
mod checks;
mod colmap_checks;
pub use checks::{check_cam, check_pair, check_pfm, check_ply};
pub use colmap_checks::{
    check_cameras_bin, check_cameras_txt, check_images_bin, check_images_txt, check_points3d_bin,
    check_points3d_txt,
};
