//! From the game to a tabular state key: the paper's features discretized by
//! d(n, r) = r * floor(n / r) (section 5.3).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::sim::{Features, Game};

/// The grid size r of d(n, r) = r * floor(n / r), or none (raw values).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Discretization(pub Option<u32>);

impl Discretization {
    /// The cell index of `n`: floor(n / r), or for no discretization n in tenths of a pixel (the
    /// game's positions are exact multiples of 0.2, so this keeps every distinct value apart).
    #[inline]
    pub fn index(self, n: f64) -> i32 {
        match self.0 {
            Some(r) => (n / r as f64).floor() as i32,
            None => (n * 10.0).round() as i32,
        }
    }
}

impl fmt::Display for Discretization {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(r) => write!(f, "{r}"),
            None => f.write_str("none"),
        }
    }
}

impl FromStr for Discretization {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.eq_ignore_ascii_case("none") {
            return Ok(Discretization(None));
        }
        match s.parse::<u32>() {
            Ok(0) => Err("the discretization must be a positive grid size or `none`, not 0".into()),
            Ok(r) => Ok(Discretization(Some(r))),
            Err(_) => Err(format!("`{s}` is not a positive grid size or `none`")),
        }
    }
}

/// Which numbers make up a tabular state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TabularFeatures {
    /// The paper's (x_diff, y_diff, y_vel); the two distances discretized, y_vel exact.
    Paper,
    /// The paper's three plus, while the bird is inside the next pipe (x_diff < 70), whether the
    /// gap after it is much higher (-1) or much lower (+1: 100 px or more) or neither (0): a bird
    /// that leaves a low gap must already be climbing if the next gap is 150 px higher, and the
    /// paper's state cannot see it. Three values only, so most states stay the paper's.
    Lookahead,
}

impl crate::named::Named for TabularFeatures {}

/// The lookahead feature is on while the next pipe is this close (px from the bird to its right
/// edge; PLE's death zone ends at 0 and starts at 68.5).
const LOOKAHEAD_X_DIFF: f32 = 70.0;
/// A gap this much higher or lower than the current one is a jump worth preparing for.
const LOOKAHEAD_JUMP: f64 = 100.0;

/// Turns a game into a table key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct StateCoder {
    /// Which numbers make up the state.
    pub features: TabularFeatures,
    /// The grid x_diff and y_diff are discretized on.
    pub discretization: Discretization,
}

impl StateCoder {
    /// The state key of the game as it is now: its four cells packed into a u64.
    #[inline]
    pub fn key(&self, game: &Game) -> u64 {
        pack(self.cells(game))
    }

    /// The state key of cells given as an observation row ([`crate::agents::View::Cells`]).
    #[inline]
    pub fn key_of_row(row: &[f32]) -> u64 {
        pack([row[0] as i32, row[1] as i32, row[2] as i32, row[3] as i32])
    }

    /// The game's cells: x_diff and y_diff discretized, y_vel, and the lookahead (0 without it).
    #[inline]
    pub fn cells(&self, game: &Game) -> [i32; 4] {
        self.cells_of(game.features(), || {
            let (next, after) = game.next_pipes();
            after.gap - next.gap
        })
    }

    /// The cells of an observation: its features, and (asked for only by the lookahead, while
    /// the bird is inside the next pipe) how much lower the gap after the next pipe's is (px).
    #[inline]
    pub fn cells_of(&self, f: Features, gap_jump: impl FnOnce() -> f64) -> [i32; 4] {
        let d = self.discretization;
        let x = d.index(f.x_diff as f64);
        let y = d.index(f.y_diff as f64);
        let v = f.y_vel as i32;
        let extra = match self.features {
            TabularFeatures::Paper => 0,
            TabularFeatures::Lookahead if f.x_diff < LOOKAHEAD_X_DIFF => {
                let delta = gap_jump();
                (delta >= LOOKAHEAD_JUMP) as i32 - (delta <= -LOOKAHEAD_JUMP) as i32
            }
            TabularFeatures::Lookahead => 0,
        };
        [x, y, v, extra]
    }

    /// Whether the cells need more than the three features (the gaps of the next two pipes).
    pub fn needs_gaps(&self) -> bool {
        self.features == TabularFeatures::Lookahead
    }
}

#[inline]
fn pack(cells: [i32; 4]) -> u64 {
    cells
        .iter()
        .enumerate()
        .fold(0u64, |k, (i, &c)| k | ((c as u16 as u64) << (16 * i)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discretization_is_r_floor_n_over_r() {
        let d = Discretization(Some(10));
        assert_eq!(
            [d.index(0.0), d.index(9.9), d.index(10.0), d.index(-0.5)],
            [0, 0, 1, -1]
        );
        let none = Discretization(None);
        assert_ne!(none.index(366.6), none.index(366.0));
        assert_eq!("none".parse::<Discretization>(), Ok(Discretization(None)));
        assert_eq!("5".parse::<Discretization>(), Ok(Discretization(Some(5))));
        assert!("0".parse::<Discretization>().unwrap_err().contains("not 0"));
        assert!("ten".parse::<Discretization>().is_err());
    }

    #[test]
    fn keys_separate_cells() {
        assert_ne!(pack([1, 2, 3, 0]), pack([2, 1, 3, 0]));
        assert_ne!(pack([-1, 0, 0, 0]), pack([0, -1, 0, 0]));
    }
}
