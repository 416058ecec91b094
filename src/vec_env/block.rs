//! One thread's share of a [`super::VecEnv`]: its games as structure-of-arrays lanes, stepped
//! by [`crate::sim::physics`]'s frame over a vector of lanes ([`Lanes`]): four games per
//! instruction with AVX2, two with NEON, one on other CPUs.
//!
//! A step is a straight pass over the lanes (the frame, rewards, limits, the next pipe moving
//! on, the observation), which also lists the lanes where something rare happened: a pipe
//! recycled (its gap is drawn from the env's own course, in the env's order), an episode ended.
//! Those, and the episodes that start again, are then done one env at a time, in env order, as
//! [`crate::sim::Env`] does them, so a lane's game is the single env's to the bit
//! (`tests/sim_env.rs` checks it at every level).

use super::{Autoreset, DIED, EpisodeEnd, GOES_ON, TRUNCATED};
use crate::sim::lanes::Lanes;
use crate::sim::observe::features_of;
use crate::sim::physics::{Flight, Frame, Game, Physics, classic_frame, ple_frame};
use crate::sim::{
    Action, Course, EnvConfig, FRAME_LEN, Features, GameState, Rewards, fill_stack, push_frame,
};

/// Lanes are padded to a multiple of this (the widest vector's lanes).
pub(super) const PAD: usize = 4;

/// An env's lane: its hot state lives in the block's arrays, this is the rest.
#[derive(Clone, Debug)]
struct Cold {
    course: Course,
    final_features: Features,
    final_state: GameState,
    /// The episode is over (and not yet reset).
    over: bool,
    /// [`Autoreset::NextStep`]: the episode ended in the last step; the next step resets it.
    reset_next: bool,
}

/// What a rare lane did in the kernel pass.
#[derive(Clone, Copy, Debug)]
struct Event {
    lane: usize,
    recycled: bool,
    moved_on: bool,
}

/// The games of envs `first .. first + n`.
pub(super) struct Block {
    first: usize,
    n: usize,
    physics: Physics,
    rewards: Rewards,
    /// The config's limits as `f64` ("none": infinity).
    max_steps: f64,
    max_score: f64,
    // One value per lane (`n` rounded up to `PAD`): the game's moving parts ([`Flight`]), the
    // gap tops in the same pipe order, and the episode's counters. Flags are 0.0 or 1.0.
    y: Vec<f64>,
    vel: Vec<f64>,
    flapped: Vec<f64>,
    thrusting: Vec<f64>,
    x: [Vec<f64>; 3],
    gap: [Vec<f64>; 3],
    score: Vec<f64>,
    ticks: Vec<f64>,
    steps: Vec<f64>,
    ret: Vec<f64>,
    /// This step's actions (1.0: flap; padding lanes never flap).
    flaps: Vec<f64>,
    cold: Vec<Cold>,
    events: Vec<Event>,
    /// Lanes whose frame stack this step already set (a new episode's).
    drawn: Vec<usize>,
    /// Lanes that start a new episode in the next step ([`Autoreset::NextStep`]).
    pending: Vec<usize>,
    /// Episodes that ended in the last step, in env order.
    pub(super) ended: Vec<EpisodeEnd>,
}

/// The envs' entries of the shared output buffers (see `super::Outputs`).
pub(super) struct Out<'a> {
    pub features: &'a mut [f32],
    pub rewards: &'a mut [f32],
    pub ends: &'a mut [u8],
    pub scores: &'a mut [u32],
    pub frames: &'a mut [u8],
    pub final_frames: &'a mut [u8],
}

impl Block {
    /// Envs `first .. first + n` of `config`, env `i` seeded with `seed + i`.
    pub(super) fn new(config: &EnvConfig, first: usize, n: usize, seed: u64) -> Block {
        let lanes = n.div_ceil(PAD) * PAD;
        let mut block = Block {
            first,
            n,
            physics: config.physics,
            rewards: config.rewards,
            max_steps: config.max_steps.map_or(f64::INFINITY, |s| s as f64),
            max_score: config.max_score.map_or(f64::INFINITY, f64::from),
            y: vec![0.0; lanes],
            vel: vec![0.0; lanes],
            flapped: vec![0.0; lanes],
            thrusting: vec![0.0; lanes],
            x: std::array::from_fn(|_| vec![0.0; lanes]),
            gap: std::array::from_fn(|_| vec![0.0; lanes]),
            score: vec![0.0; lanes],
            ticks: vec![0.0; lanes],
            steps: vec![0.0; lanes],
            ret: vec![0.0; lanes],
            flaps: vec![0.0; lanes],
            cold: Vec::with_capacity(n),
            events: Vec::new(),
            drawn: Vec::new(),
            pending: Vec::new(),
            ended: Vec::new(),
        };
        for lane in 0..lanes {
            let seed = seed.wrapping_add((first + lane.min(n.max(1) - 1)) as u64);
            let mut course = Course::new(config.physics, &config.course, seed);
            let game = course.start_game();
            block.put(lane, &game);
            if lane < n {
                block.cold.push(Cold {
                    course,
                    final_features: Features::default(),
                    final_state: game.state(),
                    over: false,
                    reset_next: false,
                });
            }
        }
        block
    }

