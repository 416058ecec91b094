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
/// sampled episode (or of its last `window` transitions), computed from its end, then consumed
/// one minibatch per update from the end backward. The episode is named by its id: if it
/// leaves the memory meanwhile, a new one is drawn.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EbuCursor {
    episode: u64,
    /// The targets of the episode's last `targets.len()` transitions.
    targets: Vec<f32>,
    /// Of those, the ones not yet trained on (they are the first `left`).
    left: usize,
}

/// What one backward sweep is made of.
#[derive(Clone, Copy, Debug)]
pub struct Sweep {
    /// Transitions per minibatch.
    pub batch_size: usize,
    pub gamma: f32,
    /// EBU's diffusion factor.
    pub beta: f32,
    /// Sweep only an episode's last `window` transitions (0: all of them).
    pub window: usize,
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
        sweep: Sweep,
        rng: &mut impl Rng,
    ) -> Option<TargetBatch> {
        let current = replay.find_episode(self.episode).filter(|_| self.left > 0);
        let ep = match current {
            Some(ep) => ep,
            None => {
                let ep = replay.sample_episode(rng)?;
                self.start(replay, ep, learner, sweep);
                ep
            }
        };
        let first = replay.steps(ep) - self.targets.len();
        let end = self.left;
        let start = end.saturating_sub(sweep.batch_size);
        self.left = start;
        let mut b = TargetBatch {
            obs: Vec::new(),
            actions: Vec::new(),
            targets: self.targets[start..end].to_vec(),
        };
        for t in first + start..first + end {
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
        if self.left > self.targets.len() || in_use && steps < Some(self.targets.len()) {
            return Err(format!(
                "the backward-update cursor holds {} targets, {} left, of episode {} ({steps:?} steps stored)",
                self.targets.len(),
                self.left,
                self.episode
            ));
        }
        Ok(())
    }

    fn start(&mut self, replay: &Replay, ep: usize, learner: &Learner, sweep: Sweep) {
        let steps = replay.steps(ep);
        let first = match sweep.window {
            0 => 0,
            w => steps.saturating_sub(w),
        };
        let mut next_q = Vec::with_capacity(2 * (steps - first));
        let mut rows = Vec::new();
        for chunk in (first..steps).step_by(TARGET_CHUNK) {
            let end = (chunk + TARGET_CHUNK).min(steps);
            rows.clear();
            for t in chunk..end {
                replay.write_input(ep, t + 1, &mut rows);
            }
            next_q.extend(learner.target_q_values(&rows, end - chunk));
        }
        let n = steps - first;
        let (mut actions, mut rewards) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let mut terminal = false;
        for t in first..steps {
            let (a, r, dead) = replay.transition((ep, t));
            actions.push(a);
            rewards.push(r);
            terminal = dead;
        }
        let (gamma, beta) = (sweep.gamma, sweep.beta);
        self.targets = ebu_targets(&actions, &rewards, terminal, &next_q, gamma, beta);
        self.episode = replay.episode_id(ep);
        self.left = n;
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    use super::*;
    use crate::agents::Input;
    use crate::agents::net::{LearnerConfig, NetConfig};
    use crate::model::{BackendKind, Ffnn, QNetwork};
    use crate::sim::{Action, Env, EnvConfig};

    /// One finished episode of at most `steps` transitions (a bird that flaps near the gap's
    /// bottom; a death or the last step ends it).
    fn memory(steps: usize) -> Replay {
        let mut replay = Replay::new(Input::Features, 10_000);
        let mut env = Env::new(EnvConfig::default(), 3);
        let id = replay.begin(env.game());
        for t in 0..steps {
            let a = if env.features().y_diff < 20.0 {
                Action::Flap
            } else {
                Action::Idle
            };
            let step = env.step(a);
            let end = step.terminated || t + 1 == steps;
            replay.push(
                id,
                env.game(),
                (a, step.reward as f32),
                step.terminated,
                end,
            );
            if end {
                break;
            }
        }
        replay
    }

    /// Every minibatch of one sweep, in order.
    fn sweep_all(replay: &Replay, learner: &Learner, sweep: Sweep) -> Vec<TargetBatch> {
        let (mut cursor, mut rng) = (EbuCursor::default(), Pcg64Mcg::seed_from_u64(1));
        let mut batches = vec![cursor.next_batch(replay, learner, sweep, &mut rng).unwrap()];
        while cursor.left > 0 {
            batches.push(cursor.next_batch(replay, learner, sweep, &mut rng).unwrap());
        }
        batches
    }

    #[test]
    fn a_windowed_sweep_trains_on_the_episodes_last_transitions_with_the_whole_sweeps_targets() {
        let replay = memory(200);
        let steps = replay.steps(0);
        assert!(
            steps > 60,
            "the episode is long enough to be windowed: {steps}"
        );
        let n = NetConfig {
            backend: BackendKind::Ndarray,
            ..NetConfig::default()
        };
        let lc = LearnerConfig {
            lr: n.lr,
            gamma: 0.99,
            huber: true,
            grad_clip: None,
            double: false,
        };
        let init = |d: &_| QNetwork::Ffnn(Ffnn::new(d));
        let learner = Learner::new(init, 3, n.backend, lc, 5).unwrap();
        let sweep = Sweep {
            batch_size: 8,
            gamma: 0.99,
            beta: 0.5,
            window: 0,
        };
        let flat = |bs: &[TargetBatch]| {
            let targets: Vec<f32> = bs.iter().rev().flat_map(|b| b.targets.clone()).collect();
            let obs: Vec<f32> = bs.iter().rev().flat_map(|b| b.obs.clone()).collect();
            (targets, obs)
        };
        let (whole_targets, whole_obs) = flat(&sweep_all(&replay, &learner, sweep));
        assert_eq!(whole_targets.len(), steps);
        let window = 45;
        let part = sweep_all(&replay, &learner, Sweep { window, ..sweep });
        assert_eq!(part.len(), window.div_ceil(8), "minibatches of the window");
        let (targets, obs) = flat(&part);
        assert_eq!(targets, whole_targets[steps - window..]);
        assert_eq!(obs, whole_obs[3 * (steps - window)..]);
        // A window past the episode's length is the whole episode.
        let longer = flat(&sweep_all(
            &replay,
            &learner,
            Sweep {
                window: 10_000,
                ..sweep
            },
        ));
        assert_eq!(longer.0, whole_targets);
    }
}
