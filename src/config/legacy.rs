//! The flat `config.json` of run folders of format 1, read into today's config in parts.

use serde::Deserialize;

use super::{
    AgentConfig, Checkpoints, EVAL_SEED_BASE, EnvSettings, Evaluation, RunConfig, Schedule,
};
use crate::agents::net::{LearnMode, NetConfig, PolicyNet};
use crate::agents::tabular::{Discretization, TabularConfig, TabularFeatures};
use crate::agents::{AgentKind, FeatureScale};
use crate::model::BackendKind;
use crate::replay::Order;
use crate::sim::Physics;

/// The flat `config.json` of run folders of format 1 (flapai before the config in parts): every
/// hyperparameter in one struct, `epsilon` the tabular epsilon and the networks' final one.
#[derive(Clone, Debug, Deserialize)]
pub struct LegacyConfig {
    agent: AgentKind,
    physics: Physics,
    discretization: Discretization,
    features: TabularFeatures,
    order: Order,
    epsilon: f64,
    epsilon_decay: bool,
    lr: f64,
    lr_decay: bool,
    gamma: f64,
    flap_prob: f64,
    episodes: u64,
    seed: u64,
    reward_alive: f32,
    reward_pipe: f32,
    reward_death: f32,
    train_max_score: u32,
    checkpoint_every: u64,
    eval_every: u64,
    eval_episodes: u32,
    eval_max_score: u32,
    mode: LearnMode,
    backend: BackendKind,
    net_lr: f64,
    #[serde(default)]
    net_lr_final: Option<f64>,
    #[serde(default = "default_net_lr_steps")]
    net_lr_steps: u64,
    batch_size: usize,
    replay_capacity: usize,
    learning_starts: u64,
    train_every: u64,
    target_every: u64,
    epsilon_start: f64,
    epsilon_steps: u64,
    ebu_beta: f64,
    double_dqn: bool,
    mse: bool,
    grad_clip: f32,
    #[serde(default)]
    target_tau: f64,
    #[serde(default)]
    policy_net: PolicyNet,
    #[serde(default = "default_envs")]
    envs: usize,
    #[serde(default = "default_frames")]
    frames: usize,
    #[serde(default)]
    checkpoint_minutes: f64,
    #[serde(default)]
    no_checkpoint_replay: bool,
}

fn default_net_lr_steps() -> u64 {
    1_000_000
}

fn default_envs() -> usize {
    1
}

fn default_frames() -> usize {
    2
}

impl From<LegacyConfig> for RunConfig {
    fn from(o: LegacyConfig) -> RunConfig {
        let family = if o.agent.is_network() {
            AgentConfig::Network(NetConfig {
                mode: o.mode,
                backend: o.backend,
                lr: o.net_lr,
                lr_final: o.net_lr_final,
                lr_steps: o.net_lr_steps,
                gamma: o.gamma,
                batch_size: o.batch_size,
                replay_capacity: o.replay_capacity,
                learning_starts: o.learning_starts,
                train_every: o.train_every,
                target_every: o.target_every,
                target_tau: o.target_tau,
                epsilon_start: o.epsilon_start,
                epsilon_final: o.epsilon,
                epsilon_steps: o.epsilon_steps,
                ebu_beta: o.ebu_beta,
                advantage_alpha: 0.0,
                augment_shift: 0,
                double_dqn: o.double_dqn,
                huber: !o.mse,
                grad_clip: o.grad_clip,
                policy_net: o.policy_net,
                envs: o.envs,
                frames: o.frames,
                frame_pool: 1,
                feature_scale: FeatureScale::Screen,
                order: o.order,
                checkpoint_replay: !o.no_checkpoint_replay,
            })
        } else {
            AgentConfig::Tabular(TabularConfig {
                discretization: o.discretization,
                features: o.features,
                order: o.order,
                epsilon: o.epsilon,
                epsilon_decay: o.epsilon_decay,
                lr: o.lr,
                lr_decay: o.lr_decay,
                gamma: o.gamma,
            })
        };
        RunConfig {
            agent: o.agent,
            seed: o.seed,
            flap_prob: o.flap_prob,
            env: EnvSettings {
                physics: o.physics,
                reward_alive: o.reward_alive,
                reward_pipe: o.reward_pipe,
                reward_death: o.reward_death,
                train_max_score: o.train_max_score,
                frame_skip: 1,
            },
            family,
            schedule: Schedule {
                episodes: o.episodes,
                total_steps: None,
            },
            // Format 1's periodic evaluations played the protocol's courses: a resumed run goes
            // on choosing its best.ckpt as it did.
            evaluation: Evaluation {
                every: o.eval_every,
                episodes: o.eval_episodes,
                max_score: o.eval_max_score,
                first_course: EVAL_SEED_BASE,
                finalists: None,
            },
            checkpoints: Checkpoints {
                every: o.checkpoint_every,
                minutes: o.checkpoint_minutes,
            },
        }
    }
}
