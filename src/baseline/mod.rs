//! Tabular agents, kept as the paper's baseline: random, SARSA and Q-learning (the paper's
//! algorithms 1 and 2) over discretized features, with epsilon-greedy exploration and updates
//! after each episode, forward or backward over the episode memory.

mod agent;
mod qtable;
mod state;

pub use agent::{Algorithm, TabularAgent, epsilon_greedy, random_action};
pub use qtable::QTable;
pub use state::{Discretization, StateCoder, TabularFeatures};
