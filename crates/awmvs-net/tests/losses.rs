//! Golden tests of the training losses against an independent PyTorch implementation.
//!
//! Data: `tests/golden/data/losses.safetensors`, written by `tests/golden/make_golden_losses.py`
//! (run with the PyTorch venv, see its docstring): B = 4 items (uniform, reversed inverse depth,
//! reversed uniform, and an item without any valid pixel), D = 8, 4x5 pixels with invalid GT
//! (0, NaN, ±inf, negative, just outside the range); nine cases (each `LossKind`, p = 1 and 2,
//! with and without offsets, non-default weights). Each case's `LossConfig` is read from the
//! file's metadata through serde, so the config names are tested too.
//!
//! Tolerance: `|a − b| ≤ 1e-4 · max(1, |b|)` with `b` the golden (float64) value, for the total,
//! each part, and every element of the gradients w.r.t. the logits and the offsets (burn autodiff
//! on the CPU). The gradients are small (≈ 1/(valid pixels · images)), so they are also held to
//! `1e-4 · max|b|` of their tensor. Run with `-- --nocapture` to see the largest errors.

use awmvs_net::burn::tensor::{Device, Tensor, TensorData};
use awmvs_net::loss::{LossConfig, depth_metrics, loss_from_parts};
use awmvs_net::{HypothesisPlanes, NetError};
use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;
use std::path::PathBuf;

const TOL: f64 = 1e-4;
const B: usize = 4;
const D: usize = 8;
const H: usize = 4;
const W: usize = 5;

struct Golden {
    bytes: Vec<u8>,
}

impl Golden {
    fn open() -> Self {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/golden/data/losses.safetensors");
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Self { bytes }
    }

    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("safetensors header")
    }

    fn get(&self, key: &str) -> (Vec<usize>, Vec<f64>) {
        let st = self.st();
        let view = st
            .tensor(key)
            .unwrap_or_else(|e| panic!("no tensor {key}: {e}"));
        let raw = view.data();
        let v = match view.dtype() {
            Dtype::F32 => raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64)
                .collect(),
            Dtype::F64 => raw
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect(),
            Dtype::U8 => raw.iter().map(|&b| b as f64).collect(),
            other => panic!("{key}: unsupported dtype {other:?}"),
        };
        (view.shape().to_vec(), v)
    }

    fn values(&self, key: &str) -> Vec<f64> {
        self.get(key).1
    }

    fn scalar(&self, key: &str) -> f64 {
        let v = self.values(key);
        assert_eq!(v.len(), 1, "{key}");
        v[0]
    }

    fn has(&self, key: &str) -> bool {
        self.st().tensor(key).is_ok()
    }

    fn tensor<const R: usize>(&self, key: &str, dev: &Device) -> Tensor<R> {
        let (shape, v) = self.get(key);
        assert_eq!(shape.len(), R, "{key}: rank");
        let v: Vec<f32> = v.into_iter().map(|x| x as f32).collect();
        Tensor::from_data(TensorData::new(v, shape), dev)
    }

    /// Case name → config, from the metadata entry `golden`.
    fn cases(&self) -> BTreeMap<String, LossConfig> {
        let (_, header) = SafeTensors::read_metadata(&self.bytes).expect("safetensors header");
        let meta = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get("golden"))
            .expect("metadata entry `golden`");
        let v: serde_json::Value = serde_json::from_str(meta).expect("metadata JSON");
        serde_json::from_value(v["cases"].clone()).expect("cases as LossConfig")
    }
}

fn host<const R: usize>(t: Tensor<R>) -> Vec<f64> {
    t.try_into_vec_as::<f32>()
        .unwrap()
        .into_iter()
        .map(f64::from)
        .collect()
}

/// `(max |a − b| / max(1, |b|), max |a − b| / max|b|)`.
fn errors(what: &str, got: &[f64], want: &[f64]) -> (f64, f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (mut rel, mut scaled) = (0.0f64, 0.0f64);
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(a.is_finite(), "{what}: non-finite {a} at {i}");
        let e = (a - b).abs();
        rel = rel.max(e / b.abs().max(1.0));
        if scale > 0.0 {
            scaled = scaled.max(e / scale);
        } else {
            scaled = scaled.max(e);
        }
    }
    (rel, scaled)
}

