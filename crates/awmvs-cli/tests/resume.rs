//! `awmvs predict` resumes: a run SIGKILLed mid-view, when rerun, predicts only the missing
//! views and leaves exactly the files of an uninterrupted run, byte for byte, and no partial
//! file; `--overwrite` and a changed config predict every view again.

mod common;
use common::{awmvs, check, text};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Every file under `dir` (hidden ones included), by relative path, with its bytes.
fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

const PREDICT: [&str; 7] = ["predict", "s", "--depth-num", "24", "--views", "3", "--out"];

#[test]
fn killed_predict_resumes_to_the_uninterrupted_result() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    check(&awmvs(
        &[
            "synth", "--out", "s", "--views", "4", "--width", "64", "--height", "48",
        ],
        root,
    ));
    let whole = [&PREDICT[..], &["a"]].concat();
    check(&awmvs(&whole, root));

    // The same run into b, killed (SIGKILL) once view 0 is written, i.e. during view 1.
    let mut child = Command::new(env!("CARGO_BIN_EXE_awmvs"))
        .args([&PREDICT[..], &["b"]].concat())
        .current_dir(root)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let first = root.join("b/depth/00000000.pfm");
    let start = Instant::now();
    while !first.is_file() {
        assert!(
            child.try_wait().unwrap().is_none(),
            "predict ended before it could be killed"
        );
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "view 0 never came"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let killed = tree(&root.join("b"));
    let depths =
        |t: &[(String, Vec<u8>)]| t.iter().filter(|(p, _)| p.starts_with("depth/")).count();
    assert!(
        depths(&killed) < 4,
        "all views were done before the kill: the test tests nothing"
    );

    // The rerun skips what is complete and finishes the rest: the uninterrupted files exactly.
    let o = awmvs(&[&PREDICT[..], &["b"]].concat(), root);
    check(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    let kept = depths(&killed);
    assert!(
        err.contains(&format!("{kept} of 4 views are already predicted")),
        "{}",
        text(&o)
    );
    let (a, b) = (tree(&root.join("a")), tree(&root.join("b")));
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b));
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs from the uninterrupted run's");
    }

    // Everything done: a rerun predicts nothing; --overwrite and another config redo all.
    let o = awmvs(&[&PREDICT[..], &["b"]].concat(), root);
    check(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("4 of 4 views are already predicted"),
        "{}",
        text(&o)
    );
    let o = awmvs(&[&PREDICT[..], &["b", "--overwrite"]].concat(), root);
    check(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--overwrite; predicting every view again"),
        "{err}"
    );
    assert!(!err.contains("already predicted"), "{err}");
    assert_eq!(tree(&root.join("b")), a);
    let mut other = PREDICT.to_vec();
    other[3] = "16";
    let o = awmvs(&[&other[..], &["b"]].concat(), root);
    check(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another config than this run's"), "{err}");
    assert!(!err.contains("already predicted"), "{err}");
}
