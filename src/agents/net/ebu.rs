//! The batches a network learns from: uniform DQN minibatches, the paper's single transitions,
//! and episodic backward update targets (Lee et al., NeurIPS 2019).

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::learner::{Batch, Learner};
use super::replay::Replay;
use crate::replay::Slot;
use crate::sim::{FRAME_LEN, FRAME_SIDE};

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
/// one-step DQN target. `terminal`: s_T is a death. `penalty[k]`, when given, is taken off
/// y_k (advantage learning, [`advantage_penalties`]).
pub fn ebu_targets(
    actions: &[u8],
    rewards: &[f32],
    terminal: bool,
    next_q: &[f32],
    (gamma, beta): (f32, f32),
    penalty: Option<&[f32]>,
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
        if let Some(p) = penalty {
            y[k] -= p[k];
        }
    }
    y
}

/// Advantage learning (Bellemare et al., AAAI 2016, "Increasing the action gap"): each
/// transition's target lowered by `alpha` times the target network's action gap at its own
/// state, alpha (max_b Q(s_k, b) - Q(s_k, a_k)). The greedy action's target is unchanged and the
/// other one's pushed down, so that the approximation's errors flip fewer greedy actions.
/// `q[2k..2k + 2]`: Q_target(s_k, .).
pub fn advantage_penalties(actions: &[u8], q: &[f32], alpha: f32) -> Vec<f32> {
    actions
        .iter()
        .enumerate()
        .map(|(k, &a)| {
            let (q0, q1) = (q[2 * k], q[2 * k + 1]);
            alpha * (q0.max(q1) - q[2 * k + a as usize])
        })
        .collect()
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

/// What the backward sweeps are made of.
#[derive(Clone, Copy, Debug)]
pub struct Sweep {
    /// Transitions per minibatch.
    pub batch_size: usize,
    /// The discount factor.
    pub gamma: f32,
    /// EBU's diffusion factor.
    pub beta: f32,
    /// Advantage learning's alpha (0: plain EBU targets).
    pub advantage_alpha: f32,
    /// Frames: the most pixels an input is shifted by along each axis ([`shift_frames`]; 0:
    /// none).
    pub shift: u32,
    /// The draw of the shifts: the run's updates so far (a resume draws the same).
    pub draw: u64,
}

/// The forward pass an input is shifted for ([`shift_inputs`]): each draws its own shifts.
#[derive(Clone, Copy, Debug)]
enum Pass {
    Targets = 1,
    Update = 2,
}

/// The shift of input `t` of episode `id` in `pass` of `draw`, each axis in -max..=max.
fn shift_of(max: u32, draw: u64, id: u64, t: usize, pass: Pass) -> (isize, isize) {
    let mut h = draw
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add(id.wrapping_mul(0xbf58_476d_1ce4_e5b9))
        .wrapping_add((t as u64).wrapping_mul(0x94d0_49bb_1331_11eb))
        .wrapping_add(pass as u64);
    // splitmix64's finalizer.
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^= h >> 31;
    let span = 2 * u64::from(max) + 1;
    let max = max as isize;
    ((h % span) as isize - max, ((h >> 32) % span) as isize - max)
}

/// Moves every 80 x 80 frame of `input` by (dx, dy): the pixel at (x, y) becomes the one at
/// (x - dx, y - dy), clamped to the frame.
pub fn shift_frames(input: &mut [f32], (dx, dy): (isize, isize), scratch: &mut Vec<f32>) {
    let last = FRAME_SIDE as isize - 1;
    for frame in input.chunks_exact_mut(FRAME_LEN) {
        scratch.clear();
        scratch.extend_from_slice(frame);
        for (y, out_row) in frame.chunks_exact_mut(FRAME_SIDE).enumerate() {
            let from = (y as isize - dy).clamp(0, last) as usize;
            let row = &scratch[from * FRAME_SIDE..(from + 1) * FRAME_SIDE];
            for (x, out) in out_row.iter_mut().enumerate() {
                *out = row[(x as isize - dx).clamp(0, last) as usize];
            }
        }
    }
}

/// Random-shift augmentation of frame inputs (DrQ: Kostrikov, Yarats and Fergus, 2020): each of
/// the `n` inputs in `rows`, those of steps `first..first + n` of episode `id`, has its stacked
/// frames moved by one (dx, dy), each in -max..=max, the pixels moved in from outside repeating
/// the edge. The shift of an input is a hash of the draw, the episode, the step and the pass:
/// no generator state, so a resumed run shifts as the run left alone does.
fn shift_inputs(rows: &mut [f32], n: usize, sweep: Sweep, id: u64, first: usize, pass: Pass) {
    if sweep.shift == 0 || n == 0 {
        return;
    }
    let mut scratch = Vec::with_capacity(FRAME_LEN);
    for (k, input) in rows.chunks_exact_mut(rows.len() / n).enumerate() {
        let shift = shift_of(sweep.shift, sweep.draw, id, first + k, pass);
        shift_frames(input, shift, &mut scratch);
    }
}

/// One minibatch of an episode's backward targets.
pub struct TargetBatch {
    /// The inputs, `[n, input_len]` flat.
    pub obs: Vec<f32>,
    /// The action taken at each input.
    pub actions: Vec<i64>,
    /// The target of each input's taken action.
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
        let end = self.left;
        let start = end.saturating_sub(sweep.batch_size);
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
        let id = replay.episode_id(ep);
        shift_inputs(&mut b.obs, end - start, sweep, id, start, Pass::Update);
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

    fn start(&mut self, replay: &Replay, ep: usize, learner: &Learner, sweep: Sweep) {
        let (steps, id) = (replay.steps(ep), replay.episode_id(ep));
        // Q_target of the observations `offset`..`offset + steps` of the episode.
        let target_q = |offset: usize| {
            let mut q = Vec::with_capacity(2 * steps);
            let mut rows = Vec::new();
            for first in (0..steps).step_by(TARGET_CHUNK) {
                let end = (first + TARGET_CHUNK).min(steps);
                rows.clear();
                for t in first..end {
                    replay.write_input(ep, t + offset, &mut rows);
                }
                let n = end - first;
                shift_inputs(&mut rows, n, sweep, id, first + offset, Pass::Targets);
                q.extend(learner.target_q_values(&rows, n));
            }
            q
        };
        let next_q = target_q(1);
        let (mut actions, mut rewards) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
        let mut terminal = false;
        for t in 0..steps {
            let (a, r, dead) = replay.transition((ep, t));
            actions.push(a);
            rewards.push(r);
            terminal = dead;
        }
        let penalty = (sweep.advantage_alpha > 0.0)
            .then(|| advantage_penalties(&actions, &target_q(0), sweep.advantage_alpha));
        let shape = (sweep.gamma, sweep.beta);
        self.targets = ebu_targets(
            &actions,
            &rewards,
            terminal,
            &next_q,
            shape,
            penalty.as_deref(),
        );
        self.episode = id;
        self.left = steps;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame whose pixel (x, y) is x + 100 y, twice (a stack of two).
    fn ramp() -> Vec<f32> {
        let frame = (0..FRAME_LEN).map(|i| ((i % FRAME_SIDE) + 100 * (i / FRAME_SIDE)) as f32);
        frame.clone().chain(frame).collect()
    }

    #[test]
    fn a_shift_moves_every_frame_and_repeats_the_edge() {
        let mut scratch = Vec::new();
        let mut same = ramp();
        shift_frames(&mut same, (0, 0), &mut scratch);
        assert_eq!(same, ramp());
        let mut moved = ramp();
        shift_frames(&mut moved, (3, -2), &mut scratch);
        let at =
            |v: &[f32], plane: usize, x: usize, y: usize| v[plane * FRAME_LEN + y * FRAME_SIDE + x];
        for plane in 0..2 {
            // (x, y) holds the pixel of (x - 3, y + 2), clamped to the frame.
            assert_eq!(at(&moved, plane, 10, 10), 7.0 + 1200.0);
            assert_eq!(at(&moved, plane, 0, 0), 200.0);
            assert_eq!(at(&moved, plane, 2, 79), 7900.0);
            assert_eq!(at(&moved, plane, 79, 78), 76.0 + 7900.0);
        }
    }

    #[test]
    fn shifts_cover_their_range_and_differ_by_pass_and_draw() {
        let shifts: Vec<_> = (0..2000)
            .map(|t| shift_of(4, 7, 3, t, Pass::Update))
            .collect();
        for axis in [|s: &(isize, isize)| s.0, |s: &(isize, isize)| s.1] {
            let values: std::collections::BTreeSet<isize> = shifts.iter().map(axis).collect();
            assert_eq!(
                values,
                (-4..=4).collect(),
                "every shift from -4 to 4, no other"
            );
        }
        assert_eq!(shift_of(4, 7, 3, 11, Pass::Update), shifts[11]);
        let other_pass = (0..2000).filter(|&t| shift_of(4, 7, 3, t, Pass::Targets) != shifts[t]);
        let other_draw = (0..2000).filter(|&t| shift_of(4, 8, 3, t, Pass::Update) != shifts[t]);
        // Two independent draws of 81 shifts agree about once in 81.
        assert!(other_pass.count() > 1900);
        assert!(other_draw.count() > 1900);
    }

    /// A three-step episode ending in a death, by hand: gamma 0.5, beta 1 (y_k bootstraps on
    /// y_{k+1} through the next action).
    #[test]
    fn advantage_learning_lowers_each_target_by_alpha_times_the_action_gap_at_its_state() {
        let (actions, rewards) = ([0u8, 1, 0], [1.0f32, 1.0, -1.0]);
        // Q_target(s_{k+1}, .) for k = 0, 1 (s_3 is the death: unused).
        let next_q = [2.0f32, 4.0, 8.0, 6.0, 0.0, 0.0];
        let shape = (0.5, 1.0);
        let plain = ebu_targets(&actions, &rewards, true, &next_q, shape, None);
        // y_2 = -1; y_1 = 1 + 0.5 max(8 -> y_2 = -1, 6) = 4; y_0 = 1 + 0.5 max(2, 4 -> y_1 = 4) = 3.
        assert_eq!(plain, [3.0, 4.0, -1.0]);
        // Q_target(s_k, .): the gaps of the actions taken are 1, 0 and 3.
        let q = [1.0f32, 2.0, 5.0, 7.0, 3.0, 6.0];
        let penalty = advantage_penalties(&actions, &q, 0.5);
        assert_eq!(penalty, [0.5, 0.0, 1.5]);
        let al = ebu_targets(&actions, &rewards, true, &next_q, shape, Some(&penalty));
        // y_2 = -1 - 1.5; y_1 = 1 + 0.5 max(-2.5, 6) - 0 = 4; y_0 = 1 + 0.5 max(2, 4) - 0.5.
        assert_eq!(al, [2.5, 4.0, -2.5]);
        // Alpha 0 is the plain target, bit for bit.
        let zero = advantage_penalties(&actions, &q, 0.0);
        assert_eq!(
            ebu_targets(&actions, &rewards, true, &next_q, shape, Some(&zero)),
            plain
        );
    }
}