    /// Envs in the block.
    pub(super) fn len(&self) -> usize {
        self.n
    }

    /// The global index of the block's first env.
    pub(super) fn first(&self) -> usize {
        self.first
    }

    /// Writes `game` into `lane`'s arrays.
    fn put(&mut self, lane: usize, game: &Game) {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        (self.y[lane], self.vel[lane]) = (game.y, game.vel);
        (self.flapped[lane], self.thrusting[lane]) = (flag(game.flapped), flag(game.thrusting));
        for (k, p) in game.pipes_from_next().into_iter().enumerate() {
            (self.x[k][lane], self.gap[k][lane]) = (p.x, p.gap);
        }
        (self.score[lane], self.ticks[lane]) = (f64::from(game.score), f64::from(game.ticks));
    }

    /// The game of env `lane` (of this block).
    pub(super) fn game(&self, lane: usize) -> Game {
        let f = Flight {
            y: self.y[lane],
            vel: self.vel[lane],
            flapped: self.flapped[lane] != 0.0,
            thrusting: self.thrusting[lane] != 0.0,
            x: [0, 1, 2].map(|k| self.x[k][lane]),
        };
        let gaps = [0, 1, 2].map(|k| self.gap[k][lane]);
        Game::from_flight(
            self.physics,
            f,
            gaps,
            self.score[lane] as u32,
            self.ticks[lane] as u32,
        )
    }

    pub(super) fn is_over(&self, lane: usize) -> bool {
        self.cold[lane].over
    }

    pub(super) fn resets_next(&self, lane: usize) -> bool {
        self.cold[lane].reset_next
    }

    pub(super) fn final_features(&self, lane: usize) -> Features {
        self.cold[lane].final_features
    }

    pub(super) fn final_state(&self, lane: usize) -> GameState {
        self.cold[lane].final_state
    }

    /// Starts a new episode of env `lane`, its course reseeded with `seed` if given; writes its
    /// first observation into `features` (3 values) and `stack` (its frames); forgets the
    /// episode that ended in the last step.
    pub(super) fn reset(
        &mut self,
        lane: usize,
        seed: Option<u64>,
        features: &mut [f32],
        stack: &mut [u8],
    ) {
        self.start(lane, seed, features, stack);
        self.ended.retain(|e| e.env != self.first + lane);
    }

    /// [`Block::reset`] without touching `ended`.
    fn start(&mut self, lane: usize, seed: Option<u64>, features: &mut [f32], stack: &mut [u8]) {
        let cold = &mut self.cold[lane];
        cold.course.restart(seed);
        let game = cold.course.start_game();
        (cold.over, cold.reset_next) = (false, false);
        self.put(lane, &game);
        (self.steps[lane], self.ret[lane]) = (0.0, 0.0);
        features.copy_from_slice(&game.features().to_array());
        if !stack.is_empty() {
            fill_stack(&game, stack);
        }
    }

    /// Steps every env of the block with its action at SIMD width `L`; envs whose episode ended
    /// start the next one as `autoreset` says. `stack` is the frames per env (0: none).
    #[inline(always)]
    pub(super) fn step<L: Lanes>(
        &mut self,
        actions: &[Action],
        out: &mut Out,
        stack: usize,
        autoreset: Autoreset,
    ) {
        let mut pending = std::mem::take(&mut self.pending);
        pending.retain(|&lane| self.cold[lane].reset_next); // not reset by hand since
        self.kernel::<L>(actions, out);
        self.rare(out, stack, autoreset);
        let len = stack * FRAME_LEN;
        for &lane in &pending {
            let (f, s) = (
                &mut out.features[lane * 3..lane * 3 + 3],
                &mut out.frames[lane * len..(lane + 1) * len],
            );
            self.start(lane, None, f, s);
            (out.rewards[lane], out.ends[lane], out.scores[lane]) = (0.0, GOES_ON, 0);
            self.drawn.push(lane);
        }
        if stack > 0 {
            self.draw(out, stack);
        }
        self.drawn.clear();
    }

