//! The game's mechanics: one frame of bird and pipes, for each physics preset.
//!
//! Every constant and the order of operations follow `physics.md` (the shared spec of the
//! projects' Python sources). State is kept in `f64` and updated with the same arithmetic as the
//! Python code (`x -= 4.0`, `y += vel`), so a trace matches PLE or flappy-bird-gymnasium to the
//! last bit, and is the same on every IEEE-754 machine (only additions, subtractions and
//! comparisons are used: no fused or transcendental operations).

use serde::{Deserialize, Serialize};

use super::lanes::Lanes;
use super::observe::Features;

/// Screen width of every variant, px.
pub const SCREEN_WIDTH: u32 = 288;
/// Screen height of every variant, px.
pub const SCREEN_HEIGHT: u32 = 512;
/// Ground line `BASEY` = 0.79 * 512 (a float in every variant).
pub const BASE_Y: f64 = 0.79 * 512.0;
/// Row where the ground sprite is drawn (the blit truncates 404.48).
pub const BASE_ROW: u32 = 404;
/// Bird sprite width, px.
pub const BIRD_WIDTH: f64 = 34.0;
/// Bird sprite height, px.
pub const BIRD_HEIGHT: f64 = 24.0;
/// Bird x: PLE's centre, or the classic family's left edge (both 57 = int(0.2 * 288)).
pub const BIRD_X: f64 = 57.0;
/// Pipe width, px.
pub const PIPE_WIDTH: f64 = 52.0;
/// Pipe image height, px.
pub const PIPE_HEIGHT: f64 = 320.0;
/// Vertical gap between the upper and the lower pipe, px.
pub const PIPE_GAP: f64 = 100.0;
/// Pipe speed, px per frame.
pub const PIPE_SPEED: f64 = 4.0;
/// Where a recycled pipe reappears: 288 + 52 + 0.2 * 288 (PLE: centre; classic: left edge).
pub const PIPE_RESPAWN_X: f64 = 340.0 + 57.6;
/// Flaps are ignored unless the bird is below this y (`-2 * bird height`).
pub const FLAP_CEILING: f64 = -2.0 * BIRD_HEIGHT;
/// Gravity is added only while the velocity is below this (terminal fall speed).
pub const MAX_DROP_SPEED: f64 = 10.0;
/// PLE's flap power (the classic family sets the velocity to minus this).
pub const FLAP_POWER: f64 = 9.0;

/// Which game the simulator reproduces.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Physics {
    /// PyGame-Learning-Environment's FlappyBird (what the paper trained on through gym-ple).
    Ple,
    /// flappy-bird-gymnasium 0.4 (FlapPyBird's classic mechanics).
    Classic,
}

impl crate::named::Named for Physics {}

impl Physics {
    /// Number of distinct gap tops and the function from an index to a gap top.
    /// PLE: `random_integers(25, 192)`; classic: `{100, 110, ..., 170}`.
    pub(crate) fn gap_choices(self) -> u32 {
        match self {
            Physics::Ple => 168,
            Physics::Classic => 8,
        }
    }

    pub(crate) fn gap_from_index(self, i: u32) -> u32 {
        match self {
            Physics::Ple => 25 + i,
            Physics::Classic => 100 + 10 * i,
        }
    }

    /// The smallest and largest gap top this preset's own generator produces.
    pub fn gap_range(self) -> (u32, u32) {
        (
            self.gap_from_index(0),
            self.gap_from_index(self.gap_choices() - 1),
        )
    }

    /// Initial pipe x positions (PLE: centres 340, 484, 628; classic: left edges 288, 432, 576).
    fn initial_pipe_x(self) -> [f64; 3] {
        match self {
            Physics::Ple => [340.0, 340.0 + 144.0, 340.0 + 288.0],
            Physics::Classic => [288.0, 432.0, 576.0],
        }
    }

    /// Left edge of a pipe in screen pixels as drawn (PLE's rect is centred and pygame 2.6 rounds
    /// the centre; the classic family blits at the truncated left edge).
    pub fn pipe_left_px(self, x: f64) -> i32 {
        match self {
            Physics::Ple => round_half_away(x) - 26,
            Physics::Classic => x as i32,
        }
    }

