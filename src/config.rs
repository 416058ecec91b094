//! The training config: the one place every hyperparameter lives. Each field's `///` line is
//! its `--help`; the resolved config is saved as `config.json` in the run folder before the first
//! episode and read back by `eval`, `watch` and `--resume`.

use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};

use crate::baseline::{Discretization, StateCoder, TabularFeatures};
use crate::error::{Error, Result};
use crate::model::BackendKind;
use crate::replay::Order;
use crate::sim::{CourseSpec, EnvConfig, Physics, Rewards};

/// Which agent learns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AgentKind {
    /// Flaps with probability --flap-prob; learns nothing (the paper's baseline).
    Random,
    /// Tabular SARSA (the paper's algorithm 2).
    Sarsa,
    /// Tabular Q-learning (the paper's algorithm 1).
    Qlearning,
    /// Q-learning with a linear Q-network on the features (Burn).
    Linear,
    /// Q-learning with the FFNN 3-50-20-2 on the features (Burn).
    Ffnn,
    /// Q-learning with the paper's CNN on 80 x 80 frames (Burn).
    Cnn,
}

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

impl AgentKind {
    pub fn name(self) -> &'static str {
        match self {
            AgentKind::Random => "random",
            AgentKind::Sarsa => "sarsa",
            AgentKind::Qlearning => "qlearning",
            AgentKind::Linear => "linear",
            AgentKind::Ffnn => "ffnn",
            AgentKind::Cnn => "cnn",
        }
    }

    /// A Q-network agent (Burn), not a tabular one.
    pub fn is_network(self) -> bool {
        matches!(self, AgentKind::Linear | AgentKind::Ffnn | AgentKind::Cnn)
    }

    /// A network that sees frames, not features.
    pub fn sees_frames(self) -> bool {
        self == AgentKind::Cnn
    }
}

fn default_backend() -> BackendKind {
    if cfg!(feature = "flex") {
        BackendKind::Flex
    } else {
        BackendKind::Ndarray
    }
}

/// Named recipes that set several hyperparameters at once; flags given on the command line
/// still win.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's best row: Q-learning, r = 10, backward updates, epsilon 0 (the defaults).
    Paper,
    /// A tabular recipe that never dies: Q-learning on the lookahead features, r = 10,
    /// gamma 0.99, 30,000 episodes truncated at score 1000 (see the README's results).
    Solved,
}

fn parse_discretization(s: &str) -> std::result::Result<Discretization, String> {
    s.parse()
}