    /// The straight pass: every lane plays its frame.
    #[inline(always)]
    fn kernel<L: Lanes>(&mut self, actions: &[Action], out: &mut Out) {
        let c = L::splat;
        let w = L::LANES;
        let r = self.rewards;
        let (alive, pipe, death) = (
            c(f64::from(r.alive)),
            c(f64::from(r.pipe)),
            c(f64::from(r.death)),
        );
        let (max_steps, max_score) = (c(self.max_steps), c(self.max_score));
        let (one, zero, half) = (c(1.0), c(0.0), c(0.5));
        let flag = |m: L::Mask| L::pick(m, one, zero);
        let physics = self.physics;
        let n = self.n;
        self.events.clear();
        // Local slices, so that the compiler knows no store moves another array.
        let lanes = self.y.len();
        let (y, vel) = (&mut self.y[..lanes], &mut self.vel[..lanes]);
        let (flapped, thrusting) = (&mut self.flapped[..lanes], &mut self.thrusting[..lanes]);
        let [x0, x1, x2] = &mut self.x;
        let [g0, g1, g2] = &mut self.gap;
        let (xs, gs) = (
            [&mut x0[..lanes], &mut x1[..lanes], &mut x2[..lanes]],
            [&mut g0[..lanes], &mut g1[..lanes], &mut g2[..lanes]],
        );
        let (scores, ticks) = (&mut self.score[..lanes], &mut self.ticks[..lanes]);
        let (steps, ret) = (&mut self.steps[..lanes], &mut self.ret[..lanes]);
        let (features, rewards) = (&mut out.features[..3 * n], &mut out.rewards[..n]);
        let (ends, out_scores) = (&mut out.ends[..n], &mut out.scores[..n]);
        let events = &mut self.events;
        ends.fill(GOES_ON); // the rare lanes below set theirs
        let flaps = &mut self.flaps[..lanes];
        for (f, &a) in flaps.iter_mut().zip(actions) {
            *f = if a == Action::Flap { 1.0 } else { 0.0 };
        }
        let mut i = 0;
        while i < n {
            // i + w <= lanes: the arrays are padded to a multiple of every width.
            let live = w.min(n.saturating_sub(i));
            let mut f = Flight {
                y: L::load(&y[i..]),
                vel: L::load(&vel[i..]),
                flapped: L::load(&flapped[i..]).above(half),
                thrusting: L::load(&thrusting[i..]).above(half),
                x: [0, 1, 2].map(|k| L::load(&xs[k][i..])),
            };
            let gap = [0, 1, 2].map(|k| L::load(&gs[k][i..]));
            let flap = L::load(&flaps[i..]).above(half);
            let o: Frame<L::Mask> = match physics {
                Physics::Ple => ple_frame(&mut f, gap[0], flap),
                Physics::Classic => classic_frame(&mut f, gap[0], flap),
            };
            let score = L::load(&scores[i..]) + flag(o.passed);
            let step = L::load(&steps[i..]) + one;
            let reward = L::pick(o.died, death, L::pick(o.passed, pipe, alive));
            let cut = (step.at_least(max_steps) | score.at_least(max_score)) & !o.died;
            // The next pipe moved on: the pipes turn one place (next, after, before).
            let m = o.moved_on;
            let turn = |v: [L; 3]| {
                [
                    L::pick(m, v[1], v[0]),
                    L::pick(m, v[2], v[1]),
                    L::pick(m, v[0], v[2]),
                ]
            };
            let (x, gap) = (turn(f.x), turn(gap));
            f.y.store(&mut y[i..]);
            f.vel.store(&mut vel[i..]);
            flag(f.flapped).store(&mut flapped[i..]);
            flag(f.thrusting).store(&mut thrusting[i..]);
            for k in 0..3 {
                x[k].store(&mut xs[k][i..]);
                gap[k].store(&mut gs[k][i..]);
            }
            score.store(&mut scores[i..]);
            step.store(&mut steps[i..]);
            (L::load(&ticks[i..]) + one).store(&mut ticks[i..]);
            (L::load(&ret[i..]) + reward).store(&mut ret[i..]);
            // The observation (`Game::features`), the reward and the score.
            let obs = features_of(physics, x[0], gap[0], f.y, f.vel);
            if live == w {
                L::store_rows_f32(obs[0], obs[1], obs[2], &mut features[3 * i..]);
                reward.store_f32(&mut rewards[i..]);
                score.store_u32(&mut out_scores[i..]);
            } else {
                // The last lanes of the block (the arrays above are not padded).
                let (mut rows, mut r, mut sc) = ([0.0; 3 * PAD], [0.0; PAD], [0; PAD]);
                L::store_rows_f32(obs[0], obs[1], obs[2], &mut rows);
                reward.store_f32(&mut r);
                score.store_u32(&mut sc);
                features[3 * i..3 * (i + live)].copy_from_slice(&rows[..3 * live]);
                rewards[i..i + live].copy_from_slice(&r[..live]);
                out_scores[i..i + live].copy_from_slice(&sc[..live]);
            }
            let (died, cut) = (L::bits(o.died), L::bits(cut));
            let rare = (died | cut | L::bits(o.recycled)) & ((1 << live) - 1);
            if rare != 0 {
                let (recycled, moved_on) = (L::bits(o.recycled), L::bits(m));
                for j in (0..live).filter(|j| rare >> j & 1 != 0) {
                    let bit = |b: u32| b >> j & 1 != 0;
                    if bit(died) {
                        ends[i + j] = DIED;
                    } else if bit(cut) {
                        ends[i + j] = TRUNCATED;
                    }
                    events.push(Event {
                        lane: i + j,
                        recycled: bit(recycled),
                        moved_on: bit(moved_on),
                    });
                }
            }
            i += w;
        }
    }

