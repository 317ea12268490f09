//! Backend selection: the device picks the backend at run time (burn 0.22 tensors name none).

use crate::NetError;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The compute backends awmvs knows. Only `Cpu` is always compiled in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    /// burn's pure-Rust `flex` CPU backend (default, no setup).
    #[default]
    Cpu,
    /// wgpu (Vulkan/Metal/WebGPU), cargo feature `wgpu`.
    Wgpu,
    /// CUDA, cargo feature `cuda` (its build downloads an LLVM bundle).
    Cuda,
}

impl DeviceKind {
    /// The name used on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Cpu => "cpu",
            DeviceKind::Wgpu => "wgpu",
            DeviceKind::Cuda => "cuda",
        }
    }

    /// Whether this build can create the device.
    pub fn is_compiled(self) -> bool {
        match self {
            DeviceKind::Cpu => true,
            DeviceKind::Wgpu => cfg!(feature = "wgpu"),
            DeviceKind::Cuda => cfg!(feature = "cuda"),
        }
    }
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DeviceKind {
    type Err = NetError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "cpu" | "flex" => Ok(DeviceKind::Cpu),
            "wgpu" | "gpu" | "vulkan" => Ok(DeviceKind::Wgpu),
            "cuda" => Ok(DeviceKind::Cuda),
            _ => Err(NetError::UnknownDevice(s.to_string())),
        }
    }
}

/// The burn device for `kind` (inference: no autodiff; call `.autodiff()` to train).
///
/// A backend missing from this build is an error that says which cargo feature to enable.
pub fn device(kind: DeviceKind) -> Result<Device, NetError> {
    match kind {
        DeviceKind::Cpu => Ok(Device::flex()),
        DeviceKind::Wgpu => wgpu_device(),
        DeviceKind::Cuda => cuda_device(),
    }
}

#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device, NetError> {
    Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device() -> Result<Device, NetError> {
    Err(NetError::BackendNotCompiled {
        backend: "wgpu",
        feature: "wgpu",
    })
}

#[cfg(feature = "cuda")]
fn cuda_device() -> Result<Device, NetError> {
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda_device() -> Result<Device, NetError> {
    Err(NetError::BackendNotCompiled {
        backend: "cuda",
        feature: "cuda",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_missing_backends_say_how_to_build() {
        for k in [DeviceKind::Cpu, DeviceKind::Wgpu, DeviceKind::Cuda] {
            assert_eq!(k.name().parse::<DeviceKind>().unwrap(), k);
        }
        assert!("tpu".parse::<DeviceKind>().is_err());
        assert!(device(DeviceKind::Cpu).is_ok());
        if !cfg!(feature = "cuda") {
            let msg = device(DeviceKind::Cuda).unwrap_err().to_string();
            assert!(msg.contains("--features") && msg.contains("cuda"), "{msg}");
        }
        if !cfg!(feature = "wgpu") {
            let msg = device(DeviceKind::Wgpu).unwrap_err().to_string();
            assert!(msg.contains("--features") && msg.contains("wgpu"), "{msg}");
        }
    }
}
