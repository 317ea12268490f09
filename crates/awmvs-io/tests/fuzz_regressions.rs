//! Replays the fuzzers' inputs without a fuzzer: every file of `fuzz/seeds/<target>/` and
//! `fuzz/regressions/<target>/` goes through the very checks the cargo-fuzz targets run
//! (`fuzz/src/checks.rs`): no panic, and a bit-exact round trip where the parse succeeds.
//! Seeds are valid files, so they must also parse.

#[path = "../../../fuzz/src/checks.rs"]
mod checks;

#[path = "../../../fuzz/src/replay.rs"]
mod replay;
use replay::replay;

#[test]
fn cam() {
    replay("cam", checks::check_cam);
}

#[test]
fn pair() {
    replay("pair", checks::check_pair);
}

#[test]
fn pfm() {
    replay("pfm", checks::check_pfm);
}

#[test]
fn ply() {
    replay("ply", checks::check_ply);
}
