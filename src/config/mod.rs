//! A run's resolved config, in parts: the game ([`EnvSettings`]), the agent's family
//! ([`AgentConfig`]: tabular or network, each with only its own hyperparameters), the
//! [`Schedule`], the periodic [`Evaluation`] and the [`Checkpoints`]. It is saved as
//! `config.json` in the run folder before the first episode and read back by `eval`, `watch` and
//! `--resume`. The command line's raw flags live in `cli` and resolve into this (ripgrep's
//! `lowargs` / `hiargs` split); the flat `config.json` of older runs is read by
//! [`LegacyConfig`].

use serde::{Deserialize, Serialize};

use crate::agents::net::{NetConfig, PolicyNet};
use crate::agents::tabular::{TabularConfig, TabularFeatures};
use crate::agents::{AgentKind, FeatureScale, Input};
use crate::error::{Error, Result};
use crate::named::Named;
use crate::sim::{CourseSpec, EnvConfig, Physics, Rewards};

/// Evaluation course k is seeded with `EVAL_SEED_BASE + k`. Training courses use the run's
/// `--seed` (one stream per run), so keep training seeds below this.
mod legacy;
mod presets;

pub use legacy::LegacyConfig;
pub use presets::Preset;

/// Evaluation course k is seeded with `EVAL_SEED_BASE + k`.
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

/// A second block of courses, for choosing among checkpoints (`flapai eval --first-course`)
/// without choosing on the protocol's courses: a run's periodic evaluations play it.
pub const VALIDATION_SEED_BASE: u64 = 2_000_000_000;

/// `flapai eval`'s default number of courses (the evaluation protocol, `docs/usage.md`).
pub const EVAL_EPISODES: u32 = 100;

/// `flapai eval`'s default score cap (the evaluation protocol, `docs/usage.md`).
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
    /// Frames a step plays with its action (PLE's `frame_skip`; 1, every frame, is the paper's
    /// game). Runs that play every frame leave it out of their config.
    #[serde(
        default = "crate::sim::env::every_frame",
        skip_serializing_if = "plays_every_frame"
    )]
    pub frame_skip: u32,
}

fn plays_every_frame(frames: &u32) -> bool {
    *frames == 1
}

impl Default for EnvSettings {
    fn default() -> Self {
        EnvSettings {
            physics: Physics::Ple,
            reward_alive: 0.5,
            reward_pipe: 5.0,
            reward_death: -1000.0,
            train_max_score: 10_000,
            frame_skip: 1,
        }
    }
}

impl EnvSettings {
    /// The rewards of the game.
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
            frame_skip: self.frame_skip,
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
    /// Random, SARSA or Q-learning.
    Tabular(TabularConfig),
    /// A Q-network: linear, FFNN or CNN.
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
/// checkpoints by chance (`docs/history.md`, "The validation cap compresses the choice").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Finalists {
    /// Finalists kept.
    pub count: u32,
    /// Score cap of their second validation.
    pub max_score: u32,
    /// Courses of their second validation, the first of the periodic evaluations' block (none:
    /// as many as the periodic evaluations play): a CNN's scores spread about as widely as their
    /// mean, so 20 courses tell close finalists apart by chance (`docs/history.md`, "More
    /// courses for the finalists").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<u32>,
    /// A second validation in two rounds (none: one round, every finalist on all its courses):
    /// every finalist first on as many courses as the periodic evaluations play, then only the
    /// best `cut` of them on all [`Finalists::courses`]. Most of many courses' cost is saved where
    /// the first round already tells the weaker finalists apart.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cut: Option<u32>,
}

impl Finalists {
    /// The courses of the second validation, for periodic evaluations of `periodic` courses.
    pub fn courses(self, periodic: u32) -> u32 {
        self.episodes.unwrap_or(periodic)
    }

    /// The second validation's rounds, for periodic evaluations of `periodic` courses: each
    /// its courses and how many finalists (the best of the round before) play it, none meaning
    /// all of them.
    pub fn rounds(self, periodic: u32) -> Vec<(u32, Option<u32>)> {
        match self.cut {
            Some(cut) => vec![(periodic, None), (self.courses(periodic), Some(cut))],
            None => vec![(self.courses(periodic), None)],
        }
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
    /// The game and its rewards.
    pub env: EnvSettings,
    /// The family's hyperparameters (`"tabular"` or `"network"` in `config.json`).
    #[serde(flatten)]
    pub family: AgentConfig,
    /// How long the run trains.
    pub schedule: Schedule,
    /// The evaluations during training and at its end.
    pub evaluation: Evaluation,
    /// When checkpoints are written.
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
        if !(1..=crate::sim::MAX_FRAME_SKIP).contains(&self.env.frame_skip) {
            return bad(format!(
                "--frame-skip must be 1 to {} frames a step, not {}",
                crate::sim::MAX_FRAME_SKIP,
                self.env.frame_skip
            ));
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
            if let Some(cut) = f.cut {
                if cut == 0 || cut >= f.count {
                    return bad(format!(
                        "--finalist-cut {cut} must be from 1 to --finalists {} less one: the best \
                         of the first round that play on",
                        f.count
                    ));
                }
                let (periodic, courses) = (
                    self.evaluation.episodes,
                    f.courses(self.evaluation.episodes),
                );
                if courses <= periodic {
                    return bad(format!(
                        "--finalist-cut {cut} needs --finalist-episodes above --eval-episodes \
                         {periodic} (the first round's courses), not {courses}"
                    ));
                }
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
        let frame_skip = match self.env.frame_skip {
            1 => String::new(),
            k => format!(" frame-skip={k}"),
        };
        match &self.family {
            AgentConfig::Network(n) => {
                let input = match n.input(self.agent) {
                    Input::Frames(k) if n.frame_pool > 1 => {
                        format!(" frames={k} frame-pool={}", n.frame_pool)
                    }
                    Input::Frames(k) => format!(" frames={k}"),
                    Input::Features(FeatureScale::Screen) => String::new(),
                    Input::Features(scale) => format!(" feature-scale={}", scale.name()),
                };
                format!(
                    "{}{input} mode={:?} backend={} adam-lr={}{} gamma={} batch={} epsilon {}->{} over {} steps physics={physics}{}{frame_skip}",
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
                "{} r={} {} {} eps={}{} lr={}{} gamma={} physics={physics}{frame_skip}",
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::tabular::Discretization;
    use crate::replay::Order;

    /// A choice has one name: the command line's (clap's derive) is the one `config.json`
    /// writes (serde's), and it reads back as the same value.
    #[test]
    fn every_choice_has_one_name() {
        use crate::agents::net::LearnMode;
        use crate::model::BackendKind;
        use crate::named::Named;
        use crate::sim::Physics;
        fn same<T: Named + Serialize + PartialEq + std::fmt::Debug>() {
            for v in T::value_variants() {
                let json = serde_json::to_value(v).unwrap();
                assert_eq!(json.as_str(), Some(v.name()), "{v:?}");
                assert_eq!(&T::parse(v.name()).unwrap(), v);
            }
            let err = T::parse("no-such-name").unwrap_err();
            assert!(err.contains(T::value_variants()[0].name()), "{err}");
        }
        same::<AgentKind>();
        same::<Preset>();
        same::<Physics>();
        same::<Order>();
        same::<BackendKind>();
        same::<FeatureScale>();
        same::<LearnMode>();
        same::<PolicyNet>();
        same::<TabularFeatures>();
    }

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
