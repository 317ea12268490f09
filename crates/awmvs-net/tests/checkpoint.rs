//! Checkpoints: D²HC key names, safetensors round trip, D²HC layouts, and errors that list
//! every missing or mis-shaped key.

mod common;

use awmvs_net::burn::tensor::Device;
use awmvs_net::checkpoint::{average_safetensors, expected_keys, torch_key};
use awmvs_net::{AwmvsNet, LoadOptions, NetConfig, NetError};
use common::{host, max_abs_diff, random_batch};
use std::collections::BTreeMap;
use std::path::Path;

type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// Minimal safetensors reader (F32 only), to inspect what we write.
fn read_st(path: &Path) -> Tensors {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut out = Tensors::new();
    for (k, v) in header.as_object().unwrap() {
        if k == "__metadata__" {
            continue;
        }
        assert_eq!(v["dtype"], "F32", "{k}");
        let shape: Vec<usize> = v["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        let off = v["data_offsets"].as_array().unwrap();
        let (a, b) = (
            off[0].as_u64().unwrap() as usize,
            off[1].as_u64().unwrap() as usize,
        );
        let vals = data[a..b]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        out.insert(k.clone(), (shape, vals));
    }
    out
}

/// Minimal safetensors writer (F32 only), to build foreign and broken checkpoints.
fn write_st(path: &Path, tensors: &Tensors) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (k, (shape, vals)) in tensors {
        let start = data.len();
        for v in vals {
            data.extend_from_slice(&v.to_le_bytes());
        }
        header.insert(
            k.clone(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}),
        );
    }
    let mut h = serde_json::to_vec(&serde_json::Value::Object(header)).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut bytes = (h.len() as u64).to_le_bytes().to_vec();
    bytes.extend(h);
    bytes.extend(data);
    std::fs::write(path, bytes).unwrap();
}

fn net(seed: u64, device: &Device) -> AwmvsNet {
    device.seed(seed);
    AwmvsNet::new(NetConfig::default(), device).unwrap()
}

#[test]
fn expected_keys_are_d2hc_names_with_the_documented_shapes() {
    let device = Device::flex();
    let keys: BTreeMap<String, Vec<usize>> = expected_keys(&net(0, &device)).into_iter().collect();
    let total: usize = keys.values().map(|s| s.iter().product::<usize>()).sum();
    assert_eq!(total, 200_659);
    let want: &[(&str, &[usize])] = &[
        ("feature.conv0_0.0.weight", &[16, 3, 3, 3]),
        ("feature.conv0_0.1.weight", &[16]),
        ("feature.conv0_0.1.bias", &[16]),
        ("feature.conv2_2.0.bias", &[32]),
        ("feature.conv.weight", &[32, 96, 3, 3]),
        ("gatenet.0.0.weight", &[4, 32, 3, 3]),
        ("gatenet.0.1.weight", &[4]),
        ("gatenet.1.stem.0.0.weight", &[4, 4, 1, 1]),
        ("gatenet.1.stem.0.1.bias", &[4]),
        ("gatenet.1.stem.1.weight", &[4, 4, 1, 1]),
        ("gatenet.1.stem.2.weight", &[4]),
        ("gatenet.2.weight", &[1, 4, 1, 1]),
        (
            "cost_regularization.cell_list.0.conv.weight",
            &[64, 48, 3, 3],
        ),
        (
            "cost_regularization.cell_list.4.conv.weight",
            &[32, 40, 3, 3],
        ),
        ("cost_regularization.deconv_0.conv.weight", &[16, 16, 3, 3]),
        ("cost_regularization.deconv_1.gn.weight", &[16]),
        ("cost_regularization.conv_0.bias", &[1]),
        ("offset_head.conv0.weight", &[8, 8, 3, 3, 3]),
        ("offset_head.conv1.weight", &[1, 8, 3, 3, 3]),
    ];
    for (k, shape) in want {
        assert_eq!(keys.get(*k).map(Vec::as_slice), Some(*shape), "{k}");
    }
    // DRENet 8×4 + 2, GateNet 4 + 4 + 2 + 2 + 2, HU-LSTM 5×2 + 2×4 + 2, offset head 4.
    assert_eq!(
        keys.len(),
        8 * 4 + 2 + (2 * 4 + 2 + 2 + 2) + (5 * 2 + 2 * 4 + 2) + 4
    );
    assert!(
        keys.keys()
            .all(|k| !k.contains("gamma") && !k.contains("beta"))
    );
    assert_eq!(
        torch_key("gatenet.res.stem0.gn.gamma"),
        "gatenet.1.stem.0.1.weight"
    );
}

