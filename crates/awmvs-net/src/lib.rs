//! awmvs-net: the awmvs network on burn 0.22 — DRENet features, gated plane-sweep cost, HU-LSTM
//! recurrent regularisation (D²HC-RMVSNet) and the paper's offset head — with a training forward
//! pass (full volumes) and a streaming inference pass (online softmax, memory independent of D).
//!
//! The exact layer list, state-dict keys and equations are in `docs/network.md`.
//! Tensors name no backend: the [`device`](device::device) picks it (CPU `flex` by default).

pub mod batch;
pub mod checkpoint;
pub mod convlstm;
pub mod cost;
pub mod device;
pub mod drenet;
pub mod error;
pub mod feature_cache;
pub mod gate;
pub mod gemm_peak;
pub mod hu_lstm;
pub mod kernel_bench;
pub mod kernels;
pub mod layers;
pub mod loss;
pub mod model;
pub mod offset_head;
pub mod photometric;
pub mod predict;
pub mod streaming;
pub mod sweep;
pub mod warp;

pub use batch::{BatchDims, HypothesisPlanes, MvsBatch, standardize};
pub use checkpoint::{LoadOptions, LoadReport};
pub use cost::CostMode;
pub use device::{DeviceKind, device};
pub use error::NetError;
pub use feature_cache::FeatureCache;
pub use model::{AwmvsNet, NetConfig, TrainOutput};
pub use offset_head::{OffsetRange, bound_offset};
pub use streaming::Streaming;
pub use sweep::InferOutput;

/// Re-exported so that callers use the same burn as this crate.
pub use burn;
