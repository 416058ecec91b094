//! N games stepped together: a batch of actions in, a batch of observations out.
//!
//! Features land in one `[N, 3]` buffer and, when frames are on, frames in one contiguous
//! `[N, 80, 80]` buffer, ready to become a tensor. Each env owns its course (seeded once with
//! `seed + i`) and resets itself when its episode ends; the observation that ended the episode
//! is kept in `final_*` so that a truncated episode can still be bootstrapped. Envs are stepped
//! on rayon's threads when the batch is large enough to pay for it.

use rayon::prelude::*;

use super::env::{Action, Env, EnvConfig};
use super::frame::{FRAME_LEN, render_frame};
use super::observe::Features;

/// Batches smaller than this are stepped on the calling thread.
const PARALLEL_MIN_ENVS: usize = 256;

/// How an episode that just ended went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    /// Which env it was.
    pub env: usize,
    pub score: u32,
    pub steps: u64,
    /// Sum of rewards.
    pub ret: f64,
    /// Ended by death (otherwise truncated).
    pub terminated: bool,
}

/// One env and its running episode totals.
#[derive(Clone, Debug)]
struct Slot {
    env: Env,
    ret: f64,
    final_features: Features,
    /// Score, steps and return of the episode that ended last.
    last_episode: (u32, u64, f64),
}

/// Per-env results of the last step, one array each so they can be handed out as slices.
#[derive(Clone, Debug, Default)]
struct Outputs {
    features: Vec<f32>,
    rewards: Vec<f32>,
    /// 1 = died, 2 = truncated, 0 = goes on.
    ends: Vec<u8>,
    frames: Vec<u8>,
    final_frames: Vec<u8>,
}

const GOES_ON: u8 = 0;
const DIED: u8 = 1;
const CUT: u8 = 2;

/// A batch of envs with shared output buffers.
pub struct VecEnv {
    slots: Vec<Slot>,
    out: Outputs,
    ended: Vec<EpisodeEnd>,
    render: bool,
}

