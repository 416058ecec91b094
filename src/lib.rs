//! flapai: a fast reinforcement-learning trainer for Flappy Bird.
//!
//! It reimplements the system of "FlapAI Bird: Training an Agent to Play Flappy Bird Using
//! Reinforcement Learning Techniques" (Vu & Tran) and goes past it. The layers, each using only
//! those before it (`docs/design.md`):
//!
//! 1. [`error`], [`checkpoint`], [`metrics`]: the error type, checkpoint files, metric rows;
//! 2. [`sim`]: the headless game (PLE and flappy-bird-gymnasium physics), its observations
//!    (the paper's features, 80 x 80 frames) and pictures;
//! 3. [`replay`]: the episode memory and the replay memory of whole episodes;
//! 4. [`model`]: the Q-networks on Burn (linear, FFNN, CNN), backends, CPU kernels and the
//!    crate's unsafe code; [`vec_env`]: N games stepped together in SIMD lanes on a pool of
//!    threads;
//! 5. [`agents`]: the roles as types ([`agents::Policy`], [`agents::Agent`]) and their two
//!    families, tabular and Q-networks;
//! 6. [`config`]: a run's resolved config in parts;
//! 7. [`eval`]: the one rollout of greedy play and the evaluation protocol;
//! 8. [`run`]: run folders, loading a policy from one, exports;
//! 9. [`train`]: the one training loop; [`experiment`], [`bench`]: reruns and measurements;
//!    [`plot`], [`watch`], [`demo`], [`trace`]: curves, GIFs, a hand-written controller,
//!    step-by-step traces.
//!
//! The command line (`src/cli/`) parses flags into a [`config::RunConfig`] and calls these.

pub mod agents;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod demo;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod metrics;
pub mod model;
pub mod plot;
pub mod replay;
pub mod run;
pub mod sim;
pub mod tensorboard;
pub mod trace;
pub mod train;
pub mod vec_env;
pub mod watch;

pub use error::{Error, Result};