    /// The bird sprite's top-left corner y as drawn. PLE blits the sprite with its top-left at the
    /// rect's centre, so the picture sits 17 px right of and 12 px below the collision rect.
    pub fn bird_top_px(self, y: f64) -> i32 {
        match self {
            Physics::Ple => round_half_away(y),
            Physics::Classic => y as i32,
        }
    }
}

/// Round half away from zero, as SDL/pygame do when a float centre is set.
fn round_half_away(v: f64) -> i32 {
    v.round() as i32
}

/// A pipe whose x (PLE: centre) is at or left of this has passed the bird (its right edge is at
/// or behind the bird's centre, 57).
const PLE_BEHIND_X: f64 = BIRD_X - PIPE_WIDTH / 2.0;
/// The same for the classic family, whose x is the left edge.
const CLASSIC_BEHIND_X: f64 = BIRD_X - PIPE_WIDTH;

/// The pipe after / before pipe `i` in the cycle 0 -> 1 -> 2 -> 0 (tables, not `% 3`: this is
/// the hottest code of the project).
const AFTER: [usize; 3] = [1, 2, 0];
const BEFORE: [usize; 3] = [2, 0, 1];

/// The moving parts of one game, or (over a vector type) of several: the bird and the pipes'
/// x, in the order next, after next, before next (the only pipe that can be recycled). The gaps
/// stay with the caller: a frame reads only the next pipe's.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Flight<L: Lanes> {
    pub y: L,
    pub vel: L,
    pub flapped: L::Mask,
    pub thrusting: L::Mask,
    pub x: [L; 3],
}

/// What a frame did to a [`Flight`], per lane.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame<M> {
    /// The next pipe was passed (score one).
    pub passed: M,
    pub died: M,
    /// The pipe before the next one was recycled to the right edge: its gap is the caller's to
    /// draw.
    pub recycled: M,
    /// The next pipe is now behind the bird: the one after it is the next (the caller rotates).
    pub moved_on: M,
}

/// PLE's `FlappyBird.step` (physics.md 3.1): collisions are tested on the positions from the
/// previous frame, then the bird and the pipes move. `gap` is the next pipe's gap top.
#[inline(always)]
pub(crate) fn ple_frame<L: Lanes>(f: &mut Flight<L>, gap: L, flap: L::Mask) -> Frame<L::Mask> {
    let c = L::splat;
    let y = f.y;
    let flap = flap & y.above(c(FLAP_CEILING));
    f.vel = L::pick(flap, c(0.0), f.vel);
    f.flapped = f.flapped | flap;
    // PLE loops over the pipes testing `is_in_pipe` (p.x - 46 <= 57 < p.x + 26) with the outer
    // pipe and the gap with every pipe whose rect overlaps the bird's (the rect is centred at
    // round(x), pygame 2.6 rounding half away from zero, so it overlaps the bird's 40..74 iff
    // 14.5 <= x < 99.5). With pipes 144+ px apart only the next pipe can pass both tests, so a
    // pipe death is: next pipe centre in (31, 99.5) and the bird outside (gap, gap + 76]. PLE's
    // extra condition that the rects overlap vertically (-12 < y < 524) only fails where the
    // ceiling or the ground kills anyway.
    let p = f.x[0];
    let in_zone = (p - c(26.0) - c(20.0)).at_most(c(BIRD_X))
        & c(BIRD_X).below(p + c(26.0))
        & p.below(c(99.5));
    let gap_miss = y.at_most(gap) | (y + c(BIRD_HEIGHT)).above(gap + c(PIPE_GAP));
    let passed = (p - c(26.0)).at_most(c(BIRD_X)) & c(BIRD_X).below(p - c(26.0) + c(4.0));
    let recycled = f.x[2].below(c(-PIPE_WIDTH));
    f.x[2] = L::pick(recycled, c(PIPE_RESPAWN_X), f.x[2]);
    let died = (in_zone & gap_miss) | y.at_least(c(BASE_Y - BIRD_HEIGHT)) | y.at_most(c(0.0));

    // BirdPlayer.update: gravity unless the thrust was applied last frame, then the thrust in
    // exactly one frame (dt is exactly 1/30 s).
    let fall = f.vel.below(c(MAX_DROP_SPEED)) & !f.thrusting;
    f.vel = L::pick(fall, f.vel + c(1.0), f.vel);
    let thrust = f.flapped & !f.thrusting;
    f.vel = L::pick(thrust, f.vel - c(FLAP_POWER), f.vel);
    (f.thrusting, f.flapped) = (thrust, thrust);
    f.y = f.y + f.vel;
    f.x = f.x.map(|x| x - c(PIPE_SPEED));
    Frame {
        passed,
        died,
        recycled,
        moved_on: f.x[0].at_most(c(PLE_BEHIND_X)),
    }
}

