//! The replay memory of a network agent: features as `f32`, frames as `u8` (each stored once),
//! over [`EpisodeReplay`]; what it stores of a game is the network's [`Input`].

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::agents::observe::{FeatureScale, Input, StoredInput};
use crate::replay::{EpisodeReplay, Slot};
use crate::sim::{Action, FRAME_LEN, Game, render_frame};

/// The replay memory of a network agent: features as `f32` in the network's units, frames as
/// `u8` (each stored once). Checkpoints store it as [`StoredReplay`].
#[derive(Clone, Debug, PartialEq)]
pub enum Replay {
    /// The three features in these units, as `f32`.
    Features(FeatureScale, EpisodeReplay<f32>),
    /// 80 x 80 frames, a byte a pixel.
    Frames(EpisodeReplay<u8>),
}

/// [`Replay`] as checkpoints write it: the variants of [`crate::agents::observe::StoredInput`]
/// (a variant per feature scale, in the order they were added), each with its memory.
#[derive(Serialize, Deserialize)]
enum StoredReplay<F, U> {
    Features(F),
    Frames(U),
    GapFeatures(F),
    ClippedFeatures(F),
}

impl Serialize for Replay {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let stored: StoredReplay<&EpisodeReplay<f32>, &EpisodeReplay<u8>> = match self {
            Replay::Features(FeatureScale::Screen, m) => StoredReplay::Features(m),
            Replay::Features(FeatureScale::Gap, m) => StoredReplay::GapFeatures(m),
            Replay::Features(FeatureScale::Clipped, m) => StoredReplay::ClippedFeatures(m),
            Replay::Frames(m) => StoredReplay::Frames(m),
        };
        stored.serialize(s)
    }
}

impl<'de> Deserialize<'de> for Replay {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Replay, D::Error> {
        Ok(match StoredReplay::deserialize(d)? {
            StoredReplay::Features(m) => Replay::Features(FeatureScale::Screen, m),
            StoredReplay::GapFeatures(m) => Replay::Features(FeatureScale::Gap, m),
            StoredReplay::ClippedFeatures(m) => Replay::Features(FeatureScale::Clipped, m),
            StoredReplay::Frames(m) => Replay::Frames(m),
        })
    }
}

macro_rules! each {
    ($self:expr, $m:ident => $e:expr) => {
        match $self {
            Replay::Features(_, $m) => $e,
            Replay::Frames($m) => $e,
        }
    };
}

impl Replay {
    /// An empty memory of `capacity` transitions of `input`'s observations.
    pub fn new(input: Input, capacity: usize) -> Replay {
        match input {
            Input::Features(scale) => Replay::Features(scale, EpisodeReplay::new(capacity, 3, 1)),
            Input::Frames(k) => Replay::Frames(EpisodeReplay::new(capacity, FRAME_LEN, k)),
        }
    }

    /// Bytes of memory a replay of `capacity` transitions needs when full (observations, actions
    /// and rewards; episode bookkeeping aside).
    pub fn bytes_when_full(input: Input, capacity: usize) -> u64 {
        let obs = match input {
            Input::Features(_) => 3 * 4,
            Input::Frames(_) => FRAME_LEN,
        };
        capacity as u64 * (obs as u64 + 1 + 4)
    }

    /// The same memory, emptied.
    pub fn emptied(&self) -> Replay {
        Replay::new(self.input(), self.capacity())
    }

    /// The input this memory stores.
    pub fn input(&self) -> Input {
        match self {
            Replay::Features(scale, _) => Input::Features(*scale),
            Replay::Frames(m) => Input::Frames(m.stack()),
        }
    }

    /// Checks a memory read from a file: it stores the observations of `input`, and it holds
    /// together ([`EpisodeReplay::check`]).
    pub fn check(&self, input: Input) -> Result<(), String> {
        let obs_len = each!(self, m => m.obs_len());
        let expected = input.obs_len();
        if self.input() != input || obs_len != expected {
            // Named as checkpoints name them.
            let (stores, reads) = (StoredInput::from(self.input()), StoredInput::from(input));
            return Err(format!(
                "the replay memory stores {stores:?} of {obs_len} elements, but the network reads \
                 {reads:?}"
            ));
        }
        each!(self, m => m.check(Action::ALL.len() as u8))
    }

    /// Starts an episode at the game's observation; the id of the episode.
    pub fn begin(&mut self, game: &Game) -> u64 {
        match self {
            Replay::Features(scale, m) => m.begin(&scale.scale(game.features())),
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
            Replay::Features(scale, m) => {
                m.push(id, a, reward, &scale.scale(game.features()), terminal, end)
            }
            Replay::Frames(m) => {
                let mut px = [0u8; FRAME_LEN];
                render_frame(game, &mut px);
                m.push(id, a, reward, &px, terminal, end);
            }
        }
    }

    /// Episodes held (the ones being played included).
    pub fn episodes(&self) -> usize {
        each!(self, m => m.episodes())
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        each!(self, m => m.len())
    }

    /// Whether it holds no transition.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Transitions it holds when full.
    pub fn capacity(&self) -> usize {
        each!(self, m => m.capacity())
    }

    /// Bytes of the observations held.
    pub fn observation_bytes(&self) -> usize {
        each!(self, m => m.observation_bytes())
    }

    /// `n` transitions drawn uniformly ([`EpisodeReplay::sample`]).
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Vec<Slot> {
        each!(self, m => m.sample(n, rng))
    }

    /// An episode drawn for a backward update ([`EpisodeReplay::sample_episode`]).
    pub fn sample_episode(&self, rng: &mut impl Rng) -> Option<usize> {
        each!(self, m => m.sample_episode(rng))
    }

    /// Steps of episode `ep`.
    pub fn steps(&self, ep: usize) -> usize {
        each!(self, m => m.steps(ep))
    }

    /// The action, reward and whether it ended in death, of a transition.
    pub fn transition(&self, slot: Slot) -> (u8, f32, bool) {
        each!(self, m => m.transition(slot))
    }

    /// Appends the network input at step `t` of episode `ep` to `out`.
    pub fn write_input(&self, ep: usize, t: usize, out: &mut Vec<f32>) {
        each!(self, m => m.write_input(ep, t, out))
    }

    /// Appends the network input of episode `id`'s newest observation to `out`.
    pub fn write_latest_input(&self, id: u64, out: &mut Vec<f32>) {
        each!(self, m => m.write_latest_input(id, out))
    }

    /// Whether episode `ep` is still being played.
    pub fn is_open(&self, ep: usize) -> bool {
        each!(self, m => m.is_open(ep))
    }

    /// The index of the episode with id `id`, if it is held.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        each!(self, m => m.index_of(id))
    }

    /// The id of the episode at index `ep`.
    pub fn episode_id(&self, ep: usize) -> u64 {
        each!(self, m => m.episode_id(ep))
    }

    /// The index of the episode with id `id`, searched from the newest.
    pub fn find_episode(&self, id: u64) -> Option<usize> {
        each!(self, m => m.find_episode(id))
    }
}
