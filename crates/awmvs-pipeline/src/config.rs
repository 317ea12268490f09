//! [`PipelineConfig`]: predict and fuse in one config, saved as `OUT/predict.toml`.

use crate::{AdaptConfig, PipelineError, Weights};
use awmvs_fusion::FusionConfig;
use awmvs_net::NetConfig;
use awmvs_net::predict::{DepthMethod, PredictConfig};
use serde::{Deserialize, Serialize};

/// What `predict.toml` holds: everything needed to reproduce a run. The same file configures
/// `awmvs reconstruct` (its `[fusion]` table is used there and ignored by `predict`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub predict: PredictConfig,
    pub net: NetConfig,
    pub fusion: FusionConfig,
    /// The weights used (see [`Weights`]); left out of a config file, the built-in ones.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<Weights>,
    /// Self-supervised adaptation to the scene before predicting it (`awmvs adapt`,
    /// `awmvs reconstruct --adapt`); absent when none was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adapt: Option<AdaptConfig>,
}

impl PipelineConfig {
    /// Parses a config file's text (unknown fields are an error).
    pub fn from_toml(text: &str) -> Result<Self, PipelineError> {
        toml::from_str(text).map_err(|e| PipelineError::Config(e.to_string()))
    }

    /// The text saved as `predict.toml`.
    pub fn to_toml(&self) -> Result<String, PipelineError> {
        toml::to_string_pretty(self).map_err(|e| PipelineError::Config(e.to_string()))
    }

    /// Settles `weights` for the method: `none` for the plane sweep (naming weights for it is
    /// an error), else `chosen` (a command-line choice), else the config's, else the built-in
    /// ones (a config's `none` with the network method means the built-in ones too).
    pub fn settle_weights(&mut self, chosen: Option<Weights>) -> Result<(), PipelineError> {
        self.weights = Some(match (self.predict.method, chosen) {
            (DepthMethod::PlaneSweep, None) => Weights::None,
            (DepthMethod::PlaneSweep, Some(_)) => {
                return Err(PipelineError::Config(
                    "the plane-sweep method uses no network: drop --weights/--random-init".into(),
                ));
            }
            (_, Some(w)) => w,
            (_, None) => match self.weights.take() {
                Some(Weights::None) | None => Weights::Builtin,
                Some(w) => w,
            },
        });
        Ok(())
    }

    /// The weights to run with (the built-in ones before [`Self::settle_weights`]).
    pub fn weights(&self) -> Weights {
        self.weights.clone().unwrap_or_default()
    }
}
