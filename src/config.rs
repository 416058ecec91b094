//! A run's resolved config, in parts: the game ([`EnvSettings`]), the agent's family
//! ([`AgentConfig`]: tabular or network, each with only its own hyperparameters), the
//! [`Schedule`], the periodic [`Evaluation`] and the [`Checkpoints`]. It is saved as
//! `config.json` in the run folder before the first episode and read back by `eval`, `watch` and
//! `--resume`. The command line's raw flags live in `cli` and resolve into this (ripgrep's
//! `lowargs` / `hiargs` split); the flat `config.json` of older runs is read by
//! [`LegacyConfig`].

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use crate::agents::net::{LearnMode, NetConfig, PolicyNet};
use crate::agents::tabular::{Discretization, TabularConfig, TabularFeatures};
use crate::agents::{AgentKind, FeatureScale, Input};
use crate::error::{Error, Result};
use crate::model::BackendKind;
use crate::replay::Order;
use crate::sim::{CourseSpec, EnvConfig, Physics, Rewards};

/// Evaluation course k is seeded with `EVAL_SEED_BASE + k`. Training courses use the run's
/// `--seed` (one stream per run), so keep training seeds below this.
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

/// A second block of courses, for choosing among checkpoints (`flapai eval --first-course`)
/// without choosing on the protocol's courses: a run's periodic evaluations play it.
pub const VALIDATION_SEED_BASE: u64 = 2_000_000_000;

/// `flapai eval`'s default number of courses (DESIGN.md's protocol).
pub const EVAL_EPISODES: u32 = 100;

/// `flapai eval`'s default score cap (DESIGN.md's protocol).
pub const EVAL_MAX_SCORE: u32 = 10_000;

/// The game a run trains on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSettings {
    /// ple (PyGame-Learning-Environment, the paper's game) or classic.
    pub physics: Physics,
    /// Reward for each frame survived.
    pub reward_alive: f32,
    /// Reward of a frame that passes a pipe (replaces the alive reward, as in the paper's code).
    pub reward_pipe: f32,
    /// Reward of the frame in which the bird dies.
    pub reward_death: f32,
    /// Truncate a training episode at this score (a time limit: it is still bootstrapped).
    pub train_max_score: u32,
}

impl Default for EnvSettings {
    fn default() -> Self {
        EnvSettings {
            physics: Physics::Ple,
            reward_alive: 0.5,
            reward_pipe: 5.0,
            reward_death: -1000.0,
            train_max_score: 10_000,
        }
    }
}

impl EnvSettings {
    pub fn rewards(&self) -> Rewards {
        Rewards {
            alive: self.reward_alive,
            pipe: self.reward_pipe,
            death: self.reward_death,
        }
    }

    /// The training env: random courses, truncated at the training cap.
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
}

/// The hyperparameters of the agent's family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AgentConfig {
    Tabular(TabularConfig),
    Network(NetConfig),
}

/// How long a run trains: to `episodes`, or to the first episode end where its finished
/// episodes have played `total_steps` env steps, whichever comes first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    /// Training episodes (a resume's `--episodes` raises it).
    pub episodes: u64,
    /// Env steps of the finished training episodes (a resume's `--total-steps` raises it): a
    /// length that is the same for a bird that dies early and one that lives long (SB3's
    /// `total_timesteps`; runs before it: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_steps: Option<u64>,
}

impl Schedule {
    /// Whether a run that has finished `episodes` episodes of `steps` env steps in all is at
    /// its end.
    pub fn reached(&self, episodes: u64, steps: u64) -> bool {
        episodes >= self.episodes || self.total_steps.is_some_and(|n| steps >= n)
    }
}

/// The evaluations during training: every `every` episodes on the courses from `first_course`
/// (the validation block: `best.ckpt` is chosen there), and at the end on the protocol's
/// courses, `episodes` courses each time, capped at `max_score`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    /// Evaluate every this many episodes (0: only at the end).
    pub every: u64,
    /// Courses per evaluation.
    pub episodes: u32,
    /// Score cap per course.
    pub max_score: u32,
    /// Seed of the periodic evaluations' first course ([`VALIDATION_SEED_BASE`]; runs of
    /// format 1 chose on the protocol's, [`EVAL_SEED_BASE`]).
    #[serde(default = "validation_block")]
    pub first_course: u64,
    /// The policies of the best few periodic evaluations, validated again at the run's end to
    /// choose its model (none: `best.ckpt` is the chosen model; runs before it: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finalists: Option<Finalists>,
}

