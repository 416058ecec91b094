//! flapai: a fast reinforcement-learning trainer for Flappy Bird.
//!
//! It reimplements the system of "FlapAI Bird: Training an Agent to Play Flappy Bird Using
//! Reinforcement Learning Techniques" (Vu & Tran) and goes past it. The layers, each using only
//! those before it (`docs/design.md`):
//!
//! 1. [`platform`]: the SIMD level, the thread pool, the allocator's settings, signals;
//! 2. [`error`], [`named`], [`checkpoint`], [`metrics`], [`stats`]: the error type, the names
//!    of choices, checkpoint files, metric rows, statistics of scores and across runs;
//! 3. [`sim`]: the headless game (PLE and flappy-bird-gymnasium physics), its observations
//!    (the paper's features, 80 x 80 frames) and pictures;
//! 4. [`replay`]: the episode memory and the replay memory of whole episodes;
//! 5. [`kernels`]: the CNN's fused CPU operation (direct SIMD kernels, im2col + `gemm`);
//!    [`model`]: the Q-networks on Burn (linear, FFNN, CNN) and their backends; [`vec_env`]:
//!    N games stepped together in SIMD lanes on a pool of threads;
//! 6. [`agents`]: the roles as types ([`agents::Policy`], [`agents::Agent`]) and their two
//!    families, tabular and Q-networks;
//! 7. [`config`]: a run's resolved config in parts;
//! 8. [`eval`]: the one rollout of greedy play and the evaluation protocol;
//! 9. [`run`]: run folders, loading a policy from one, exports;
//! 10. [`train`]: the one training loop; [`experiment`], [`bench`]: reruns and measurements;
//!     [`plot`], [`watch`], [`demo`], [`trace`]: curves, GIFs, a hand-written controller,
//!     step-by-step traces.
//!
//! The command line (`src/cli/`) parses flags into a [`config::RunConfig`] and calls these.

#![warn(clippy::undocumented_unsafe_blocks)]
#![warn(missing_docs)]

pub mod agents;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod demo;
pub mod error;
pub mod eval;
#[cfg(not(target_arch = "wasm32"))]
pub mod experiment;
pub mod kernels;
pub mod metrics;
pub mod model;
pub mod named;
pub mod platform;
#[cfg(not(target_arch = "wasm32"))]
pub mod plot;
pub mod replay;
pub mod run;
#[cfg(not(target_arch = "wasm32"))]
pub mod serve;
pub mod sim;
pub mod stats;
pub mod tensorboard;
pub mod timing;
pub mod trace;
pub mod train;
pub mod vec_env;
pub mod watch;

pub use error::{Error, Result};
pub use named::Named;
