//! The Q-network agents: linear and FFNN on the paper's features, the paper's CNN on 80 x 80
//! frames. Their config part ([`NetConfig`]), their greedy policy ([`NetPolicy`]), the learner
//! (online + target network + optimizer, [`learner`]), the batches it learns from ([`ebu`]),
//! their replay memory ([`replay`]), the agent the training loop drives ([`NetAgent`]) and its
//! checkpoints ([`checkpoint`]).

mod agent;
pub mod checkpoint;
pub mod ebu;
pub mod learner;
pub mod pack;
pub mod replay;

use burn::prelude::*;
use clap::ValueEnum;
use serde::{Deserialize, Serialize};

pub use agent::{NetAgent, Player};
pub use ebu::{EbuCursor, Sweep, TargetBatch, advantage_penalties, batch_of, ebu_targets};
pub use learner::{Batch, Learner, LearnerConfig, LearnerRecord};
pub use replay::Replay;

use super::{AgentKind, FeatureScale, Input, Policy, View};
use crate::error::{Error, Result};
use crate::model::{BackendKind, Cnn, CnnConfig, Ffnn, LinearQ, QNetwork};
use crate::named::Named;
use crate::replay::Order;
use crate::sim::FRAME_SIDE;

/// How a Q-network learns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LearnMode {
    /// The paper's: after each episode one gradient step per transition, in --order.
    Paper,
    /// DQN: uniform minibatches from the replay memory, target network.
    Dqn,
    /// Episodic backward update (Lee et al. 2019): whole episodes, targets computed backward.
    Ebu,
}

impl crate::named::Named for LearnMode {}

/// Which of a learner's networks is its policy: what plays evaluations, `best.ckpt`'s choice,
/// exports, `eval` and `watch`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PolicyNet {
    /// The network being trained.
    #[default]
    Online,
    /// The target network: with --target-tau, an exponential average of the recent online
    /// networks (measured: it plays better and varies less from one update to the next).
    Target,
}

impl crate::named::Named for PolicyNet {}

/// The backend of the default build: flex where it is compiled in.
pub fn default_backend() -> BackendKind {
    if cfg!(feature = "flex") {
        BackendKind::Flex
    } else {
        BackendKind::Ndarray
    }
}

/// Every hyperparameter of the Q-network family (`config.json`'s `network` part).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// How it learns: paper, dqn or ebu.
    pub mode: LearnMode,
    /// The Burn backend.
    pub backend: BackendKind,
    /// Adam's learning rate at the start.
    pub lr: f64,
    /// Adam's learning rate after `lr_steps` env steps, reached linearly (none: `lr` throughout).
    pub lr_final: Option<f64>,
    /// Env steps of the learning-rate decay.
    pub lr_steps: u64,
    /// Discount factor of the TD targets.
    pub gamma: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Transitions the replay memory holds (oldest whole episodes go first).
    pub replay_capacity: usize,
    /// Env steps before the first update.
    pub learning_starts: u64,
    /// Env steps per gradient update (dqn and ebu).
    pub train_every: u64,
    /// Gradient updates between hard target-network syncs.
    pub target_every: u64,
    /// Soft target updates, target += tau (online - target) after every update (0: hard copies).
    pub target_tau: f64,
    /// Exploration: epsilon at the start, decayed linearly to `epsilon_final`.
    pub epsilon_start: f64,
    /// Exploration: epsilon after `epsilon_steps` env steps.
    pub epsilon_final: f64,
    /// Env steps of the linear epsilon decay.
    pub epsilon_steps: u64,
    /// EBU's diffusion factor beta.
    pub ebu_beta: f64,
    /// EBU: advantage learning's alpha, targets lowered by alpha times the target network's
    /// action gap (0: off; configs before it: 0).
    #[serde(default)]
    pub advantage_alpha: f64,
    /// CNN, EBU: random-shift augmentation, each input's frames moved by up to this many pixels
    /// along each axis (0: off; configs without it: off).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub augment_shift: u32,
    /// Double-DQN targets (dqn).
    pub double_dqn: bool,
    /// Huber loss (delta 1); false: the squared error.
    pub huber: bool,
    /// Clip the gradient norm at this (0: no clipping).
    pub grad_clip: f32,
    /// Which network is the policy.
    pub policy_net: PolicyNet,
    /// Games played side by side, one batched forward pass per step.
    pub envs: usize,
    /// CNN: frames per input.
    pub frames: usize,
    /// CNN: each frame averaged over this many pixels square before the first convolution (1:
    /// off; configs without it: off).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub frame_pool: usize,
    /// Linear and FFNN: the units the features are read in (configs before it: screen).
    #[serde(default)]
    pub feature_scale: FeatureScale,
    /// Paper mode: the order of the updates over an episode.
    pub order: Order,
    /// Keep the replay memory in checkpoints (exact resume; large files for frames).
    pub checkpoint_replay: bool,
}

