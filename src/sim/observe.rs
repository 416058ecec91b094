//! Observations of a game as numbers: PLE's `getGameState` and the paper's three features.

use serde::{Deserialize, Serialize};

use super::lanes::Lanes;
use super::physics::{Game, PIPE_GAP, PIPE_WIDTH, Physics};

/// PLE's `getGameState()` dict (physics.md section 5), computed for either preset. Distances are
/// from the bird to the pipe's right edge (PLE: from the bird's centre x, 57; classic: from the
/// bird's left edge, also 57); "next" is the nearest pipe that can still hit the bird.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GameState {
    /// Bird y in the preset's convention (PLE: centre; classic: top edge).
    pub player_y: f64,
    /// Vertical velocity, px per frame, down positive.
    pub player_vel: f64,
    /// Horizontal distance from the bird to the next pipe's right edge, px.
    pub next_pipe_dist_to_player: f64,
    /// The next gap's top, px.
    pub next_pipe_top_y: f64,
    /// The next gap's bottom, px.
    pub next_pipe_bottom_y: f64,
    /// Horizontal distance from the bird to the pipe after it, px.
    pub next_next_pipe_dist_to_player: f64,
    /// The gap after it: its top, px.
    pub next_next_pipe_top_y: f64,
    /// The gap after it: its bottom, px.
    pub next_next_pipe_bottom_y: f64,
}

/// The paper's state (section 5.1): `x_diff` = PLE's `next_pipe_dist_to_player`, `y_diff` =
/// `next_pipe_bottom_y - player_y`, `y_vel` = `player_vel`. Raw pixels, not normalised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Features {
    /// Horizontal distance from the bird to the next pipe's right edge, px.
    pub x_diff: f32,
    /// The next gap's bottom minus the bird's y, px (positive: the bird is above it).
    pub y_diff: f32,
    /// The bird's vertical velocity, px per frame (down is positive).
    pub y_vel: f32,
}

impl Features {
    /// The three values in the order the paper lists them.
    pub fn to_array(self) -> [f32; 3] {
        [self.x_diff, self.y_diff, self.y_vel]
    }
}

/// Distance from the bird to a pipe's right edge (PLE: `x + 26 - 57`; classic: `x + 52 - 57`),
/// over any [`Lanes`]. A pipe is ahead while this is positive.
#[inline(always)]
fn pipe_dist<L: Lanes>(physics: Physics, x: L) -> L {
    let half_or_whole = match physics {
        Physics::Ple => PIPE_WIDTH / 2.0,
        Physics::Classic => PIPE_WIDTH,
    };
    x + L::splat(half_or_whole) - L::splat(57.0)
}

/// The paper's three features (x_diff, y_diff, y_vel) of a bird at `y` with velocity `vel`
/// before the pipe at `x` with gap top `gap`, over any [`Lanes`]: one game's (`Game::features`)
/// or a batch's (`vec_env`).
#[inline(always)]
pub(crate) fn features_of<L: Lanes>(physics: Physics, x: L, gap: L, y: L, vel: L) -> [L; 3] {
    [pipe_dist(physics, x), gap + L::splat(PIPE_GAP) - y, vel]
}

impl Game {
    #[inline]
    fn pipe_dist(&self, x: f64) -> f64 {
        pipe_dist(self.physics, x)
    }

    /// PLE's `getGameState()`.
    pub fn state(&self) -> GameState {
        let (p, q) = self.next_pipes();
        GameState {
            player_y: self.y,
            player_vel: self.vel,
            next_pipe_dist_to_player: self.pipe_dist(p.x),
            next_pipe_top_y: p.gap,
            next_pipe_bottom_y: p.gap + PIPE_GAP,
            next_next_pipe_dist_to_player: self.pipe_dist(q.x),
            next_next_pipe_top_y: q.gap,
            next_next_pipe_bottom_y: q.gap + PIPE_GAP,
        }
    }

    /// The paper's three features.
    #[inline]
    pub fn features(&self) -> Features {
        self.features_as(self.physics)
    }

    /// The features of this game, whose physics is `physics` (a constant where the caller has
    /// dispatched on it already).
    #[inline(always)]
    pub(crate) fn features_as(&self, physics: Physics) -> Features {
        let (p, _) = self.next_pipes();
        let [x_diff, y_diff, y_vel] = features_of(physics, p.x, p.gap, self.y, self.vel);
        Features {
            x_diff: x_diff as f32,
            y_diff: y_diff as f32,
            y_vel: y_vel as f32,
        }
    }
}