fn validation_block() -> u64 {
    VALIDATION_SEED_BASE
}

/// A run's finalists: the policies of its `count` best periodic evaluations so far, kept in
/// `checkpoints/finalists/`. At the run's end each plays the same validation courses again,
/// capped at `max_score` rather than the periodic evaluations' cap, and the best of them is
/// the run's chosen model: a low cap that most courses reach ranks a good network's
/// checkpoints by chance (`docs/results.md`, "The validation cap compresses the choice").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Finalists {
    /// Finalists kept.
    pub count: u32,
    /// Score cap of their second validation.
    pub max_score: u32,
    /// Courses of their second validation, the first of the periodic evaluations' block (none:
    /// as many as the periodic evaluations play): a CNN's scores spread about as widely as their
    /// mean, so 20 courses tell close finalists apart by chance (`docs/results.md`, "More
    /// courses for the finalists").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<u32>,
}

impl Finalists {
    /// The courses of the second validation, for periodic evaluations of `periodic` courses.
    pub fn courses(self, periodic: u32) -> u32 {
        self.episodes.unwrap_or(periodic)
    }
}

/// When checkpoints are written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoints {
    /// Every this many episodes (and at the end, and on Ctrl-C).
    pub every: u64,
    /// Also at the first episode end this many minutes after the last one (0: never).
    pub minutes: f64,
}

/// Every setting of a training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    /// Which agent learns.
    pub agent: AgentKind,
    /// Seed of the training course, of exploration and of the networks' initial weights.
    pub seed: u64,
    /// Probability of flapping for random actions and for breaking exact ties.
    pub flap_prob: f64,
    pub env: EnvSettings,
    /// The family's hyperparameters (`"tabular"` or `"network"` in `config.json`).
    #[serde(flatten)]
    pub family: AgentConfig,
    pub schedule: Schedule,
    pub evaluation: Evaluation,
    pub checkpoints: Checkpoints,
}

impl Default for RunConfig {
    /// The paper's best row: Q-learning, r = 10, backward updates, epsilon 0.
    fn default() -> Self {
        RunConfig::new(AgentKind::Qlearning)
    }
}

impl RunConfig {
    /// The defaults for `agent`: its family's defaults, the paper's game and 8000 episodes.
    pub fn new(agent: AgentKind) -> RunConfig {
        RunConfig {
            agent,
            seed: 0,
            flap_prob: 0.1,
            env: EnvSettings::default(),
            family: if agent.is_network() {
                AgentConfig::Network(NetConfig::default())
            } else {
                AgentConfig::Tabular(TabularConfig::default())
            },
            schedule: Schedule {
                episodes: 8000,
                total_steps: None,
            },
            evaluation: Evaluation {
                every: 0,
                episodes: 100,
                max_score: 10_000,
                first_course: VALIDATION_SEED_BASE,
                finalists: None,
            },
            checkpoints: Checkpoints {
                every: 500,
                minutes: 10.0,
            },
        }
    }

    /// The network part, if the agent is a network.
    pub fn net(&self) -> Option<&NetConfig> {
        match &self.family {
            AgentConfig::Network(n) => Some(n),
            AgentConfig::Tabular(_) => None,
        }
    }

    /// The network part, if the agent is a network.
    pub fn net_mut(&mut self) -> Option<&mut NetConfig> {
        match &mut self.family {
            AgentConfig::Network(n) => Some(n),
            AgentConfig::Tabular(_) => None,
        }
    }

    /// The tabular part, if the agent is tabular.
    pub fn tabular(&self) -> Option<&TabularConfig> {
        match &self.family {
            AgentConfig::Tabular(t) => Some(t),
            AgentConfig::Network(_) => None,
        }
    }

    /// The tabular part, if the agent is tabular.
    pub fn tabular_mut(&mut self) -> Option<&mut TabularConfig> {
        match &mut self.family {
            AgentConfig::Tabular(t) => Some(t),
            AgentConfig::Network(_) => None,
        }
    }

