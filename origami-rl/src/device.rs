//! Which Burn device a run uses: flex on the CPU by default, wgpu or CUDA behind cargo features.

use burn::tensor::Device;
use origami_core::error::{OrigamiError, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The Burn backend of a run (`--backend flex|wgpu|cuda`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// Burn's pure-Rust CPU backend.
    #[default]
    Flex,
    /// Any GPU wgpu finds (Vulkan, Metal, DX12, GL); needs the `wgpu` feature.
    Wgpu,
    /// NVIDIA GPUs through CUDA, loaded at run time; needs the `cuda` feature.
    Cuda,
}

impl Backend {
    /// The plain (non-autodiff) device; fails when the backend was not compiled in.
    pub fn device(self) -> Result<Device> {
        match self {
            Self::Flex => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "cuda")]
            Self::Cuda => Ok(Device::cuda(0usize)),
            #[allow(unreachable_patterns)]
            other => Err(OrigamiError::invalid(format!(
                "backend {other} is not compiled in: rebuild with `--features {other}` on origami-rl"
            ))),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Flex => "flex",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        })
    }
}

impl FromStr for Backend {
    type Err = OrigamiError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "flex" => Ok(Self::Flex),
            "wgpu" => Ok(Self::Wgpu),
            "cuda" => Ok(Self::Cuda),
            _ => Err(OrigamiError::invalid(format!(
                "backend {s:?}: expected flex, wgpu or cuda"
            ))),
        }
    }
}
