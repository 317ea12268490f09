//! Helpers every end-to-end test of the `awmvs` binary uses (each test file includes this
//! module and uses a subset of it).
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// Runs `awmvs ARGS` in `dir`.
pub fn awmvs(args: &[&str], dir: &Path) -> Output {
    awmvs_env(args, dir, &[])
}

/// Runs `awmvs ARGS` in `dir` with extra environment variables.
pub fn awmvs_env(args: &[&str], dir: &Path, env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_awmvs"));
    cmd.args(args).current_dir(dir);
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run awmvs")
}

/// Status, stdout and stderr of a run, for assertion messages.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Panics with the run's output unless it succeeded.
pub fn check(o: &Output) {
    assert!(o.status.success(), "{}", text(o));
}
