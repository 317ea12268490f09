//! MAT v5 files written by scipy.io.savemat (plain and compressed; tests/eval_agreement.py
//! write-data), read back against the values scipy wrote.

use awmvs_eval::{MatData, ObsMask, read_mat, read_plane};
use std::path::PathBuf;

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/eval")
        .join(name)
}

#[test]
fn scipy_files_plain_and_compressed() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("mat_expected.json")).unwrap()).unwrap();
    for file in ["mat_types.mat", "mat_types_z.mat"] {
        let vars = read_mat(&data(file)).unwrap();
        for (name, want) in expected.as_object().unwrap() {
            let var = vars
                .iter()
                .find(|v| &v.name == name)
                .unwrap_or_else(|| panic!("{file}: no variable {name}"));
            if want.get("unsupported").is_some() {
                assert!(
                    matches!(var.data, MatData::Unsupported(_)),
                    "{file}:{name} should be skipped, got {:?}",
                    var.data
                );
                continue;
            }
            let dims: Vec<u64> = var.dims.iter().map(|&d| d as u64).collect();
            assert_eq!(serde_json::json!(dims), want["dims"], "{file}:{name} dims");
            let got = var.to_f64().unwrap();
            let want_v: Vec<f64> = want["values"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(got, want_v, "{file}:{name} values (column-major)");
            assert_eq!(
                var.logical,
                want["logical"].as_bool().unwrap(),
                "{file}:{name}"
            );
        }
    }
}

#[test]
fn obs_mask_and_plane() {
    for f in ["golden_obsmask.mat", "golden_obsmask_plain.mat"] {
        let m = ObsMask::read(&data(f)).unwrap();
        assert_eq!(m.dims(), [17, 17, 7]);
        assert_eq!(m.res(), 5.0);
        assert_eq!(m.bb_min(), [-10.0, -10.0, -20.0]);
        assert_eq!(m.bb_max(), [70.0, 70.0, 10.0]);
    }
    assert_eq!(
        read_plane(&data("golden_plane.mat")).unwrap(),
        [0.0, 0.0, 1.0, 10.0]
    );
}

#[test]
fn errors_name_the_file_and_what_was_expected() {
    let e = ObsMask::read(&data("mat_types.mat"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("mat_types.mat") && e.contains("expected a variable 'ObsMask'"),
        "{e}"
    );
    let e = read_plane(&data("golden_obsmask.mat"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("'P'"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("cut.mat");
    let bytes = std::fs::read(data("golden_obsmask_plain.mat")).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let e = ObsMask::read(&bad).unwrap_err().to_string();
    assert!(e.contains("cut.mat") && e.contains("truncated"), "{e}");
    let e = read_plane(&dir.path().join("missing.mat"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.mat"), "{e}");
    std::fs::write(&bad, b"not a mat file").unwrap();
    let e = read_mat(&bad).unwrap_err().to_string();
    assert!(e.contains("128-byte header"), "{e}");
}
