//! N games stepped together: a batch of actions in, a batch of observations out (what
//! `flapai bench`, the examples and the Python vector env use; the trainer keeps its own games,
//! whose state is part of its checkpoints).
//!
//! Features land in one `[N, 3]` buffer and, when frames are on, each env's stack of its `k`
//! newest frames (oldest first) in one contiguous `[N, k, 80, 80]` buffer, ready to become a
//! tensor or a numpy array. Each env owns its course (seeded with `seed + i`). What happens when
//! an episode ends is the [`Autoreset`] mode, Gymnasium's three: reset in the same step (the
//! observation that ended the episode kept in `final_*`, so that a truncated episode can still be
//! bootstrapped), in the next step, or only when asked. Large batches are split over a
//! [`SpinPool`] of persistent threads, one fixed part of the envs per thread; the parts are
//! disjoint slices of every buffer, so this module is safe code.

use std::sync::Mutex;

use crate::model::pool::SpinPool;
use crate::sim::{Action, Env, EnvConfig, FRAME_LEN, Features, GameState, fill_stack, push_frame};

/// Env steps per batch step (a frame counts as ~100 feature steps) below which the batch is
/// stepped on the calling thread: smaller work does not pay for handing it to another core.
const PARALLEL_MIN_WORK: usize = 2048;

/// When an env whose episode ended starts the next one (Gymnasium's `AutoresetMode`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Autoreset {
    /// In the step after the one that ended it: that step returns the final observation, the
    /// next one ignores the env's action and returns the first observation of the new episode
    /// with reward 0 (Gymnasium's default).
    NextStep,
    /// In the step that ended it: the step returns the new episode's first observation and keeps
    /// the final one in `final_*`.
    #[default]
    SameStep,
    /// Never by itself: an env whose episode ended waits for [`VecEnv::reset`]; stepping it
    /// first is a bug of the caller's.
    Disabled,
}

/// How a [`VecEnv`] observes and resets its envs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VecOptions {
    /// Frames kept per env (each step renders the newest), 0 for none.
    pub frames: usize,
    pub autoreset: Autoreset,
    /// Threads that step the batch (the caller's included); `None`: every core when the batch
    /// is large enough to pay for it.
    pub threads: Option<usize>,
}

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
    final_state: GameState,
    /// Score, steps and return of the episode that ended last.
    last_episode: (u32, u64, f64),
    /// [`Autoreset::NextStep`]: the episode ended in the last step; the next step resets it.
    reset_next: bool,
}

/// Per-env results of the last step, one array each so they can be handed out as slices.
#[derive(Clone, Debug, Default)]
struct Outputs {
    features: Vec<f32>,
    rewards: Vec<f32>,
    /// 1 = died, 2 = truncated, 0 = goes on.
    ends: Vec<u8>,
    /// Pipes passed in the episode the observation shows.
    scores: Vec<u32>,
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
    /// Frames per env's stack (0: no frames).
    stack: usize,
    autoreset: Autoreset,
    /// Envs whose episode is over and waits for [`VecEnv::reset`] ([`Autoreset::Disabled`]).
    waiting: usize,
    pool: Option<SpinPool>,
}

/// One thread's part of a step: the same envs' entries of every buffer.
struct Part<'a> {
    slots: &'a mut [Slot],
    actions: &'a [Action],
    features: &'a mut [f32],
    rewards: &'a mut [f32],
    ends: &'a mut [u8],
    scores: &'a mut [u32],
    frames: &'a mut [u8],
    final_frames: &'a mut [u8],
}

