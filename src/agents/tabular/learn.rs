//! SARSA and Q-learning after each episode (the paper's algorithms 1 and 2).

use serde::{Deserialize, Serialize};

use super::qtable::QTable;
use crate::replay::{EpisodeMemory, Order, Transition};

/// Which target the update uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Algorithm {
    /// r + gamma * Q(s', a'), with a' the action the policy took (on-policy).
    Sarsa,
    /// r + gamma * max_a' Q(s', a') (off-policy).
    QLearning,
}

/// A Q-table and the update that learns it.
#[derive(Clone, Debug, PartialEq)]
pub struct TableLearner {
    /// SARSA or Q-learning.
    pub algorithm: Algorithm,
    /// The Q-values learned.
    pub table: QTable,
}

impl TableLearner {
    /// A learner with an empty table.
    pub fn new(algorithm: Algorithm) -> Self {
        TableLearner {
            algorithm,
            table: QTable::new(),
        }
    }

    /// Updates the table from one episode, one update per transition in `order`:
    /// Q(s, a) = (1 - eta) Q(s, a) + eta (r + gamma * target(s')), where the target is 0 after a
    /// death (no bootstrap from a terminal state) and is bootstrapped after a truncation.
    pub fn learn(&mut self, memory: &EpisodeMemory<u64>, order: Order, eta: f64, gamma: f64) {
        let t = memory.as_slice();
        match order {
            Order::Forward => t.iter().for_each(|t| self.update(t, eta, gamma)),
            Order::Backward => t.iter().rev().for_each(|t| self.update(t, eta, gamma)),
        }
    }

    #[inline]
    fn update(&mut self, t: &Transition<u64>, eta: f64, gamma: f64) {
        let future = if t.terminal {
            0.0
        } else {
            let next = self.table.get(t.next_state);
            match self.algorithm {
                Algorithm::QLearning => next[0].max(next[1]),
                Algorithm::Sarsa => next[t.next_action as usize],
            }
        };
        let q = &mut self.table.get_mut(t.state)[t.action as usize];
        *q = (1.0 - eta) * *q + eta * (t.reward as f64 + gamma * future);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent(algorithm: Algorithm) -> TableLearner {
        TableLearner::new(algorithm)
    }

    fn chain() -> EpisodeMemory<u64> {
        // s1 -a0-> s2 -a1-> s3 (death): rewards 0.5 then -1000.
        let mut m = EpisodeMemory::new();
        m.push(Transition {
            state: 1,
            action: 0,
            reward: 0.5,
            next_state: 2,
            next_action: 1,
            terminal: false,
        });
        m.push(Transition {
            state: 2,
            action: 1,
            reward: -1000.0,
            next_state: 3,
            next_action: 0,
            terminal: true,
        });
        m
    }

    #[test]
    fn backward_updates_carry_the_death_to_the_first_state_in_one_pass() {
        // The paper's section 7.4 example.
        let mut fwd = agent(Algorithm::QLearning);
        fwd.learn(&chain(), Order::Forward, 1.0, 1.0);
        assert_eq!(fwd.table.get(1), [0.5, 0.0]);
        assert_eq!(fwd.table.get(2), [0.0, -1000.0]);
        let mut bwd = agent(Algorithm::QLearning);
        bwd.learn(&chain(), Order::Backward, 1.0, 1.0);
        // max over s2's values: flap 0 beats idle -1000, so Q(s1, flap) = 0.5 + 0.
        assert_eq!(bwd.table.get(1), [0.5, 0.0]);
        let mut sarsa = agent(Algorithm::Sarsa);
        sarsa.learn(&chain(), Order::Backward, 1.0, 1.0);
        // SARSA follows the action taken in s2 (idle): the death reaches s1.
        assert_eq!(sarsa.table.get(1), [0.5 - 1000.0, 0.0]);
    }

    #[test]
    fn terminal_states_are_not_bootstrapped_but_truncated_ones_are() {
        let mut a = agent(Algorithm::QLearning);
        *a.table.get_mut(3) = [7.0, 7.0];
        a.learn(&chain(), Order::Forward, 1.0, 1.0);
        assert_eq!(a.table.get(2)[1], -1000.0);
        let mut m = chain();
        let mut last = m.as_slice()[1];
        last.terminal = false;
        m.clear();
        m.push(last);
        a.learn(&m, Order::Forward, 0.5, 1.0);
        assert_eq!(a.table.get(2)[1], 0.5 * -1000.0 + 0.5 * (-1000.0 + 7.0));
    }
}