/// flappy-bird-gymnasium 0.4's `step` (physics.md 3.2): score on the old positions, move, then
/// test the crash on the new positions. `gap` is the next pipe's gap top.
#[inline(always)]
pub(crate) fn classic_frame<L: Lanes>(f: &mut Flight<L>, gap: L, flap: L::Mask) -> Frame<L::Mask> {
    let c = L::splat;
    let flap = flap & f.y.above(c(FLAP_CEILING));
    f.vel = L::pick(flap, c(-FLAP_POWER), f.vel);
    f.flapped = f.flapped | flap;
    let bird_mid = c(BIRD_X + BIRD_WIDTH / 2.0);
    let mid = f.x[0] + c(PIPE_WIDTH / 2.0);
    let passed = mid.at_most(bird_mid) & bird_mid.below(mid + c(4.0));
    let fall = f.vel.below(c(MAX_DROP_SPEED)) & !f.flapped;
    f.vel = L::pick(fall, f.vel + c(1.0), f.vel);
    f.flapped = L::none();
    f.y = f.y + f.vel.min(c(BASE_Y) - f.y - c(BIRD_HEIGHT));
    f.x = f.x.map(|x| x - c(PIPE_SPEED));
    let recycled = f.x[2].below(c(-PIPE_WIDTH));
    f.x[2] = L::pick(recycled, c(PIPE_RESPAWN_X), f.x[2]);
    // pygame rects truncate their float arguments toward zero (integer sums below are exact in
    // f64).
    let (top, left, gap) = (f.y.trunc(), f.x[0].trunc(), gap.trunc());
    let overlaps_x = c(57.0).below(left + c(52.0)) & (c(57.0) + c(34.0)).above(left);
    let hits_upper = top.below(gap) & (top + c(24.0)).above(gap - c(320.0));
    let hits_lower = top.below(gap + c(100.0) + c(320.0)) & (top + c(24.0)).above(gap + c(100.0));
    let died =
        (f.y + c(BIRD_HEIGHT)).at_least(c(BASE_Y - 1.0)) | overlaps_x & (hits_upper | hits_lower);
    Frame {
        passed,
        died,
        recycled,
        moved_on: f.x[0].at_most(c(CLASSIC_BEHIND_X)),
    }
}

/// One pipe pair: its x (PLE: centre; classic: left edge) and the y of its gap's top edge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pipe {
    /// Its x, px (PLE: its centre; classic: its left edge).
    pub x: f64,
    /// Its gap's top, px.
    pub gap: f64,
}

/// What one frame did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct FrameOutcome {
    /// Pipes passed in this frame (0 or 1 in practice).
    pub passed: u32,
    /// The bird died in this frame.
    pub died: bool,
}