    /// The training env.
    pub fn train_env(&self) -> EnvConfig {
        self.env.train_env()
    }

    /// Checks every value; the message names the flag and the bad value.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::invalid(msg));
        if !(0.0..=1.0).contains(&self.flap_prob) {
            return bad(format!(
                "--flap-prob must be in [0, 1], not {}",
                self.flap_prob
            ));
        }
        match &self.family {
            AgentConfig::Tabular(t) if !self.agent.is_network() => t.validate()?,
            AgentConfig::Network(n) if self.agent.is_network() => {
                n.validate(self.agent)?;
                crate::model::device(n.backend)?;
            }
            _ => {
                return bad(format!(
                    "the config of a {} agent holds the other family's part",
                    self.agent.name()
                ));
            }
        }
        for (name, v) in [
            ("episodes", self.schedule.episodes),
            ("checkpoint-every", self.checkpoints.every),
            ("eval-episodes", self.evaluation.episodes.into()),
            ("eval-max-score", self.evaluation.max_score.into()),
            ("train-max-score", self.env.train_max_score.into()),
        ] {
            if v == 0 {
                return bad(format!("--{name} must be positive, not 0"));
            }
        }
        if let Some(f) = self.evaluation.finalists {
            if f.count == 0 {
                return bad("--finalists must be positive, not 0".into());
            }
            if f.max_score == 0 {
                return bad("--finalist-max-score must be positive, not 0".into());
            }
            if f.episodes == Some(0) {
                return bad("--finalist-episodes must be positive, not 0".into());
            }
            if self.evaluation.every == 0 {
                return bad(format!(
                    "--finalists {} needs periodic evaluations to choose among: give --eval-every N \
                     (or --finalists 0)",
                    f.count
                ));
            }
        }
        if self.schedule.total_steps == Some(0) {
            return bad("--total-steps must be positive, not 0".into());
        }
        let minutes = self.checkpoints.minutes;
        if !(minutes >= 0.0 && minutes.is_finite()) {
            return bad(format!("--checkpoint-minutes must be >= 0, not {minutes}"));
        }
        for (name, v) in [
            ("reward-alive", self.env.reward_alive),
            ("reward-pipe", self.env.reward_pipe),
            ("reward-death", self.env.reward_death),
        ] {
            if !v.is_finite() {
                return bad(format!("--{name} must be finite, not {v}"));
            }
        }
        Ok(())
    }

    /// A one-line summary for logs and tables.
    pub fn describe(&self) -> String {
        let physics = self.env.physics.name();
        match &self.family {
            AgentConfig::Network(n) => {
                let input = match n.input(self.agent) {
                    Input::Frames(k) => format!(" frames={k}"),
                    Input::Features => String::new(),
                    Input::GapFeatures => " feature-scale=gap".into(),
                    Input::ClippedFeatures => " feature-scale=clipped".into(),
                };
                format!(
                    "{}{input} mode={:?} backend={} adam-lr={}{} gamma={} batch={} epsilon {}->{} over {} steps physics={physics}{}",
                    self.agent.name(),
                    n.mode,
                    n.backend.name(),
                    n.lr,
                    n.lr_final
                        .map(|f| format!("->{f} over {} steps", n.lr_steps))
                        .unwrap_or_default(),
                    n.gamma,
                    n.batch_size,
                    n.epsilon_start,
                    n.epsilon_final,
                    n.epsilon_steps,
                    match n.policy_net {
                        PolicyNet::Online => "",
                        PolicyNet::Target => " policy=target-network",
                    }
                )
            }
            AgentConfig::Tabular(t) => format!(
                "{} r={} {} {} eps={}{} lr={}{} gamma={} physics={physics}",
                self.agent.name(),
                t.discretization,
                match t.features {
                    TabularFeatures::Paper => "paper-features",
                    TabularFeatures::Lookahead => "lookahead-features",
                },
                t.order.name(),
                t.epsilon,
                if t.epsilon_decay { "/(i+1)" } else { "" },
                t.lr,
                if t.lr_decay { "/(i+1)" } else { "" },
                t.gamma,
            ),
        }
    }
}

