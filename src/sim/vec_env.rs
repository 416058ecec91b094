//! N games stepped together: a batch of actions in, a batch of observations out.
//!
//! Features land in one `[N, 3]` buffer and, when frames are on, frames in one contiguous
//! `[N, 80, 80]` buffer, ready to become a tensor. Each env owns its course (seeded once with
//! `seed + i`) and resets itself when its episode ends; the observation that ended the episode
//! is kept in `final_*` so that a truncated episode can still be bootstrapped. Large batches are
//! split over a [`SpinPool`] of persistent threads, one fixed part of the envs per thread.

use super::env::{Action, Env, EnvConfig};
use super::frame::{FRAME_LEN, render_frame};
use super::observe::Features;
use super::spin_pool::SpinPool;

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

/// A raw pointer that may cross threads; each thread touches a disjoint range through it.
struct Shared<T>(*mut T);
impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Shared<T> {}
unsafe impl<T> Send for Shared<T> {}
unsafe impl<T> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// The element pointer `i` places on. A method (not `.0`) so that closures capture the
    /// whole `Shared`, which is `Sync`, rather than its raw field.
    fn at(self, i: usize) -> *mut T {
        // SAFETY: callers stay inside the buffer the pointer came from.
        unsafe { self.0.add(i) }
    }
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
        let slots = Shared(self.slots.as_mut_ptr());
        let features = Shared(o.features.as_mut_ptr());
        let rewards = Shared(o.rewards.as_mut_ptr());
        let ends = Shared(o.ends.as_mut_ptr());
        let frames = Shared(o.frames.as_mut_ptr());
        let final_frames = Shared(o.final_frames.as_mut_ptr());
        let parts = self.pool.as_ref().map_or(1, SpinPool::parts);
        let part = |p: usize| {
            for i in p * n / parts..(p + 1) * n / parts {
                // SAFETY: every buffer holds `n` envs' entries and part `p` touches only envs
                // p*n/parts .. (p+1)*n/parts, so no two threads touch the same element; the
                // buffers outlive the call (`run` returns only when every part is done).
                unsafe {
                    let frames = render.then(|| {
                        (
                            std::slice::from_raw_parts_mut(frames.at(i * FRAME_LEN), FRAME_LEN),
                            std::slice::from_raw_parts_mut(
                                final_frames.at(i * FRAME_LEN),
                                FRAME_LEN,
                            ),
                        )
                    });
                    step_slot(
                        &mut *slots.at(i),
                        actions[i],
                        std::slice::from_raw_parts_mut(features.at(i * 3), 3),
                        &mut *rewards.at(i),
                        &mut *ends.at(i),
                        frames,
                    );
                }
            }
        };
        match &self.pool {
            Some(pool) => pool.run(&part),
            None => part(0),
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
