//! Replays a fuzz target's inputs without a fuzzer, for the plain `cargo test` of the crates
//! whose parsers are fuzzed (included by `#[path]` from their `tests/fuzz_regressions.rs`, which
//! live two folders below the repository root, beside `fuzz/`).

use std::path::{Path, PathBuf};

/// The repository's `fuzz/` folder.
pub fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

/// The files of `fuzz/<kind>/<target>/`, sorted (none if the folder does not exist).
pub fn files(kind: &str, target: &str) -> Vec<PathBuf> {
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

/// Every seed of `target` must pass `check` (they are valid files); every regression input
/// must not panic.
pub fn replay(target: &str, check: fn(&[u8]) -> bool) {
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