/// Every hyperparameter of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Args)]
pub struct TrainConfig {
    /// Agent: random (baseline), sarsa, qlearning (tabular), linear or ffnn (Q-networks on the
    /// features), cnn (Q-network on 80 x 80 frames).
    #[arg(long, value_enum, default_value_t = AgentKind::Qlearning)]
    pub agent: AgentKind,
    /// Physics preset: ple (PyGame-Learning-Environment, the paper's game) or classic.
    #[arg(long, value_enum, default_value_t = Physics::Ple)]
    pub physics: Physics,
    /// Grid size r of d(n, r) = r * floor(n / r) for x_diff and y_diff, or `none`.
    #[arg(long, default_value = "10", value_parser = parse_discretization)]
    pub discretization: Discretization,
    /// State features of the table: paper (x_diff, y_diff, y_vel) or lookahead (+ next gap).
    #[arg(long, value_enum, default_value_t = TabularFeatures::Paper)]
    pub features: TabularFeatures,
    /// Order of the updates over the episode memory after each episode.
    #[arg(long, value_enum, default_value_t = Order::Backward)]
    pub order: Order,
    /// Exploration: probability of a random action.
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f64,
    /// Decay epsilon as epsilon / (episode + 1).
    #[arg(long)]
    pub epsilon_decay: bool,
    /// Learning rate eta of the tabular update (0.95: the best of a sweep, see the README).
    #[arg(long, default_value_t = 0.95)]
    pub lr: f64,
    /// Decay the learning rate as lr / (episode + 1).
    #[arg(long)]
    pub lr_decay: bool,
    /// Discount factor gamma (the paper uses 1; network agents default to 0.99 unless given).
    #[arg(long, default_value_t = 1.0)]
    pub gamma: f64,
    /// Probability of flapping for random actions and for breaking exact ties.
    #[arg(long, default_value_t = 0.1)]
    pub flap_prob: f64,
    /// Training episodes (with --resume: the total to reach).
    #[arg(long, default_value_t = 8000)]
    pub episodes: u64,
    /// Seed of the training course and of exploration.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Reward for each frame survived.
    #[arg(long, default_value_t = 0.5, allow_negative_numbers = true)]
    pub reward_alive: f32,
    /// Reward of a frame that passes a pipe (replaces the alive reward, as in the paper's code).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    pub reward_pipe: f32,
    /// Reward of the frame in which the bird dies.
    #[arg(long, default_value_t = -1000.0, allow_negative_numbers = true)]
    pub reward_death: f32,
    /// Truncate a training episode at this score (a time limit: it is still bootstrapped).
    #[arg(long, default_value_t = 10_000)]
    pub train_max_score: u32,
    /// Write a checkpoint every this many episodes (and at the end, and on Ctrl-C).
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: u64,
    /// Evaluate every this many episodes during training (0: only at the end).
    #[arg(long, default_value_t = 0)]
    pub eval_every: u64,
    /// Evaluation episodes (fixed seeds, disjoint from training).
    #[arg(long, default_value_t = 100)]
    pub eval_episodes: u32,
    /// Evaluation score cap: an episode that reaches it counts as capped.
    #[arg(long, default_value_t = 10_000)]
    pub eval_max_score: u32,
    /// Networks: how they learn (paper, dqn, or ebu: episodic backward update).
    #[arg(long, value_enum, default_value_t = LearnMode::Ebu)]
    pub mode: LearnMode,
    /// Networks: Burn backend (ndarray, flex, or wgpu if compiled in).
    #[arg(long, value_enum, default_value_t = default_backend())]
    pub backend: BackendKind,
    /// Networks: Adam's learning rate (at the start, with --net-lr-final).
    #[arg(long, default_value_t = 5e-4)]
    pub net_lr: f64,
    /// Networks: Adam's learning rate after --net-lr-steps env steps, reached linearly from
    /// --net-lr (unset: --net-lr throughout).
    #[arg(long)]
    #[serde(default)]
    pub net_lr_final: Option<f64>,
    /// Networks: env steps of the linear learning-rate decay to --net-lr-final.
    #[arg(long, default_value_t = 1_000_000)]
    #[serde(default = "default_net_lr_steps")]
    pub net_lr_steps: u64,
    /// Networks: minibatch size.
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Networks: transitions the replay memory holds (oldest whole episodes go first).
    #[arg(long, default_value_t = 100_000)]
    pub replay_capacity: usize,
    /// Networks: env steps before the first update.
    #[arg(long, default_value_t = 1_000)]
    pub learning_starts: u64,
    /// Networks: env steps per gradient update (dqn and ebu).
    #[arg(long, default_value_t = 4)]
    pub train_every: u64,
    /// Networks: gradient updates between target-network syncs (hard updates).
    #[arg(long, default_value_t = 500)]
    pub target_every: u64,
    /// Networks: epsilon at the start, decayed linearly to --epsilon over --epsilon-steps.
    #[arg(long, default_value_t = 1.0)]
    pub epsilon_start: f64,
    /// Networks: env steps of the linear epsilon decay.
    #[arg(long, default_value_t = 50_000)]
    pub epsilon_steps: u64,
    /// Networks (ebu): diffusion factor beta of the backward targets.
    #[arg(long, default_value_t = 0.5)]
    pub ebu_beta: f64,
    /// Networks (dqn): double-DQN targets.
    #[arg(long)]
    pub double_dqn: bool,
    /// Networks: squared-error loss instead of Huber.
    #[arg(long)]
    pub mse: bool,
    /// Networks: clip the gradient norm at this (0: no clipping).
    #[arg(long, default_value_t = 10.0)]
    pub grad_clip: f32,
    /// Networks: soft target updates, target += tau (online - target) after every update
    /// (0: hard copies every --target-every updates).
    #[arg(long, default_value_t = 0.0)]
    #[serde(default)]
    pub target_tau: f64,
    /// Networks: which network is the policy (plays evaluations, is kept as best.ckpt and
    /// exported): online, or target (best with --target-tau).
    #[arg(long, value_enum, default_value_t = PolicyNet::Online)]
    #[serde(default)]
    pub policy_net: PolicyNet,
    /// Networks: games played side by side, one batched forward pass per step (1 to 4096).
    #[arg(long, default_value_t = 1)]
    #[serde(default = "default_envs")]
    pub envs: usize,
    /// CNN: frames per input, the k most recent (1 is the paper's input; 2 or 4 show velocity).
    #[arg(long, default_value_t = 2)]
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// Also checkpoint at the first episode end after this many minutes (0: only every
    /// --checkpoint-every episodes).
    #[arg(long, default_value_t = 10.0)]
    #[serde(default)]
    pub checkpoint_minutes: f64,
    /// Networks: leave the replay memory out of checkpoints (small files; a resume starts with
    /// an empty memory, so it is no longer exact).
    #[arg(long)]
    #[serde(default)]
    pub no_checkpoint_replay: bool,
}