/// The most pixels `--augment-shift` may move a frame by (a tenth of its side).
pub const MAX_AUGMENT_SHIFT: u32 = 8;

fn is_zero(pixels: &u32) -> bool {
    *pixels == 0
}

fn one() -> usize {
    1
}

fn is_one(pool: &usize) -> bool {
    *pool == 1
}

/// The frame pools `--frame-pool` takes: factors of the 80-pixel side that leave the two
/// convolutions a picture (20 x 20 at 4).
pub const FRAME_POOLS: [usize; 3] = [1, 2, 4];

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            mode: LearnMode::Ebu,
            backend: default_backend(),
            lr: 5e-4,
            lr_final: None,
            lr_steps: 1_000_000,
            // With gamma 1 the bootstrapped values of a network grow without bound.
            gamma: 0.99,
            batch_size: 32,
            replay_capacity: 100_000,
            learning_starts: 1_000,
            train_every: 4,
            target_every: 500,
            target_tau: 0.0,
            epsilon_start: 1.0,
            epsilon_final: 0.0,
            epsilon_steps: 50_000,
            ebu_beta: 0.5,
            advantage_alpha: 0.0,
            augment_shift: 0,
            double_dqn: false,
            huber: true,
            grad_clip: 10.0,
            policy_net: PolicyNet::Online,
            envs: 1,
            frames: 2,
            frame_pool: 1,
            feature_scale: FeatureScale::Screen,
            order: Order::Backward,
            checkpoint_replay: true,
        }
    }
}

impl NetConfig {
    /// Checks every value; the message names the flag and the bad value.
    pub fn validate(&self, agent: AgentKind) -> Result<()> {
        let bad = |msg: String| Err(Error::invalid(msg));
        for (name, v) in [
            ("epsilon-start", self.epsilon_start),
            ("epsilon", self.epsilon_final),
            ("ebu-beta", self.ebu_beta),
            ("advantage-alpha", self.advantage_alpha),
            ("gamma", self.gamma),
            ("target-tau", self.target_tau),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("--{name} must be in [0, 1], not {v}"));
            }
        }
        for (name, v) in [("net-lr", Some(self.lr)), ("net-lr-final", self.lr_final)] {
            if let Some(lr) = v
                && !(lr > 0.0 && lr.is_finite())
            {
                return bad(format!("--{name} must be positive, not {lr}"));
            }
        }
        if !(self.grad_clip >= 0.0 && self.grad_clip.is_finite()) {
            return bad(format!("--grad-clip must be >= 0, not {}", self.grad_clip));
        }
        if !(1..=4096).contains(&self.envs) {
            return bad(format!("--envs must be in 1..=4096, not {}", self.envs));
        }
        if agent.sees_frames() && self.feature_scale != FeatureScale::Screen {
            return bad(format!(
                "--feature-scale is for the networks of features (linear, ffnn), not {}",
                agent.name()
            ));
        }
        if self.advantage_alpha > 0.0 && self.mode != LearnMode::Ebu {
            return bad(format!(
                "--advantage-alpha is for --mode ebu, not {:?}",
                self.mode
            ));
        }
        if self.augment_shift > 0 && !(agent.sees_frames() && self.mode == LearnMode::Ebu) {
            return bad(format!(
                "--augment-shift is for the CNN in --mode ebu, not {} in --mode {}",
                agent.name(),
                self.mode.name()
            ));
        }
        if self.augment_shift > MAX_AUGMENT_SHIFT {
            return bad(format!(
                "--augment-shift must be at most {MAX_AUGMENT_SHIFT} pixels, not {}",
                self.augment_shift
            ));
        }
        if !FRAME_POOLS.contains(&self.frame_pool) {
            return bad(format!(
                "--frame-pool must be one of {FRAME_POOLS:?}, not {}",
                self.frame_pool
            ));
        }
        if self.frame_pool > 1 && !agent.sees_frames() {
            return bad(format!("--frame-pool is for the CNN, not {}", agent.name()));
        }
        if agent.sees_frames() && !(1..=8).contains(&self.frames) {
            return bad(format!("--frames must be in 1..=8, not {}", self.frames));
        }
        for (name, v) in [
            ("batch-size", self.batch_size as u64),
            ("replay-capacity", self.replay_capacity as u64),
            ("train-every", self.train_every),
            ("target-every", self.target_every),
        ] {
            if v == 0 {
                return bad(format!("--{name} must be positive, not 0"));
            }
        }
        Ok(())
    }

    /// What the network of `agent` sees.
    pub fn input(&self, agent: AgentKind) -> Input {
        if agent.sees_frames() {
            Input::Frames(self.frames)
        } else {
            Input::Features(self.feature_scale)
        }
    }

    /// Epsilon after `steps` env steps (linear from `epsilon_start` to `epsilon_final`).
    pub fn epsilon_at(&self, steps: u64) -> f64 {
        let f = (steps as f64 / self.epsilon_steps.max(1) as f64).min(1.0);
        self.epsilon_start + f * (self.epsilon_final - self.epsilon_start)
    }

    /// Adam's learning rate after `steps` env steps (linear from `lr` to `lr_final` over
    /// `lr_steps`, then constant).
    pub fn lr_at(&self, steps: u64) -> f64 {
        match self.lr_final {
            Some(end) => {
                let f = (steps as f64 / self.lr_steps.max(1) as f64).min(1.0);
                self.lr + f * (end - self.lr)
            }
            None => self.lr,
        }
    }

    /// The learner of `agent`'s network on this config's backend, initialized from `seed`.
    pub fn learner(&self, agent: AgentKind, seed: u64) -> Result<Learner> {
        let lc = LearnerConfig {
            lr: self.lr,
            gamma: self.gamma as f32,
            huber: self.huber,
            grad_clip: (self.grad_clip > 0.0).then_some(self.grad_clip),
            double: self.double_dqn,
        };
        let shape = CnnConfig {
            frames: self.frames,
            side: FRAME_SIDE,
            pool: self.frame_pool,
        };
        let init: fn(&Device, CnnConfig) -> QNetwork = match agent {
            AgentKind::Linear => |d, _| QNetwork::Linear(LinearQ::new(d)),
            AgentKind::Ffnn => |d, _| QNetwork::Ffnn(Ffnn::new(d)),
            AgentKind::Cnn => |d, shape| QNetwork::Cnn(Cnn::new(shape, d)),
            AgentKind::Random | AgentKind::Sarsa | AgentKind::Qlearning => {
                return Err(Error::invalid(format!(
                    "{} is not a network agent",
                    agent.name()
                )));
            }
        };
        let init = move |d: &Device| init(d, shape);
        let len = self.input(agent).input_len();
        Learner::new(init, len, self.backend, lc, seed ^ 0x0e7_5eed)
    }
}

