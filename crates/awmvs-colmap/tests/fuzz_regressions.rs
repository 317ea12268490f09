//! Replays the COLMAP fuzzers' inputs without a fuzzer: every file of `fuzz/seeds/<target>/`
//! and `fuzz/regressions/<target>/` goes through the very checks the cargo-fuzz targets run
//! (`fuzz/src/colmap_checks.rs`): no panic, and bit-exact round trips through the writers where
//! the parse succeeds. Seeds are valid files, so they must also parse.

#[path = "../../../fuzz/src/colmap_checks.rs"]
mod colmap_checks;

use std::path::{Path, PathBuf};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

/// The files of `fuzz/<kind>/<target>/`, sorted (none if the folder does not exist).
fn files(kind: &str, target: &str) -> Vec<PathBuf> {
    let dir = fuzz_dir().join(kind).join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && p.file_name().is_some_and(|n| n != ".gitkeep"))
        .collect();
    v.sort();
    v
}

fn replay(target: &str, check: fn(&[u8]) -> bool) {
    let seeds = files("seeds", target);
    assert!(
        !seeds.is_empty(),
        "no seeds for {target} under {}",
        fuzz_dir().display()
    );
    for path in &seeds {
        let bytes = std::fs::read(path).unwrap();
        assert!(check(&bytes), "seed {} does not parse", path.display());
    }
    for path in files("regressions", target) {
        let bytes = std::fs::read(&path).unwrap();
        // The check's own panic message is printed first; this names the input.
        let result = std::panic::catch_unwind(|| check(&bytes));
        assert!(result.is_ok(), "regression input {} fails", path.display());
    }
}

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
