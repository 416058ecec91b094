//! Q-networks on Burn: linear, FFNN 3-50-20-2 and the paper's CNN. Burn 0.22 has no backend
//! type parameter: a module runs on whichever backend its `Device` names (see [`backend`]).
//!
//! Every network maps a batch of observations to one Q-value per action, `[batch, 2]`, with
//! output 0 = flap and 1 = idle (the paper's action encoding). No activation on the output: the
//! paper's code put a ReLU there, which makes the negative values of dying impossible.
//!
//! The CNN's forward and backward pass is one fused operation of [`crate::kernels`].

pub mod backend;
mod cnn;
mod mlp;
mod qnet;

pub use backend::{BackendKind, device};
pub use cnn::{Cnn, CnnConfig, conv_out};
pub use mlp::{Ffnn, LinearQ};
pub use qnet::QNetwork;
pub(crate) use qnet::without_panics;
