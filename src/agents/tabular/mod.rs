//! The tabular family, kept as the paper's baseline: random, SARSA and Q-learning (the paper's
//! algorithms 1 and 2) over discretized features, with epsilon-greedy exploration and updates
//! after each episode, forward or backward over the episode memory.

mod learn;
mod qtable;
mod state;

use std::path::Path;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

pub use learn::{Algorithm, TableLearner};
pub use qtable::QTable;
pub use state::{Discretization, StateCoder, TabularFeatures};

use super::{Agent, AgentKind, AnyPolicy, Contents, Counters, Ended, Policy, View, epsilon_greedy};
use crate::checkpoint::{self, Kind};
use crate::error::{Error, Result};
use crate::metrics::EpisodeRow;
use crate::named::Named;
use crate::replay::{EpisodeMemory, Order, Transition};
use crate::sim::{Course, Env, EnvConfig};

/// Every hyperparameter of the tabular family (`config.json`'s `tabular` part).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TabularConfig {
    /// Grid size r of d(n, r) = r * floor(n / r) for x_diff and y_diff, or none.
    pub discretization: Discretization,
    /// State features: the paper's, or with the lookahead.
    pub features: TabularFeatures,
    /// Order of the updates over the episode memory after each episode.
    pub order: Order,
    /// Exploration: probability of a random action.
    pub epsilon: f64,
    /// Decay epsilon as epsilon / (episode + 1).
    pub epsilon_decay: bool,
    /// Learning rate eta of the update.
    pub lr: f64,
    /// Decay the learning rate as lr / (episode + 1).
    pub lr_decay: bool,
    /// Discount factor gamma (the paper's is 1).
    pub gamma: f64,
}

impl Default for TabularConfig {
    /// The paper's best row: r = 10, backward updates, epsilon 0, gamma 1; eta 0.95, the best
    /// of a sweep (`docs/results.md`).
    fn default() -> Self {
        TabularConfig {
            discretization: Discretization(Some(10)),
            features: TabularFeatures::Paper,
            order: Order::Backward,
            epsilon: 0.0,
            epsilon_decay: false,
            lr: 0.95,
            lr_decay: false,
            gamma: 1.0,
        }
    }
}