#[test]
fn losses_match_pytorch_values_and_gradients() {
    let g = Golden::open();
    let dev = Device::flex().autodiff();
    let cases = g.cases();
    assert_eq!(cases.len(), 9, "{:?}", cases.keys());
    let want_valid = g.scalar("num_valid") as usize;
    let mut worst = (0.0f64, 0.0f64);
    for (name, cfg) in &cases {
        let logits: Tensor<4> = g.tensor::<4>("logits", &dev).require_grad();
        let units: Tensor<4> = g.tensor::<4>("offset_units", &dev).require_grad();
        let out = loss_from_parts(
            cfg,
            logits.clone(),
            units.clone(),
            g.tensor("depths", &dev),
            g.tensor("spacing", &dev),
            g.tensor("gt", &dev),
        )
        .unwrap();
        assert_eq!(out.num_valid, want_valid, "{name}");
        assert_eq!(out.num_valid_images, 3, "{name}: item 3 has no valid pixel");

        let mut report = Vec::new();
        let total = host(out.total.clone());
        let e = errors("total", &total, &[g.scalar(&format!("{name}.total"))]);
        report.push(("total", e));
        let mut parts_seen = 0;
        for (part, v) in &out.parts {
            let key = format!("{name}.part.{part}");
            assert!(g.has(&key), "{name}: golden lacks part {part}");
            report.push((part, errors(part, &[*v], &[g.scalar(&key)])));
            parts_seen += 1;
        }
        let golden_parts = g
            .st()
            .names()
            .into_iter()
            .filter(|k| k.starts_with(&format!("{name}.part.")))
            .count();
        assert_eq!(parts_seen, golden_parts, "{name}: number of parts");

        let grads = out.total.backward();
        let gl = host(logits.grad(&grads).expect("logits gradient"));
        let gu = units
            .grad(&grads)
            .map_or_else(|| vec![0.0; B * D * H * W], host);
        report.push((
            "grad_logits",
            errors(
                "grad_logits",
                &gl,
                &g.values(&format!("{name}.grad_logits")),
            ),
        ));
        report.push((
            "grad_offset_units",
            errors(
                "grad_offset_units",
                &gu,
                &g.values(&format!("{name}.grad_offset_units")),
            ),
        ));
        for (what, (rel, scaled)) in report {
            eprintln!("{name:>13} {what:>17}: rel {rel:.2e}, vs max|b| {scaled:.2e}");
            assert!(rel <= TOL, "{name}: {what}: rel err {rel:.3e}");
            assert!(scaled <= TOL, "{name}: {what}: err/max|b| {scaled:.3e}");
            worst = (worst.0.max(rel), worst.1.max(scaled));
        }
    }
    eprintln!(
        "worst over all cases: rel {:.2e}, vs max|b| {:.2e}",
        worst.0, worst.1
    );
}

#[test]
fn validity_mask_matches_pytorch() {
    let g = Golden::open();
    let dev = Device::flex();
    let target = awmvs_net::loss::gt_target(
        &g.tensor("depths", &dev),
        &g.tensor("spacing", &dev),
        g.tensor("gt", &dev),
    );
    assert_eq!(host(target.valid.float()), g.values("valid"));
}

#[test]
fn depth_metrics_match_pytorch() -> Result<(), NetError> {
    let g = Golden::open();
    let dev = Device::flex();
    let planes = HypothesisPlanes::new(g.tensor("depths", &dev), g.tensor("spacing", &dev))?;
    let m = depth_metrics(
        g.tensor("metrics.pred", &dev),
        g.tensor("gt", &dev),
        &planes,
    )?;
    assert_eq!(m.num_valid, g.scalar("num_valid") as usize);
    for (key, got) in [
        ("mean_abs_err", m.mean_abs_err),
        ("mean_abs_err_intervals", m.mean_abs_err_intervals),
        ("frac_within_1", m.frac_within_1),
        ("frac_within_3", m.frac_within_3),
    ] {
        let want = g.scalar(&format!("metrics.{key}"));
        let (rel, _) = errors(key, &[got], &[want]);
        eprintln!("metrics {key}: {got} vs {want} (rel {rel:.2e})");
        assert!(rel <= TOL, "{key}: {got} vs {want}");
    }
    Ok(())
}
