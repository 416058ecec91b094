//! The replay memory of the network agents: a bounded store of transitions that keeps episode
//! boundaries, so `dqn` can sample a uniform minibatch and `ebu` a whole episode to replay
//! backward (Lee et al., NeurIPS 2019). Generic over what an observation is.

use std::collections::VecDeque;

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::Transition;

/// A ring of transitions, at most `capacity` of them, evicting the oldest whole episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayMemory<O> {
    capacity: usize,
    transitions: VecDeque<Transition<O>>,
    /// Length of each stored episode, oldest first; the last may still be growing.
    episodes: VecDeque<usize>,
    /// The newest episode is still being played.
    open: bool,
}

impl<O: Clone> ReplayMemory<O> {
    /// A memory of at most `capacity` transitions (at least one).
    pub fn new(capacity: usize) -> Self {
        assert!(
            capacity > 0,
            "a replay memory needs room for one transition"
        );
        ReplayMemory {
            capacity,
            transitions: VecDeque::new(),
            episodes: VecDeque::new(),
            open: false,
        }
    }

    /// Adds a transition of the episode being played; `episode_end` closes that episode.
    pub fn push(&mut self, t: Transition<O>, episode_end: bool) {
        if self.open {
            *self.episodes.back_mut().expect("an open episode") += 1;
        } else {
            self.episodes.push_back(1);
        }
        self.transitions.push_back(t);
        self.open = !episode_end;
        // Evict whole episodes from the front, but never the one being played.
        while self.transitions.len() > self.capacity && self.episodes.len() > 1 {
            let n = self.episodes.pop_front().unwrap();
            self.transitions.drain(..n);
        }
        // A single episode longer than the memory loses its oldest transitions.
        if self.transitions.len() > self.capacity {
            let extra = self.transitions.len() - self.capacity;
            self.transitions.drain(..extra);
            *self.episodes.front_mut().unwrap() -= extra;
        }
    }

    /// The most transitions it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Episodes stored (the one being played included).
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// `n` transitions drawn uniformly with replacement.
    pub fn sample<'a>(&'a self, n: usize, rng: &mut impl Rng) -> Vec<&'a Transition<O>> {
        assert!(!self.is_empty(), "sampling an empty replay memory");
        (0..n)
            .map(|_| &self.transitions[rng.random_range(0..self.transitions.len())])
            .collect()
    }

    /// A finished episode drawn uniformly, in play order (iterate it `.rev()` to replay it
    /// backward); `None` until one episode has ended.
    pub fn sample_episode<'a>(&'a self, rng: &mut impl Rng) -> Option<Vec<&'a Transition<O>>> {
        let finished = self.episodes.len() - usize::from(self.open);
        if finished == 0 {
            return None;
        }
        let k = rng.random_range(0..finished);
        let start: usize = self.episodes.iter().take(k).sum();
        Some(
            self.transitions
                .range(start..start + self.episodes[k])
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    fn t(obs: u32, terminal: bool) -> Transition<u32> {
        Transition {
            state: obs,
            action: 0,
            reward: 0.0,
            next_state: obs + 1,
            next_action: 0,
            terminal,
        }
    }

    #[test]
    fn keeps_episode_boundaries_and_evicts_whole_old_episodes() {
        let mut m = ReplayMemory::new(5);
        for (obs, end) in [(0, false), (1, true), (10, false), (11, false), (12, true)] {
            m.push(t(obs, end), end);
        }
        assert_eq!((m.len(), m.episodes()), (5, 2));
        m.push(t(20, false), false); // over capacity: episode 0..1 goes
        assert_eq!((m.len(), m.episodes()), (4, 2));
        let mut rng = Pcg64Mcg::seed_from_u64(0);
        // Only the finished episode 10..12 can be drawn.
        for _ in 0..20 {
            let ep = m.sample_episode(&mut rng).unwrap();
            assert_eq!(ep.iter().map(|t| t.state).collect::<Vec<_>>(), [10, 11, 12]);
        }
        assert_eq!(m.sample(50, &mut rng).len(), 50);
    }

    #[test]
    fn an_episode_longer_than_the_memory_keeps_its_newest_transitions() {
        let mut m = ReplayMemory::new(3);
        for obs in 0..10 {
            m.push(t(obs, obs == 9), obs == 9);
        }
        assert_eq!((m.len(), m.episodes()), (3, 1));
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let ep = m.sample_episode(&mut rng).unwrap();
        assert_eq!(ep.iter().map(|t| t.state).collect::<Vec<_>>(), [7, 8, 9]);
    }
}