impl TabularConfig {
    /// Checks every value; the message names the flag and the bad value.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("epsilon", self.epsilon), ("gamma", self.gamma)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid(format!(
                    "--{name} must be in [0, 1], not {v}"
                )));
            }
        }
        if !(self.lr > 0.0 && self.lr <= 1.0) {
            return Err(Error::invalid(format!(
                "--lr must be in (0, 1] for a tabular agent, not {}",
                self.lr
            )));
        }
        Ok(())
    }

    /// How the agent turns a game into a table's state.
    pub fn coder(&self) -> StateCoder {
        StateCoder {
            features: self.features,
            discretization: self.discretization,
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
}

/// A Q-table's greedy policy (an empty table for the random baseline: every state ties, so
/// every action is drawn with the flap probability).
#[derive(Clone, Debug, PartialEq)]
pub struct TabularPolicy {
    /// How a game becomes a state.
    pub coder: StateCoder,
    /// The Q-values of the states seen.
    pub table: QTable,
    /// Probability of flapping when the two action values tie exactly.
    pub flap_prob: f64,
}

impl Policy for TabularPolicy {
    fn view(&self) -> View {
        View::Cells(self.coder)
    }

    fn q_values(&self, rows: &[f32], n: usize) -> Vec<[f64; 2]> {
        rows.chunks_exact(4)
            .take(n)
            .map(|cells| self.table.get(StateCoder::key_of_row(cells)))
            .collect()
    }

    fn flap_prob(&self) -> f64 {
        self.flap_prob
    }

    fn parallel(&self) -> bool {
        true
    }
}

/// A tabular agent: one env, its episode memory, and the table it learns after each episode
/// (none for the random baseline).
pub struct TabularAgent {
    agent: AgentKind,
    config: TabularConfig,
    flap_prob: f64,
    /// `None`: the random baseline, which learns nothing.
    learner: Option<TableLearner>,
    env: Env,
    /// The course as the last episode left it, before the next one drew its pipes: what a
    /// checkpoint stores (a resume rebuilds the env from it).
    course: Course,
    /// Exploration and tie-breaking.
    rng: Pcg64Mcg,
    memory: EpisodeMemory<u64>,
}

impl TabularAgent {
    /// A fresh agent (empty table) on the course of `seed`.
    pub fn new(
        agent: AgentKind,
        config: &TabularConfig,
        env: &EnvConfig,
        seed: u64,
        flap_prob: f64,
    ) -> Result<TabularAgent> {
        let course = Course::new(env.physics, &env.course, seed);
        TabularAgent::with(agent, config, env, flap_prob, QTable::new(), course, {
            // Exploration has its own stream, apart from the course's.
            Pcg64Mcg::seed_from_u64(seed ^ 0xa11c_e5ee_d000_0001)
        })
    }

    fn with(
        agent: AgentKind,
        config: &TabularConfig,
        env: &EnvConfig,
        flap_prob: f64,
        table: QTable,
        course: Course,
        rng: Pcg64Mcg,
    ) -> Result<TabularAgent> {
        let algorithm = match agent {
            AgentKind::Random => None,
            AgentKind::Sarsa => Some(Algorithm::Sarsa),
            AgentKind::Qlearning => Some(Algorithm::QLearning),
            other => {
                return Err(Error::invalid(format!(
                    "{} is not a tabular agent",
                    other.name()
                )));
            }
        };
        Ok(TabularAgent {
            agent,
            config: config.clone(),
            flap_prob,
            learner: algorithm.map(|a| TableLearner {
                algorithm: a,
                table,
            }),
            env: Env::from_course(env.clone(), course.clone()),
            course,
            rng,
            memory: EpisodeMemory::new(),
        })
    }

    /// The agent stored in the checkpoint at `path`, checked against the run's config, and the
    /// run's counters.
    pub fn load(
        path: &Path,
        agent: AgentKind,
        config: &TabularConfig,
        env: &EnvConfig,
        flap_prob: f64,
    ) -> Result<(TabularAgent, Counters)> {
        let ck = TabularCheckpoint::load(path, agent, config)?;
        let table = QTable::from_entries(ck.table.iter().copied());
        let counters = Counters {
            episode: ck.episode,
            env_steps: ck.total_steps,
            updates: 0,
            wall_s: ck.wall_s,
        };
        let me = TabularAgent::with(agent, config, env, flap_prob, table, ck.course, ck.rng)?;
        Ok((me, counters))
    }

    fn table(&self) -> Option<&QTable> {
        self.learner.as_ref().map(|l| &l.table)
    }

    /// The state key (0 for the random agent) and the epsilon-greedy action in it.
    #[inline]
    fn act(&mut self, epsilon: f64) -> (u64, crate::sim::Action) {
        let game = self.env.game();
        match &self.learner {
            None => (0, super::random_action(self.flap_prob, &mut self.rng)),
            Some(l) => {
                let key = self.config.coder().key(game);
                let q = l.table.get(key);
                (
                    key,
                    epsilon_greedy(q, epsilon, self.flap_prob, &mut self.rng),
                )
            }
        }
    }
}

impl Agent for TabularAgent {
    /// One whole episode: played with (s, a, r, s', a') remembered, then learned from.
    fn play(&mut self, counters: &mut Counters) -> Result<Vec<Ended>> {
        let i = counters.episode;
        let (epsilon, lr) = (self.config.epsilon_at(i), self.config.lr_at(i));
        let wall_start = counters.wall_s;
        self.memory.clear();
        let mut ret = 0.0f64;
        let (mut s, mut a) = self.act(epsilon);
        let last = loop {
            let step = self.env.step(a);
            ret += step.reward as f64;
            let (s2, a2) = self.act(epsilon);
            self.memory.push(Transition {
                state: s,
                action: a.index() as u8,
                reward: step.reward,
                next_state: s2,
                next_action: a2.index() as u8,
                terminal: step.terminated,
            });
            if step.terminated || step.truncated {
                break step;
            }
            (s, a) = (s2, a2);
        };
        if let Some(l) = &mut self.learner {
            l.learn(&self.memory, self.config.order, lr, self.config.gamma);
        }
        let steps = self.memory.len() as u64;
        counters.env_steps += steps;
        let row = EpisodeRow {
            episode: 0,
            steps,
            score: last.score,
            ret,
            epsilon,
            lr,
            table_states: self.table().map_or(0, QTable::len) as u64,
            truncated: last.truncated,
            loss: None,
            updates: 0,
            wall_s: 0.0,
            sps: 0.0,
        };
        self.course = self.env.course().clone();
        self.env.reset(None);
        Ok(vec![Ended { row, wall_start }])
    }

    fn policy(&self) -> AnyPolicy {
        AnyPolicy::Tabular(TabularPolicy {
            coder: self.config.coder(),
            table: self.table().cloned().unwrap_or_default(),
            flap_prob: self.flap_prob,
        })
    }

    fn status(&self, _: &Counters) -> String {
        format!("states {}", self.table().map_or(0, QTable::len))
    }

    fn save(&self, path: &Path, counters: &Counters, pending: &[Ended], _: Contents) -> Result<()> {
        debug_assert!(
            pending.is_empty(),
            "a tabular agent plays one episode at a time"
        );
        checkpoint::save(path, Kind::Tabular, &self.checkpoint(counters)?)
    }
}

impl TabularAgent {
    /// The bytes of the checkpoint [`Agent::save`] writes (where there are no files, as in a web
    /// page): what [`policy_from_bytes`] and [`TabularAgent::load`] read.
    pub fn to_bytes(&self, counters: &Counters) -> Result<Vec<u8>> {
        checkpoint::encode(Kind::Tabular, &self.checkpoint(counters)?)
    }

    /// The checkpoint of this moment; an error if a Q-value is not finite.
    fn checkpoint(&self, counters: &Counters) -> Result<TabularCheckpoint> {
        let table = match self.table() {
            None => Vec::new(),
            Some(t) => {
                if let Some((k, q)) = t.first_non_finite() {
                    return Err(Error::invalid(format!(
                        "Q-value of state {k:#x} is {q:?}: not finite; stopping without \
                         writing it (the last good checkpoint is kept)"
                    )));
                }
                t.to_sorted_vec()
            }
        };
        let ck = TabularCheckpoint {
            agent: self.agent,
            coder: self.config.coder(),
            episode: counters.episode,
            total_steps: counters.env_steps,
            wall_s: counters.wall_s,
            table,
            rng: self.rng.clone(),
            course: self.course.clone(),
        };
        Ok(ck)
    }
}

/// Everything a tabular run needs to continue exactly where it stopped.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TabularCheckpoint {
    /// Which tabular agent wrote it.
    pub agent: AgentKind,
    /// How a game becomes a state.
    pub coder: StateCoder,
    /// Training episodes completed.
    pub episode: u64,
    /// Frames played in all of them.
    pub total_steps: u64,
    /// Training seconds so far.
    pub wall_s: f64,
    /// The Q-table, sorted by state key.
    pub table: Vec<(u64, [f64; 2])>,
    /// Exploration and tie-breaking RNG.
    pub rng: Pcg64Mcg,
    /// The training course, before the next episode's pipes are drawn.
    pub course: Course,
}