fn default_net_lr_steps() -> u64 {
    1_000_000
}

fn default_frames() -> usize {
    2
}

fn default_envs() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        use clap::Parser;
        #[derive(Parser)]
        struct Wrap {
            #[command(flatten)]
            c: TrainConfig,
        }
        Wrap::parse_from(["flapai"]).c
    }
}

impl TrainConfig {
    /// Checks every value; the message names the flag and the bad value.
    pub fn validate(&self) -> Result<()> {
        let unit = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(Error::invalid(format!(
                    "--{name} must be in [0, 1], not {v}"
                )))
            }
        };
        unit("epsilon", self.epsilon)?;
        unit("flap-prob", self.flap_prob)?;
        unit("gamma", self.gamma)?;
        if self.agent.is_network() {
            unit("epsilon-start", self.epsilon_start)?;
            unit("ebu-beta", self.ebu_beta)?;
            if !(self.net_lr > 0.0 && self.net_lr.is_finite()) {
                return Err(Error::invalid(format!(
                    "--net-lr must be positive, not {}",
                    self.net_lr
                )));
            }
            if let Some(lr) = self.net_lr_final
                && !(lr > 0.0 && lr.is_finite())
            {
                return Err(Error::invalid(format!(
                    "--net-lr-final must be positive, not {lr}"
                )));
            }
            if !(self.grad_clip >= 0.0 && self.grad_clip.is_finite()) {
                return Err(Error::invalid(format!(
                    "--grad-clip must be >= 0, not {}",
                    self.grad_clip
                )));
            }
            unit("target-tau", self.target_tau)?;
            if !(1..=4096).contains(&self.envs) {
                return Err(Error::invalid(format!(
                    "--envs must be in 1..=4096, not {}",
                    self.envs
                )));
            }
            if self.agent.sees_frames() && !(1..=8).contains(&self.frames) {
                return Err(Error::invalid(format!(
                    "--frames must be in 1..=8, not {}",
                    self.frames
                )));
            }
            for (name, v) in [
                ("batch-size", self.batch_size as u64),
                ("replay-capacity", self.replay_capacity as u64),
                ("train-every", self.train_every),
                ("target-every", self.target_every),
            ] {
                if v == 0 {
                    return Err(Error::invalid(format!("--{name} must be positive, not 0")));
                }
            }
            crate::model::device(self.backend)?;
        }
        if !(self.lr > 0.0 && self.lr <= 1.0) {
            return Err(Error::invalid(format!(
                "--lr must be in (0, 1] for a tabular agent, not {}",
                self.lr
            )));
        }
        let positive = |name: &str, v: u64| {
            if v > 0 {
                Ok(())
            } else {
                Err(Error::invalid(format!("--{name} must be positive, not 0")))
            }
        };
        positive("episodes", self.episodes)?;
        positive("checkpoint-every", self.checkpoint_every)?;
        if !(self.checkpoint_minutes >= 0.0 && self.checkpoint_minutes.is_finite()) {
            return Err(Error::invalid(format!(
                "--checkpoint-minutes must be >= 0, not {}",
                self.checkpoint_minutes
            )));
        }
        positive("eval-episodes", self.eval_episodes as u64)?;
        positive("eval-max-score", self.eval_max_score as u64)?;
        positive("train-max-score", self.train_max_score as u64)?;
        for (name, v) in [
            ("reward-alive", self.reward_alive),
            ("reward-pipe", self.reward_pipe),
            ("reward-death", self.reward_death),
        ] {
            if !v.is_finite() {
                return Err(Error::invalid(format!("--{name} must be finite, not {v}")));
            }
        }
        Ok(())
    }

    /// The preset's values, for every field the user did not set (`is_set(field)`).
    pub fn apply_preset(&mut self, preset: Preset, is_set: impl Fn(&str) -> bool) {
        let base = TrainConfig::default();
        let recipe = match preset {
            Preset::Paper => base,
            // Never dies in evaluation (100 of 100 courses reach the 10,000 cap): the lookahead
            // feature lets the bird prepare for a far higher or lower next gap, gamma 0.99 keeps
            // the values bounded (with gamma 1 they grow with the time left, which the state
            // cannot see), and training episodes truncated at 1000 keep the starts varied.
            Preset::Solved => TrainConfig {
                features: TabularFeatures::Lookahead,
                discretization: Discretization(Some(10)),
                gamma: 0.99,
                train_max_score: 1000,
                episodes: 30_000,
                ..base
            },
        };
        macro_rules! take {
            ($($field:ident),*) => {$(
                if !is_set(stringify!($field)) {
                    self.$field = recipe.$field.clone();
                }
            )*};
        }
        take!(
            agent,
            physics,
            discretization,
            features,
            order,
            epsilon,
            epsilon_decay,
            lr,
            lr_decay,
            gamma,
            flap_prob,
            episodes,
            reward_alive,
            reward_pipe,
            reward_death,
            train_max_score
        );
    }

    /// Defaults that differ for the network agents, for every field the user did not set:
    /// gamma 0.99 (with gamma 1 the bootstrapped values of a network grow without bound).
    pub fn apply_network_defaults(&mut self, is_set: impl Fn(&str) -> bool) {
        if self.agent.is_network() && !is_set("gamma") {
            self.gamma = 0.99;
        }
    }

    pub fn rewards(&self) -> Rewards {
        Rewards {
            alive: self.reward_alive,
            pipe: self.reward_pipe,
            death: self.reward_death,
        }
    }

    /// The training env: random course from the run's seed, truncated at the training cap.
    pub fn train_env(&self) -> EnvConfig {
        EnvConfig {
            physics: self.physics,
            rewards: self.rewards(),
            course: CourseSpec::Random,
            max_steps: None,
            max_score: Some(self.train_max_score),
        }
    }

    /// The evaluation env: the same game, capped at the evaluation score.
    pub fn eval_env(&self, max_score: u32) -> EnvConfig {
        EnvConfig {
            max_score: Some(max_score),
            ..self.train_env()
        }
    }

    pub fn coder(&self) -> StateCoder {
        StateCoder {
            features: self.features,
            discretization: self.discretization,
        }
    }

    /// Networks: epsilon after `steps` env steps (linear from --epsilon-start to --epsilon).
    pub fn net_epsilon_at(&self, steps: u64) -> f64 {
        let f = (steps as f64 / self.epsilon_steps.max(1) as f64).min(1.0);
        self.epsilon_start + f * (self.epsilon - self.epsilon_start)
    }

    /// Networks: Adam's learning rate after `steps` env steps (linear from --net-lr to
    /// --net-lr-final over --net-lr-steps, then constant).
    pub fn net_lr_at(&self, steps: u64) -> f64 {
        match self.net_lr_final {
            Some(end) => {
                let f = (steps as f64 / self.net_lr_steps.max(1) as f64).min(1.0);
                self.net_lr + f * (end - self.net_lr)
            }
            None => self.net_lr,
        }
    }

    /// Epsilon in episode `i` (0-based).
    pub fn epsilon_at(&self, i: u64) -> f64 {
        if self.epsilon_decay {
            self.epsilon / (i + 1) as f64
        } else {
            self.epsilon
        }
    }

    /// Learning rate in episode `i` (0-based).
    pub fn lr_at(&self, i: u64) -> f64 {
        if self.lr_decay {
            self.lr / (i + 1) as f64
        } else {
            self.lr
        }
    }

    /// A one-line summary for logs and tables.
    pub fn describe(&self) -> String {
        if self.agent.is_network() {
            let input = if self.agent.sees_frames() {
                format!(" frames={}", self.frames)
            } else {
                String::new()
            };
            return format!(
                "{}{input} mode={:?} backend={} adam-lr={}{} gamma={} batch={} epsilon {}->{} over {} steps physics={}{}",
                self.agent.name(),
                self.mode,
                self.backend.name(),
                self.net_lr,
                self.net_lr_final
                    .map(|f| format!("->{f} over {} steps", self.net_lr_steps))
                    .unwrap_or_default(),
                self.gamma,
                self.batch_size,
                self.epsilon_start,
                self.epsilon,
                self.epsilon_steps,
                self.physics.name(),
                match self.policy_net {
                    PolicyNet::Online => "",
                    PolicyNet::Target => " policy=target-network",
                }
            );
        }
        format!(
            "{} r={} {} {} eps={}{} lr={}{} gamma={} physics={}",
            self.agent.name(),
            self.discretization,
            self.features_name(),
            self.order.name(),
            self.epsilon,
            if self.epsilon_decay { "/(i+1)" } else { "" },
            self.lr,
            if self.lr_decay { "/(i+1)" } else { "" },
            self.gamma,
            self.physics.name()
        )
    }

    fn features_name(&self) -> &'static str {
        match self.features {
            TabularFeatures::Paper => "paper-features",
            TabularFeatures::Lookahead => "lookahead-features",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_best_row_and_valid() {
        let c = TrainConfig::default();
        assert_eq!(c.agent, AgentKind::Qlearning);
        assert_eq!(c.discretization, Discretization(Some(10)));
        assert_eq!(
            (c.order, c.epsilon, c.episodes),
            (Order::Backward, 0.0, 8000)
        );
        c.validate().unwrap();
    }

    #[test]
    fn bad_values_name_the_flag() {
        let bad = [
            TrainConfig {
                lr: 0.0,
                ..Default::default()
            },
            TrainConfig {
                epsilon: 1.5,
                ..Default::default()
            },
            TrainConfig {
                episodes: 0,
                ..Default::default()
            },
        ];
        let msgs: Vec<String> = bad
            .iter()
            .map(|c| c.validate().unwrap_err().to_string())
            .collect();
        assert!(msgs[0].contains("--lr"));
        assert!(msgs[1].contains("--epsilon"));
        assert!(msgs[2].contains("--episodes"));
    }

    #[test]
    fn the_network_learning_rate_decays_linearly_then_stays() {
        let constant = TrainConfig {
            net_lr: 2e-4,
            ..Default::default()
        };
        assert_eq!(constant.net_lr_at(5_000_000), 2e-4);
        let decayed = TrainConfig {
            net_lr_final: Some(2e-5),
            net_lr_steps: 1000,
            ..constant
        };
        let at = |s| decayed.net_lr_at(s);
        assert_eq!(at(0), 2e-4);
        assert!((at(500) - 1.1e-4).abs() < 1e-12, "{}", at(500));
        assert!((at(1000) - 2e-5).abs() < 1e-12 && at(1000) == at(9000));
    }

    #[test]
    fn presets_keep_flags_the_user_set() {
        let mut c = TrainConfig {
            lr: 0.3,
            ..Default::default()
        };
        c.apply_preset(Preset::Solved, |f| f == "lr");
        assert_eq!(c.lr, 0.3);
        assert_eq!(c.features, TabularFeatures::Lookahead);
    }
}
