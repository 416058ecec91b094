//! The CPU kernels of the paper's CNN, below the networks that call them: its two convolutions,
//! ReLUs and dense layer as one fused Burn operation ([`conv`]), computed on the host
//! (`host`) by the direct SIMD kernels (`direct`: AVX-512F, AVX2 + FMA or NEON) where the SIMD
//! level ([`crate::platform::simd`]) has them, else by im2col + `gemm` (`im2col`). Every path
//! gives the same values to float rounding (`tests/model.rs`).
//!
//! Most of the crate's unsafe code is here: the SIMD intrinsics (`direct`) and the raw-pointer
//! writes of disjoint slices from threads (`im2col`). Each `unsafe` block says why it is sound.

pub mod conv;
// On a target with none of its instruction sets (wasm32), the plan is compiled but never chosen.
#[cfg_attr(
    not(any(target_arch = "x86_64", target_arch = "aarch64")),
    allow(dead_code, unused_imports, unused_macros, unused_variables)
)]
mod direct;
mod host;
mod im2col;