impl Part<'_> {
    fn step(&mut self, stack: usize, autoreset: Autoreset) {
        let len = stack * FRAME_LEN;
        for (k, slot) in self.slots.iter_mut().enumerate() {
            let frames = (stack > 0).then(|| {
                let px = k * len..(k + 1) * len;
                (&mut self.frames[px.clone()], &mut self.final_frames[px])
            });
            step_slot(
                slot,
                self.actions[k],
                autoreset,
                &mut self.features[k * 3..k * 3 + 3],
                &mut self.rewards[k],
                &mut self.ends[k],
                frames,
            );
            self.scores[k] = slot.env.game().score;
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
    /// `n` envs with the same config, env `i` seeded with `seed + i`, reset in the step that
    /// ends their episode. With `render`, every step also draws each env's 80 x 80 frame. Large
    /// batches use every core.
    pub fn new(config: &EnvConfig, n: usize, seed: u64, render: bool) -> VecEnv {
        let frames = usize::from(render);
        VecEnv::with_options(
            config,
            n,
            seed,
            VecOptions {
                frames,
                ..VecOptions::default()
            },
        )
    }

    /// As [`VecEnv::new`], stepped on exactly `threads` threads (the caller's included).
    pub fn with_threads(
        config: &EnvConfig,
        n: usize,
        seed: u64,
        render: bool,
        threads: usize,
    ) -> VecEnv {
        let options = VecOptions {
            frames: usize::from(render),
            threads: Some(threads),
            ..VecOptions::default()
        };
        VecEnv::with_options(config, n, seed, options)
    }

    /// `n` envs with the same config, env `i` seeded with `seed + i`, observed and reset as
    /// `options` say.
    ///
    /// # Panics
    /// If `n` is 0.
    pub fn with_options(config: &EnvConfig, n: usize, seed: u64, options: VecOptions) -> VecEnv {
        assert!(n > 0, "a VecEnv needs at least one env");
        let stack = options.frames;
        let threads = options.threads.unwrap_or_else(|| {
            let work = if stack > 0 { n * 100 } else { n };
            let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
            if work >= PARALLEL_MIN_WORK { cores } else { 1 }
        });
        let slots: Vec<Slot> = (0..n)
            .map(|i| {
                let env = Env::new(config.clone(), seed.wrapping_add(i as u64));
                Slot {
                    final_features: Features::default(),
                    final_state: env.game().state(),
                    env,
                    ret: 0.0,
                    last_episode: (0, 0, 0.0),
                    reset_next: false,
                }
            })
            .collect();
        let frame_bytes = n * stack * FRAME_LEN;
        let out = Outputs {
            features: vec![0.0; n * 3],
            rewards: vec![0.0; n],
            ends: vec![GOES_ON; n],
            scores: vec![0; n],
            frames: vec![0; frame_bytes],
            final_frames: vec![0; frame_bytes],
        };
        let threads = threads.clamp(1, n);
        let mut venv = VecEnv {
            slots,
            out,
            ended: Vec::new(),
            stack,
            autoreset: options.autoreset,
            waiting: 0,
            pool: (threads > 1).then(|| SpinPool::new(threads)),
        };
        for i in 0..n {
            venv.observe_first(i);
        }
        venv
    }

    /// Writes env `i`'s first observation of an episode into the buffers.
    fn observe_first(&mut self, i: usize) {
        let game = self.slots[i].env.game();
        self.out.features[i * 3..i * 3 + 3].copy_from_slice(&game.features().to_array());
        let len = self.stack * FRAME_LEN;
        if len > 0 {
            fill_stack(game, &mut self.out.frames[i * len..(i + 1) * len]);
        }
    }

    /// Starts a new episode of env `i` now, its course reseeded with `seed` if given (else going
    /// on with its stream); its reward and end flags of the last step are cleared.
    pub fn reset(&mut self, i: usize, seed: Option<u64>) {
        let slot = &mut self.slots[i];
        if slot.env.is_over() && !slot.reset_next {
            self.waiting -= 1;
        }
        slot.env.reset(seed);
        slot.ret = 0.0;
        slot.reset_next = false;
        self.out.rewards[i] = 0.0;
        self.out.ends[i] = GOES_ON;
        self.out.scores[i] = 0;
        self.ended.retain(|e| e.env != i);
        self.observe_first(i);
    }

    /// Resets every env, env `i` reseeded with `seed + i` if a seed is given.
    pub fn reset_all(&mut self, seed: Option<u64>) {
        for i in 0..self.len() {
            self.reset(i, seed.map(|s| s.wrapping_add(i as u64)));
        }
    }

    /// The first env whose episode is over and not yet reset: under [`Autoreset::Disabled`],
    /// one that [`VecEnv::step`] must not be called with.
    pub fn first_over(&self) -> Option<usize> {
        if self.waiting == 0 {
            return None;
        }
        self.slots
            .iter()
            .position(|s| s.env.is_over() && !s.reset_next)
    }

    /// The autoreset mode.
    pub fn autoreset(&self) -> Autoreset {
        self.autoreset
    }

    /// Frames per env's stack (0: no frames).
    pub fn frame_stack(&self) -> usize {
        self.stack
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Never true: a VecEnv has at least one env.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Steps every env with its action; envs whose episode ended start the next one as the
    /// [`Autoreset`] mode says.
    ///
    /// # Panics
    /// If `actions.len()` differs from the number of envs, or (under [`Autoreset::Disabled`]) an
    /// env's episode is over ([`VecEnv::first_over`]).
    pub fn step(&mut self, actions: &[Action]) {
        assert_eq!(actions.len(), self.slots.len(), "one action per env");
        if let Some(i) = self.first_over() {
            panic!("VecEnv::step: env {i}'s episode is over; reset it first");
        }
        let n = self.slots.len();
        let (stack, autoreset) = (self.stack, self.autoreset);
        let o = &mut self.out;
        let parts = self.pool.as_ref().map_or(1, SpinPool::parts);
        let frame_len = stack * FRAME_LEN;
        let (mut slots, mut actions) = (&mut self.slots[..], actions);
        let (mut features, mut rewards, mut ends, mut scores) = (
            &mut o.features[..],
            &mut o.rewards[..],
            &mut o.ends[..],
            &mut o.scores[..],
        );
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
                    scores: take(&mut scores, len),
                    frames: take(&mut frames, frame_len * len),
                    final_frames: take(&mut final_frames, frame_len * len),
                })
            })
            .collect();
        let part = |p: usize| {
            let mut part = split[p].lock().unwrap_or_else(|e| e.into_inner());
            part.step(stack, autoreset);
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
        if autoreset == Autoreset::Disabled {
            self.waiting = self.ended.len();
        }
    }

    /// Rewards and ends of the last step as Gymnasium's vector env returns them: rewards as
    /// f64, terminations and truncations as flags, one per env, written into `rewards`,
    /// `terminated` and `truncated` (each `len()` long).
    pub fn outcomes_into(
        &self,
        rewards: &mut [f64],
        terminated: &mut [bool],
        truncated: &mut [bool],
    ) {
        for (r, &x) in rewards.iter_mut().zip(&self.out.rewards) {
            *r = f64::from(x);
        }
        for ((d, c), &e) in terminated
            .iter_mut()
            .zip(truncated.iter_mut())
            .zip(&self.out.ends)
        {
            *d = e == DIED;
            *c = e == CUT;
        }
    }

    /// Observations after the last step, `[N, 3]` (x_diff, y_diff, y_vel per env).
    pub fn features(&self) -> &[f32] {
        &self.out.features
    }

    /// Frame stacks after the last step, `[N, k, 80, 80]` (empty without frames).
    pub fn frames(&self) -> &[u8] {
        &self.out.frames
    }

    /// Each env's score after the last step: pipes passed in the episode its observation shows
    /// (the final score of an episode that ended, except under [`Autoreset::SameStep`]).
    pub fn scores(&self) -> &[u32] {
        &self.out.scores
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

    /// The game state that ended env `i`'s last episode (valid when it just ended).
    pub fn final_state(&self, i: usize) -> GameState {
        self.slots[i].final_state
    }

    /// The frame stack that ended env `i`'s last episode, `[k, 80, 80]` (valid when it just
    /// ended under [`Autoreset::SameStep`], with frames).
    pub fn final_frame(&self, i: usize) -> &[u8] {
        let len = self.stack * FRAME_LEN;
        &self.out.final_frames[i * len..(i + 1) * len]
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
    autoreset: Autoreset,
    features: &mut [f32],
    reward: &mut f32,
    end: &mut u8,
    frames: Option<(&mut [u8], &mut [u8])>,
) {
    *end = GOES_ON;
    if s.reset_next {
        s.reset_next = false;
        s.env.reset(None);
        *reward = 0.0;
        features.copy_from_slice(&s.env.features().to_array());
        if let Some((stack, _)) = frames {
            fill_stack(s.env.game(), stack);
        }
        return;
    }
    let step = s.env.step(action);
    *reward = step.reward;
    s.ret += step.reward as f64;
    features.copy_from_slice(&step.observation.to_array());
    let frames = frames.map(|(stack, final_stack)| {
        push_frame(s.env.game(), stack);
        (stack, final_stack)
    });
    if !(step.terminated || step.truncated) {
        return;
    }
    *end = if step.terminated { DIED } else { CUT };
    s.final_features = step.observation;
    s.final_state = s.env.game().state();
    s.last_episode = (step.score, s.env.steps(), s.ret);
    s.ret = 0.0;
    match autoreset {
        Autoreset::SameStep => {
            s.env.reset(None);
            features.copy_from_slice(&s.env.features().to_array());
            if let Some((stack, final_stack)) = frames {
                final_stack.copy_from_slice(stack);
                fill_stack(s.env.game(), stack);
            }
        }
        Autoreset::NextStep => s.reset_next = true,
        Autoreset::Disabled => {}
    }
}
