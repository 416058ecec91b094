//! What a policy sees of a game: a network's input (the three normalized features or a stack of
//! 80 x 80 frames), a table's discretized cells, or the raw features; and the [`Observer`] that
//! keeps the observation rows of the games being played.

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use super::tabular::StateCoder;
use crate::replay::Element;
use crate::sim::{FRAME_LEN, Features, Game, render_frame};

/// Scales that bring the features to about [-1, 1]: x_diff (0..367 px) / 288, y_diff
/// (-255..292 px) / 512... as px over the screen size, and y_vel (-9..10 px/frame) / 10.
pub const FEATURE_SCALE: [f32; 3] = [1.0 / 288.0, 1.0 / 512.0, 1.0 / 10.0];

/// Scales in units of the pipe gap: x_diff and y_diff over the gap's 100 px (0..3.7 and
/// -2.6..2.9), y_vel over 10 px/frame. The distances that decide a flap, a few px, are then
/// 5 times larger in the network's input than with [`FEATURE_SCALE`].
pub const GAP_FEATURE_SCALE: [f32; 3] = [1.0 / 100.0, 1.0 / 100.0, 1.0 / 10.0];

/// The farthest a pipe ahead is from the bird once the first pipe is near, px: the largest
/// x_diff after the first pipe is passed is 162.6 (PLE) and 164.6 (classic) over 2 million
/// steps of a steering policy; an episode starts at 309 (PLE) or 283 (classic).
pub const X_HORIZON: f32 = 165.0;

fn scale_features(f: Features, scale: [f32; 3]) -> [f32; 3] {
    let a = f.to_array();
    [a[0] * scale[0], a[1] * scale[1], a[2] * scale[2]]
}

/// The units in which a network reads the paper's three features (`--feature-scale`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FeatureScale {
    /// Over the screen's size ([`FEATURE_SCALE`]): the shipped FFNN's input.
    #[default]
    Screen,
    /// Over the pipe gap ([`GAP_FEATURE_SCALE`]).
    Gap,
    /// Over the screen's size, x_diff clipped at [`X_HORIZON`]: an episode's first ~36 frames,
    /// which no later frame resembles, then read as the moments after any pipe.
    Clipped,
}

impl crate::named::Named for FeatureScale {}

impl FeatureScale {
    /// The network input of one observation of the features.
    pub fn scale(self, f: Features) -> [f32; 3] {
        match self {
            FeatureScale::Screen => scale_features(f, FEATURE_SCALE),
            FeatureScale::Gap => scale_features(f, GAP_FEATURE_SCALE),
            FeatureScale::Clipped => {
                let clipped = Features {
                    x_diff: f.x_diff.min(X_HORIZON),
                    ..f
                };
                scale_features(clipped, FEATURE_SCALE)
            }
        }
    }
}

/// A network's input. Network checkpoints store it as [`StoredInput`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "StoredInput", into = "StoredInput")]
pub enum Input {
    /// The paper's three features, in these units.
    Features(FeatureScale),
    /// The `k` most recent frames, oldest first, pixels in [0, 1].
    Frames(usize),
}

/// [`Input`] as network checkpoints write it: one variant per feature scale, in the order they
/// were added (postcard writes a variant's index: the order is the file format).
#[derive(Debug, Serialize, Deserialize)]
pub(crate) enum StoredInput {
    Features,
    Frames(usize),
    GapFeatures,
    ClippedFeatures,
}

impl From<StoredInput> for Input {
    fn from(s: StoredInput) -> Input {
        match s {
            StoredInput::Features => Input::Features(FeatureScale::Screen),
            StoredInput::GapFeatures => Input::Features(FeatureScale::Gap),
            StoredInput::ClippedFeatures => Input::Features(FeatureScale::Clipped),
            StoredInput::Frames(k) => Input::Frames(k),
        }
    }
}

impl From<Input> for StoredInput {
    fn from(input: Input) -> StoredInput {
        match input {
            Input::Features(FeatureScale::Screen) => StoredInput::Features,
            Input::Features(FeatureScale::Gap) => StoredInput::GapFeatures,
            Input::Features(FeatureScale::Clipped) => StoredInput::ClippedFeatures,
            Input::Frames(k) => StoredInput::Frames(k),
        }
    }
}

impl Input {
    /// The network input of one observation of the features, `None` for frames.
    pub fn scaled_features(self, f: Features) -> Option<[f32; 3]> {
        match self {
            Input::Features(scale) => Some(scale.scale(f)),
            Input::Frames(_) => None,
        }
    }