/// The whole state of one game.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Game {
    /// Which game's physics.
    pub physics: Physics,
    /// Bird y in the preset's own convention (PLE: centre; classic: top edge), px, down positive.
    pub y: f64,
    /// Bird vertical velocity, px per frame, down positive.
    pub vel: f64,
    /// A flap is pending or being applied (PLE's `flapped`; the classic family's flag).
    pub flapped: bool,
    /// PLE only: the thrust was applied in the previous update (`thrust_time != 0`).
    pub thrusting: bool,
    /// The three pipes, in the order the game recycles them (set them with
    /// [`Game::set_pipes`], which keeps `next` right).
    pub pipes: [Pipe; 3],
    /// Index of the next pipe: the nearest one still ahead of the bird (PLE: centre x > 31;
    /// classic: left edge > 5). Pipes are recycled in cyclic order and are 144+ px apart, so
    /// this is the only pipe that can kill the bird or score, the one before it
    /// (`(next + 2) % 3`) the only one that can be recycled, and the one after it the pipe after
    /// next. Keeping it saves scanning all three pipes for each test.
    next: usize,
    /// Pipes passed.
    pub score: u32,
    /// Frames played in this episode.
    pub ticks: u32,
}

impl Game {
    /// A new game with the three initial gap tops. PLE starts at y 256 with the automatic flap
    /// armed and velocity 0 (PLE itself carries the last episode's velocity over: a bug we do
    /// not copy); classic starts at y 244 with velocity -9.
    pub fn new(physics: Physics, gaps: [u32; 3]) -> Game {
        let xs = physics.initial_pipe_x();
        let pipes = [0, 1, 2].map(|i| Pipe {
            x: xs[i],
            gap: gaps[i] as f64,
        });
        let (y, vel, flapped) = match physics {
            Physics::Ple => (256.0, 0.0, true),
            Physics::Classic => (244.0, -FLAP_POWER, false),
        };
        let mut game = Game {
            physics,
            y,
            vel,
            flapped,
            thrusting: false,
            pipes,
            next: 0,
            score: 0,
            ticks: 0,
        };
        game.sync_next();
        game
    }

    /// Pipes behind this x (PLE: centre; classic: left edge) have passed the bird.
    #[inline]
    fn behind_x(&self) -> f64 {
        match self.physics {
            Physics::Ple => PLE_BEHIND_X,
            Physics::Classic => CLASSIC_BEHIND_X,
        }
    }

    /// Replaces the pipes (tests and tools that build a position by hand).
    pub fn set_pipes(&mut self, pipes: [Pipe; 3]) {
        self.pipes = pipes;
        self.sync_next();
    }

    fn sync_next(&mut self) {
        let behind = self.behind_x();
        self.next = (0..3)
            .filter(|&i| self.pipes[i].x > behind)
            .min_by(|&a, &b| self.pipes[a].x.total_cmp(&self.pipes[b].x))
            .unwrap_or(0);
    }

    /// The next pipe and the one after it (see `next`).
    #[inline]
    pub fn next_pipes(&self) -> (Pipe, Pipe) {
        (self.pipes[self.next], self.pipes[AFTER[self.next]])
    }

    /// Plays one frame. `next_gap` is called once for every pipe that is recycled.
    #[inline(always)]
    pub fn advance(&mut self, flap: bool, next_gap: impl FnMut() -> u32) -> FrameOutcome {
        self.advance_observed(flap, next_gap).0
    }

    /// [`Game::advance`] and the features it leaves, on one dispatch on the physics (the
    /// single env's step: the features' offsets are then constants).
    #[inline(always)]
    pub(crate) fn advance_observed(
        &mut self,
        flap: bool,
        next_gap: impl FnMut() -> u32,
    ) -> (FrameOutcome, Features) {
        self.ticks += 1;
        match self.physics {
            Physics::Ple => {
                let out = self.advance_ple(flap, next_gap);
                (out, self.features_as(Physics::Ple))
            }
            Physics::Classic => {
                let out = self.advance_classic(flap, next_gap);
                (out, self.features_as(Physics::Classic))
            }
        }
    }

    /// The moving parts of this game as one lane of [`Flight`] (pipes from the next one on).
    #[inline(always)]
    pub(crate) fn flight(&self) -> Flight<f64> {
        let n = self.next;
        Flight {
            y: self.y,
            vel: self.vel,
            flapped: self.flapped,
            thrusting: self.thrusting,
            x: [n, AFTER[n], BEFORE[n]].map(|i| self.pipes[i].x),
        }
    }

