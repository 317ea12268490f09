//! Weights in and out: PyTorch `.pth` / safetensors state dicts with D²HC-RMVSNet's key names.
//!
//! PyTorch keys follow `nn.Sequential` indices (`feature.conv0_0.0.weight`, `gatenet.1.stem.2.bias`);
//! burn paths follow our field names (`feature.conv0_0.conv.weight`, `gatenet.res.stem2.beta`).
//! [`KEY_PREFIXES`] maps one to the other; GroupNorm `weight/bias` ↔ `gamma/beta` is done by
//! burn-store's PyTorch adapters. Our own checkpoints are written with the PyTorch names too, so
//! one loader reads both and PyTorch can `load_state_dict` what we save.

use crate::NetError;
use crate::model::AwmvsNet;
use burn::store::{
    ApplyResult, BurnToPyTorchAdapter, KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter,
    PytorchStore, SafetensorsStore,
};
use std::path::{Path, PathBuf};

/// `(PyTorch prefix, burn prefix)` for every layer whose path differs; all others are equal
/// (`feature.conv`, `cost_regularization.*`, `offset_head.*`).
pub const KEY_PREFIXES: &[(&str, &str)] = &[
    ("feature.conv0_0.0", "feature.conv0_0.conv"),
    ("feature.conv0_0.1", "feature.conv0_0.gn"),
    ("feature.conv0_1.0", "feature.conv0_1.conv"),
    ("feature.conv0_1.1", "feature.conv0_1.gn"),
    ("feature.conv0_2.0", "feature.conv0_2.conv"),
    ("feature.conv0_2.1", "feature.conv0_2.gn"),
    ("feature.conv0_3.0", "feature.conv0_3.conv"),
    ("feature.conv0_3.1", "feature.conv0_3.gn"),
    ("feature.conv1_1.0", "feature.conv1_1.conv"),
    ("feature.conv1_1.1", "feature.conv1_1.gn"),
    ("feature.conv1_2.0", "feature.conv1_2.conv"),
    ("feature.conv1_2.1", "feature.conv1_2.gn"),
    ("feature.conv2_1.0", "feature.conv2_1.conv"),
    ("feature.conv2_1.1", "feature.conv2_1.gn"),
    ("feature.conv2_2.0", "feature.conv2_2.conv"),
    ("feature.conv2_2.1", "feature.conv2_2.gn"),
    ("gatenet.0.0", "gatenet.conv0.conv"),
    ("gatenet.0.1", "gatenet.conv0.gn"),
    ("gatenet.1.stem.0.0", "gatenet.res.stem0.conv"),
    ("gatenet.1.stem.0.1", "gatenet.res.stem0.gn"),
    ("gatenet.1.stem.1", "gatenet.res.stem1"),
    ("gatenet.1.stem.2", "gatenet.res.stem2"),
    ("gatenet.2", "gatenet.out"),
];

/// How to read a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct LoadOptions {
    /// Key of the state dict inside a larger dict (D²HC saves `{"model": ..., "optimizer": ...}`).
    /// `None`: the file is the state dict (a leading `model.` is still stripped).
    pub top_level_key: Option<String>,
    /// Accept a checkpoint without `offset_head.*` (a plain D²HC model); the head keeps its
    /// current (random) weights.
    pub allow_missing_offset_head: bool,
}

/// What a successful load did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoadReport {
    /// Burn paths that received a tensor.
    pub applied: Vec<String>,
    /// Burn paths left as they were (only `offset_head.*`, when allowed).
    pub missing_allowed: Vec<String>,
    /// Checkpoint keys the network has no use for (D²HC's unused `refine_network.*`, ...).
    pub unused: Vec<String>,
}

fn escape(prefix: &str) -> String {
    prefix.replace('.', r"\.")
}

fn remapper(to_burn: bool) -> Result<KeyRemapper, NetError> {
    let mut patterns: Vec<(String, String)> = Vec::new();
    if to_burn {
        // DataParallel's `module.` and a flattened `model.` dict level.
        patterns.push((r"^(model\.)?(module\.)?".into(), String::new()));
    }
    for (torch, burn) in KEY_PREFIXES {
        let (from, to) = if to_burn {
            (torch, burn)
        } else {
            (burn, torch)
        };
        patterns.push((format!("^{}\\.", escape(from)), format!("{to}.")));
    }
    KeyRemapper::from_patterns(patterns).map_err(|e| NetError::Checkpoint {
        path: PathBuf::new(),
        message: format!("bad key pattern: {e}"),
    })
}

/// The PyTorch key of a burn parameter path (`gamma/beta` become `weight/bias` in norms).
pub fn torch_key(burn_path: &str) -> String {
    let mut key = burn_path.to_string();
    for (torch, burn) in KEY_PREFIXES {
        if let Some(rest) = burn_path.strip_prefix(&format!("{burn}.")) {
            key = format!("{torch}.{rest}");
            break;
        }
    }
    if let Some(stem) = key.strip_suffix(".gamma") {
        key = format!("{stem}.weight");
    } else if let Some(stem) = key.strip_suffix(".beta") {
        key = format!("{stem}.bias");
    }
    key
}