#[test]
fn safetensors_round_trip_is_exact_and_uses_pytorch_names() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.safetensors");
    let a = net(1, &device);
    a.save_safetensors(&path).unwrap();
    let file = read_st(&path);
    let expected: BTreeMap<String, Vec<usize>> = expected_keys(&a).into_iter().collect();
    let file_shapes: BTreeMap<String, Vec<usize>> = file
        .iter()
        .map(|(k, (s, _))| (k.clone(), s.clone()))
        .collect();
    assert_eq!(file_shapes, expected);

    let mut b = net(2, &device);
    let report = b.load_checkpoint(&path, &LoadOptions::default()).unwrap();
    assert_eq!(report.applied.len(), expected.len());
    assert!(report.unused.is_empty() && report.missing_allowed.is_empty());
    // Saving again gives the same bytes for every tensor.
    let path_b = dir.path().join("b.safetensors");
    b.save_safetensors(&path_b).unwrap();
    assert_eq!(read_st(&path_b), file);
    // The whole file, header included: its keys are sorted, so the bytes (and a manifest's
    // SHA-256) are the same however burn's hash maps were ordered.
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(std::fs::read(&path_b).unwrap(), bytes);
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0);
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let keys: Vec<&String> = header.as_object().unwrap().keys().collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(keys, sorted);
    assert_eq!(header["__metadata__"]["keys"], "d2hc-pytorch");
    // Canonicalising is idempotent, and it does not touch the tensor bytes.
    assert_eq!(
        awmvs_net::checkpoint::canonical_safetensors(&bytes).unwrap(),
        bytes
    );
    // And the same outputs.
    let batch = random_batch(1, 2, 8, 8, 3, &device);
    let (oa, ob) = (
        a.infer_streaming(&batch).unwrap(),
        b.infer_streaming(&batch).unwrap(),
    );
    assert_eq!(host(oa.depth), host(ob.depth));
    assert_eq!(host(oa.confidence), host(ob.confidence));
}

#[test]
fn d2hc_layout_loads_without_offset_head_and_reports_unused_keys() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let ours = dir.path().join("ours.safetensors");
    let a = net(3, &device);
    a.save_safetensors(&ours).unwrap();
    // DataParallel prefix, an unused module, no offset head.
    let d2hc: Tensors = read_st(&ours)
        .into_iter()
        .filter(|(k, _)| !k.starts_with("offset_head."))
        .map(|(k, v)| (format!("module.{k}"), v))
        .chain([(
            "module.refine_network.conv.weight".to_string(),
            (vec![2], vec![1.0, 2.0]),
        )])
        .collect();
    let path = dir.path().join("d2hc.safetensors");
    write_st(&path, &d2hc);

    let mut b = net(4, &device);
    let head_before = host(b.offset_head.conv0.weight.val());
    let err = b
        .load_checkpoint(&path, &LoadOptions::default())
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("offset_head.conv0.weight") && msg.contains("offset_head.conv1.bias"),
        "{msg}"
    );

    let options = LoadOptions {
        allow_missing_offset_head: true,
        ..LoadOptions::default()
    };
    let report = b.load_checkpoint(&path, &options).unwrap();
    assert_eq!(report.missing_allowed.len(), 4);
    assert_eq!(
        report.unused,
        vec!["refine_network.conv.weight".to_string()]
    );
    assert_eq!(host(b.offset_head.conv0.weight.val()), head_before);
    assert_eq!(
        host(b.feature.conv0_0.gn.gamma.as_ref().unwrap().val()),
        host(a.feature.conv0_0.gn.gamma.as_ref().unwrap().val())
    );
    assert_eq!(b.backbone_params(), a.backbone_params());
}

#[test]
fn missing_and_mis_shaped_keys_are_all_listed() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let ours = dir.path().join("ours.safetensors");
    net(5, &device).save_safetensors(&ours).unwrap();
    let mut tensors = read_st(&ours);
    tensors.remove("gatenet.1.stem.2.bias");
    tensors.remove("cost_regularization.cell_list.3.conv.weight");
    tensors.insert("feature.conv.bias".into(), (vec![31], vec![0.0; 31]));
    tensors.insert(
        "cost_regularization.deconv_1.gn.weight".into(),
        (vec![8], vec![1.0; 8]),
    );
    let path = dir.path().join("broken.safetensors");
    write_st(&path, &tensors);
    let err = net(6, &device)
        .load_checkpoint(&path, &LoadOptions::default())
        .unwrap_err();
    match &err {
        NetError::CheckpointMismatch {
            missing,
            mismatched,
            ..
        } => {
            assert_eq!(missing.len(), 2, "{missing:?}");
            assert!(
                missing.contains(&"gatenet.1.stem.2.bias".to_string()),
                "{missing:?}"
            );
            assert!(missing.contains(&"cost_regularization.cell_list.3.conv.weight".to_string()));
            assert_eq!(mismatched.len(), 2, "{mismatched:?}");
        }
        other => panic!("unexpected error {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("feature.conv.bias") && msg.contains("deconv_1.gn"),
        "{msg}"
    );
    assert!(
        net(6, &device)
            .load_checkpoint(&dir.path().join("nope.pth"), &LoadOptions::default())
            .is_err()
    );
}

