//! Replays the COLMAP fuzzers' inputs without a fuzzer: every file of `fuzz/seeds/<target>/`
//! and `fuzz/regressions/<target>/` goes through the very checks the cargo-fuzz targets run
//! (`fuzz/src/colmap_checks.rs`): no panic, and bit-exact round trips through the writers where
//! the parse succeeds. Seeds are valid files, so they must also parse.

#[path = "../../../fuzz/src/colmap_checks.rs"]
mod colmap_checks;

#[path = "../../../fuzz/src/replay.rs"]
mod replay;
use replay::replay;

#[test]
fn cameras_txt() {
    replay("cameras_txt", colmap_checks::check_cameras_txt);
}

#[test]
fn cameras_bin() {
    replay("cameras_bin", colmap_checks::check_cameras_bin);
}

#[test]
fn images_txt() {
    replay("images_txt", colmap_checks::check_images_txt);
}

#[test]
fn images_bin() {
    replay("images_bin", colmap_checks::check_images_bin);
}

#[test]
fn points3d_txt() {
    replay("points3d_txt", colmap_checks::check_points3d_txt);
}

#[test]
fn points3d_bin() {
    replay("points3d_bin", colmap_checks::check_points3d_bin);
}
