//! Observations of a game as numbers: PLE's `getGameState` and the paper's three features.

use serde::{Deserialize, Serialize};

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
    pub next_pipe_dist_to_player: f64,
    pub next_pipe_top_y: f64,
    pub next_pipe_bottom_y: f64,
    pub next_next_pipe_dist_to_player: f64,
    pub next_next_pipe_top_y: f64,
    pub next_next_pipe_bottom_y: f64,
}

/// The paper's state (section 5.1): `x_diff` = PLE's `next_pipe_dist_to_player`, `y_diff` =
/// `next_pipe_bottom_y - player_y`, `y_vel` = `player_vel`. Raw pixels, not normalised.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Features {
    pub x_diff: f32,
    pub y_diff: f32,
    pub y_vel: f32,
}

impl Features {
    /// The three values in the order the paper lists them.
    pub fn to_array(self) -> [f32; 3] {
        [self.x_diff, self.y_diff, self.y_vel]
    }
}

impl Game {
    /// Distance from the bird to each pipe's right edge (PLE: `x + 26 - 57`; classic:
    /// `x + 52 - 57`). A pipe is ahead while this is positive.
    #[inline]
    fn pipe_dist(&self, x: f64) -> f64 {
        x + self.right_edge_offset() - 57.0
    }

    /// From a pipe's x to its right edge: PLE's x is the centre, classic's the left edge.
    #[inline]
    fn right_edge_offset(&self) -> f64 {
        match self.physics {
            Physics::Ple => PIPE_WIDTH / 2.0,
            Physics::Classic => PIPE_WIDTH,
        }
    }

    /// Indices of the nearest and second-nearest pipes still ahead of the bird.
    #[inline]
    fn next_two_pipes(&self) -> (usize, usize) {
        let d = self.pipes.map(|p| self.pipe_dist(p.x));
        // Exactly one pipe can be behind the bird; the other two are ahead, 144+ px apart.
        let behind = (0..3).find(|&i| d[i] <= 0.0);
        let (a, b) = match behind {
            Some(0) => (1, 2),
            Some(1) => (0, 2),
            Some(_) => (0, 1),
            None => {
                // All three ahead: drop the farthest.
                let far = if d[0] >= d[1] && d[0] >= d[2] {
                    0
                } else if d[1] >= d[2] {
                    1
                } else {
                    2
                };
                match far {
                    0 => (1, 2),
                    1 => (0, 2),
                    _ => (0, 1),
                }
            }
        };
        if d[a] <= d[b] { (a, b) } else { (b, a) }
    }

    /// PLE's `getGameState()`.
    pub fn state(&self) -> GameState {
        let (n, nn) = self.next_two_pipes();
        let (p, q) = (self.pipes[n], self.pipes[nn]);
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
        // The next pipe is the ahead pipe with the smallest distance.
        let mut best = f64::INFINITY;
        let mut gap = 0.0;
        let offset = self.right_edge_offset();
        for p in &self.pipes {
            let d = p.x + offset - 57.0;
            if d > 0.0 && d < best {
                best = d;
                gap = p.gap;
            }
        }
        Features {
            x_diff: best as f32,
            y_diff: (gap + PIPE_GAP - self.y) as f32,
            y_vel: self.vel as f32,
        }
    }
}