/// A trained network's greedy policy: one of its networks without autodiff, the device it lives
/// on, and what it sees.
#[derive(Clone, Debug)]
pub struct NetPolicy {
    /// The network that plays (without autodiff).
    pub model: QNetwork,
    /// The device it runs on.
    pub device: Device,
    /// What it reads of a game.
    pub input: Input,
    /// Probability of flapping when the two action values tie exactly.
    pub flap_prob: f64,
}

impl NetPolicy {
    /// The policy of `learner`'s online or target network, as `net` says.
    pub fn of(learner: &Learner, input: Input, net: PolicyNet, flap_prob: f64) -> NetPolicy {
        let (model, device) = match net {
            PolicyNet::Online => learner.online(),
            PolicyNet::Target => learner.target(),
        };
        NetPolicy {
            model,
            device,
            input,
            flap_prob,
        }
    }

    /// Q-values of `n` input rows (`[n, input_len]` flat): `[n, 2]` flat, as the network
    /// computes them.
    pub fn q_values_f32(&self, inputs: &[f32], n: usize) -> Vec<f32> {
        let data = TensorData::new(inputs.to_vec(), [n, self.input.input_len()]);
        self.model
            .forward(Tensor::from_data(data, &self.device))
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 Q-values")
    }
}

impl Policy for NetPolicy {
    fn view(&self) -> View {
        View::Net(self.input)
    }

    fn q_values(&self, rows: &[f32], n: usize) -> Vec<[f64; 2]> {
        self.q_values_f32(rows, n)
            .chunks_exact(2)
            .map(|q| [q[0] as f64, q[1] as f64])
            .collect()
    }

    fn flap_prob(&self) -> f64 {
        self.flap_prob
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_network_learning_rate_decays_linearly_then_stays() {
        let constant = NetConfig {
            lr: 2e-4,
            ..Default::default()
        };
        assert_eq!(constant.lr_at(5_000_000), 2e-4);
        let decayed = NetConfig {
            lr_final: Some(2e-5),
            lr_steps: 1000,
            ..constant
        };
        let at = |s| decayed.lr_at(s);
        assert_eq!(at(0), 2e-4);
        assert!((at(500) - 1.1e-4).abs() < 1e-12, "{}", at(500));
        assert!((at(1000) - 2e-5).abs() < 1e-12 && at(1000) == at(9000));
    }
}
