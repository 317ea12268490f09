//! Golden tests: every block of the network against the PyTorch reference of docs/network.md.
//!
//! The data come from `tests/golden/make_golden.py` (run with the PyTorch venv, see its
//! docstring) and live in `tests/golden/data/*.safetensors` at the repository root.
//!
//! Tolerance: elementwise `|a − b| ≤ 1e-4 · max(1, |b|)` with `b` the golden value (relative for
//! large values, absolute for values below 1). The golden outputs are the float64 evaluation of
//! the float32 weights and inputs, so the whole budget is ours; PyTorch's own float32 run stays
//! within 6e-6 of them (the logits after 8 recurrent slices are the most sensitive output). Each
//! test prints its largest error (`cargo test -p awmvs-net --release --test golden -- --nocapture`).
//!
//! Block weights are set directly from the piece files (keys with the piece's D²HC prefix), so the
//! block tests do not depend on the checkpoint key mapping; the full-model tests load
//! `state_dict.safetensors` through the crate's checkpoint loader and so test that mapping too.

use awmvs_core::{Camera, DVec3, camera::mat3_from_rows};
use awmvs_net::convlstm::ConvLstmCell;
use awmvs_net::cost::{CostMode, cost_of_stack};
use awmvs_net::drenet::DreNet;
use awmvs_net::gate::GateNet;
use awmvs_net::hu_lstm::{HuLstm, HuLstmState};
use awmvs_net::offset_head::{OffsetHead, OffsetRange, bound_offset};
use awmvs_net::photometric::{PhotometricConfig, photometric_loss};
use awmvs_net::warp::{sampling_grid_px, warp_features};
use awmvs_net::{AwmvsNet, HypothesisPlanes, LoadOptions, MvsBatch, NetConfig};
use burn::module::Param;
use burn::nn::GroupNorm;
use burn::nn::conv::{Conv2d, Conv3d, ConvTranspose2d};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};
use std::path::PathBuf;

const TOL: f64 = 1e-4;

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/golden/data")
}

fn device() -> Device {
    Device::flex()
}

/// One golden file: tensors by name, converted to f64 (F32, F64 and U8 are stored).
struct Golden {
    name: &'static str,
    bytes: Vec<u8>,
}

impl Golden {
    fn open(name: &'static str) -> Self {
        let path = data_dir().join(name);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Self { name, bytes }
    }

    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("safetensors header")
    }

    /// `(shape, values)` of tensor `key`.
    fn get(&self, key: &str) -> (Vec<usize>, Vec<f64>) {
        let st = self.st();
        let view = st
            .tensor(key)
            .unwrap_or_else(|e| panic!("{}: no tensor {key}: {e}", self.name));
        let raw = view.data();
        let values: Vec<f64> = match view.dtype() {
            Dtype::F32 => raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64)
                .collect(),
            Dtype::F64 => raw
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect(),
            Dtype::U8 => raw.iter().map(|&b| b as f64).collect(),
            Dtype::I64 => raw
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().unwrap()) as f64)
                .collect(),
            other => panic!("{}: {key}: unsupported dtype {other:?}", self.name),
        };
        (view.shape().to_vec(), values)
    }

    fn values(&self, key: &str) -> Vec<f64> {
        self.get(key).1
    }

    /// A float32 tensor of rank `D`, optionally a slice `[i]` of the leading axis.
    fn tensor<const D: usize>(&self, key: &str, dev: &Device) -> Tensor<D> {
        let (shape, v) = self.get(key);
        assert_eq!(
            shape.len(),
            D,
            "{}: {key} has rank {}",
            self.name,
            shape.len()
        );
        let v: Vec<f32> = v.into_iter().map(|x| x as f32).collect();
        Tensor::from_data(TensorData::new(v, shape), dev)
    }
}

fn to_vec<const D: usize>(t: Tensor<D>) -> (Vec<usize>, Vec<f64>) {
    let shape = t.dims().to_vec();
    let v: Vec<f32> = t
        .into_data()
        .convert::<f32>()
        .try_to_vec()
        .expect("f32 data");
    (shape, v.into_iter().map(|x| x as f64).collect())
}

/// Largest `|a − b| / max(1, |b|)`; panics if shapes differ or anything is not finite.
fn max_rel_err(what: &str, got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: length {} vs {}",
        got.len(),
        want.len()
    );
    let mut worst = (0.0f64, 0usize);
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(a.is_finite(), "{what}: non-finite value {a} at {i}");
        let e = (a - b).abs() / b.abs().max(1.0);
        if e > worst.0 {
            worst = (e, i);
        }
    }
    if worst.0 > 0.0 {
        let i = worst.1;
        eprintln!(
            "  {what}: max rel err {:.3e} at flat index {i} (got {}, want {})",
            worst.0, got[i], want[i]
        );
    } else {
        eprintln!("  {what}: exact");
    }
    worst.0
}

/// Compares a tensor with golden tensor `key` (same shape) and returns the max error.
fn check<const D: usize>(g: &Golden, key: &str, got: Tensor<D>) -> f64 {
    let (shape, v) = to_vec(got);
    let (wshape, w) = g.get(key);
    assert_eq!(shape, wshape, "{}: {key}: shape", g.name);
    let e = max_rel_err(&format!("{}:{key}", g.name), &v, &w);
    assert!(e <= TOL, "{}: {key}: max rel err {e:.3e} > {TOL:e}", g.name);
    e
}

// ------------------------------------------------------------------------------------------------
// Setting block weights straight from D²HC keys (independent of the crate's checkpoint mapping).
// ------------------------------------------------------------------------------------------------

fn set_conv2d(c: &mut Conv2d, g: &Golden, key: &str, dev: &Device) {
    let w: Tensor<4> = g.tensor(&format!("{key}.weight"), dev);
    assert_eq!(w.dims(), c.weight.dims(), "{key}.weight shape");
    c.weight = Param::from_tensor(w);
    c.bias = Some(Param::from_tensor(g.tensor(&format!("{key}.bias"), dev)));
}

fn set_conv_t2d(c: &mut ConvTranspose2d, g: &Golden, key: &str, dev: &Device) {
    let w: Tensor<4> = g.tensor(&format!("{key}.weight"), dev);
    assert_eq!(w.dims(), c.weight.dims(), "{key}.weight shape");
    c.weight = Param::from_tensor(w);
    c.bias = Some(Param::from_tensor(g.tensor(&format!("{key}.bias"), dev)));
}

fn set_conv3d(c: &mut Conv3d, g: &Golden, key: &str, dev: &Device) {
    let w: Tensor<5> = g.tensor(&format!("{key}.weight"), dev);
    assert_eq!(w.dims(), c.weight.dims(), "{key}.weight shape");
    c.weight = Param::from_tensor(w);
    c.bias = Some(Param::from_tensor(g.tensor(&format!("{key}.bias"), dev)));
}

