//! `awmvs bench net` end to end at tiny probe shapes: well-formed JSON with every case key, the
//! table, the baseline columns. Nothing here depends on how long anything takes.

mod common;
use common::text;

use std::path::Path;
use std::process::Output;

const KEYS: [&str; 8] = [
    "train_160x128_d48_v3",
    "train_160x128_d48_v7",
    "train_160x128_d192_v3",
    "train_160x128_d192_v7",
    "infer_640x512_d128_v3",
    "infer_640x512_d512_v3",
    "infer_1600x1200_d128_v3",
    "infer_1600x1200_d512_v3",
];

#[test]
fn quick_bench_writes_every_case_and_compares_against_a_baseline() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "bench",
            "net",
            "--quick",
            "--tiny-probes",
            "--threads",
            "1",
            "--json",
            "ours.json",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("ours.json")).unwrap())
            .unwrap();
    assert_eq!(json["tool"], "awmvs");
    assert_eq!(json["mode"], "quick");
    let cases = json["cases"].as_object().unwrap();
    assert_eq!(cases.len(), KEYS.len(), "{json:#}");
    for key in KEYS {
        let c = &cases[key];
        assert_eq!(c["how"], "est", "{key}: {c}");
        assert!(c["ms"].as_f64().unwrap() >= 0.0, "{key}: {c}");
        assert!(c["note"].as_str().unwrap().contains("D=2,3"), "{key}: {c}");
        if cfg!(target_os = "linux") {
            assert!(c["rss_mb"].as_f64().unwrap() > 0.0, "{key}: {c}");
        }
        let tape = &c["tape"];
        if key.starts_with("train") {
            assert!(tape == "plain" || tape == "checkpointed", "{key}: {c}");
        } else {
            assert!(tape.is_null(), "{key}: {c}");
        }
    }
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("| kind"), "{out}");
    assert!(
        out.contains("1600x1200") && out.contains("load average"),
        "{out}"
    );

    // Our own JSON, relabelled, stands in for the PyTorch one: every ratio is then ~1.00x.
    let mut base = json.clone();
    base["tool"] = "pytorch".into();
    std::fs::write(tmp.path().join("base.json"), base.to_string()).unwrap();
    let o = awmvs(
        &[
            "bench",
            "net",
            "--quick",
            "--tiny-probes",
            "--threads",
            "1",
            "--baseline",
            "base.json",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("PyTorch time") && out.contains("time ratio"),
        "{out}"
    );
    let rows: Vec<&str> = out
        .lines()
        .filter(|l| l.starts_with("| train") || l.starts_with("| infer"))
        .collect();
    assert_eq!(rows.len(), KEYS.len(), "{out}");
    assert!(rows.iter().all(|r| r.contains('~')), "{out}");
}

#[test]
fn bad_baselines_and_unbuilt_devices_fail_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("bad.json"), "{\"cases\": 1}").unwrap();
    let o = awmvs(
        &["bench", "net", "--quick", "--baseline", "bad.json"],
        tmp.path(),
    );
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("bad.json"), "{}", text(&o));

    let o = awmvs(&["bench", "net", "--quick", "--device", "tpu"], tmp.path());
    assert!(!o.status.success(), "{}", text(&o));
    if !cfg!(feature = "cuda") {
        let o = awmvs(&["bench", "net", "--quick", "--device", "cuda"], tmp.path());
        assert!(!o.status.success(), "{}", text(&o));
        assert!(text(&o).contains("--features"), "{}", text(&o));
    }
}

#[test]
fn the_pytorch_script_writes_the_same_case_keys() {
    // The PyTorch bench builds its keys with this exact expression; keep the two in step.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../benches/pytorch_net_bench.py");
    let src = std::fs::read_to_string(script).unwrap();
    assert!(src.contains(r#"f"{kind}_{w}x{h}_d{d}_v{v}""#));
    for field in ["ms=ms", "rss_mb=rss", "how=how", "cases=results"] {
        assert!(src.contains(field), "{field}");
    }
}

fn awmvs(args: &[&str], dir: &Path) -> Output {
    common::awmvs_env(args, dir, &[("RAYON_NUM_THREADS", "1")])
}

#[test]
fn gemm_bench_measures_every_shape_at_every_thread_count() {
    let tmp = tempfile::tempdir().unwrap();
    let o = awmvs(
        &[
            "bench",
            "gemm",
            "--quick",
            "--threads",
            "1,2",
            "--json",
            "g.json",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", text(&o));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("g.json")).unwrap()).unwrap();
    let rows = json.as_array().unwrap();
    assert_eq!(rows.len(), 2 * 9);
    for r in rows {
        // 2·m·n·k over the best time, whatever that time is.
        let s = &r["shape"];
        let flop =
            2.0 * s["m"].as_f64().unwrap() * s["n"].as_f64().unwrap() * s["k"].as_f64().unwrap();
        let g = r["gflops"].as_f64().unwrap();
        let t = r["best_seconds"].as_f64().unwrap();
        assert!((g - flop / t / 1e9).abs() <= 1e-9 * g, "{r}");
    }
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("square 256") && out.contains("of peak"),
        "{out}"
    );
    let o = awmvs(&["bench", "gemm", "--threads", "0"], tmp.path());
    assert!(!o.status.success());
}