    /// Values of one observation.
    pub fn obs_len(self) -> usize {
        match self {
            Input::Features(_) => 3,
            Input::Frames(_) => FRAME_LEN,
        }
    }

    /// Observations per input.
    pub fn stack(self) -> usize {
        match self {
            Input::Features(_) => 1,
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
            View::Net(input @ Input::Features(_)) => {
                out.copy_from_slice(&input.scaled_features(game.features()).expect("features"))
            }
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
    /// An observer of `n` games, each row as `view` reads it.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::net::Replay;
    use crate::sim::{Action, Physics};

    #[test]
    fn the_gap_scale_reads_the_distances_over_the_gap_and_its_memory_stores_them() {
        let game = Game::new(Physics::Ple, [180, 120, 200]);
        let f = game.features().to_array();
        let (mut screen, mut gap) = ([0.0; 3], [0.0; 3]);
        View::Net(Input::Features(FeatureScale::Screen)).observe(&game, &mut screen);
        View::Net(Input::Features(FeatureScale::Gap)).observe(&game, &mut gap);
        for k in 0..3 {
            assert_eq!(screen[k], f[k] * FEATURE_SCALE[k]);
            assert_eq!(gap[k], f[k] * GAP_FEATURE_SCALE[k]);
        }
        assert!(
            f[1] != 0.0 && (gap[1] / screen[1] - 5.12).abs() < 1e-5,
            "{gap:?} {screen:?}"
        );
        assert_eq!(gap[2], screen[2]);

        let mut memory = Replay::new(Input::Features(FeatureScale::Gap), 10);
        let id = memory.begin(&game);
        memory.push(id, &game, (Action::Idle, 0.1), true, true);
        let mut row = Vec::new();
        memory.write_input(0, 0, &mut row);
        assert_eq!(row, gap);
        assert_eq!(memory.input(), Input::Features(FeatureScale::Gap));
        assert_eq!(memory.emptied().input(), Input::Features(FeatureScale::Gap));
        assert!(memory.check(Input::Features(FeatureScale::Gap)).is_ok());
        let err = memory
            .check(Input::Features(FeatureScale::Screen))
            .unwrap_err();
        assert!(err.contains("GapFeatures"), "{err}");
    }

    #[test]
    fn the_clipped_scale_reads_a_far_pipe_at_the_horizon_and_a_near_one_as_the_screen_scale() {
        // A new game: the first pipe is 309 px away, past the horizon.
        let start = Game::new(Physics::Ple, [180, 120, 200]);
        let mut near = start.clone();
        near.set_pipes(start.pipes.map(|p| crate::sim::physics::Pipe {
            x: p.x - 200.0,
            ..p
        }));
        for game in [&start, &near] {
            let f = game.features().to_array();
            let (mut screen, mut clipped) = ([0.0; 3], [0.0; 3]);
            View::Net(Input::Features(FeatureScale::Screen)).observe(game, &mut screen);
            View::Net(Input::Features(FeatureScale::Clipped)).observe(game, &mut clipped);
            assert_eq!(clipped[0], f[0].min(X_HORIZON) * FEATURE_SCALE[0]);
            assert_eq!(clipped[1..], screen[1..]);
        }
        let mut c = [0.0; 3];
        View::Net(Input::Features(FeatureScale::Clipped)).observe(&start, &mut c);
        assert!(start.features().x_diff > X_HORIZON);
        assert_eq!(c[0], X_HORIZON * FEATURE_SCALE[0]);
        View::Net(Input::Features(FeatureScale::Clipped)).observe(&near, &mut c);
        assert!(near.features().x_diff < X_HORIZON);
        assert_eq!(c[0], near.features().x_diff * FEATURE_SCALE[0]);

        let mut memory = Replay::new(Input::Features(FeatureScale::Clipped), 10);
        let id = memory.begin(&start);
        memory.push(id, &near, (Action::Idle, 0.1), true, true);
        let mut row = Vec::new();
        memory.write_input(0, 0, &mut row);
        View::Net(Input::Features(FeatureScale::Clipped)).observe(&start, &mut c);
        assert_eq!(row, c);
        assert_eq!(
            memory.emptied().input(),
            Input::Features(FeatureScale::Clipped)
        );
        assert!(memory.check(Input::Features(FeatureScale::Clipped)).is_ok());
        assert!(memory.check(Input::Features(FeatureScale::Screen)).is_err());
    }
}