    /// The pipes from the next one on: next, after next, before next (the same game whatever
    /// index the next pipe has in [`Game::pipes`]).
    pub fn pipes_from_next(&self) -> [Pipe; 3] {
        let n = self.next;
        [n, AFTER[n], BEFORE[n]].map(|i| self.pipes[i])
    }

    /// The game of one lane of a batch: `f` and `gaps` in [`Flight`]'s order (that of
    /// [`Game::pipes_from_next`]).
    pub(crate) fn from_flight(
        physics: Physics,
        f: Flight<f64>,
        gaps: [f64; 3],
        score: u32,
        ticks: u32,
    ) -> Game {
        Game {
            physics,
            y: f.y,
            vel: f.vel,
            flapped: f.flapped,
            thrusting: f.thrusting,
            pipes: [0, 1, 2].map(|i| Pipe {
                x: f.x[i],
                gap: gaps[i],
            }),
            next: 0,
            score,
            ticks,
        }
    }

    /// Takes back a frame played on [`Game::flight`]: the new positions, the recycled pipe's gap
    /// drawn from `next_gap`, the next pipe moved on.
    #[inline(always)]
    fn land(
        &mut self,
        f: Flight<f64>,
        out: Frame<bool>,
        next_gap: impl FnOnce() -> u32,
    ) -> FrameOutcome {
        let n = self.next;
        (self.y, self.vel, self.flapped, self.thrusting) = (f.y, f.vel, f.flapped, f.thrusting);
        for (i, x) in [n, AFTER[n], BEFORE[n]].into_iter().zip(f.x) {
            self.pipes[i].x = x;
        }
        if out.recycled {
            self.pipes[BEFORE[n]].gap = f64::from(next_gap());
        }
        if out.moved_on {
            self.next = AFTER[n];
        }
        let passed = u32::from(out.passed);
        self.score += passed;
        FrameOutcome {
            passed,
            died: out.died,
        }
    }

    #[inline(always)]
    fn advance_ple(&mut self, flap: bool, next_gap: impl FnMut() -> u32) -> FrameOutcome {
        let mut f = self.flight();
        let out = ple_frame(&mut f, self.pipes[self.next].gap, flap);
        self.land(f, out, next_gap)
    }

    #[inline(always)]
    fn advance_classic(&mut self, flap: bool, next_gap: impl FnMut() -> u32) -> FrameOutcome {
        let mut f = self.flight();
        let out = classic_frame(&mut f, self.pipes[self.next].gap, flap);
        self.land(f, out, next_gap)
    }

    /// Index of the bird sprite frame shown now (0 upflap, 1 midflap, 2 downflap).
    /// PLE steps 0 -> 1 -> 2 every 15 ticks; the classic family cycles 0, 1, 2, 1 every 3.
    pub fn bird_frame(&self) -> usize {
        match self.physics {
            Physics::Ple => (((self.ticks + 1) / 15) % 3) as usize,
            Physics::Classic => [0, 1, 2, 1][((self.ticks / 3) % 4) as usize],
        }
    }

    /// The ground's scroll offset in px (cosmetic): PLE 0, -4, ..., -48; classic 0, -4, ..., -44.
    pub fn base_offset(&self) -> i32 {
        match self.physics {
            Physics::Ple => -4 * (self.ticks % 13) as i32,
            Physics::Classic => -4 * (self.ticks % 12) as i32,
        }
    }

    /// The bird's centre y (both presets), px.
    pub fn bird_centre_y(&self) -> f64 {
        match self.physics {
            Physics::Ple => self.y,
            Physics::Classic => self.y + BIRD_HEIGHT / 2.0,
        }
    }

    /// A pipe's left edge, px (float, before any pixel rounding).
    pub fn pipe_left(&self, p: &Pipe) -> f64 {
        match self.physics {
            Physics::Ple => p.x - PIPE_WIDTH / 2.0,
            Physics::Classic => p.x,
        }
    }
}