fn set_gn(n: &mut GroupNorm, g: &Golden, key: &str, dev: &Device) {
    n.gamma = Some(Param::from_tensor(g.tensor(&format!("{key}.weight"), dev)));
    n.beta = Some(Param::from_tensor(g.tensor(&format!("{key}.bias"), dev)));
}

fn set_convgnrelu(m: &mut awmvs_net::layers::ConvGnRelu, g: &Golden, key: &str, dev: &Device) {
    set_conv2d(&mut m.conv, g, &format!("{key}.0"), dev);
    set_gn(&mut m.gn, g, &format!("{key}.1"), dev);
}

fn drenet_from(g: &Golden, dev: &Device) -> DreNet {
    let mut m = DreNet::new(dev);
    set_convgnrelu(&mut m.conv0_0, g, "feature.conv0_0", dev);
    set_convgnrelu(&mut m.conv0_1, g, "feature.conv0_1", dev);
    set_convgnrelu(&mut m.conv0_2, g, "feature.conv0_2", dev);
    set_convgnrelu(&mut m.conv0_3, g, "feature.conv0_3", dev);
    set_convgnrelu(&mut m.conv1_1, g, "feature.conv1_1", dev);
    set_convgnrelu(&mut m.conv1_2, g, "feature.conv1_2", dev);
    set_convgnrelu(&mut m.conv2_1, g, "feature.conv2_1", dev);
    set_convgnrelu(&mut m.conv2_2, g, "feature.conv2_2", dev);
    set_conv2d(&mut m.conv, g, "feature.conv", dev);
    m
}

fn gatenet_from(g: &Golden, dev: &Device) -> GateNet {
    let mut m = GateNet::new(32, dev);
    set_convgnrelu(&mut m.conv0, g, "gatenet.0", dev);
    set_convgnrelu(&mut m.res.stem0, g, "gatenet.1.stem.0", dev);
    set_conv2d(&mut m.res.stem1, g, "gatenet.1.stem.1", dev);
    set_gn(&mut m.res.stem2, g, "gatenet.1.stem.2", dev);
    set_conv2d(&mut m.out, g, "gatenet.2", dev);
    m
}

fn cell_from(
    g: &Golden,
    k: usize,
    input_dim: usize,
    hidden_dim: usize,
    dev: &Device,
) -> ConvLstmCell {
    let mut m = ConvLstmCell::new(input_dim, hidden_dim, dev);
    set_conv2d(
        &mut m.conv,
        g,
        &format!("cost_regularization.cell_list.{k}.conv"),
        dev,
    );
    m
}

fn hu_lstm_from(g: &Golden, dev: &Device) -> HuLstm {
    let mut m = HuLstm::new(dev);
    for k in 0..5 {
        set_conv2d(
            &mut m.cell_list[k].conv,
            g,
            &format!("cost_regularization.cell_list.{k}.conv"),
            dev,
        );
    }
    set_conv_t2d(
        &mut m.deconv_0.conv,
        g,
        "cost_regularization.deconv_0.conv",
        dev,
    );
    set_gn(
        &mut m.deconv_0.gn,
        g,
        "cost_regularization.deconv_0.gn",
        dev,
    );
    set_conv_t2d(
        &mut m.deconv_1.conv,
        g,
        "cost_regularization.deconv_1.conv",
        dev,
    );
    set_gn(
        &mut m.deconv_1.gn,
        g,
        "cost_regularization.deconv_1.gn",
        dev,
    );
    set_conv2d(&mut m.conv_0, g, "cost_regularization.conv_0", dev);
    m
}

fn offset_head_from(g: &Golden, dev: &Device) -> OffsetHead {
    let mut m = OffsetHead::new(dev);
    set_conv3d(&mut m.conv0, g, "offset_head.conv0", dev);
    set_conv3d(&mut m.conv1, g, "offset_head.conv1", dev);
    m
}

// ------------------------------------------------------------------------------------------------
// Blocks
// ------------------------------------------------------------------------------------------------

#[test]
fn golden_files_are_small_and_complete() {
    let mut total = 0;
    for f in [
        "state_dict.safetensors",
        "warp.safetensors",
        "gate.safetensors",
        "convlstm_cell.safetensors",
        "hu_lstm_step.safetensors",
        "drenet.safetensors",
        "offset_head.safetensors",
        "cost.safetensors",
        "full_forward.safetensors",
        "kernels.safetensors",
        "photometric.safetensors",
    ] {
        let n = std::fs::metadata(data_dir().join(f)).unwrap().len();
        assert!(n < 1_000_000, "{f}: {n} bytes");
        total += n;
    }
    assert!(total < 6_000_000, "{total} bytes");
    let sd = Golden::open("state_dict.safetensors");
    let n: usize = sd
        .st()
        .tensors()
        .iter()
        .map(|(_, v)| v.shape().iter().product::<usize>())
        .sum();
    assert_eq!(n, 200_659, "parameter count of docs/network.md");
}

#[test]
fn drenet_matches_pytorch() {
    let dev = device();
    let g = Golden::open("drenet.safetensors");
    let net = drenet_from(&g, &dev);
    let out = net.forward(g.tensor::<4>("input", &dev));
    check(&g, "output", out);
}

#[test]
fn gate_matches_pytorch() {
    let dev = device();
    let g = Golden::open("gate.safetensors");
    let net = gatenet_from(&g, &dev);
    check(&g, "output", net.forward(g.tensor::<4>("input", &dev)));
}

#[test]
fn convlstm_cell_step_matches_pytorch() {
    let dev = device();
    let g = Golden::open("convlstm_cell.safetensors");
    for (k, input_dim, hidden_dim) in [(0usize, 32usize, 16usize), (4, 32, 8)] {
        let cell = cell_from(&g, k, input_dim, hidden_dim, &dev);
        let p = format!("cell{k}");
        let (h, c) = cell.forward(
            g.tensor::<4>(&format!("{p}.x"), &dev),
            g.tensor::<4>(&format!("{p}.h"), &dev),
            g.tensor::<4>(&format!("{p}.c"), &dev),
        );
        check(&g, &format!("{p}.h_next"), h);
        check(&g, &format!("{p}.c_next"), c);
    }
}

