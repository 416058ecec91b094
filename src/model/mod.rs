//! Q-networks on Burn: linear, FFNN 3-50-20-2 and the paper's CNN. Burn 0.22 has no backend
//! type parameter: a module runs on whichever backend its `Device` names (see [`backend`]).
//!
//! Every network maps a batch of observations to one Q-value per action, `[batch, 2]`, with
//! output 0 = flap and 1 = idle (the paper's action encoding). No activation on the output: the
//! paper's code put a ReLU there, which makes the negative values of dying impossible.
//!
//! All of the crate's unsafe code and CPU kernels live here: the fused CNN operation
//! ([`conv`], `host`, `direct`, `im2col`), the allocator settings ([`malloc`]) and the spinning
//! thread pool of the vectorized envs ([`pool`]) and the signal an experiment sends its runs
//! ([`signal`]). [`simd`] says which SIMD level the kernels run at (`FLAPAI_SIMD` forces one).

pub mod backend;
mod cnn;
pub mod conv;
mod direct;
mod host;
mod im2col;
pub mod malloc;
mod mlp;
pub mod pool;
mod qnet;
pub mod signal;
pub mod simd;

pub use backend::{BackendKind, device};
pub use cnn::{Cnn, CnnConfig, conv_out};
pub use mlp::{Ffnn, LinearQ};
pub use qnet::QNetwork;
pub(crate) use qnet::without_panics;
