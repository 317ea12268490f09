//! The weights built into the binary (`weights/awmvs_synthetic.safetensors`, provenance in
//! `weights/PROVENANCE.md`), so that `awmvs predict`, `reconstruct` and `demo` work with no file
//! to download.

/// What `predict.toml` records as `weights` when the built-in weights were used.
pub const BUILTIN: &str = "builtin:awmvs_synthetic";

/// The safetensors bytes (D²HC key names, f32).
pub const BYTES: &[u8] = include_bytes!("../../../weights/awmvs_synthetic.safetensors");