#[test]
fn hu_lstm_two_steps_match_pytorch() {
    let dev = device();
    let g = Golden::open("hu_lstm_step.safetensors");
    let net = hu_lstm_from(&g, &dev);
    let [b, _, h, w] = g.tensor::<4>("x1", &dev).dims();
    let mut state = HuLstmState::zeros(b, h, w, &dev);
    for step in 1..=2 {
        let x = g.tensor::<4>(&format!("x{step}"), &dev);
        let (logit, h4) = net.step(x, &mut state);
        check(&g, &format!("step{step}.logit"), logit);
        check(&g, &format!("step{step}.h4"), h4);
        for k in 0..5 {
            check(&g, &format!("step{step}.h{k}"), state.h[k].clone());
            check(&g, &format!("step{step}.c{k}"), state.c[k].clone());
        }
    }
}

#[test]
fn offset_head_matches_pytorch() {
    let dev = device();
    let g = Golden::open("offset_head.safetensors");
    let head = offset_head_from(&g, &dev);
    let raw = head.forward(g.tensor::<5>("states", &dev));
    check(&g, "raw", raw.clone());
    check(
        &g,
        "u_symmetric_half",
        bound_offset(raw.clone(), OffsetRange::SymmetricHalf),
    );
    check(
        &g,
        "u_zero_to_one",
        bound_offset(raw, OffsetRange::ZeroToOne),
    );
}

#[test]
fn offset_head_streaming_windows_match_pytorch() {
    // The streaming path (rings of 3) gives the same raw offsets as the 3-D conv over all slices.
    let dev = device();
    let g = Golden::open("offset_head.safetensors");
    let head = offset_head_from(&g, &dev);
    let states = g.tensor::<5>("states", &dev);
    let [b, c, d, h, w] = states.dims();
    let slice = |k: isize| -> Tensor<4> {
        if k < 0 || k >= d as isize {
            Tensor::zeros([b, c, h, w], &dev)
        } else {
            states.clone().narrow(2, k as usize, 1).squeeze_dim(2)
        }
    };
    let a: Vec<Tensor<4>> = (-1..=d as isize)
        .map(|k| {
            if k < 0 || k >= d as isize {
                Tensor::zeros([b, c, h, w], &dev)
            } else {
                head.stream_conv0(slice(k - 1), slice(k), slice(k + 1))
            }
        })
        .collect();
    let raws: Vec<Tensor<3>> = (0..d)
        .map(|k| head.stream_conv1(a[k].clone(), a[k + 1].clone(), a[k + 2].clone()))
        .collect();
    check(&g, "raw", Tensor::stack::<4>(raws, 1));
}

// ------------------------------------------------------------------------------------------------
// Warping and cost
// ------------------------------------------------------------------------------------------------