/// Named recipes: a whole config; flags given on the command line still win.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's best row: Q-learning, r = 10, backward updates, epsilon 0 (the defaults).
    Paper,
    /// A tabular recipe that never dies: Q-learning on the lookahead features, r = 10,
    /// gamma 0.99, 30,000 episodes truncated at score 1000 (`docs/results.md`).
    Solved,
    /// The FFNN's recipe: EBU, rewards scaled to +0.1 / +1 / -1, Adam 2.5e-4, epsilon 1 -> 0.001
    /// over 200,000 steps, hard target copies every 1000 updates, training episodes truncated
    /// at 30 pipes, an evaluation every 250 episodes, 16,000 episodes (`docs/results.md`).
    Ffnn,
    /// The shipped CNN's recipe (run D): 2 frames, EBU, a 200,000-frame replay, soft target
    /// updates (tau 0.005) and the target network as the policy, Adam 2e-4 -> 2e-5 over a
    /// million steps, training episodes truncated at 1000, 2,000,000 env steps.
    Cnn,
}

impl Preset {
    /// The name the command line gives it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Solved => "solved",
            Preset::Ffnn => "ffnn",
            Preset::Cnn => "cnn",
        }
    }

    pub fn config(self) -> RunConfig {
        let mut c = RunConfig::default();
        // The networks' recipes scale the rewards: the paper's -1000 dwarfs everything else a
        // network must resolve (`docs/results.md`).
        let scaled = EnvSettings {
            reward_alive: 0.1,
            reward_pipe: 1.0,
            reward_death: -1.0,
            ..EnvSettings::default()
        };
        // The networks' choice: the 5 best periodic validations, played again at the
        // protocol's cap when the run ends (`docs/results.md`, "Choosing among finalists").
        let finalists = Some(Finalists {
            count: 5,
            max_score: EVAL_MAX_SCORE,
            episodes: None,
        });
        match self {
            Preset::Paper => {}
            // Never dies in evaluation (100 of 100 courses reach the 10,000 cap): the lookahead
            // feature lets the bird prepare for a far higher or lower next gap, gamma 0.99 keeps
            // the values bounded (with gamma 1 they grow with the time left, which the state
            // cannot see), and training episodes truncated at 1000 keep the starts varied.
            Preset::Solved => {
                let t = c.tabular_mut().expect("the paper's agent is tabular");
                t.features = TabularFeatures::Lookahead;
                t.discretization = Discretization(Some(10));
                t.gamma = 0.99;
                c.env.train_max_score = 1000;
                c.schedule.episodes = 30_000;
            }
            // Truncating training episodes at 30 pipes keeps episode starts (the first pipe's
            // far x distances, which no later frame shows) in the memory: with long episodes
            // the network forgets them and collapses (`docs/results.md`, "The FFNN over seeds"). 16,000
            // episodes, not 8000: the runs that had not learned by 8000 were the short ones
            // (birds that die early play few steps), and the longer runs catch up (`docs/results.md`).
            Preset::Ffnn => {
                c = RunConfig::new(AgentKind::Ffnn);
                c.env = EnvSettings {
                    train_max_score: 30,
                    ..scaled
                };
                c.schedule.episodes = 16_000;
                // Most good checkpoints cap the validations at 1000: the finalists tell them
                // apart.
                c.evaluation = Evaluation {
                    every: 250,
                    episodes: 20,
                    max_score: 1000,
                    finalists,
                    ..c.evaluation
                };
                let n = c.net_mut().expect("a network");
                (n.mode, n.lr, n.target_every) = (LearnMode::Ebu, 2.5e-4, 1000);
                (n.epsilon_final, n.epsilon_steps) = (0.001, 200_000);
            }
            // Training episodes truncated at 30 pipes, as the FFNN's: at 1000, a good bird's
            // episodes grow to thousands of env steps, so the memory holds few of them (few
            // starts) and a run validates rarely per env step; at 30 every seed of three at the
            // AVX2 level passed 200 where 1000 passed it on two (`docs/results.md`, "CNN
            // variants over seeds").
            Preset::Cnn => {
                c = RunConfig::new(AgentKind::Cnn);
                c.env = EnvSettings {
                    train_max_score: 30,
                    ..scaled
                };
                // A length in env steps, not episodes: 1500 episodes were 2.0 M env steps for
                // seed 0 and 0.5-0.8 M for the seeds that learned slower (their birds die
                // sooner), which then stopped with a quarter of the experience
                // (`docs/results.md`, "`--preset cnn` in env steps"). Seed 0's 1500 episodes end at 2.0 M.
                (c.schedule.episodes, c.schedule.total_steps) = (1_000_000, Some(2_000_000));
                // Most good checkpoints cap the validations at 200: the finalists tell them
                // apart.
                c.evaluation = Evaluation {
                    every: 50,
                    episodes: 20,
                    max_score: 200,
                    finalists,
                    ..c.evaluation
                };
                c.checkpoints.every = 1000;
                let n = c.net_mut().expect("a network");
                (n.mode, n.frames, n.replay_capacity) = (LearnMode::Ebu, 2, 200_000);
                (n.lr, n.lr_final, n.lr_steps) = (2e-4, Some(2e-5), 1_000_000);
                (n.epsilon_start, n.epsilon_final, n.epsilon_steps) = (1.0, 0.001, 20_000);
                (n.target_tau, n.train_every, n.learning_starts) = (0.005, 4, 1000);
                n.policy_net = PolicyNet::Target;
            }
        }
        c
    }
}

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
                double_dqn: o.double_dqn,
                huber: !o.mse,
                grad_clip: o.grad_clip,
                policy_net: o.policy_net,
                envs: o.envs,
                frames: o.frames,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_best_row_and_valid() {
        let c = RunConfig::default();
        assert_eq!(c.agent, AgentKind::Qlearning);
        let t = c.tabular().unwrap();
        assert_eq!(t.discretization, Discretization(Some(10)));
        assert_eq!(
            (t.order, t.epsilon, c.schedule.episodes),
            (Order::Backward, 0.0, 8000)
        );
        c.validate().unwrap();
        for agent in [AgentKind::Linear, AgentKind::Ffnn, AgentKind::Cnn] {
            let n = RunConfig::new(agent);
            assert_eq!(n.net().unwrap().gamma, 0.99);
            n.validate().unwrap();
        }
    }

    #[test]
    fn bad_values_name_the_flag() {
        let mut lr = RunConfig::default();
        lr.tabular_mut().unwrap().lr = 0.0;
        let mut epsilon = RunConfig::default();
        epsilon.tabular_mut().unwrap().epsilon = 1.5;
        let mut episodes = RunConfig::default();
        episodes.schedule.episodes = 0;
        let mut steps = RunConfig::default();
        steps.schedule.total_steps = Some(0);
        let msgs: Vec<String> = [lr, epsilon, episodes, steps]
            .iter()
            .map(|c| c.validate().unwrap_err().to_string())
            .collect();
        assert!(msgs[0].contains("--lr"));
        assert!(msgs[1].contains("--epsilon"));
        assert!(msgs[2].contains("--episodes"));
        assert!(msgs[3].contains("--total-steps"), "{}", msgs[3]);
    }

    #[test]
    fn a_schedule_ends_at_its_episodes_or_its_steps_whichever_comes_first() {
        let episodes = Schedule {
            episodes: 10,
            total_steps: None,
        };
        assert!(!episodes.reached(9, u64::MAX));
        assert!(episodes.reached(10, 0));
        let steps = Schedule {
            total_steps: Some(500),
            ..episodes
        };
        assert!(!steps.reached(9, 499));
        assert!(steps.reached(9, 500));
        assert!(steps.reached(10, 0));
        // Configs before it read as episodes only, and write as they did.
        let old: Schedule = serde_json::from_str(r#"{"episodes": 10}"#).unwrap();
        assert_eq!(old, episodes);
        assert_eq!(serde_json::to_string(&old).unwrap(), r#"{"episodes":10}"#);
    }

    #[test]
    fn the_config_round_trips_through_json_in_parts() {
        for c in [RunConfig::default(), RunConfig::new(AgentKind::Cnn)] {
            let json = serde_json::to_value(&c).unwrap();
            let part = if c.agent.is_network() {
                "network"
            } else {
                "tabular"
            };
            assert!(json.get(part).is_some(), "{json}");
            assert_eq!(serde_json::from_value::<RunConfig>(json).unwrap(), c);
        }
    }
}
