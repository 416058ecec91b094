//! The batches a network learns from: uniform DQN minibatches, the paper's single transitions,
//! and episodic backward update targets (Lee et al., NeurIPS 2019).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::learner::{Batch, Learner};
use super::replay::Replay;
use crate::replay::Slot;

/// The DQN batch of these transitions: inputs of s and s', actions, rewards, not-done flags.
pub fn batch_of(replay: &Replay, slots: &[Slot]) -> Batch {
    let mut b = Batch::default();
    for &(ep, t) in slots {
        let (action, reward, terminal) = replay.transition((ep, t));
        replay.write_input(ep, t, &mut b.obs);
        replay.write_input(ep, t + 1, &mut b.next_obs);
        b.actions.push(action as i64);
        b.rewards.push(reward);
        b.not_done.push(if terminal { 0.0 } else { 1.0 });
    }
    b
}

/// Rows of s' per target forward pass when an episode's targets are computed (bounds the
/// memory of a long episode of frames).
const TARGET_CHUNK: usize = 256;

/// The backward targets of one episode.
///
/// With Q~_k = Q_target(s_{k+1}, .) for every transition k: y_T = r_T (+ gamma max Q~_T if the
/// episode was truncated), and going back, Q~_k[a_{k+1}] = beta y_{k+1} + (1 - beta) Q~_k[a_{k+1}],
/// y_k = r_k + gamma max Q~_k. beta = 1 is a pure Monte-Carlo-like backward sweep, beta = 0 the
/// one-step DQN target. `terminal`: s_T is a death.
pub fn ebu_targets(
    actions: &[u8],
    rewards: &[f32],
    terminal: bool,
    next_q: &[f32],
    gamma: f32,
    beta: f32,
) -> Vec<f32> {
    let t = actions.len();
    let mut y = vec![0.0f32; t];
    for k in (0..t).rev() {
        y[k] = if terminal && k + 1 == t {
            rewards[k]
        } else {
            let mut q = [next_q[2 * k], next_q[2 * k + 1]];
            if k + 1 < t {
                let a = actions[k + 1] as usize;
                q[a] = beta * y[k + 1] + (1.0 - beta) * q[a];
            }
            rewards[k] + gamma * q[0].max(q[1])
        };
    }
    y
}

/// Episodic backward update (Lee et al., NeurIPS 2019, algorithm 2): the targets of a whole
/// sampled episode, computed from its end, then consumed one minibatch per update from the
/// end backward. The episode is named by its id: if it leaves the memory meanwhile, a new one
/// is drawn.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EbuCursor {
    episode: u64,
    targets: Vec<f32>,
    /// Transitions of this episode not yet trained on (they are the first `left`).
    left: usize,
}

/// One minibatch of an episode's backward targets.
pub struct TargetBatch {
    pub obs: Vec<f32>,
    pub actions: Vec<i64>,
    pub targets: Vec<f32>,
}

impl EbuCursor {
    /// The next minibatch of targets, sampling (and computing) a new episode when the current
    /// one is used up. `None` while the memory has no finished episode.
    pub fn next_batch(
        &mut self,
        replay: &Replay,
        learner: &Learner,
        (batch_size, gamma, beta): (usize, f32, f32),
        rng: &mut impl Rng,
    ) -> Option<TargetBatch> {
        let current = replay.find_episode(self.episode).filter(|_| self.left > 0);
        let ep = match current {
            Some(ep) => ep,
            None => {
                let ep = replay.sample_episode(rng)?;
                self.start(replay, ep, learner, (gamma, beta));
                ep
            }
        };
        let end = self.left;
        let start = end.saturating_sub(batch_size);
        self.left = start;
        let mut b = TargetBatch {
            obs: Vec::new(),
            actions: Vec::new(),
            targets: self.targets[start..end].to_vec(),
        };
        for t in start..end {
            replay.write_input(ep, t, &mut b.obs);
            b.actions.push(replay.transition((ep, t)).0 as i64);
        }
        Some(b)
    }

    /// Checks a cursor read from a file against its memory: the targets left are targets of
    /// the episode it names, while that episode is stored (used up, the cursor is ignored).
    pub fn check(&self, replay: &Replay) -> Result<(), String> {
        let steps = replay.find_episode(self.episode).map(|ep| replay.steps(ep));
        let in_use = self.left > 0 && steps.is_some();
        if self.left > self.targets.len() || in_use && steps != Some(self.targets.len()) {
            return Err(format!(
                "the backward-update cursor holds {} targets, {} left, of episode {} ({steps:?} steps stored)",
                self.targets.len(),
                self.left,
                self.episode
            ));
        }
        Ok(())
    }

    fn start(&mut self, replay: &Replay, ep: usize, learner: &Learner, (gamma, beta): (f32, f32)) {
        let steps = replay.steps(ep);
        let mut next_q = Vec::with_capacity(2 * steps);
        let mut rows = Vec::new();
        for first in (0..steps).step_by(TARGET_CHUNK) {
            let end = (first + TARGET_CHUNK).min(steps);
            rows.clear();
            for t in first..end {
                replay.write_input(ep, t + 1, &mut rows);
            }
            next_q.extend(learner.target_q_values(&rows, end - first));
        }
        let (mut actions, mut rewards) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
        let mut terminal = false;
        for t in 0..steps {
            let (a, r, dead) = replay.transition((ep, t));
            actions.push(a);
            rewards.push(r);
            terminal = dead;
        }
        self.targets = ebu_targets(&actions, &rewards, terminal, &next_q, gamma, beta);
        self.episode = replay.episode_id(ep);
        self.left = steps;
    }
}
