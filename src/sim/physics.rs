//! The game's mechanics: one frame of bird and pipes, for each physics preset.
//!
//! Every constant and the order of operations follow `physics.md` (the shared spec of the
//! projects' Python sources). State is kept in `f64` and updated with the same arithmetic as the
//! Python code (`x -= 4.0`, `y += vel`), so a trace matches PLE or flappy-bird-gymnasium to the
//! last bit, and is the same on every IEEE-754 machine (only additions, subtractions and
//! comparisons are used: no fused or transcendental operations).

use serde::{Deserialize, Serialize};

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

impl Physics {
    /// The preset's name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            Physics::Ple => "ple",
            Physics::Classic => "classic",
        }
    }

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

/// One pipe pair: its x (PLE: centre; classic: left edge) and the y of its gap's top edge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pipe {
    pub x: f64,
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

    /// After the pipes moved: the next pipe moves on once it is behind the bird.
    #[inline]
    fn advance_next(&mut self, behind_x: f64) {
        if self.pipes[self.next].x <= behind_x {
            self.next = AFTER[self.next];
        }
    }

    /// Plays one frame. `next_gap` is called once for every pipe that is recycled.
    #[inline]
    pub fn advance(&mut self, flap: bool, next_gap: impl FnMut() -> u32) -> FrameOutcome {
        self.ticks += 1;
        match self.physics {
            Physics::Ple => self.advance_ple(flap, next_gap),
            Physics::Classic => self.advance_classic(flap, next_gap),
        }
    }

    /// PLE's `FlappyBird.step` (physics.md 3.1). Collisions are tested on the positions from the
    /// previous frame, then the bird and the pipes move.
    #[inline]
    fn advance_ple(&mut self, flap: bool, mut next_gap: impl FnMut() -> u32) -> FrameOutcome {
        let y = self.y;
        if flap && y > FLAP_CEILING {
            self.vel = 0.0;
            self.flapped = true;
        }
        // PLE loops over the pipes testing `is_in_pipe` (p.x - 46 <= 57 < p.x + 26) with the
        // outer pipe and the gap with every pipe whose rect overlaps the bird's (the rect is
        // centred at round(x), pygame 2.6 rounding half away from zero, so it overlaps the
        // bird's 40..74 iff 14.5 <= x < 99.5). With pipes 144+ px apart only the next pipe can
        // pass both tests, so a pipe death is: next pipe centre in (31, 99.5) and the bird
        // outside (gap, gap + 76]. PLE's extra condition that the rects overlap vertically
        // (-12 < y < 524) only fails where the ceiling or the ground kills anyway.
        let p = self.pipes[self.next];
        let in_zone = p.x - 26.0 - 20.0 <= BIRD_X && BIRD_X < p.x + 26.0 && p.x < 99.5;
        let gap_miss = y <= p.gap || y + BIRD_HEIGHT > p.gap + PIPE_GAP;
        let passed = (p.x - 26.0 <= BIRD_X && BIRD_X < p.x - 26.0 + 4.0) as u32;
        let prev = BEFORE[self.next];
        if self.pipes[prev].x < -PIPE_WIDTH {
            self.pipes[prev] = Pipe {
                x: PIPE_RESPAWN_X,
                gap: next_gap() as f64,
            };
        }
        let died = (in_zone && gap_miss) || y >= BASE_Y - BIRD_HEIGHT || y <= 0.0;

        // BirdPlayer.update: gravity unless the thrust was applied last frame, then the thrust
        // in exactly one frame (dt is exactly 1/30 s).
        if self.vel < MAX_DROP_SPEED && !self.thrusting {
            self.vel += 1.0;
        }
        if self.flapped && !self.thrusting {
            self.thrusting = true;
            self.vel -= FLAP_POWER;
        } else {
            self.thrusting = false;
            self.flapped = false;
        }
        self.y += self.vel;
        for p in &mut self.pipes {
            p.x -= PIPE_SPEED;
        }
        self.advance_next(PLE_BEHIND_X);
        self.score += passed;
        FrameOutcome { passed, died }
    }

    /// flappy-bird-gymnasium 0.4's `step` (physics.md 3.2): score on the old positions, move,
    /// then test the crash on the new positions.
    #[inline]
    fn advance_classic(&mut self, flap: bool, mut next_gap: impl FnMut() -> u32) -> FrameOutcome {
        if flap && self.y > FLAP_CEILING {
            self.vel = -FLAP_POWER;
            self.flapped = true;
        }
        // Only the next pipe can score or hit the bird, and only the one before it can be
        // recycled (see `next`).
        let bird_mid = BIRD_X + BIRD_WIDTH / 2.0;
        let mid = self.pipes[self.next].x + PIPE_WIDTH / 2.0;
        let passed = (mid <= bird_mid && bird_mid < mid + 4.0) as u32;
        if self.vel < MAX_DROP_SPEED && !self.flapped {
            self.vel += 1.0;
        }
        self.flapped = false;
        self.y += self.vel.min(BASE_Y - self.y - BIRD_HEIGHT);
        for p in &mut self.pipes {
            p.x -= PIPE_SPEED;
        }
        let prev = BEFORE[self.next];
        if self.pipes[prev].x < -PIPE_WIDTH {
            self.pipes[prev] = Pipe {
                x: PIPE_RESPAWN_X,
                gap: next_gap() as f64,
            };
        }
        // pygame rects truncate their float arguments toward zero.
        let top = self.y as i32;
        let p = self.pipes[self.next];
        let (left, gap) = (p.x as i32, p.gap as i32);
        let overlaps_x = 57 < left + 52 && 57 + 34 > left;
        let hits_upper = top < gap && top + 24 > gap - 320;
        let hits_lower = top < gap + 100 + 320 && top + 24 > gap + 100;
        let died = self.y + BIRD_HEIGHT >= BASE_Y - 1.0 || overlaps_x && (hits_upper || hits_lower);
        self.advance_next(CLASSIC_BEHIND_X);
        self.score += passed;
        FrameOutcome { passed, died }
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
