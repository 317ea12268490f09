//! [`Weights`]: what the network runs with, and the weights built into awmvs
//! (`weights/awmvs_synthetic.safetensors`, provenance in `weights/PROVENANCE.md`), so that
//! prediction works with no file to download.

use crate::PipelineError;
use awmvs_net::{AwmvsNet, LoadOptions, NetConfig};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::path::{Path, PathBuf};

/// How `predict.toml` names the built-in weights.
pub const BUILTIN_NAME: &str = "builtin:awmvs_synthetic";

/// The built-in safetensors bytes (D²HC key names, f32).
pub const BUILTIN_BYTES: &[u8] = include_bytes!("../../../weights/awmvs_synthetic.safetensors");

/// The network's parameters. In TOML a string: `builtin:awmvs_synthetic`, `random`, `none`
/// (the plane sweep, no network) or a path.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Weights {
    /// The weights built into the binary.
    #[default]
    Builtin,
    /// A safetensors file written by `awmvs train`, or a D²HC-RMVSNet `.pth` state dict.
    File(PathBuf),
    /// The seeded random initialisation (a baseline, and for testing the pipeline).
    Random,
    /// No network (the plane-sweep method).
    None,
}

impl fmt::Display for Weights {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Builtin => f.write_str(BUILTIN_NAME),
            Self::File(p) => write!(f, "{}", p.display()),
            Self::Random => f.write_str("random"),
            Self::None => f.write_str("none"),
        }
    }
}

impl From<&str> for Weights {
    fn from(s: &str) -> Self {
        match s {
            BUILTIN_NAME => Self::Builtin,
            "random" => Self::Random,
            "none" => Self::None,
            path => Self::File(PathBuf::from(path)),
        }
    }
}

impl Serialize for Weights {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for Weights {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        if s.is_empty() {
            return Err(serde::de::Error::custom(
                "expected \"builtin:awmvs_synthetic\", \"random\", \"none\" or a path, found an empty string",
            ));
        }
        Ok(Self::from(s.as_str()))
    }
}

/// Seed of the device's generator before an untrained network (`Weights::Random`) is built.
pub const RANDOM_INIT_SEED: u64 = 0;

/// Builds the network of `net_cfg` and loads `weights` into it (`Random` keeps the seeded
/// initialisation). `None` is an error: there is no network to build.
pub fn load_net(
    net_cfg: &NetConfig,
    weights: &Weights,
    device: &awmvs_net::burn::tensor::Device,
) -> Result<AwmvsNet, PipelineError> {
    if matches!(weights, Weights::Random) {
        // The same untrained network in every process (a baseline must repeat).
        device.seed(RANDOM_INIT_SEED);
    }
    let mut net = AwmvsNet::new(net_cfg.clone(), device)?;
    let opts = LoadOptions {
        allow_missing_offset_head: !net_cfg.use_offset,
        ..LoadOptions::default()
    };
    let wrap = |source| PipelineError::Weights {
        weights: weights.to_string(),
        source,
    };
    match weights {
        Weights::Builtin => {
            let report = net
                .load_safetensors_bytes(BUILTIN_BYTES, Path::new(BUILTIN_NAME), &opts)
                .map_err(wrap)?;
            tracing::info!(
                "loaded {} tensors of the built-in weights (weights/PROVENANCE.md)",
                report.applied.len()
            );
        }
        Weights::File(path) => {
            let report = net.load_checkpoint(path, &opts).map_err(wrap)?;
            tracing::info!(
                "loaded {} tensors from {}",
                report.applied.len(),
                path.display()
            );
        }
        Weights::Random => {
            tracing::warn!("untrained network (--random-init): depth maps are not meaningful");
        }
        Weights::None => {
            return Err(PipelineError::Config(
                "weights = \"none\" names no network: the network method needs weights".into(),
            ));
        }
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_read_and_write_as_their_predict_toml_strings() {
        for (w, s) in [
            (Weights::Builtin, "builtin:awmvs_synthetic"),
            (Weights::Random, "random"),
            (Weights::None, "none"),
            (
                Weights::File("runs/a b/model.safetensors".into()),
                "runs/a b/model.safetensors",
            ),
        ] {
            assert_eq!(w.to_string(), s);
            assert_eq!(Weights::from(s), w);
            #[derive(Serialize, Deserialize, PartialEq, Debug)]
            struct T {
                weights: Weights,
            }
            let text = toml::to_string(&T { weights: w.clone() }).unwrap();
            assert_eq!(text, format!("weights = \"{s}\"\n"));
            assert_eq!(toml::from_str::<T>(&text).unwrap().weights, w);
        }
        #[derive(Deserialize, Debug)]
        struct T {
            #[allow(dead_code)]
            weights: Weights,
        }
        assert!(toml::from_str::<T>("weights = \"\"").is_err());
    }
}