    /// The rare lanes, in env order: recycled pipes get their gap, ended episodes are recorded
    /// and (same-step autoreset) start again.
    fn rare(&mut self, out: &mut Out, stack: usize, autoreset: Autoreset) {
        self.ended.clear();
        let len = stack * FRAME_LEN;
        for e in std::mem::take(&mut self.events) {
            let lane = e.lane;
            if self.cold[lane].reset_next {
                continue; // its step is void: it starts again below
            }
            if e.recycled {
                // The recycled pipe is "before next", or "after next" if the next moved on.
                let k = if e.moved_on { 1 } else { 2 };
                self.gap[k][lane] = f64::from(self.cold[lane].course.next_gap());
                if self.cold[lane].course.exhausted() && out.ends[lane] == GOES_ON {
                    out.ends[lane] = TRUNCATED;
                }
            }
            if out.ends[lane] == GOES_ON {
                continue;
            }
            let game = self.game(lane);
            let (score, steps, ret) = (game.score, self.steps[lane] as u64, self.ret[lane]);
            let cold = &mut self.cold[lane];
            cold.final_features = game.features();
            cold.final_state = game.state();
            cold.over = true;
            self.ret[lane] = 0.0;
            self.ended.push(EpisodeEnd {
                env: self.first + lane,
                score,
                steps,
                ret,
                terminated: out.ends[lane] == DIED,
            });
            match autoreset {
                Autoreset::SameStep => {
                    let (stack_px, final_px) = (
                        &mut out.frames[lane * len..(lane + 1) * len],
                        &mut out.final_frames[lane * len..(lane + 1) * len],
                    );
                    if len > 0 {
                        push_frame(&game, stack_px);
                        final_px.copy_from_slice(stack_px);
                    }
                    let features = &mut out.features[lane * 3..lane * 3 + 3];
                    self.start(lane, None, features, stack_px);
                    out.scores[lane] = 0;
                    self.drawn.push(lane);
                }
                Autoreset::NextStep => {
                    self.cold[lane].reset_next = true;
                    self.pending.push(lane);
                }
                Autoreset::Disabled => {}
            }
        }
    }

    /// Draws each env's newest frame into its stack (those set this step excepted).
    fn draw(&mut self, out: &mut Out, stack: usize) {
        let len = stack * FRAME_LEN;
        self.drawn.sort_unstable();
        let mut skip = self.drawn.iter().peekable();
        for lane in 0..self.n {
            if skip.peek() == Some(&&lane) {
                skip.next();
                continue;
            }
            push_frame(
                &self.game(lane),
                &mut out.frames[lane * len..(lane + 1) * len],
            );
        }
    }
}
