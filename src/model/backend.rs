//! Which Burn backend runs the networks, chosen at run time.

#![allow(deprecated)] // Device::ndarray() is deprecated in Burn 0.22 (flex replaces it)

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// A Burn backend this build may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// ndarray on the CPU: the backend of every test.
    Ndarray,
    /// Burn's flex CPU backend (gemm, SIMD, threads): the fast one for CPU training.
    Flex,
    /// wgpu: a GPU through Vulkan, Metal or DX12 (cargo feature `wgpu`).
    Wgpu,
}

impl BackendKind {
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Ndarray => "ndarray",
            BackendKind::Flex => "flex",
            BackendKind::Wgpu => "wgpu",
        }
    }

    /// The backends compiled into this build.
    pub fn compiled() -> Vec<BackendKind> {
        let mut v = vec![BackendKind::Ndarray];
        if cfg!(feature = "flex") {
            v.push(BackendKind::Flex);
        }
        if cfg!(feature = "wgpu") {
            v.push(BackendKind::Wgpu);
        }
        v
    }
}

/// The device of a backend, or a clear error if this build does not have it.
pub fn device(kind: BackendKind) -> Result<Device> {
    let missing = |feature: &str| {
        Error::invalid(format!(
            "the {} backend is not compiled into this build: rebuild with `--features {feature}` \
             (compiled: {})",
            kind.name(),
            BackendKind::compiled()
                .iter()
                .map(|b| b.name())
                .collect::<Vec<_>>()
                .join(", ")
        ))
    };
    match kind {
        BackendKind::Ndarray => Ok(Device::ndarray()),
        #[cfg(feature = "flex")]
        BackendKind::Flex => Ok(Device::flex()),
        #[cfg(not(feature = "flex"))]
        BackendKind::Flex => Err(missing("flex")),
        #[cfg(feature = "wgpu")]
        BackendKind::Wgpu => Ok(Device::wgpu(DeviceKind::default())),
        #[cfg(not(feature = "wgpu"))]
        BackendKind::Wgpu => Err(missing("wgpu")),
    }
}
