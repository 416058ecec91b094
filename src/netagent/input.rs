//! What a Q-network sees: the three normalized features or a stack of 80 x 80 frames; the
//! stacks of the games being played, and the replay memory of either kind of observation.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::model::normalize_features;
use crate::replay::{EpisodeReplay, Slot};
use crate::sim::{Action, FRAME_LEN, Game, render_frame};

/// A network's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Input {
    /// The paper's three features, normalized ([`crate::model::FEATURE_SCALE`]).
    Features,
    /// The `k` most recent frames, oldest first, pixels in [0, 1].
    Frames(usize),
}

impl Input {
    pub fn of(config: &TrainConfig) -> Input {
        if config.agent.sees_frames() {
            Input::Frames(config.frames)
        } else {
            Input::Features
        }
    }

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

    /// The game's current observation as input values.
    fn observe(self, game: &Game, out: &mut [f32]) {
        match self {
            Input::Features => out.copy_from_slice(&normalize_features(game.features())),
            Input::Frames(_) => {
                let mut px = [0u8; FRAME_LEN];
                render_frame(game, &mut px);
                for (o, p) in out.iter_mut().zip(px) {
                    *o = p as f32 * (1.0 / 255.0);
                }
            }
        }
    }
}

/// The inputs of `n` games being played: each one's `k` most recent observations.
#[derive(Clone, Debug)]
pub struct Stacks {
    input: Input,
    data: Vec<f32>,
}

impl Stacks {
    pub fn new(input: Input, n: usize) -> Stacks {
        Stacks {
            input,
            data: vec![0.0; n * input.input_len()],
        }
    }

    fn row_mut(&mut self, i: usize) -> &mut [f32] {
        let len = self.input.input_len();
        &mut self.data[i * len..(i + 1) * len]
    }

    /// Starts game `i`'s episode: every slot of its stack holds the first observation.
    pub fn reset(&mut self, i: usize, game: &Game) {
        let (input, obs) = (self.input, self.input.obs_len());
        let row = self.row_mut(i);
        input.observe(game, &mut row[..obs]);
        for j in 1..input.stack() {
            row.copy_within(..obs, j * obs);
        }
    }

    /// Adds game `i`'s newest observation, dropping its oldest.
    pub fn push(&mut self, i: usize, game: &Game) {
        let (input, obs) = (self.input, self.input.obs_len());
        let row = self.row_mut(i);
        row.copy_within(obs.., 0);
        let len = row.len();
        input.observe(game, &mut row[len - obs..]);
    }

    /// The input row of game `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        let len = self.input.input_len();
        &self.data[i * len..(i + 1) * len]
    }
}

/// The replay memory of a network agent: features as `f32`, frames as `u8` (each stored once).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Replay {
    Features(EpisodeReplay<f32>),
    Frames(EpisodeReplay<u8>),
}

macro_rules! each {
    ($self:expr, $m:ident => $e:expr) => {
        match $self {
            Replay::Features($m) => $e,
            Replay::Frames($m) => $e,
        }
    };
}

impl Replay {
    pub fn new(input: Input, capacity: usize) -> Replay {
        match input {
            Input::Features => Replay::Features(EpisodeReplay::new(capacity, 3, 1)),
            Input::Frames(k) => Replay::Frames(EpisodeReplay::new(capacity, FRAME_LEN, k)),
        }
    }

    /// The same memory, emptied.
    pub fn emptied(&self) -> Replay {
        match self {
            Replay::Features(m) => Replay::Features(EpisodeReplay::new(m.capacity(), 3, 1)),
            Replay::Frames(m) => {
                Replay::Frames(EpisodeReplay::new(m.capacity(), FRAME_LEN, m.stack()))
            }
        }
    }

    /// The input this memory stores.
    pub fn input(&self) -> Input {
        match self {
            Replay::Features(_) => Input::Features,
            Replay::Frames(m) => Input::Frames(m.stack()),
        }
    }

    /// Starts an episode at the game's observation; the id of the episode.
    pub fn begin(&mut self, game: &Game) -> u64 {
        match self {
            Replay::Features(m) => m.begin(&normalize_features(game.features())),
            Replay::Frames(m) => {
                let mut px = [0u8; FRAME_LEN];
                render_frame(game, &mut px);
                m.begin(&px)
            }
        }
    }

    /// Records a step of episode `id` that led to the game's current observation.
    pub fn push(&mut self, id: u64, game: &Game, step: (Action, f32), terminal: bool, end: bool) {
        let (a, reward) = (step.0.index() as u8, step.1);
        match self {
            Replay::Features(m) => m.push(
                id,
                a,
                reward,
                &normalize_features(game.features()),
                terminal,
                end,
            ),
            Replay::Frames(m) => {
                let mut px = [0u8; FRAME_LEN];
                render_frame(game, &mut px);
                m.push(id, a, reward, &px, terminal, end);
            }
        }
    }

    pub fn len(&self) -> usize {
        each!(self, m => m.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn capacity(&self) -> usize {
        each!(self, m => m.capacity())
    }

    pub fn observation_bytes(&self) -> usize {
        each!(self, m => m.observation_bytes())
    }

    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Vec<Slot> {
        each!(self, m => m.sample(n, rng))
    }

    pub fn sample_episode(&self, rng: &mut impl Rng) -> Option<usize> {
        each!(self, m => m.sample_episode(rng))
    }

    pub fn steps(&self, ep: usize) -> usize {
        each!(self, m => m.steps(ep))
    }

    pub fn transition(&self, slot: Slot) -> (u8, f32, bool) {
        each!(self, m => m.transition(slot))
    }

    pub fn write_input(&self, ep: usize, t: usize, out: &mut Vec<f32>) {
        each!(self, m => m.write_input(ep, t, out))
    }

    pub fn write_latest_input(&self, id: u64, out: &mut Vec<f32>) {
        each!(self, m => m.write_latest_input(id, out))
    }

    pub fn index_of(&self, id: u64) -> Option<usize> {
        each!(self, m => m.index_of(id))
    }

    pub fn episode_id(&self, ep: usize) -> u64 {
        each!(self, m => m.episode_id(ep))
    }

    pub fn find_episode(&self, id: u64) -> Option<usize> {
        each!(self, m => m.find_episode(id))
    }
}