/// Every PyTorch key the network expects, with its shape (docs/network.md's table, expanded).
pub fn expected_keys(net: &AwmvsNet) -> Vec<(String, Vec<usize>)> {
    let mut keys: Vec<(String, Vec<usize>)> = net
        .collect(None, None, false)
        .into_iter()
        .map(|t| (torch_key(&t.name), t.shape.iter().copied().collect()))
        .collect();
    keys.sort();
    keys
}

fn finish(path: &Path, result: ApplyResult, options: &LoadOptions) -> Result<LoadReport, NetError> {
    let mut missing = Vec::new();
    let mut missing_allowed = Vec::new();
    for (burn_path, _) in &result.missing {
        if options.allow_missing_offset_head && burn_path.starts_with("offset_head.") {
            missing_allowed.push(burn_path.clone());
        } else {
            missing.push(torch_key(burn_path));
        }
    }
    let mismatched: Vec<String> = result.errors.iter().map(|e| e.to_string()).collect();
    if !missing.is_empty() || !mismatched.is_empty() {
        return Err(NetError::CheckpointMismatch {
            path: path.to_path_buf(),
            missing,
            mismatched,
        });
    }
    Ok(LoadReport {
        applied: result.applied,
        missing_allowed,
        unused: result.unused,
    })
}

fn is_safetensors(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("safetensors"))
}

impl AwmvsNet {
    /// Loads weights from a PyTorch `.pth`/`.pt` state dict or a `.safetensors` file (by
    /// extension) with D²HC key names, replacing the current ones.
    ///
    /// Missing or mis-shaped keys are an error that lists them all; unused keys are reported.
    pub fn load_checkpoint(
        &mut self,
        path: &Path,
        options: &LoadOptions,
    ) -> Result<LoadReport, NetError> {
        let io_err = |message: String| NetError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        if !path.is_file() {
            return Err(io_err("no such file".into()));
        }
        let result = if is_safetensors(path) {
            self.load_safetensors_store(SafetensorsStore::from_file(path))
                .map_err(io_err)?
        } else {
            let mut store = PytorchStore::from_file(path)
                .remap(remapper(true)?)
                .map_indices_contiguous(false)
                .allow_partial(true)
                .validate(false);
            if let Some(key) = &options.top_level_key {
                store = store.with_top_level_key(key.clone());
            }
            self.load_from(&mut store)
                .map_err(|e| io_err(e.to_string()))?
        };
        finish(path, result, options)
    }

    /// Loads safetensors weights held in memory (the weights built into the binary); `label`
    /// names them in errors.
    pub fn load_safetensors_bytes(
        &mut self,
        bytes: &[u8],
        label: &Path,
        options: &LoadOptions,
    ) -> Result<LoadReport, NetError> {
        let result = self
            .load_safetensors_store(SafetensorsStore::from_bytes(Some(bytes.to_vec())))
            .map_err(|message| NetError::Checkpoint {
                path: label.to_path_buf(),
                message,
            })?;
        finish(label, result, options)
    }

    fn load_safetensors_store(&mut self, store: SafetensorsStore) -> Result<ApplyResult, String> {
        let mut store = store
            .remap(remapper(true).map_err(|e| e.to_string())?)
            .with_from_adapter(PyTorchToBurnAdapter)
            .allow_partial(true)
            .validate(false);
        self.load_from(&mut store).map_err(|e| e.to_string())
    }

    /// Saves the weights as safetensors with PyTorch (D²HC) key names, f32, atomically.
    ///
    /// The header is written with sorted keys ([`canonical_safetensors`]): burn builds it from
    /// hash maps, so the same weights would otherwise give files (and manifest hashes) that
    /// differ from run to run.
    pub fn save_safetensors(&self, path: &Path) -> Result<(), NetError> {
        let fail = |message: String| NetError::Checkpoint {
            path: path.to_path_buf(),
            message,
        };
        let mut store = SafetensorsStore::from_bytes(None)
            .remap(remapper(false)?)
            .with_to_adapter(BurnToPyTorchAdapter)
            .metadata("format", "awmvs-net")
            .metadata("keys", "d2hc-pytorch");
        self.save_into(&mut store)
            .map_err(|e| fail(e.to_string()))?;
        let bytes = store.get_bytes().map_err(|e| fail(e.to_string()))?;
        let bytes = canonical_safetensors(&bytes).map_err(fail)?;
        awmvs_io::write_atomic(path, |w| w.write_all(&bytes)).map_err(|e| fail(e.to_string()))
    }
}

