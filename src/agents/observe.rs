//! What a policy sees of a game: a network's input (the three normalized features or a stack of
//! 80 x 80 frames), a table's discretized cells, or the raw features; and the [`Observer`] that
//! keeps the observation rows of the games being played.

use serde::{Deserialize, Serialize};

use super::tabular::StateCoder;
use crate::replay::Element;
use crate::sim::{FRAME_LEN, Features, Game, render_frame};

/// Scales that bring the features to about [-1, 1]: x_diff (0..367 px) / 288, y_diff
/// (-255..292 px) / 512... as px over the screen size, and y_vel (-9..10 px/frame) / 10.
pub const FEATURE_SCALE: [f32; 3] = [1.0 / 288.0, 1.0 / 512.0, 1.0 / 10.0];

/// The network input of one observation: the features times [`FEATURE_SCALE`].
pub fn normalize_features(f: Features) -> [f32; 3] {
    let a = f.to_array();
    [
        a[0] * FEATURE_SCALE[0],
        a[1] * FEATURE_SCALE[1],
        a[2] * FEATURE_SCALE[2],
    ]
}

/// A network's input (stored in network checkpoints: the variants keep their order).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Input {
    /// The paper's three features, normalized ([`FEATURE_SCALE`]).
    Features,
    /// The `k` most recent frames, oldest first, pixels in [0, 1].
    Frames(usize),
}

impl Input {
    /// Values of one observation.
    pub fn obs_len(self) -> usize {
        match self {
            Input::Features => 3,
            Input::Frames(_) => FRAME_LEN,
        }
    }

    /// Observations per input.
    pub fn stack(self) -> usize {
        match self {
            Input::Features => 1,
            Input::Frames(k) => k,
        }
    }

    /// Values of one input row.
    pub fn input_len(self) -> usize {
        self.obs_len() * self.stack()
    }
}

/// What a policy reads of a game.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum View {
    /// A network's input.
    Net(Input),
    /// A table's state: the four cells of [`StateCoder::cells`] (exact small integers).
    Cells(StateCoder),
    /// The paper's three features as the game gives them (x_diff, y_diff, y_vel), unscaled.
    Features,
}

impl View {
    /// Values of one observation.
    fn obs_len(self) -> usize {
        match self {
            View::Net(input) => input.obs_len(),
            View::Cells(_) => 4,
            View::Features => 3,
        }
    }

    /// Observations per row.
    fn stack(self) -> usize {
        match self {
            View::Net(input) => input.stack(),
            View::Cells(_) | View::Features => 1,
        }
    }

    /// Values of one row.
    pub fn row_len(self) -> usize {
        self.obs_len() * self.stack()
    }

    /// The game's current observation, written into `out` (`obs_len` values).
    pub fn observe(self, game: &Game, out: &mut [f32]) {
        match self {
            View::Net(Input::Features) => out.copy_from_slice(&normalize_features(game.features())),
            View::Net(Input::Frames(_)) => {
                let mut px = [0u8; FRAME_LEN];
                render_frame(game, &mut px);
                for (o, p) in out.iter_mut().zip(px) {
                    *o = p.to_input();
                }
            }
            View::Cells(coder) => {
                for (o, c) in out.iter_mut().zip(coder.cells(game)) {
                    *o = c as f32;
                }
            }
            View::Features => out.copy_from_slice(&game.features().to_array()),
        }
    }
}

/// The observation rows of `n` games being played: each one's `k` most recent observations.
#[derive(Clone, Debug)]
pub struct Observer {
    view: View,
    data: Vec<f32>,
}

impl Observer {
    pub fn new(view: View, n: usize) -> Observer {
        Observer {
            view,
            data: vec![0.0; n * view.row_len()],
        }
    }

    fn row_mut(&mut self, i: usize) -> &mut [f32] {
        let len = self.view.row_len();
        &mut self.data[i * len..(i + 1) * len]
    }

    /// Starts game `i`'s episode: every slot of its stack holds the first observation.
    pub fn reset(&mut self, i: usize, game: &Game) {
        let (view, obs) = (self.view, self.view.obs_len());
        let row = self.row_mut(i);
        view.observe(game, &mut row[..obs]);
        for j in 1..view.stack() {
            row.copy_within(..obs, j * obs);
        }
    }

    /// Adds game `i`'s newest observation, dropping its oldest.
    pub fn push(&mut self, i: usize, game: &Game) {
        let (view, obs) = (self.view, self.view.obs_len());
        let row = self.row_mut(i);
        row.copy_within(obs.., 0);
        let len = row.len();
        view.observe(game, &mut row[len - obs..]);
    }

    /// The row of game `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        let len = self.view.row_len();
        &self.data[i * len..(i + 1) * len]
    }
}
