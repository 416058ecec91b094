//! flapai: a fast reinforcement-learning trainer for Flappy Bird.
//!
//! It reimplements the system of "FlapAI Bird: Training an Agent to Play Flappy Bird Using
//! Reinforcement Learning Techniques" (Vu & Tran) and goes past it. The pieces:
//!
//! - [`sim`]: the headless game (PLE and flappy-bird-gymnasium physics), its observations
//!   (the paper's features, 80 x 80 frames), pictures and vectorized envs;
//! - [`baseline`]: the tabular agents (random, SARSA, Q-learning); [`train`]: their trainer,
//!   run folders and resume, shared with the networks;
//! - [`model`]: the Q-networks on Burn (linear, FFNN, CNN) and backends; [`learner`]: online and
//!   target networks, optimizer, one gradient step; [`netagent`]: what the networks see, their
//!   policy, and the training loop of the paper, DQN and EBU modes over `--envs` games;
//! - [`replay`]: the episode memory and the replay memory of whole episodes;
//! - [`checkpoint`], [`run`], [`metrics`], [`eval`]: files, folders, rows and the evaluation
//!   protocol; [`plot`], [`watch`], [`experiment`]: curves, GIFs, the paper's Table 1;
//! - [`trace`]: step-by-step JSON traces for comparing the simulator with other implementations;
//! - [`bench`]: throughput measurements; [`demo`]: a hand-written controller.

pub mod agent;
pub mod baseline;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod demo;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod learner;
pub mod malloc;
pub mod metrics;
pub mod model;
pub mod netagent;
pub mod plot;
pub mod replay;
pub mod run;
pub mod sim;
pub mod trace;
pub mod train;
pub mod watch;

pub use error::{Error, Result};
