//! The agents the trainer drives (roles as types: the policy that acts and the state it
//! checkpoints), and their checkpoint payload.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::baseline::{Algorithm, QTable, StateCoder, TabularAgent, epsilon_greedy, random_action};
use crate::config::{AgentKind, TrainConfig};
use crate::error::{Error, Result};
use crate::netagent::NetPolicy;
use crate::sim::{Action, Course, Game};

/// A tabular-family agent: the paper's random baseline or a Q-table learner.
#[derive(Clone, Debug)]
pub enum Agent {
    Random,
    Tabular(TabularAgent),
    /// A trained Q-network (built by [`crate::netagent`], not by [`Agent::new`]).
    Net(NetPolicy),
}

impl Agent {
    /// A fresh agent for the config (empty Q-table).
    pub fn new(config: &TrainConfig) -> Agent {
        let coder = config.coder();
        match config.agent {
            AgentKind::Random => Agent::Random,
            AgentKind::Sarsa => Agent::Tabular(TabularAgent::new(Algorithm::Sarsa, coder)),
            AgentKind::Qlearning => Agent::Tabular(TabularAgent::new(Algorithm::QLearning, coder)),
            AgentKind::Linear | AgentKind::Ffnn | AgentKind::Cnn => {
                panic!("network agents are built by netagent::NetLearner, not Agent::new")
            }
        }
    }

    /// The state key (0 for the random agent) and the epsilon-greedy action in it.
    #[inline]
    pub fn act(
        &self,
        game: &Game,
        epsilon: f64,
        flap_prob: f64,
        rng: &mut impl Rng,
    ) -> (u64, Action) {
        match self {
            Agent::Random => (0, random_action(flap_prob, rng)),
            Agent::Tabular(t) => {
                let key = t.coder.key(game);
                (
                    key,
                    epsilon_greedy(t.table.get(key), epsilon, flap_prob, rng),
                )
            }
            Agent::Net(p) => (0, p.act(game, epsilon, flap_prob, rng)),
        }
    }

    /// States in the Q-table (0 for the random agent).
    pub fn table_states(&self) -> usize {
        match self {
            Agent::Random | Agent::Net(_) => 0,
            Agent::Tabular(t) => t.table.len(),
        }
    }
}

/// Everything a tabular run needs to continue exactly where it stopped.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TabularCheckpoint {
    pub agent: AgentKind,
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
    /// The agent stored here, checked against the run's config.
    pub fn agent_for(&self, config: &TrainConfig) -> Result<Agent> {
        if self.agent != config.agent || self.coder != config.coder() {
            return Err(Error::invalid(format!(
                "the checkpoint holds a {} agent with {:?}, but the run's config asks for a {} agent with {:?}",
                self.agent.name(),
                self.coder,
                config.agent.name(),
                config.coder()
            )));
        }
        let mut agent = Agent::new(config);
        if let Agent::Tabular(t) = &mut agent {
            t.table = QTable::from_entries(self.table.iter().copied());
        }
        Ok(agent)
    }
}