/// The same safetensors file with its JSON header re-serialised with every object's keys
/// sorted, padded with spaces to a multiple of 8 bytes (the format's alignment); the tensor
/// bytes are untouched (their offsets are relative to the end of the header).
pub fn canonical_safetensors(bytes: &[u8]) -> Result<Vec<u8>, String> {
    fn sorted(v: serde_json::Value) -> serde_json::Value {
        match v {
            serde_json::Value::Object(map) => {
                let tree: std::collections::BTreeMap<String, serde_json::Value> =
                    map.into_iter().map(|(k, v)| (k, sorted(v))).collect();
                serde_json::Value::Object(tree.into_iter().collect())
            }
            serde_json::Value::Array(items) => {
                serde_json::Value::Array(items.into_iter().map(sorted).collect())
            }
            other => other,
        }
    }
    let (header, data) = split_safetensors(bytes)?;
    let mut text = serde_json::to_vec(&sorted(header)).map_err(|e| e.to_string())?;
    while text.len() % 8 != 0 {
        text.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + data.len());
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(data);
    Ok(out)
}

/// The header (parsed JSON) and the tensor bytes of a safetensors file.
fn split_safetensors(bytes: &[u8]) -> Result<(serde_json::Value, &[u8]), String> {
    let len_bytes: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or("safetensors data shorter than its 8-byte header length")?;
    let header_len = usize::try_from(u64::from_le_bytes(len_bytes))
        .map_err(|_| "safetensors header length does not fit in memory".to_string())?;
    let end = 8usize
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or("safetensors header runs past the end of the data")?;
    let header = serde_json::from_slice(&bytes[8..end])
        .map_err(|e| format!("safetensors header is not JSON: {e}"))?;
    Ok((header, &bytes[end..]))
}

/// The element-wise mean of safetensors files that hold the same tensors (names, dtypes,
/// shapes and offsets; `__metadata__` may differ): every `F32` tensor is averaged in f64 and
/// rounded once to f32; any other dtype must be equal in every file. The result has the first
/// file's header, so it loads wherever that file does.
///
/// This is checkpoint averaging (the weights of the last few checkpoints of a run, as
/// fairseq's `average_checkpoints.py` does): it smooths the step-to-step noise of the last
/// updates without another pass over the data.
pub fn average_safetensors(files: &[&[u8]]) -> Result<Vec<u8>, String> {
    let first = *files.first().ok_or("no files to average")?;
    let (header, first_data) = split_safetensors(first)?;
    let tensors = |h: &serde_json::Value| {
        h.as_object().map(|m| {
            m.iter()
                .filter(|(k, _)| k.as_str() != "__metadata__")
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect::<std::collections::BTreeMap<_, _>>()
        })
    };
    let layout = tensors(&header).ok_or("safetensors header is not a JSON object")?;
    let mut datas = vec![first_data];
    for (i, bytes) in files.iter().enumerate().skip(1) {
        let (h, data) = split_safetensors(bytes).map_err(|e| format!("file {}: {e}", i + 1))?;
        let other =
            tensors(&h).ok_or_else(|| format!("file {}: header is not an object", i + 1))?;
        if other != layout {
            let differ = layout
                .keys()
                .chain(other.keys())
                .find(|k| layout.get(*k) != other.get(*k))
                .cloned()
                .unwrap_or_default();
            return Err(format!(
                "file {} holds other tensors than file 1 (first difference: `{differ}`): \
                 only checkpoints of the same network can be averaged",
                i + 1
            ));
        }
        if data.len() != first_data.len() {
            return Err(format!("file {}: tensor data of another length", i + 1));
        }
        datas.push(data);
    }
    let mut out_data = first_data.to_vec();
    for (name, info) in &layout {
        let range = info
            .get("data_offsets")
            .and_then(|o| o.as_array())
            .and_then(|o| Some((o.first()?.as_u64()?, o.get(1)?.as_u64()?)))
            .and_then(|(a, b)| Some(usize::try_from(a).ok()?..usize::try_from(b).ok()?))
            .filter(|r| r.start <= r.end && r.end <= first_data.len())
            .ok_or_else(|| format!("tensor `{name}`: bad data_offsets"))?;
        match info.get("dtype").and_then(|d| d.as_str()) {
            Some("F32") => {
                if range.len() % 4 != 0 {
                    return Err(format!(
                        "tensor `{name}`: F32 data not a multiple of 4 bytes"
                    ));
                }
                let n = files.len() as f64;
                for at in range.step_by(4) {
                    let sum: f64 = datas
                        .iter()
                        .map(|d| {
                            let b = [d[at], d[at + 1], d[at + 2], d[at + 3]];
                            f64::from(f32::from_le_bytes(b))
                        })
                        .sum();
                    out_data[at..at + 4].copy_from_slice(&((sum / n) as f32).to_le_bytes());
                }
            }
            dtype => {
                if datas
                    .iter()
                    .any(|d| d[range.clone()] != first_data[range.clone()])
                {
                    return Err(format!(
                        "tensor `{name}` ({}) differs between the files and is not F32, \
                         so it cannot be averaged",
                        dtype.unwrap_or("no dtype")
                    ));
                }
            }
        }
    }
    let data_start = first.len() - first_data.len();
    let mut out = first[..data_start].to_vec();
    out.extend_from_slice(&out_data);
    Ok(out)
}
