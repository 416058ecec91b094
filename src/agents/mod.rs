//! The roles of play and learning, as types (after burn-rl's `Policy` / `PolicyLearner` and
//! border's `base::{Policy, Agent}`):
//!
//! - a [`Policy`] acts greedily on a batch of observations: what evaluation, `watch`, `demo`,
//!   the deaths example and exports need;
//! - an [`Agent`] also explores, observes, learns and checkpoints: what the one training loop
//!   ([`crate::train`]) drives.
//!
//! Two families implement both: [`tabular`] (the paper's random baseline, SARSA and Q-learning)
//! and [`net`] (Q-networks on Burn: linear, FFNN, CNN). What a policy reads of a game is its
//! [`View`] ([`observe`]). Exploration wraps the greedy choice: [`epsilon_greedy`].

pub mod net;
pub mod observe;
pub mod tabular;

use std::path::Path;

use clap::ValueEnum;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

pub use observe::{FEATURE_SCALE, FeatureScale, GAP_FEATURE_SCALE, Input, Observer, View};

use crate::error::Result;
use crate::metrics::EpisodeRow;
use crate::sim::Action;

/// Which agent learns: the list of agents, as the command line and `config.json` name them.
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

impl crate::named::Named for AgentKind {}

impl AgentKind {
    /// A Q-network agent (Burn), not a tabular one.
    pub fn is_network(self) -> bool {
        matches!(self, AgentKind::Linear | AgentKind::Ffnn | AgentKind::Cnn)
    }

    /// A network that sees frames, not features.
    pub fn sees_frames(self) -> bool {
        self == AgentKind::Cnn
    }
}

/// A greedy policy over a batch of games in play.
pub trait Policy: Sync {
    /// What the policy reads of each game: the rollout keeps an [`Observer`] of this view.
    fn view(&self) -> View;

    /// The action values (`[0]` = flap, `[1]` = idle) of `n` observation rows laid out by
    /// [`Policy::view`], `view().row_len()` values each.
    fn q_values(&self, rows: &[f32], n: usize) -> Vec<[f64; 2]>;

    /// The probability of flapping when two action values tie exactly (and for random actions).
    fn flap_prob(&self) -> f64;

    /// Whether batches may be played on several threads at once. A network spreads one batch
    /// over the cores itself, and its rounding may depend on the batch, so it says no.
    fn parallel(&self) -> bool {
        false
    }
}

/// The policy of either family, as a run folder or an export loads it.
pub enum AnyPolicy {
    /// A table's greedy policy.
    Tabular(tabular::TabularPolicy),
    /// A Q-network's greedy policy.
    Net(Box<net::NetPolicy>),
}

impl AnyPolicy {
    fn inner(&self) -> &dyn Policy {
        match self {
            AnyPolicy::Tabular(p) => p,
            AnyPolicy::Net(p) => p.as_ref(),
        }
    }
}

impl Policy for AnyPolicy {
    fn view(&self) -> View {
        self.inner().view()
    }
    fn q_values(&self, rows: &[f32], n: usize) -> Vec<[f64; 2]> {
        self.inner().q_values(rows, n)
    }
    fn flap_prob(&self) -> f64 {
        self.inner().flap_prob()
    }
    fn parallel(&self) -> bool {
        self.inner().parallel()
    }
}

/// Flap with probability `flap_prob`, otherwise idle (the paper's random policy).
#[inline]
pub fn random_action(flap_prob: f64, rng: &mut impl Rng) -> Action {
    if rng.random::<f64>() < flap_prob {
        Action::Flap
    } else {
        Action::Idle
    }
}

/// With probability `epsilon` a random action, otherwise the greedy one; exact ties are broken
/// at random with the flap probability (as the paper's agents do for unvisited states).
#[inline]
pub fn epsilon_greedy(q: [f64; 2], epsilon: f64, flap_prob: f64, rng: &mut impl Rng) -> Action {
    if epsilon > 0.0 && rng.random::<f64>() < epsilon {
        return random_action(flap_prob, rng);
    }
    if q[0] > q[1] {
        Action::Flap
    } else if q[1] > q[0] {
        Action::Idle
    } else {
        random_action(flap_prob, rng)
    }
}

/// The counters of a run that every agent shares with the training loop (and checkpoints).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counters {
    /// Training episodes recorded.
    pub episode: u64,
    /// Env steps played, in every env, episodes in progress included (what the schedules of
    /// epsilon and the learning rate count; `--total-steps` counts finished episodes' steps).
    pub env_steps: u64,
    /// Gradient updates made (0 for the tabular family).
    pub updates: u64,
    /// Training seconds, resumes included.
    pub wall_s: f64,
}

/// A finished episode's row, numbered and timed by the training loop when it is recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ended {
    /// The episode's metrics row.
    pub row: EpisodeRow,
    /// Training seconds when the episode began.
    pub wall_start: f64,
}

/// What the training loop drives: an agent that explores, observes, learns and checkpoints.
pub trait Agent {
    /// Plays on to the next point where a checkpoint is exact, learning as it goes: one whole
    /// episode for the tabular family (it learns after each), one step of every env for the
    /// networks. The rows of the episodes that ended (their `episode`, `wall_s` and `sps` are
    /// the loop's to fill in).
    fn play(&mut self, counters: &mut Counters) -> Result<Vec<Ended>>;

    /// The greedy policy as it stands: what evaluations play and `best.ckpt` keeps.
    fn policy(&self) -> AnyPolicy;

    /// The agent's part of the progress line (table size, epsilon, loss).
    fn status(&self, counters: &Counters) -> String;

    /// Writes the checkpoint of this moment to `path`, holding `contents`. `pending` are rows
    /// of episodes that ended past the run's target.
    fn save(
        &self,
        path: &Path,
        counters: &Counters,
        pending: &[Ended],
        contents: Contents,
    ) -> Result<()>;
}

/// What a checkpoint holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Contents {
    /// Everything to resume from: a network's replay memory too (unless the run leaves it out,
    /// `--no-checkpoint-replay`).
    Resumable,
    /// What plays: a network's replay memory left out (`best.ckpt`, the finalists). The tabular
    /// family's checkpoint is its table either way.
    Policy,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    #[test]
    fn ties_are_broken_with_the_flap_probability() {
        let mut rng = Pcg64Mcg::seed_from_u64(0);
        let flaps = (0..10_000)
            .filter(|_| epsilon_greedy([0.0, 0.0], 0.0, 0.1, &mut rng) == Action::Flap)
            .count();
        assert!((800..1200).contains(&flaps), "{flaps}");
        assert_eq!(epsilon_greedy([1.0, 0.0], 0.0, 0.1, &mut rng), Action::Flap);
        assert_eq!(epsilon_greedy([0.0, 1.0], 0.0, 0.9, &mut rng), Action::Idle);
        let random = (0..10_000)
            .filter(|_| epsilon_greedy([1.0, 0.0], 1.0, 0.5, &mut rng) == Action::Idle)
            .count();
        assert!((4500..5500).contains(&random), "{random}");
    }
}
