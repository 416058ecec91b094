//! Which Burn backend runs the networks, chosen at run time.

#![allow(deprecated)] // Device::ndarray() is deprecated in Burn 0.22 (flex replaces it)

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::named::Named;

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

impl crate::named::Named for BackendKind {}

impl BackendKind {
    /// The backends compiled into this build.
    pub fn compiled() -> Vec<BackendKind> {
        let mut v = Vec::new();
        if cfg!(feature = "ndarray") {
            v.push(BackendKind::Ndarray);
        }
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
    #[allow(unused_variables)] // unused when every backend is compiled in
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
        #[cfg(feature = "ndarray")]
        BackendKind::Ndarray => Ok(Device::ndarray()),
        #[cfg(not(feature = "ndarray"))]
        BackendKind::Ndarray => Err(missing("ndarray")),
        #[cfg(feature = "flex")]
        BackendKind::Flex => Ok(Device::flex()),
        #[cfg(not(feature = "flex"))]
        BackendKind::Flex => Err(missing("flex")),
        #[cfg(feature = "wgpu")]
        BackendKind::Wgpu => wgpu_device(),
        #[cfg(not(feature = "wgpu"))]
        BackendKind::Wgpu => Err(missing("wgpu")),
    }
}

/// The default wgpu device, checked with one tiny operation: without a usable adapter (no GPU and
/// no software Vulkan such as Mesa's lavapipe) wgpu panics on first use, which becomes an error.
#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device> {
    use std::sync::OnceLock;
    static CHECKED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    let device = Device::wgpu(DeviceKind::default());
    let probe = device.clone();
    let ok = CHECKED.get_or_init(|| {
        std::panic::catch_unwind(move || {
            let t = Tensor::<1>::zeros([1], &probe);
            let _ = t.into_data();
        })
        .map_err(|p| {
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        })
    });
    match ok {
        Ok(()) => Ok(device),
        Err(why) => Err(Error::invalid(format!(
            "the wgpu backend found no usable adapter (a GPU, or Mesa's software Vulkan: \
             `apt-get install mesa-vulkan-drivers`): {why}"
        ))),
    }
}