impl TabularCheckpoint {
    /// Reads the checkpoint at `path`, checked against the run's agent and config.
    fn load(path: &Path, agent: AgentKind, config: &TabularConfig) -> Result<TabularCheckpoint> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        TabularCheckpoint::from_bytes(&bytes, path, agent, config)
    }

    /// [`TabularCheckpoint::load`] of a checkpoint's bytes (`path` names them in errors).
    fn from_bytes(
        bytes: &[u8],
        path: &Path,
        agent: AgentKind,
        config: &TabularConfig,
    ) -> Result<TabularCheckpoint> {
        let ck: TabularCheckpoint =
            checkpoint::decode_with(bytes, path, Kind::Tabular, |_, p| postcard::from_bytes(p))?;
        if ck.agent != agent || ck.coder != config.coder() {
            return Err(Error::invalid(format!(
                "{}: the checkpoint holds a {} agent with {:?}, but the run's config asks for a {} agent with {:?}",
                path.display(),
                ck.agent.name(),
                ck.coder,
                agent.name(),
                config.coder()
            )));
        }
        Ok(ck)
    }
}

/// The greedy policy stored in a tabular checkpoint, checked against the run's agent and
/// config; and the checkpoint's episode.
pub fn load_policy(
    path: &Path,
    agent: AgentKind,
    config: &TabularConfig,
    flap_prob: f64,
) -> Result<(TabularPolicy, u64)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    policy_from_bytes(&bytes, path, agent, config, flap_prob)
}

/// [`load_policy`] of a checkpoint's bytes (`path` names them in errors).
pub fn policy_from_bytes(
    bytes: &[u8],
    path: &Path,
    agent: AgentKind,
    config: &TabularConfig,
    flap_prob: f64,
) -> Result<(TabularPolicy, u64)> {
    let ck = TabularCheckpoint::from_bytes(bytes, path, agent, config)?;
    // The random baseline's table stays empty: every state ties.
    let policy = TabularPolicy {
        coder: ck.coder,
        table: QTable::from_entries(ck.table.iter().copied()),
        flap_prob,
    };
    Ok((policy, ck.episode))
}
