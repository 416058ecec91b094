//! N games stepped together: a batch of actions in, a batch of observations out (what
//! `flapai bench`, the examples and the Python vector env use; the trainer keeps its own games,
//! whose state is part of its checkpoints).
//!
//! Features land in one `[N, 3]` buffer and, when frames are on, each env's stack of its `k`
//! newest frames (oldest first) in one contiguous `[N, k, 80, 80]` buffer, ready to become a
//! tensor or a numpy array. Each env owns its course (seeded with `seed + i`). What happens when
//! an episode ends is the [`Autoreset`] mode, Gymnasium's three: reset in the same step (the
//! observation that ended the episode kept in `final_*`, so that a truncated episode can still be
//! bootstrapped), in the next step, or only when asked.
//!
//! The envs are split into one [`block`] per thread, each a fixed range of envs whose games are
//! kept as structure-of-arrays lanes and stepped by the physics compiled for the SIMD level of
//! the process ([`crate::platform::simd`]: four games per AVX2 instruction, two per NEON one), on a
//! [`SpinPool`] of persistent threads; each block writes disjoint slices of every buffer.

mod block;
mod simd;

use std::sync::Mutex;

use block::{Block, Out};

use crate::named::Named;
use crate::platform::pool::SpinPool;
use crate::platform::simd::Level;
use crate::sim::{Action, EnvConfig, FRAME_LEN, Features, Game, GameState};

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
    /// What happens at an episode's end.
    pub autoreset: Autoreset,
    /// Threads that step the batch (the caller's included); `None`: every core when the batch
    /// is large enough to pay for it.
    pub threads: Option<usize>,
    /// The SIMD level of the physics; `None`: the process's ([`crate::platform::simd::level`],
    /// which `FLAPAI_SIMD` can force).
    pub simd: Option<Level>,
}

/// How an episode that just ended went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    /// Which env it was.
    pub env: usize,
    /// Pipes passed.
    pub score: u32,
    /// Frames played.
    pub steps: u64,
    /// Sum of rewards.
    pub ret: f64,
    /// Ended by death (otherwise truncated).
    pub terminated: bool,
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
const TRUNCATED: u8 = 2;

/// A batch of envs with shared output buffers.
pub struct VecEnv {
    /// One per thread, in env order.
    blocks: Vec<Mutex<Block>>,
    n: usize,
    out: Outputs,
    ended: Vec<EpisodeEnd>,
    /// Frames per env's stack (0: no frames).
    stack: usize,
    autoreset: Autoreset,
    level: Level,
    /// Envs whose episode is over and waits for [`VecEnv::reset`] ([`Autoreset::Disabled`]).
    waiting: usize,
    pool: Option<SpinPool>,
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
    /// If `n` is 0, if `config` skips frames (the vectorized game plays every frame), or if
    /// `options.simd` names a level this CPU does not have.
    pub fn with_options(config: &EnvConfig, n: usize, seed: u64, options: VecOptions) -> VecEnv {
        assert!(n > 0, "a VecEnv needs at least one env");
        assert_eq!(
            config.frame_skip, 1,
            "a VecEnv plays every frame: step a single Env to skip frames"
        );
        let stack = options.frames;
        let threads = options.threads.unwrap_or_else(|| {
            let work = if stack > 0 { n * 100 } else { n };
            let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
            if work >= PARALLEL_MIN_WORK { cores } else { 1 }
        });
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
        let level = options.simd.unwrap_or_else(crate::platform::simd::level);
        assert!(
            level.available(),
            "VecEnv: this CPU has no {} level",
            level.name()
        );
        let blocks = (0..threads)
            .map(|p| {
                let first = p * n / threads;
                let len = (p + 1) * n / threads - first;
                Mutex::new(Block::new(config, first, len, seed))
            })
            .collect();
        let mut venv = VecEnv {
            blocks,
            n,
            out,
            ended: Vec::new(),
            stack,
            autoreset: options.autoreset,
            level,
            waiting: 0,
            pool: (threads > 1).then(|| SpinPool::new(threads)),
        };
        for i in 0..n {
            venv.observe_first(i);
        }
        venv
    }

    /// The block holding env `i` (locked), and `i`'s lane in it.
    fn locate(blocks: &[Mutex<Block>], i: usize) -> (std::sync::MutexGuard<'_, Block>, usize) {
        let p = blocks.partition_point(|b| {
            let b = lock(b);
            b.first() + b.len() <= i
        });
        let block = lock(&blocks[p]);
        let lane = i - block.first();
        (block, lane)
    }

    /// Env `i`'s game now.
    ///
    /// # Panics
    /// If there is no env `i`.
    pub fn game(&self, i: usize) -> Game {
        assert!(i < self.n, "env {i} of {} envs", self.n);
        let (block, lane) = Self::locate(&self.blocks, i);
        block.game(lane)
    }

