//! Memories of play: the episode memory that every agent learns from after an episode, replayed
//! forward or backward (the paper's algorithms 1 and 2), and the bounded replay memory of whole
//! episodes that the network agents sample from.

use serde::{Deserialize, Serialize};

mod episodes;
pub use episodes::{Element, EpisodeReplay, Slot};

/// The order in which an episode's transitions are replayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// First frame first (the paper's forward updates).
    Forward,
    /// Last frame first: the death's -1000 reaches the earlier states in one pass.
    Backward,
}

impl crate::named::Named for Order {}

/// One step of play: `(s, a, r, s', a')` and whether `s'` ended the episode by death. The next
/// action is the one the policy chose in `s'` (SARSA's target; unused by Q-learning); when
/// `terminal` is true, `s'` has no future value and is never bootstrapped from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition<S> {
    /// The state `s`.
    pub state: S,
    /// The action taken in `s`.
    pub action: u8,
    /// The reward of the step.
    pub reward: f32,
    /// The state `s'` it led to.
    pub next_state: S,
    /// The action chosen in `s'`.
    pub next_action: u8,
    /// Whether `s'` ended the episode by death.
    pub terminal: bool,
}

/// The transitions of the episode being played, cleared at the start of each episode.
#[derive(Clone, Debug, Default)]
pub struct EpisodeMemory<S> {
    transitions: Vec<Transition<S>>,
}

impl<S> EpisodeMemory<S> {
    /// An empty memory.
    pub fn new() -> Self {
        EpisodeMemory {
            transitions: Vec::new(),
        }
    }

    /// Forgets every transition (after an episode's updates).
    pub fn clear(&mut self) {
        self.transitions.clear();
    }

    /// Records a step.
    pub fn push(&mut self, t: Transition<S>) {
        self.transitions.push(t);
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether it holds no transition.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// The transitions in replay order.
    pub fn replay(&self, order: Order) -> Box<dyn Iterator<Item = &Transition<S>> + '_> {
        match order {
            Order::Forward => Box::new(self.transitions.iter()),
            Order::Backward => Box::new(self.transitions.iter().rev()),
        }
    }

    /// The transitions in the order they were played.
    pub fn as_slice(&self) -> &[Transition<S>] {
        &self.transitions
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(state: u32) -> Transition<u32> {
        Transition {
            state,
            action: 0,
            reward: 0.0,
            next_state: state + 1,
            next_action: 1,
            terminal: false,
        }
    }

    #[test]
    fn replays_forward_and_backward() {
        let mut m = EpisodeMemory::new();
        for s in 0..4 {
            m.push(t(s));
        }
        let f: Vec<u32> = m.replay(Order::Forward).map(|t| t.state).collect();
        let b: Vec<u32> = m.replay(Order::Backward).map(|t| t.state).collect();
        assert_eq!(f, [0, 1, 2, 3]);
        assert_eq!(b, [3, 2, 1, 0]);
        m.clear();
        assert!(m.is_empty());
    }
}