impl VecEnv {
    /// `n` envs with the same config, env `i` seeded with `seed + i`. With `render`, every step
    /// also draws each env's 80 x 80 frame.
    pub fn new(config: &EnvConfig, n: usize, seed: u64, render: bool) -> VecEnv {
        assert!(n > 0, "a VecEnv needs at least one env");
        let slots: Vec<Slot> = (0..n)
            .map(|i| Slot {
                env: Env::new(config.clone(), seed.wrapping_add(i as u64)),
                ret: 0.0,
                final_features: Features::default(),
                last_episode: (0, 0, 0.0),
            })
            .collect();
        let frame_bytes = if render { n * FRAME_LEN } else { 0 };
        let mut out = Outputs {
            features: vec![0.0; n * 3],
            rewards: vec![0.0; n],
            ends: vec![GOES_ON; n],
            frames: vec![0; frame_bytes],
            final_frames: vec![0; frame_bytes],
        };
        for (i, s) in slots.iter().enumerate() {
            out.features[i * 3..i * 3 + 3].copy_from_slice(&s.env.features().to_array());
            if render {
                render_frame(
                    s.env.game(),
                    &mut out.frames[i * FRAME_LEN..(i + 1) * FRAME_LEN],
                );
            }
        }
        VecEnv {
            slots,
            out,
            ended: Vec::new(),
            render,
        }
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Never true: a VecEnv has at least one env.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Steps every env with its action; envs whose episode ended are reset at once.
    ///
    /// # Panics
    /// If `actions.len()` differs from the number of envs.
    pub fn step(&mut self, actions: &[Action]) {
        assert_eq!(actions.len(), self.slots.len(), "one action per env");
        let o = &mut self.out;
        if self.slots.len() < PARALLEL_MIN_ENVS {
            for (i, (s, &a)) in self.slots.iter_mut().zip(actions).enumerate() {
                let frames = self.render.then(|| {
                    let r = i * FRAME_LEN..(i + 1) * FRAME_LEN;
                    (&mut o.frames[r.clone()], &mut o.final_frames[r])
                });
                let f = &mut o.features[i * 3..i * 3 + 3];
                step_slot(s, a, f, &mut o.rewards[i], &mut o.ends[i], frames);
            }
        } else {
            let per_env = self
                .slots
                .par_iter_mut()
                .zip(actions.par_iter())
                .zip(o.features.par_chunks_mut(3))
                .zip(o.rewards.par_iter_mut())
                .zip(o.ends.par_iter_mut());
            if self.render {
                let frames = o
                    .frames
                    .par_chunks_mut(FRAME_LEN)
                    .zip(o.final_frames.par_chunks_mut(FRAME_LEN));
                per_env.zip(frames).with_min_len(16).for_each(
                    |(((((s, &a), f), r), e), (fr, ffr))| step_slot(s, a, f, r, e, Some((fr, ffr))),
                );
            } else {
                per_env
                    .with_min_len(512)
                    .for_each(|((((s, &a), f), r), e)| step_slot(s, a, f, r, e, None));
            }
        }
        self.ended.clear();
        for (i, &e) in self.out.ends.iter().enumerate() {
            if e != GOES_ON {
                let (score, steps, ret) = self.slots[i].last_episode;
                self.ended.push(EpisodeEnd {
                    env: i,
                    score,
                    steps,
                    ret,
                    terminated: e == DIED,
                });
            }
        }
    }

    /// Observations after the last step, `[N, 3]` (x_diff, y_diff, y_vel per env).
    pub fn features(&self) -> &[f32] {
        &self.out.features
    }

    /// Frames after the last step, `[N, 80, 80]` (empty unless rendering).
    pub fn frames(&self) -> &[u8] {
        &self.out.frames
    }

    /// Rewards of the last step, one per env.
    pub fn rewards(&self) -> &[f32] {
        &self.out.rewards
    }

    /// Did env `i`'s episode end by death in the last step?
    pub fn terminated(&self, i: usize) -> bool {
        self.out.ends[i] == DIED
    }

    /// Was env `i`'s episode truncated in the last step?
    pub fn truncated(&self, i: usize) -> bool {
        self.out.ends[i] == CUT
    }

    /// The features that ended env `i`'s last episode (valid when it just ended).
    pub fn final_features(&self, i: usize) -> Features {
        self.slots[i].final_features
    }

    /// The frame that ended env `i`'s last episode (valid when it just ended and rendering).
    pub fn final_frame(&self, i: usize) -> &[u8] {
        &self.out.final_frames[i * FRAME_LEN..(i + 1) * FRAME_LEN]
    }

    /// Episodes that ended in the last step.
    pub fn ended(&self) -> &[EpisodeEnd] {
        &self.ended
    }

    /// Env `i` itself.
    pub fn env(&self, i: usize) -> &Env {
        &self.slots[i].env
    }
}

#[inline]
fn step_slot(
    s: &mut Slot,
    action: Action,
    features: &mut [f32],
    reward: &mut f32,
    end: &mut u8,
    frames: Option<(&mut [u8], &mut [u8])>,
) {
    let step = s.env.step(action);
    *reward = step.reward;
    s.ret += step.reward as f64;
    if !(step.terminated || step.truncated) {
        *end = GOES_ON;
        features.copy_from_slice(&step.observation.to_array());
        if let Some((frame, _)) = frames {
            render_frame(s.env.game(), frame);
        }
        return;
    }
    *end = if step.terminated { DIED } else { CUT };
    s.final_features = step.observation;
    s.last_episode = (step.score, s.env.steps(), s.ret);
    s.ret = 0.0;
    if let Some((frame, final_frame)) = frames {
        render_frame(s.env.game(), final_frame);
        s.env.reset(None);
        render_frame(s.env.game(), frame);
    } else {
        s.env.reset(None);
    }
    features.copy_from_slice(&s.env.features().to_array());
}