    /// Writes env `i`'s first observation of an episode into the buffers.
    fn observe_first(&mut self, i: usize) {
        let game = self.game(i);
        self.out.features[i * 3..i * 3 + 3].copy_from_slice(&game.features().to_array());
        let len = self.stack * FRAME_LEN;
        if len > 0 {
            crate::sim::fill_stack(&game, &mut self.out.frames[i * len..(i + 1) * len]);
        }
    }

    /// Starts a new episode of env `i` now, its course reseeded with `seed` if given (else going
    /// on with its stream); its reward and end flags of the last step are cleared.
    pub fn reset(&mut self, i: usize, seed: Option<u64>) {
        let len = self.stack * FRAME_LEN;
        let (mut b, lane) = Self::locate(&self.blocks, i);
        if b.is_over(lane) && !b.resets_next(lane) {
            self.waiting -= 1;
        }
        b.reset(
            lane,
            seed,
            &mut self.out.features[i * 3..i * 3 + 3],
            &mut self.out.frames[i * len..(i + 1) * len],
        );
        drop(b);
        self.out.rewards[i] = 0.0;
        self.out.ends[i] = GOES_ON;
        self.out.scores[i] = 0;
        self.ended.retain(|e| e.env != i);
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
        (0..self.n).find(|&i| {
            let (b, lane) = Self::locate(&self.blocks, i);
            b.is_over(lane) && !b.resets_next(lane)
        })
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
        self.n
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
        assert_eq!(actions.len(), self.n, "one action per env");
        if let Some(i) = self.first_over() {
            panic!("VecEnv::step: env {i}'s episode is over; reset it first");
        }
        let (stack, autoreset, level) = (self.stack, self.autoreset, self.level);
        let frame_len = stack * FRAME_LEN;
        let o = &mut self.out;
        let (mut features, mut rewards, mut ends, mut scores) = (
            &mut o.features[..],
            &mut o.rewards[..],
            &mut o.ends[..],
            &mut o.scores[..],
        );
        let (mut frames, mut final_frames) = (&mut o.frames[..], &mut o.final_frames[..]);
        let mut rest = actions;
        // Block p's entries of every buffer, locked only by the thread that steps it.
        let parts: Vec<Mutex<(&[Action], Out)>> = self
            .blocks
            .iter_mut()
            .map(|b| {
                let len = b.get_mut().unwrap_or_else(|e| e.into_inner()).len();
                let (a, tail) = rest.split_at(len);
                rest = tail;
                Mutex::new((
                    a,
                    Out {
                        features: take(&mut features, 3 * len),
                        rewards: take(&mut rewards, len),
                        ends: take(&mut ends, len),
                        scores: take(&mut scores, len),
                        frames: take(&mut frames, frame_len * len),
                        final_frames: take(&mut final_frames, frame_len * len),
                    },
                ))
            })
            .collect();
        let blocks = &self.blocks;
        let part = |p: usize| {
            let mut block = lock(&blocks[p]);
            let mut part = parts[p].lock().unwrap_or_else(|e| e.into_inner());
            let (actions, out) = &mut *part;
            step_block(&mut block, actions, out, stack, autoreset, level);
        };
        match &self.pool {
            Some(pool) => pool.run(&part),
            None => part(0),
        }
        drop(parts);
        self.ended.clear();
        for b in &self.blocks {
            self.ended.extend_from_slice(&lock(b).ended);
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
            *c = e == TRUNCATED;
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
        self.out.ends[i] == TRUNCATED
    }

    /// The features that ended env `i`'s last episode (valid when it just ended).
    pub fn final_features(&self, i: usize) -> Features {
        let (block, lane) = Self::locate(&self.blocks, i);
        block.final_features(lane)
    }

    /// The game state that ended env `i`'s last episode (valid when it just ended).
    pub fn final_state(&self, i: usize) -> GameState {
        let (block, lane) = Self::locate(&self.blocks, i);
        block.final_state(lane)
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
}

/// A block's lock (a panic in another thread's step leaves the data as it was written).
fn lock(block: &Mutex<Block>) -> std::sync::MutexGuard<'_, Block> {
    block.lock().unwrap_or_else(|e| e.into_inner())
}

/// Steps `block` at `level`'s SIMD width.
fn step_block(
    block: &mut Block,
    actions: &[Action],
    out: &mut Out,
    stack: usize,
    autoreset: Autoreset,
    level: Level,
) {
    match level {
        // SAFETY: `VecEnv::with_options` checked that the CPU has the level.
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 | Level::Avx2 => unsafe {
            simd::avx2::step(block, actions, out, stack, autoreset)
        },
        #[cfg(target_arch = "aarch64")]
        Level::Neon => unsafe { simd::neon::step(block, actions, out, stack, autoreset) },
        _ => block.step::<f64>(actions, out, stack, autoreset),
    }
}
