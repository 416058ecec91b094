//! N games stepped together: a batch of actions in, a batch of observations out (what
//! `flapai bench`, the examples and, next, the Python vector env use; the trainer keeps its own
//! games, whose state is part of its checkpoints).
//!
//! Features land in one `[N, 3]` buffer and, when frames are on, frames in one contiguous
//! `[N, 80, 80]` buffer, ready to become a tensor. Each env owns its course (seeded once with
//! `seed + i`) and resets itself when its episode ends; the observation that ended the episode
//! is kept in `final_*` so that a truncated episode can still be bootstrapped. Large batches are
//! split over a [`SpinPool`] of persistent threads, one fixed part of the envs per thread; the
//! parts are disjoint slices of every buffer, so this module is safe code.

use std::sync::Mutex;

use crate::model::pool::SpinPool;
use crate::sim::{Action, Env, EnvConfig, FRAME_LEN, Features, render_frame};

/// Env steps per batch step (a frame counts as ~100 feature steps) below which the batch is
/// stepped on the calling thread: smaller work does not pay for handing it to another core.
const PARALLEL_MIN_WORK: usize = 2048;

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
    pool: Option<SpinPool>,
}

/// One thread's part of a step: the same envs' entries of every buffer.
struct Part<'a> {
    slots: &'a mut [Slot],
    actions: &'a [Action],
    features: &'a mut [f32],
    rewards: &'a mut [f32],
    ends: &'a mut [u8],
    frames: &'a mut [u8],
    final_frames: &'a mut [u8],
}

impl Part<'_> {
    fn step(&mut self, render: bool) {
        for (k, slot) in self.slots.iter_mut().enumerate() {
            let frames = render.then(|| {
                let px = k * FRAME_LEN..(k + 1) * FRAME_LEN;
                (&mut self.frames[px.clone()], &mut self.final_frames[px])
            });
            step_slot(
                slot,
                self.actions[k],
                &mut self.features[k * 3..k * 3 + 3],
                &mut self.rewards[k],
                &mut self.ends[k],
                frames,
            );
        }
    }
}

/// Cuts the first `len` entries off the front of `rest`.
fn take<'a, T>(rest: &mut &'a mut [T], len: usize) -> &'a mut [T] {
    let (head, tail) = std::mem::take(rest).split_at_mut(len);
    *rest = tail;
    head
}

impl VecEnv {
    /// `n` envs with the same config, env `i` seeded with `seed + i`. With `render`, every step
    /// also draws each env's 80 x 80 frame. Large batches use every core.
    pub fn new(config: &EnvConfig, n: usize, seed: u64, render: bool) -> VecEnv {
        let work = if render { n * 100 } else { n };
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        let threads = if work >= PARALLEL_MIN_WORK { cores } else { 1 };
        VecEnv::with_threads(config, n, seed, render, threads)
    }

    /// As [`VecEnv::new`], stepped on exactly `threads` threads (the caller's included).
    pub fn with_threads(
        config: &EnvConfig,
        n: usize,
        seed: u64,
        render: bool,
        threads: usize,
    ) -> VecEnv {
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
        let threads = threads.clamp(1, n);
        VecEnv {
            slots,
            out,
            ended: Vec::new(),
            render,
            pool: (threads > 1).then(|| SpinPool::new(threads)),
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
        let n = self.slots.len();
        let render = self.render;
        let o = &mut self.out;
        let parts = self.pool.as_ref().map_or(1, SpinPool::parts);
        let frame_len = if render { FRAME_LEN } else { 0 };
        let (mut slots, mut actions) = (&mut self.slots[..], actions);
        let (mut features, mut rewards, mut ends) =
            (&mut o.features[..], &mut o.rewards[..], &mut o.ends[..]);
        let (mut frames, mut final_frames) = (&mut o.frames[..], &mut o.final_frames[..]);
        // Part p: envs p*n/parts .. (p+1)*n/parts, locked only by the thread that runs it.
        let split: Vec<Mutex<Part>> = (0..parts)
            .map(|p| {
                let len = (p + 1) * n / parts - p * n / parts;
                let (a, rest) = actions.split_at(len);
                actions = rest;
                Mutex::new(Part {
                    slots: take(&mut slots, len),
                    actions: a,
                    features: take(&mut features, 3 * len),
                    rewards: take(&mut rewards, len),
                    ends: take(&mut ends, len),
                    frames: take(&mut frames, frame_len * len),
                    final_frames: take(&mut final_frames, frame_len * len),
                })
            })
            .collect();
        let part = |p: usize| {
            let mut part = split[p].lock().unwrap_or_else(|e| e.into_inner());
            part.step(render);
        };
        match &self.pool {
            Some(pool) => pool.run(&part),
            None => part(0),
        }
        drop(split);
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