/// `[[f64; 3]; 3]` from a row-major slice.
fn rows3(v: &[f64]) -> [[f64; 3]; 3] {
    [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
}

fn camera(k: &[f64], r: &[f64], t: &[f64]) -> Camera {
    Camera::new(
        mat3_from_rows(rows3(k)),
        mat3_from_rows(rows3(r)),
        DVec3::new(t[0], t[1], t[2]),
    )
    .expect("golden camera")
}

#[test]
fn warp_matches_pytorch_grid_sample_align_corners() {
    let dev = device();
    let g = Golden::open("warp.safetensors");
    for case in ["a", "b"] {
        let cam = |which: &str| {
            camera(
                &g.values(&format!("{case}.K_{which}")),
                &g.values(&format!("{case}.R_{which}")),
                &g.values(&format!("{case}.t_{which}")),
            )
        };
        let (reference, src) = (cam("ref"), cam("src"));
        let depths = g.values(&format!("{case}.depths"));
        let (wshape, warped) = g.get(&format!("{case}.warped"));
        let [_, _, c, h, w] = wshape[..] else {
            panic!("warped shape {wshape:?}")
        };
        let us = g.values(&format!("{case}.u"));
        let vs = g.values(&format!("{case}.v"));
        let valid = g.values(&format!("{case}.valid"));
        let src_fea = g.tensor::<4>(&format!("{case}.src"), &dev);
        let per = c * h * w;
        let mut n_invalid = 0;
        for (i, &d) in depths.iter().enumerate() {
            // The grid in pixel coordinates (f64) and the validity mask p_z > 1e-6.
            let grid = sampling_grid_px(&reference, &src, d, h, w);
            let (mut gu, mut gv) = (Vec::new(), Vec::new());
            for (j, p) in grid.iter().enumerate() {
                let k = i * h * w + j;
                assert_eq!(
                    p.is_some(),
                    valid[k] == 1.0,
                    "case {case} depth {d} pixel {j}: validity"
                );
                if let Some([u, v]) = p {
                    gu.push((*u, us[k]));
                    gv.push((*v, vs[k]));
                } else {
                    n_invalid += 1;
                }
            }
            let (a, b): (Vec<f64>, Vec<f64>) = gu.into_iter().chain(gv).unzip();
            let e = max_rel_err(&format!("warp {case} d={d} grid px"), &a, &b);
            assert!(e <= 1e-9, "grid: {e:e}");
            // The warped features.
            let out = warp_features(
                src_fea.clone(),
                &[reference],
                &[src],
                Tensor::from_data(TensorData::new(vec![d as f32], [1]), &dev),
            )
            .unwrap();
            let (_, got) = to_vec(out);
            let e = max_rel_err(
                &format!("warp {case} d={d} features"),
                &got,
                &warped[i * per..(i + 1) * per],
            );
            assert!(e <= TOL, "warp {case} depth {d}: {e:e}");
        }
        if case == "b" {
            assert!(n_invalid > 0, "case b must exercise p_z <= 1e-6");
        }
    }
}

#[test]
fn gated_and_variance_cost_match_pytorch() {
    // Through the model's own CostAccumulator, one source at a time.
    let dev = device();
    let g = Golden::open("cost.safetensors");
    let gate = gatenet_from(&g, &dev);
    let reference = g.tensor::<4>("ref", &dev);
    let warped = g.tensor::<5>("warped", &dev);
    let [b, s, c, h, w] = warped.dims();
    check(
        &g,
        "gated",
        cost_of_stack(CostMode::Gated, &gate, reference.clone(), warped.clone()),
    );
    check(
        &g,
        "variance",
        cost_of_stack(CostMode::Variance, &gate, reference.clone(), warped.clone()),
    );
    // The per-view gate weights, as the cost uses them.
    let diff = warped - reference.unsqueeze_dim::<5>(1);
    let sq = (diff.clone() * diff).reshape([b * s, c, h, w]);
    check(
        &g,
        "gate_weights",
        gate.forward(sq).reshape([b, s, 1, h, w]),
    );
}

// ------------------------------------------------------------------------------------------------
// Full model, through the checkpoint loader
// ------------------------------------------------------------------------------------------------

fn loaded_net(config: NetConfig, dev: &Device) -> AwmvsNet {
    let mut net = AwmvsNet::new(config, dev).unwrap();
    let report = net
        .load_checkpoint(
            &data_dir().join("state_dict.safetensors"),
            &LoadOptions::default(),
        )
        .expect("golden state dict loads");
    assert!(
        report.missing_allowed.is_empty() && report.unused.is_empty(),
        "{report:?}"
    );
    net
}

fn full_batch(g: &Golden, run: &str, dev: &Device) -> MvsBatch {
    let images = g.tensor::<5>("images", dev);
    let [b, v, _, _, _] = images.dims();
    let (k, r, t) = (g.values("K"), g.values("R"), g.values("t"));
    let cameras = (0..b)
        .map(|bi| {
            (0..v)
                .map(|vi| {
                    let i = bi * v + vi;
                    camera(
                        &k[9 * i..9 * i + 9],
                        &r[9 * i..9 * i + 9],
                        &t[3 * i..3 * i + 3],
                    )
                })
                .collect()
        })
        .collect();
    let (dshape, dv) = g.get(&format!("{run}.depth_values"));
    let depths: Vec<Vec<f64>> = dv.chunks(dshape[1]).map(<[f64]>::to_vec).collect();
    let planes = HypothesisPlanes::from_depths(&depths, dev).unwrap();
    MvsBatch::new(images, cameras, planes).unwrap()
}

/// Compares a depth map, skipping the pixels whose two best logits are within 1e-4 (their
/// argmax may legitimately flip under f32 rounding, ~1e-5 here); at most 2% may be skipped.
fn check_depth(g: &Golden, key: &str, run: &str, got: Tensor<3>) -> f64 {
    let (shape, v) = to_vec(got);
    let (wshape, w) = g.get(key);
    assert_eq!(shape, wshape, "{key}: shape");
    let gap = g.values(&format!("{run}.top2_gap"));
    let keep: Vec<usize> = (0..w.len()).filter(|&i| gap[i] >= 1e-4).collect();
    assert!(keep.len() * 50 >= w.len() * 49, "{key}: too many near-ties");
    let a: Vec<f64> = keep.iter().map(|&i| v[i]).collect();
    let b: Vec<f64> = keep.iter().map(|&i| w[i]).collect();
    let e = max_rel_err(
        &format!(
            "{}:{key} ({} near-tie pixels skipped)",
            g.name,
            w.len() - keep.len()
        ),
        &a,
        &b,
    );
    assert!(e <= TOL, "{key}: max rel err {e:.3e}");
    e
}

const RUNS: [&str; 2] = ["uniform", "inverse_reversed"];

#[test]
fn full_forward_train_matches_pytorch() {
    let dev = device();
    let g = Golden::open("full_forward.safetensors");
    let net = loaded_net(NetConfig::default(), &dev);
    let net_z1 = loaded_net(
        NetConfig {
            offset_range: OffsetRange::ZeroToOne,
            ..NetConfig::default()
        },
        &dev,
    );
    for run in RUNS {
        let batch = full_batch(&g, run, &dev);
        let out = net.forward_train(&batch).unwrap();
        check(&g, &format!("{run}.logits"), out.logits);
        check(&g, &format!("{run}.prob"), out.prob);
        check(&g, &format!("{run}.offset_units"), out.offset_units);
        check(&g, &format!("{run}.confidence"), out.confidence);
        check(&g, &format!("{run}.expectation"), out.expectation);
        check_depth(&g, &format!("{run}.depth"), run, out.depth);
        let out = net_z1.forward_train(&batch).unwrap();
        check_depth(&g, &format!("{run}.depth_zero_to_one"), run, out.depth);
    }
}

#[test]
fn full_streaming_inference_matches_pytorch() {
    let dev = device();
    let g = Golden::open("full_forward.safetensors");
    let net = loaded_net(NetConfig::default(), &dev);
    for run in RUNS {
        let batch = full_batch(&g, run, &dev);
        let out = net.infer_streaming(&batch).unwrap();
        check(&g, &format!("{run}.confidence"), out.confidence);
        check(&g, &format!("{run}.expectation"), out.expectation);
        check_depth(&g, &format!("{run}.depth"), run, out.depth);
    }
}

#[test]
fn checkpoint_loader_maps_every_d2hc_key() {
    // Load the golden state dict, save it back with PyTorch names: same keys, same values.
    let dev = device();
    let net = loaded_net(NetConfig::default(), &dev);
    assert_eq!(net.backbone_params(), 198_706);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("roundtrip.safetensors");
    net.save_safetensors(&path).unwrap();
    let want = Golden::open("state_dict.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let got = SafeTensors::deserialize(&bytes).unwrap();
    let mut got_names: Vec<&str> = got.names();
    let want_st = want.st();
    let mut want_names: Vec<&str> = want_st.names();
    got_names.sort_unstable();
    want_names.sort_unstable();
    assert_eq!(got_names, want_names);
    for name in want_names {
        let (shape, w) = want.get(name);
        let view = got.tensor(name).unwrap();
        assert_eq!(view.shape(), &shape[..], "{name}");
        assert_eq!(view.dtype(), Dtype::F32, "{name}");
        let v: Vec<f64> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64)
            .collect();
        assert_eq!(v, w, "{name}: values changed in the round trip");
    }
    // And the blocks loaded by the checkpoint loader equal those set straight from the keys.
    let g = Golden::open("drenet.safetensors");
    check(
        &g,
        "output",
        net.feature.forward(g.tensor::<4>("input", &dev)),
    );
}

/// By hand: `python tests/golden/make_golden.py --pth DIR`, then
/// `AWMVS_GOLDEN_PTH=DIR/checkpoint.pth cargo test -p awmvs-net --release --test golden -- --ignored`.
#[test]
#[ignore = "needs a .pth written by make_golden.py --pth (pickles are not committed)"]
fn pth_checkpoint_matches_pytorch() {
    let path =
        std::env::var("AWMVS_GOLDEN_PTH").expect("set AWMVS_GOLDEN_PTH to the checkpoint.pth");
    let dev = device();
    let mut net = AwmvsNet::new(NetConfig::default(), &dev).unwrap();
    let options = LoadOptions {
        top_level_key: Some("model".into()),
        ..LoadOptions::default()
    };
    net.load_checkpoint(std::path::Path::new(&path), &options)
        .unwrap();
    let g = Golden::open("full_forward.safetensors");
    let out = net.forward_train(&full_batch(&g, "uniform", &dev)).unwrap();
    check(&g, "uniform.logits", out.logits);
    check(&g, "uniform.offset_units", out.offset_units);
}

// ------------------------------------------------------------------------------------------------
// Our own kernels (awmvs_net::kernels) against PyTorch and against burn's own ops, values and
// gradients, through autodiff on flex (tests/golden/make_golden_kernels.py).
// ------------------------------------------------------------------------------------------------

/// Number of conv cases in kernels.safetensors.
const KERNEL_CONV_CASES: usize = 6;

#[test]
fn conv2d_kernel_matches_pytorch_and_burn_values_and_gradients() {
    let g = Golden::open("kernels.safetensors");
    let dev = Device::flex().autodiff();
    for i in 0..KERNEL_CONV_CASES {
        let key = |k: &str| format!("conv{i}.{k}");
        let meta = g.values(&key("meta"));
        let (d, p) = (meta[0] as usize, meta[1] as usize);
        let w: Tensor<4> = g.tensor(&key("weight"), &dev);
        let [c_out, c_in, k, _] = w.dims();
        let mut conv = burn::nn::conv::Conv2dConfig::new([c_in, c_out], [k, k])
            .with_dilation([d, d])
            .with_padding(burn::nn::PaddingConfig2d::Explicit(p, p, p, p))
            .init(&dev);
        conv.weight = Param::from_tensor(w);
        conv.bias = Some(Param::from_tensor(g.tensor(&key("bias"), &dev)));
        let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
        let run = |ours: bool| {
            let x: Tensor<4> = g.tensor::<4>(&key("x"), &dev).require_grad();
            let out = if ours {
                awmvs_net::kernels::conv2d(&conv, x.clone())
            } else {
                conv.forward(x.clone())
            };
            let grads = (out.clone() * dout.clone()).sum().backward();
            let dx = x.grad(&grads).expect("dx");
            let dw = conv.weight.grad(&grads).expect("dweight");
            let db = conv.bias.as_ref().unwrap().grad(&grads).expect("dbias");
            (out.inner(), dx, dw, db)
        };
        let (out, dx, dw, db) = run(true);
        check(&g, &key("out"), out.clone());
        check(&g, &key("dx"), dx.clone());
        check(&g, &key("dweight"), dw.clone());
        check(&g, &key("dbias"), db.clone());
        // burn's own op on the same inputs agrees to float32 rounding.
        let (b_out, b_dx, b_dw, b_db) = run(false);
        for (what, a, b) in [
            ("out", to_vec(out).1, to_vec(b_out).1),
            ("dx", to_vec(dx).1, to_vec(b_dx).1),
            ("dweight", to_vec(dw).1, to_vec(b_dw).1),
        ] {
            let e = max_rel_err(&format!("conv{i} {what} vs burn"), &a, &b);
            assert!(e <= TOL, "conv{i} {what}: ours vs burn {e:.3e}");
        }
        let e = max_rel_err(
            &format!("conv{i} dbias vs burn"),
            &to_vec(db).1,
            &to_vec(b_db).1,
        );
        assert!(e <= TOL, "conv{i} dbias: ours vs burn {e:.3e}");
    }
}

/// Number of cases in deconv.safetensors (tests/golden/make_golden_deconv.py).
const DECONV_CASES: usize = 4;

#[test]
fn deconv_kernel_matches_pytorch_and_burn_values_and_gradients() {
    // The HU-LSTM's ConvTranspose2d(k3, s2, p1, op1) as phases on our conv2d
    // (kernels/deconv.rs), on a tape, under checkpointing and without a tape.
    let g = Golden::open("deconv.safetensors");
    for dev in [
        Device::flex().autodiff(),
        Device::flex().autodiff().gradient_checkpointing(),
        Device::flex(),
    ] {
        for i in 0..DECONV_CASES {
            let key = |k: &str| format!("deconv{i}.{k}");
            let w: Tensor<4> = g.tensor(&key("weight"), &dev);
            let [c_in, c_out, _, _] = w.dims();
            let mut conv = burn::nn::conv::ConvTranspose2dConfig::new([c_in, c_out], [3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1])
                .with_padding_out([1, 1])
                .init(&dev);
            conv.weight = Param::from_tensor(w);
            conv.bias = Some(Param::from_tensor(g.tensor(&key("bias"), &dev)));
            assert!(awmvs_net::kernels::deconv::applies(&conv));
            if !dev.is_autodiff() {
                let x: Tensor<4> = g.tensor(&key("x"), &dev);
                check(
                    &g,
                    &key("out"),
                    awmvs_net::kernels::conv_transpose2d_x2(&conv, x),
                );
                continue;
            }
            let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
            let run = |ours: bool| {
                let x: Tensor<4> = g.tensor::<4>(&key("x"), &dev).require_grad();
                let out = if ours {
                    awmvs_net::kernels::conv_transpose2d_x2(&conv, x.clone())
                } else {
                    conv.forward(x.clone())
                };
                let grads = (out.clone() * dout.clone()).sum().backward();
                let dx = x.grad(&grads).expect("dx");
                let dw = conv.weight.grad(&grads).expect("dweight");
                let db = conv.bias.as_ref().unwrap().grad(&grads).expect("dbias");
                (out.inner(), dx, dw, db)
            };
            let (out, dx, dw, db) = run(true);
            check(&g, &key("out"), out.clone());
            check(&g, &key("dx"), dx.clone());
            check(&g, &key("dweight"), dw.clone());
            check(&g, &key("dbias"), db.clone());
            let (b_out, b_dx, b_dw, b_db) = run(false);
            for (what, a, b) in [
                ("out", to_vec(out).1, to_vec(b_out).1),
                ("dx", to_vec(dx).1, to_vec(b_dx).1),
                ("dweight", to_vec(dw).1, to_vec(b_dw).1),
                ("dbias", to_vec(db).1, to_vec(b_db).1),
            ] {
                let e = max_rel_err(&format!("deconv{i} {what} vs burn"), &a, &b);
                assert!(e <= TOL, "deconv{i} {what}: ours vs burn {e:.3e}");
            }
        }
    }
}

/// Cases in `maxpool.safetensors`; the last has ties.
const MAXPOOL_CASES: usize = 4;

#[test]
fn max_pool_kernel_matches_pytorch_and_burn_values_and_gradients() {
    // The HU-LSTM's 2x2, stride-2 max pool (kernels/max_pool.rs), on a tape, under
    // checkpointing and without one; odd sizes, and ties (the first maximum takes the
    // gradient, as in PyTorch; burn's op is compared on the cases without ties).
    let g = Golden::open("maxpool.safetensors");
    for dev in [
        Device::flex().autodiff(),
        Device::flex().autodiff().gradient_checkpointing(),
        Device::flex(),
    ] {
        for i in 0..MAXPOOL_CASES {
            let key = |k: &str| format!("maxpool{i}.{k}");
            if !dev.is_autodiff() {
                let x: Tensor<4> = g.tensor(&key("x"), &dev);
                check(&g, &key("out"), awmvs_net::kernels::max_pool2x2(x));
                continue;
            }
            let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
            let run = |ours: bool| {
                let x: Tensor<4> = g.tensor::<4>(&key("x"), &dev).require_grad();
                let out = if ours {
                    awmvs_net::kernels::max_pool2x2(x.clone())
                } else {
                    burn::tensor::module::max_pool2d(
                        x.clone(),
                        burn::tensor::ops::MaxPoolOptions::new([2, 2]),
                    )
                };
                let grads = (out.clone() * dout.clone()).sum().backward();
                (out.inner(), x.grad(&grads).expect("dx"))
            };
            let (out, dx) = run(true);
            check(&g, &key("out"), out.clone());
            check(&g, &key("dx"), dx.clone());
            if i + 1 < MAXPOOL_CASES {
                let (b_out, b_dx) = run(false);
                for (what, a, b) in [
                    ("out", to_vec(out).1, to_vec(b_out).1),
                    ("dx", to_vec(dx).1, to_vec(b_dx).1),
                ] {
                    let e = max_rel_err(&format!("maxpool{i} {what} vs burn"), &a, &b);
                    assert!(e <= TOL, "maxpool{i} {what}: ours vs burn {e:.3e}");
                }
            }
        }
    }
}

#[test]
fn conv2d_kernel_runs_without_a_tape_and_under_checkpointing() {
    // The plain flex path (streaming inference) and the checkpointed tape give the same numbers.
    let g = Golden::open("kernels.safetensors");
    let key = |k: &str| format!("conv0.{k}");
    for dev in [
        Device::flex(),
        Device::flex().autodiff().gradient_checkpointing(),
    ] {
        let w: Tensor<4> = g.tensor(&key("weight"), &dev);
        let [c_out, c_in, k, _] = w.dims();
        let mut conv = burn::nn::conv::Conv2dConfig::new([c_in, c_out], [k, k])
            .with_padding(burn::nn::PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&dev);
        conv.weight = Param::from_tensor(w);
        conv.bias = Some(Param::from_tensor(g.tensor(&key("bias"), &dev)));
        let x: Tensor<4> = g.tensor::<4>(&key("x"), &dev);
        if dev.is_autodiff() {
            let x = x.require_grad();
            let out = awmvs_net::kernels::conv2d(&conv, x.clone());
            let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
            let grads = (out.clone() * dout).sum().backward();
            check(&g, &key("out"), out.inner());
            check(&g, &key("dx"), x.grad(&grads).expect("dx"));
            check(
                &g,
                &key("dweight"),
                conv.weight.grad(&grads).expect("dweight"),
            );
        } else {
            check(&g, &key("out"), awmvs_net::kernels::conv2d(&conv, x));
        }
    }
}

#[test]
fn grid_sample_kernel_matches_pytorch_and_burn_values_and_gradients() {
    let g = Golden::open("kernels.safetensors");
    let dev = Device::flex().autodiff();
    let dout: Tensor<4> = g.tensor("grid.dout", &dev);
    let run = |ours: bool| {
        let src: Tensor<4> = g.tensor::<4>("grid.src", &dev).require_grad();
        let grid: Tensor<4> = g.tensor::<4>("grid.grid", &dev).require_grad();
        let out = if ours {
            awmvs_net::kernels::grid_sample_bilinear_zeros(src.clone(), grid.clone())
        } else {
            let options = burn::tensor::ops::GridSampleOptions::new(
                burn::tensor::ops::InterpolateMode::Bilinear,
            )
            .with_padding_mode(burn::tensor::ops::GridSamplePaddingMode::Zeros)
            .with_align_corners(true);
            src.clone().grid_sample_2d(grid.clone(), options)
        };
        let grads = (out.clone() * dout.clone()).sum().backward();
        (
            out.inner(),
            src.grad(&grads).expect("dsrc"),
            grid.grad(&grads).expect("dgrid"),
        )
    };
    let (out, dsrc, dgrid) = run(true);
    check(&g, "grid.out", out.clone());
    check(&g, "grid.dsrc", dsrc.clone());
    check(&g, "grid.dgrid", dgrid.clone());
    let (b_out, b_dsrc, b_dgrid) = run(false);
    for (what, a, b) in [
        ("out", to_vec(out).1, to_vec(b_out).1),
        ("dsrc", to_vec(dsrc).1, to_vec(b_dsrc).1),
        ("dgrid", to_vec(dgrid).1, to_vec(b_dgrid).1),
    ] {
        let e = max_rel_err(&format!("grid {what} vs burn"), &a, &b);
        assert!(e <= TOL, "grid {what}: ours vs burn {e:.3e}");
    }
    // Without a tape too.
    let flex = Device::flex();
    check(
        &g,
        "grid.out",
        awmvs_net::kernels::grid_sample_bilinear_zeros(
            g.tensor("grid.src", &flex),
            g.tensor("grid.grid", &flex),
        ),
    );
}

#[test]
fn lstm_gate_kernels_match_pytorch_and_burn_values_and_gradients() {
    let g = Golden::open("kernels.safetensors");
    let dev = Device::flex().autodiff();
    let (dh, dc): (Tensor<4>, Tensor<4>) = (g.tensor("lstm.dh", &dev), g.tensor("lstm.dc", &dev));
    let run = |ours: bool| {
        let gates: Tensor<4> = g.tensor::<4>("lstm.gates", &dev).require_grad();
        let c: Tensor<4> = g.tensor::<4>("lstm.c", &dev).require_grad();
        let (h_next, c_next) = if ours {
            awmvs_net::kernels::lstm_update(gates.clone(), c.clone())
        } else {
            // burn's elementwise ops, the formula of D²HC's ConvLSTMCell.
            let n = c.dims()[1];
            let gate = |k: usize| gates.clone().narrow(1, k * n, n);
            let s = burn::tensor::activation::sigmoid;
            let c_next = s(gate(1)) * c.clone() + s(gate(0)) * gate(3).tanh();
            (s(gate(2)) * c_next.clone().tanh(), c_next)
        };
        let loss = (h_next.clone() * dh.clone()).sum() + (c_next.clone() * dc.clone()).sum();
        let grads = loss.backward();
        (
            h_next.inner(),
            c_next.inner(),
            gates.grad(&grads).expect("dgates"),
            c.grad(&grads).expect("dc"),
        )
    };
    let (h, c, dgates, dc_prev) = run(true);
    check(&g, "lstm.h_next", h.clone());
    check(&g, "lstm.c_next", c.clone());
    check(&g, "lstm.dgates", dgates.clone());
    check(&g, "lstm.dc_prev", dc_prev.clone());
    let (bh, bc, bdg, bdc) = run(false);
    for (what, a, b) in [
        ("h_next", to_vec(h).1, to_vec(bh).1),
        ("c_next", to_vec(c).1, to_vec(bc).1),
        ("dgates", to_vec(dgates).1, to_vec(bdg).1),
        ("dc_prev", to_vec(dc_prev).1, to_vec(bdc).1),
    ] {
        let e = max_rel_err(&format!("lstm {what} vs burn"), &a, &b);
        assert!(e <= TOL, "lstm {what}: ours vs burn {e:.3e}");
    }
    // Without a tape too.
    let flex = Device::flex();
    let (h, c) =
        awmvs_net::kernels::lstm_update(g.tensor("lstm.gates", &flex), g.tensor("lstm.c", &flex));
    check(&g, "lstm.h_next", h);
    check(&g, "lstm.c_next", c);
}

#[test]
fn conv3d_through_the_conv2d_kernel_matches_pytorch_and_burn_values_and_gradients() {
    let g = Golden::open("kernels.safetensors");
    let dev = Device::flex().autodiff();
    let mut conv = burn::nn::conv::Conv3dConfig::new([3, 2], [3, 3, 3])
        .with_padding(burn::nn::PaddingConfig3d::Explicit(1, 1, 1))
        .init(&dev);
    conv.weight = Param::from_tensor(g.tensor("conv3d.weight", &dev));
    conv.bias = Some(Param::from_tensor(g.tensor("conv3d.bias", &dev)));
    let dout: Tensor<5> = g.tensor("conv3d.dout", &dev);
    let run = |ours: bool| {
        let x: Tensor<5> = g.tensor::<5>("conv3d.x", &dev).require_grad();
        let out = if ours {
            awmvs_net::kernels::conv3d(&conv, x.clone())
        } else {
            conv.forward(x.clone())
        };
        let grads = (out.clone() * dout.clone()).sum().backward();
        (
            out.inner(),
            x.grad(&grads).expect("dx"),
            conv.weight.grad(&grads).expect("dweight"),
            conv.bias.as_ref().unwrap().grad(&grads).expect("dbias"),
        )
    };
    let (out, dx, dw, db) = run(true);
    check(&g, "conv3d.out", out.clone());
    check(&g, "conv3d.dx", dx.clone());
    check(&g, "conv3d.dweight", dw.clone());
    check(&g, "conv3d.dbias", db.clone());
    let (bo, bdx, bdw, bdb) = run(false);
    for (what, a, b) in [
        ("out", to_vec(out).1, to_vec(bo).1),
        ("dx", to_vec(dx).1, to_vec(bdx).1),
        ("dweight", to_vec(dw).1, to_vec(bdw).1),
        ("dbias", to_vec(db).1, to_vec(bdb).1),
    ] {
        let e = max_rel_err(&format!("conv3d {what} vs burn"), &a, &b);
        assert!(e <= TOL, "conv3d {what}: ours vs burn {e:.3e}");
    }
    // The streaming form: the middle output slice of a window of three slices (depth 1..4 of
    // x, so the window needs no depth padding) is output slice 2.
    let flex = Device::flex();
    let mut conv_f = burn::nn::conv::Conv3dConfig::new([3, 2], [3, 3, 3])
        .with_padding(burn::nn::PaddingConfig3d::Explicit(1, 1, 1))
        .init(&flex);
    conv_f.weight = Param::from_tensor(g.tensor("conv3d.weight", &flex));
    conv_f.bias = Some(Param::from_tensor(g.tensor("conv3d.bias", &flex)));
    let x: Tensor<5> = g.tensor("conv3d.x", &flex);
    let mid = awmvs_net::kernels::conv3d_middle_slice(&conv_f, x.narrow(2, 1, 3));
    let (_, want) = g.get("conv3d.out");
    let [n, c, d, h, w] = [2, 2, 5, 7, 9];
    let want_mid: Vec<f64> = (0..n * c)
        .flat_map(|nc| want[(nc * d + 2) * h * w..(nc * d + 3) * h * w].to_vec())
        .collect();
    let e = max_rel_err("conv3d middle slice", &to_vec(mid).1, &want_mid);
    assert!(e <= TOL, "conv3d middle slice {e:.3e}");
}

#[test]
fn group_norm_kernel_matches_pytorch_and_burn_values_and_gradients() {
    let g = Golden::open("kernels.safetensors");
    let dev = Device::flex().autodiff();
    for (name, relu) in [("gn", false), ("gn_relu", true)] {
        let key = |k: &str| format!("{name}.{k}");
        let mut gn = burn::nn::GroupNormConfig::new(2, 8)
            .with_epsilon(1e-5)
            .init(&dev);
        gn.gamma = Some(Param::from_tensor(g.tensor(&key("gamma"), &dev)));
        gn.beta = Some(Param::from_tensor(g.tensor(&key("beta"), &dev)));
        let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
        let run = |ours: bool| {
            let x: Tensor<4> = g.tensor::<4>(&key("x"), &dev).require_grad();
            let out = if ours {
                awmvs_net::kernels::group_norm(&gn, x.clone(), relu)
            } else {
                let y = gn.forward(x.clone());
                if relu {
                    burn::tensor::activation::relu(y)
                } else {
                    y
                }
            };
            let grads = (out.clone() * dout.clone()).sum().backward();
            (
                out.inner(),
                x.grad(&grads).expect("dx"),
                gn.gamma.as_ref().unwrap().grad(&grads).expect("dgamma"),
                gn.beta.as_ref().unwrap().grad(&grads).expect("dbeta"),
            )
        };
        let (out, dx, dgm, dbt) = run(true);
        check(&g, &key("out"), out.clone());
        check(&g, &key("dx"), dx.clone());
        check(&g, &key("dgamma"), dgm.clone());
        check(&g, &key("dbeta"), dbt.clone());
        let (bo, bdx, bdg, bdb) = run(false);
        for (what, a, b) in [
            ("out", to_vec(out).1, to_vec(bo).1),
            ("dx", to_vec(dx).1, to_vec(bdx).1),
            ("dgamma", to_vec(dgm).1, to_vec(bdg).1),
            ("dbeta", to_vec(dbt).1, to_vec(bdb).1),
        ] {
            let e = max_rel_err(&format!("{name} {what} vs burn"), &a, &b);
            assert!(e <= TOL, "{name} {what}: ours vs burn {e:.3e}");
        }
    }
}

#[test]
fn photometric_loss_matches_pytorch_values_and_gradients() {
    let dev = Device::flex().autodiff();
    let g = Golden::open("photometric.safetensors");
    let (k, r, t) = (g.values("K"), g.values("R"), g.values("t"));
    let cameras: Vec<Vec<Camera>> = (0..2)
        .map(|i| {
            (0..3)
                .map(|j| {
                    let n = i * 3 + j;
                    camera(
                        &k[n * 9..n * 9 + 9],
                        &r[n * 9..n * 9 + 9],
                        &t[n * 3..n * 3 + 3],
                    )
                })
                .collect()
        })
        .collect();
    for (case, ssim_weight, smoothness_weight, min_over_sources) in
        [("min", 0.85, 1e-3, true), ("mean", 0.5, 0.1, false)]
    {
        let images: Tensor<5> = g.tensor::<5>("images", &dev).require_grad();
        let depth: Tensor<3> = g.tensor::<3>("depth", &dev).require_grad();
        let cfg = PhotometricConfig {
            ssim_weight,
            smoothness_weight,
            min_over_sources,
        };
        let out = photometric_loss(&images, &cameras, depth.clone(), &cfg).unwrap();
        check(
            &g,
            &format!("{case}.reprojection"),
            out.reprojection.clone(),
        );
        check(&g, &format!("{case}.smoothness"), out.smoothness.clone());
        check(&g, &format!("{case}.total"), out.total.clone());
        let grads = out.total.backward();
        check(
            &g,
            &format!("{case}.grad_depth"),
            depth.grad(&grads).expect("ddepth"),
        );
        check(
            &g,
            &format!("{case}.grad_images"),
            images.grad(&grads).expect("dimages"),
        );
    }
}

/// Cases in `costterms.safetensors`: elementwise (`sqdiff`, `gatescale`) and grids.
const COSTTERM_CASES: usize = 3;
const PLANEGRID_CASES: usize = 2;

/// Checks a two-input kernel (`ours`) against golden case `pre` of `g` (inputs `names[0..2]`,
/// their gradients `names[2..4]`, `out`, `dout`) and against burn's ops (`burn`): values, and
/// on a tape both gradients.
fn binary_kernel_matches(
    g: &Golden,
    dev: &Device,
    pre: &str,
    names: [&str; 4],
    ours: fn(Tensor<4>, Tensor<4>) -> Tensor<4>,
    burn: fn(Tensor<4>, Tensor<4>) -> Tensor<4>,
) {
    let key = |k: &str| format!("{pre}.{k}");
    let tape = dev.is_autodiff();
    let run = |op: fn(Tensor<4>, Tensor<4>) -> Tensor<4>| {
        let mut x: Tensor<4> = g.tensor(&key(names[0]), dev);
        let mut y: Tensor<4> = g.tensor(&key(names[1]), dev);
        if tape {
            (x, y) = (x.require_grad(), y.require_grad());
        }
        let out = op(x.clone(), y.clone());
        if !tape {
            return vec![to_vec(out).1];
        }
        let dout: Tensor<4> = g.tensor(&key("dout"), dev);
        let grads = (out.clone() * dout).sum().backward();
        vec![
            to_vec(out.inner()).1,
            to_vec(x.grad(&grads).expect("first input's gradient")).1,
            to_vec(y.grad(&grads).expect("second input's gradient")).1,
        ]
    };
    let (a, b) = (run(ours), run(burn));
    for (k, (o, r)) in ["out", names[2], names[3]].iter().zip(a.into_iter().zip(b)) {
        let e = max_rel_err(&key(k), &o, &g.values(&key(k)));
        assert!(e <= TOL, "{}: {e:.3e}", key(k));
        let e = max_rel_err(&format!("{} vs burn", key(k)), &o, &r);
        assert!(e <= TOL, "{}: ours vs burn {e:.3e}", key(k));
    }
}

#[test]
fn cost_terms_and_plane_grid_match_pytorch_and_burn_values_and_gradients() {
    // The gated cost's `(a − b)²` and `sq·(1 + w)` (kernels/cost_terms.rs) and the sweep's
    // sampling grid (kernels/plane_grid.rs), on a tape, under checkpointing and without one;
    // odd sizes, points behind the camera. Each is also compared with burn's own ops.
    let g = Golden::open("costterms.safetensors");
    let agree = |what: &str, a: Vec<f64>, b: Vec<f64>| {
        let e = max_rel_err(&format!("{what} vs burn"), &a, &b);
        assert!(e <= TOL, "{what}: ours vs burn {e:.3e}");
    };
    for dev in [
        Device::flex().autodiff(),
        Device::flex().autodiff().gradient_checkpointing(),
        Device::flex(),
    ] {
        let tape = dev.is_autodiff();
        for i in 0..COSTTERM_CASES {
            binary_kernel_matches(
                &g,
                &dev,
                &format!("sqdiff{i}"),
                ["a", "b", "da", "db"],
                awmvs_net::kernels::sq_diff,
                |a, b| {
                    let diff = a - b;
                    diff.clone() * diff
                },
            );
            binary_kernel_matches(
                &g,
                &dev,
                &format!("gatescale{i}"),
                ["sq", "w", "dsq", "dw"],
                awmvs_net::kernels::gate_scale,
                |sq, w| sq * w.add_scalar(1.0),
            );
        }
        for i in 0..PLANEGRID_CASES {
            let key = |k: &str| format!("planegrid{i}.{k}");
            let run = |ours: bool| {
                let mut a: Tensor<4> = g.tensor(&key("a"), &dev);
                let mut b: Tensor<4> = g.tensor(&key("b"), &dev);
                let mut d: Tensor<1> = g.tensor(&key("d"), &dev);
                if tape {
                    (a, b, d) = (a.require_grad(), b.require_grad(), d.require_grad());
                }
                let out = if ours {
                    awmvs_net::kernels::plane_grid(&a, &b, &d, 1e-6, -4.0)
                        .expect("the kernel applies on flex")
                } else {
                    {
                        let n = d.dims()[0];
                        awmvs_net::warp::grid_by_ops(&a, &b, d.clone().reshape([n, 1, 1, 1]))
                    }
                };
                if !tape {
                    return vec![to_vec(out).1];
                }
                let dout: Tensor<4> = g.tensor(&key("dout"), &dev);
                let grads = (out.clone() * dout).sum().backward();
                vec![
                    to_vec(out.inner()).1,
                    to_vec(a.grad(&grads).expect("da")).1,
                    to_vec(b.grad(&grads).expect("db")).1,
                    to_vec(d.grad(&grads).expect("dd")).1,
                ]
            };
            let (ours, burn) = (run(true), run(false));
            for (k, (o, b)) in ["out", "da", "db", "dd"]
                .iter()
                .zip(ours.into_iter().zip(burn))
            {
                let e = max_rel_err(&key(k), &o, &g.values(&key(k)));
                assert!(e <= TOL, "{}: {e:.3e}", key(k));
                agree(&key(k), o, b);
            }
        }
    }
}