/// A real PyTorch `.pth` (D²HC layout `{"epoch", "model"}`), written by the PyTorch found in
/// `AWMVS_TORCH_PYTHON` or `/work/venv-torch`; skipped where there is none.
#[test]
fn pytorch_pth_loads_like_the_safetensors_it_was_made_from() {
    let python = std::env::var("AWMVS_TORCH_PYTHON")
        .unwrap_or_else(|_| "/work/venv-torch/bin/python".into());
    if !Path::new(&python).exists() {
        eprintln!("skipped: no PyTorch python at {python}");
        return;
    }
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let st = dir.path().join("w.safetensors");
    let pth = dir.path().join("w.pth");
    let a = net(7, &device);
    a.save_safetensors(&st).unwrap();
    let script = format!(
        "import torch\nfrom safetensors.torch import load_file\nsd = load_file({st:?})\nsd = {{'module.' + k: v for k, v in sd.items()}}\ntorch.save({{'epoch': 3, 'model': sd}}, {pth:?})\n",
        st = st.to_str().unwrap(),
        pth = pth.to_str().unwrap()
    );
    let status = std::process::Command::new(&python)
        .arg("-c")
        .arg(script)
        .status()
        .unwrap();
    if !status.success() {
        eprintln!("skipped: {python} could not write a .pth");
        return;
    }
    let mut b = net(8, &device);
    let options = LoadOptions {
        top_level_key: Some("model".into()),
        ..LoadOptions::default()
    };
    let report = b.load_checkpoint(&pth, &options).unwrap();
    assert_eq!(report.applied.len(), expected_keys(&a).len());
    for (x, y) in a.clone().into_record_pairs(&b) {
        assert!(max_abs_diff(&x, &y) == 0.0);
    }
}

trait Pairs {
    fn into_record_pairs(self, other: &AwmvsNet) -> Vec<(Vec<f32>, Vec<f32>)>;
}

impl Pairs for AwmvsNet {
    fn into_record_pairs(self, other: &AwmvsNet) -> Vec<(Vec<f32>, Vec<f32>)> {
        vec![
            (
                host(self.feature.conv.weight.val()),
                host(other.feature.conv.weight.val()),
            ),
            (
                host(self.gatenet.res.stem2.beta.as_ref().unwrap().val()),
                host(other.gatenet.res.stem2.beta.as_ref().unwrap().val()),
            ),
            (
                host(self.cost_regularization.deconv_0.conv.weight.val()),
                host(other.cost_regularization.deconv_0.conv.weight.val()),
            ),
            (
                host(self.offset_head.conv1.weight.val()),
                host(other.offset_head.conv1.weight.val()),
            ),
        ]
    }
}

/// The mean of the weight files `paths` ([`average_safetensors`] on their bytes).
fn average(paths: &[std::path::PathBuf]) -> Result<Vec<u8>, String> {
    let bytes: Vec<Vec<u8>> = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let refs: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
    average_safetensors(&refs)
}

#[test]
fn averaged_checkpoints_hold_the_mean_of_every_weight_and_load() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let paths: Vec<_> = (0..3)
        .map(|i| dir.path().join(format!("n{i}.safetensors")))
        .collect();
    for (seed, p) in (10..).zip(&paths) {
        net(seed, &device).save_safetensors(p).unwrap();
    }
    let out = dir.path().join("mean.safetensors");
    std::fs::write(&out, average(&paths).unwrap()).unwrap();
    let inputs: Vec<Tensors> = paths.iter().map(|p| read_st(p)).collect();
    let mean = read_st(&out);
    assert_eq!(mean.len(), inputs[0].len());
    let mut moved = 0;
    for (k, (shape, vals)) in &mean {
        assert_eq!(shape, &inputs[0][k].0, "{k}");
        for (i, v) in vals.iter().enumerate() {
            let want = inputs.iter().map(|t| f64::from(t[k].1[i])).sum::<f64>() / 3.0;
            assert_eq!(*v, want as f32, "{k}[{i}]");
            moved += usize::from(*v != inputs[0][k].1[i]);
        }
    }
    assert!(
        moved > 100_000,
        "only {moved} weights differ from the first file's"
    );
    // It is a checkpoint like any other.
    let mut c = net(0, &device);
    let report = c.load_checkpoint(&out, &LoadOptions::default()).unwrap();
    assert_eq!(report.applied.len(), mean.len());

    // Files of other networks are refused with the tensor that differs.
    let mut other = inputs[0].clone();
    other.remove("offset_head.conv1.weight");
    let odd = dir.path().join("odd.safetensors");
    write_st(&odd, &other);
    let err = average(&[paths[0].clone(), odd]).unwrap_err();
    assert!(err.contains("holds other tensors"), "{err}");
}
