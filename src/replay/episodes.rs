//! The replay memory of the network agents: whole episodes, each observation stored once.
//!
//! An episode of `T` transitions keeps its `T + 1` observations `s_0 .. s_T` (a transition's
//! next observation is the next transition's observation), its `T` actions and rewards, and
//! whether `s_T` was a death. An observation is `obs_len` elements of `E`: three `f32`
//! features, or one 80 x 80 `u8` frame. A network input is the stack of the `stack` most recent
//! observations of the same episode (the first one repeated before the episode's start), built
//! at sampling time, so k-frame stacks cost no memory.
//!
//! Several episodes may be open at once (one per env of a vectorized trainer), each named by the
//! id [`EpisodeReplay::begin`] returns. The memory is bounded in transitions: the oldest
//! finished episodes are evicted first, and when only open ones are left the oldest loses its
//! oldest steps. Only finished episodes are sampled, uniformly by transition (`dqn`) or whole
//! (`ebu`).

use std::collections::VecDeque;

use rand::{Rng, RngExt};
use serde::de::{SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// An element of an observation, read as a network input.
pub trait Element: Copy + Default + PartialEq + std::fmt::Debug {
    /// The value as a network reads it.
    fn to_input(self) -> f32;

    /// Writes an episode's observations (a sequence of elements).
    fn serialize_all<S: Serializer>(all: &[Self], s: S) -> Result<S::Ok, S::Error>;

    /// Reads what [`Element::serialize_all`] wrote.
    fn deserialize_all<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Self>, D::Error>;
}

/// Features are stored normalized, as the network reads them.
impl Element for f32 {
    fn to_input(self) -> f32 {
        self
    }

    fn serialize_all<S: Serializer>(all: &[Self], s: S) -> Result<S::Ok, S::Error> {
        all.serialize(s)
    }

    fn deserialize_all<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Self>, D::Error> {
        Vec::deserialize(d)
    }
}

/// Pixels are stored as bytes and read as `[0, 1]`.
///
/// They are written as one byte string, not byte by byte: in postcard both are the length and
/// then the bytes (so checkpoints of either way read the same), but the byte string is one copy
/// where a sequence is a call per pixel (a 1.28 GB memory of frames: ~10 s of a checkpoint's
/// time, see `cargo bench --bench checkpoint`).
impl Element for u8 {
    fn to_input(self) -> f32 {
        self as f32 * (1.0 / 255.0)
    }

    fn serialize_all<S: Serializer>(all: &[Self], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(all)
    }

    fn deserialize_all<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Self>, D::Error> {
        d.deserialize_bytes(Bytes)
    }
}

/// Reads a byte string, or a sequence of bytes from a format that writes it so.
struct Bytes;

impl<'de> Visitor<'de> for Bytes {
    type Value = Vec<u8>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("the pixels of an episode's frames")
    }

    fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
        Ok(v.to_vec())
    }

    fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
        Ok(v)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
        let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
        while let Some(b) = seq.next_element()? {
            v.push(b);
        }
        Ok(v)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "E: Element")]
struct Episode<E> {
    /// Unique in the memory's life; a new one when a finished episode loses its oldest steps.
    id: u64,
    /// `(steps + 1) * obs_len` elements: every observation of the episode once.
    #[serde(
        serialize_with = "E::serialize_all",
        deserialize_with = "E::deserialize_all"
    )]
    obs: Vec<E>,
    actions: Vec<u8>,
    rewards: Vec<f32>,
    /// The last observation is a death (never bootstrapped from).
    terminal: bool,
    /// Still being played.
    open: bool,
}

impl<E> Episode<E> {
    fn steps(&self) -> usize {
        self.actions.len()
    }
}

/// A transition's place: (episode index, step within it).
pub type Slot = (usize, usize);

/// Whole episodes of play, at most `capacity` transitions of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(bound = "E: Element")]
pub struct EpisodeReplay<E> {
    obs_len: usize,
    stack: usize,
    capacity: usize,
    episodes: VecDeque<Episode<E>>,
    /// Transitions stored, open episodes included.
    transitions: usize,
    /// Transitions of finished episodes (the ones that can be sampled).
    finished_transitions: usize,
    next_id: u64,
}

impl<E: Element> EpisodeReplay<E> {
    /// A memory of at most `capacity` transitions (at least one) of observations of `obs_len`
    /// elements, read as stacks of `stack` (at least one).
    pub fn new(capacity: usize, obs_len: usize, stack: usize) -> Self {
        assert!(
            capacity > 0,
            "a replay memory needs room for one transition"
        );
        assert!(obs_len > 0 && stack > 0, "an observation has elements");
        EpisodeReplay {
            obs_len,
            stack,
            capacity,
            episodes: VecDeque::new(),
            transitions: 0,
            finished_transitions: 0,
            next_id: 0,
        }
    }

    /// The most transitions it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Elements of one observation.
    pub fn obs_len(&self) -> usize {
        self.obs_len
    }

    /// Observations per network input.
    pub fn stack(&self) -> usize {
        self.stack
    }

    /// Elements of one network input (`stack * obs_len`).
    pub fn input_len(&self) -> usize {
        self.stack * self.obs_len
    }

    /// Transitions stored (the episode being played included).
    pub fn len(&self) -> usize {
        self.transitions
    }

    /// Whether it holds no transition.
    pub fn is_empty(&self) -> bool {
        self.transitions == 0
    }

    /// Episodes stored (the one being played included).
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Bytes held by observations (what dominates the memory's size).
    pub fn observation_bytes(&self) -> usize {
        self.episodes
            .iter()
            .map(|e| e.obs.capacity() * std::mem::size_of::<E>())
            .sum()
    }

    /// Checks what every memory holds true, for one read from a file (a damaged checkpoint can
    /// decode to anything): each episode's lengths agree, actions are below `actions`, the ids
    /// are in order and below the next one, and the counts are the episodes' sums.
    pub fn check(&self, actions: u8) -> Result<(), String> {
        if self.capacity == 0 || self.obs_len == 0 || self.stack == 0 {
            return Err(format!(
                "a replay memory of capacity {}, observations of {} elements, stacks of {}",
                self.capacity, self.obs_len, self.stack
            ));
        }
        let (mut transitions, mut finished) = (0usize, 0usize);
        let mut previous: Option<u64> = None;
        for (k, e) in self.episodes.iter().enumerate() {
            let n = e.steps();
            let obs = (n + 1).checked_mul(self.obs_len);
            if e.rewards.len() != n || obs != Some(e.obs.len()) {
                return Err(format!(
                    "replay episode {k} holds {n} actions, {} rewards and {} observation elements (observations of {})",
                    e.rewards.len(),
                    e.obs.len(),
                    self.obs_len
                ));
            }
            if let Some(a) = e.actions.iter().find(|&&a| a >= actions) {
                return Err(format!("replay episode {k} holds action {a}"));
            }
            if previous.is_some_and(|p| e.id <= p) || e.id >= self.next_id {
                return Err(format!(
                    "replay episode {k} has id {} (previous {previous:?}, next {})",
                    e.id, self.next_id
                ));
            }
            previous = Some(e.id);
            transitions += n;
            if !e.open {
                finished += n;
            }
        }
        if (transitions, finished) != (self.transitions, self.finished_transitions)
            || transitions > self.capacity
        {
            return Err(format!(
                "the replay memory counts {} transitions ({} finished), its episodes hold {transitions} ({finished}), its capacity is {}",
                self.transitions, self.finished_transitions, self.capacity
            ));
        }
        Ok(())
    }

    /// Episode `ep`'s actions and rewards, and whether its last observation is a death.
    pub fn record(&self, ep: usize) -> (&[u8], &[f32], bool) {
        let e = &self.episodes[ep];
        (&e.actions, &e.rewards, e.terminal)
    }

    /// Episode `ep`'s observations, `s_0` to `s_T`, one after another.
    pub fn observations(&self, ep: usize) -> &[E] {
        &self.episodes[ep].obs
    }

    /// Drops every episode's observations and keeps the rest (what a packed checkpoint stores:
    /// the observations are played again from the actions). The memory does not hold together
    /// ([`EpisodeReplay::check`]) until [`EpisodeReplay::set_observations`] gives them back.
    pub fn drop_observations(&mut self) {
        for e in &mut self.episodes {
            e.obs = Vec::new();
        }
    }

    /// Gives episode `ep` its observations again: `steps + 1` of them.
    pub fn set_observations(&mut self, ep: usize, obs: Vec<E>) -> Result<(), String> {
        let e = &mut self.episodes[ep];
        if obs.len() != (e.steps() + 1) * self.obs_len {
            return Err(format!(
                "replay episode {ep} of {} steps given {} observation elements",
                e.steps(),
                obs.len()
            ));
        }
        e.obs = obs;
        Ok(())
    }

    /// Whether episode `ep` is still being played.
    pub fn is_open(&self, ep: usize) -> bool {
        self.episodes[ep].open
    }

    /// Starts an episode at observation `first`; its id names it in [`EpisodeReplay::push`].
    pub fn begin(&mut self, first: &[E]) -> u64 {
        assert_eq!(
            first.len(),
            self.obs_len,
            "an observation has obs_len elements"
        );
        self.next_id += 1;
        self.episodes.push_back(Episode {
            id: self.next_id - 1,
            obs: first.to_vec(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminal: false,
            open: true,
        });
        self.next_id - 1
    }

    /// Adds the step `(a, r, s')` to the open episode `id`; `terminal` says `s'` is a death,
    /// `end` that the episode ends there (by death or truncation).
    pub fn push(
        &mut self,
        id: u64,
        action: u8,
        reward: f32,
        next: &[E],
        terminal: bool,
        end: bool,
    ) {
        assert_eq!(
            next.len(),
            self.obs_len,
            "an observation has obs_len elements"
        );
        let ep = self.find_open(id);
        let e = &mut self.episodes[ep];
        e.obs.extend_from_slice(next);
        e.actions.push(action);
        e.rewards.push(reward);
        e.terminal = terminal;
        self.transitions += 1;
        if end {
            e.open = false;
            self.finished_transitions += e.steps();
        }
        self.evict();
    }

    /// The index of open episode `id` (open episodes are the newest: searched from the back).
    fn find_open(&self, id: u64) -> usize {
        let ep = (0..self.episodes.len())
            .rev()
            .find(|&i| self.episodes[i].id <= id)
            .filter(|&i| self.episodes[i].id == id && self.episodes[i].open);
        ep.unwrap_or_else(|| panic!("episode {id} is not open"))
    }

    fn evict(&mut self) {
        while self.transitions > self.capacity {
            // The oldest finished episode goes first (never one being played) ...
            if let Some(i) = self.episodes.iter().position(|e| !e.open)
                && self.episodes.len() > 1
            {
                let e = self.episodes.remove(i).unwrap();
                self.transitions -= e.steps();
                self.finished_transitions -= e.steps();
                continue;
            }
            // ... then, when one episode is longer than the memory (or only episodes being
            // played are left), the oldest loses its oldest steps.
            let extra = self.transitions - self.capacity;
            let e = self.episodes.front_mut().unwrap();
            let cut = extra.min(e.steps());
            e.obs.drain(..cut * self.obs_len);
            e.actions.drain(..cut);
            e.rewards.drain(..cut);
            self.transitions -= cut;
            if !e.open {
                // A finished episode that changed is a new one for whoever sampled it (it is
                // alone here, so the ids stay in order); an open one keeps the id its env holds.
                e.id = self.next_id;
                self.next_id += 1;
                self.finished_transitions -= cut;
            }
        }
    }

    /// Finished episodes (those that can be sampled).
    fn finished(&self) -> usize {
        self.episodes.iter().filter(|e| !e.open).count()
    }

    /// `n` transitions of finished episodes drawn uniformly with replacement; empty when no
    /// episode has finished.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Vec<Slot> {
        if self.finished_transitions == 0 {
            return Vec::new();
        }
        (0..n)
            .map(|_| {
                let mut k = rng.random_range(0..self.finished_transitions);
                for (i, e) in self.episodes.iter().enumerate().filter(|(_, e)| !e.open) {
                    if k < e.steps() {
                        return (i, k);
                    }
                    k -= e.steps();
                }
                unreachable!("the index is below the finished transitions")
            })
            .collect()
    }

    /// A finished episode drawn uniformly; `None` until one has ended.
    pub fn sample_episode(&self, rng: &mut impl Rng) -> Option<usize> {
        let finished = self.finished();
        if finished == 0 {
            return None;
        }
        let k = rng.random_range(0..finished);
        self.episodes
            .iter()
            .enumerate()
            .filter(|(_, e)| !e.open)
            .nth(k)
            .map(|(i, _)| i)
    }

    /// Transitions of episode `ep`.
    pub fn steps(&self, ep: usize) -> usize {
        self.episodes[ep].steps()
    }

    /// The action and reward of a transition, and whether its next observation is a death.
    pub fn transition(&self, (ep, t): Slot) -> (u8, f32, bool) {
        let e = &self.episodes[ep];
        let last = t + 1 == e.steps();
        (e.actions[t], e.rewards[t], last && e.terminal)
    }

    /// Appends the network input of observation `t` of episode `ep` (`0 ..= steps`): the stack
    /// of its `stack` most recent observations, oldest first.
    pub fn write_input(&self, ep: usize, t: usize, out: &mut Vec<f32>) {
        let e = &self.episodes[ep];
        for j in 0..self.stack {
            let i = (t + j + 1).saturating_sub(self.stack);
            let o = &e.obs[i * self.obs_len..(i + 1) * self.obs_len];
            out.extend(o.iter().map(|x| x.to_input()));
        }
    }

    /// The network input of the newest observation of open episode `id`.
    pub fn write_latest_input(&self, id: u64, out: &mut Vec<f32>) {
        let ep = self.find_open(id);
        let t = self.episodes[ep].steps();
        self.write_input(ep, t, out);
    }

    /// The index of episode `id`, open or finished, if it is still stored whole.
    pub fn index_of(&self, id: u64) -> Option<usize> {
        self.find_episode(id)
    }

    /// The id of episode `ep`: it names the same steps for as long as they are stored.
    pub fn episode_id(&self, ep: usize) -> u64 {
        self.episodes[ep].id
    }

    /// The index of the episode with this id, if it is still stored whole.
    pub fn find_episode(&self, id: u64) -> Option<usize> {
        self.episodes.binary_search_by_key(&id, |e| e.id).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_pcg::Pcg64Mcg;

    /// Episodes whose observations are their step numbers plus `base`.
    fn play(m: &mut EpisodeReplay<f32>, base: f32, steps: usize, terminal: bool) {
        let id = m.begin(&[base]);
        for t in 1..=steps {
            let end = t == steps;
            m.push(
                id,
                t as u8,
                -(t as f32),
                &[base + t as f32],
                terminal && end,
                end,
            );
        }
    }

    fn input(m: &EpisodeReplay<f32>, ep: usize, t: usize) -> Vec<f32> {
        let mut v = Vec::new();
        m.write_input(ep, t, &mut v);
        v
    }

    #[test]
    fn stores_each_observation_once_and_stacks_at_read_time() {
        let mut m = EpisodeReplay::new(100, 1, 3);
        play(&mut m, 0.0, 4, true);
        assert_eq!((m.len(), m.episodes()), (4, 1));
        assert!(m.observation_bytes() >= 5 * 4);
        // Before the episode's start the first observation repeats.
        assert_eq!(input(&m, 0, 0), [0.0, 0.0, 0.0]);
        assert_eq!(input(&m, 0, 1), [0.0, 0.0, 1.0]);
        assert_eq!(input(&m, 0, 4), [2.0, 3.0, 4.0]);
        assert_eq!(m.transition((0, 0)), (1, -1.0, false));
        assert_eq!(m.transition((0, 3)), (4, -4.0, true));
    }

    #[test]
    fn evicts_whole_old_episodes_and_samples_only_finished_ones() {
        let mut m = EpisodeReplay::new(5, 1, 1);
        play(&mut m, 0.0, 2, true);
        play(&mut m, 10.0, 3, false);
        assert_eq!((m.len(), m.episodes()), (5, 2));
        let id = m.begin(&[20.0]);
        m.push(id, 0, 0.0, &[21.0], false, false); // over capacity: the first episode goes
        assert_eq!((m.len(), m.episodes()), (4, 2));
        assert_eq!(
            (m.find_episode(0), m.find_episode(1), m.find_episode(2)),
            (None, Some(0), Some(1))
        );
        let mut rng = Pcg64Mcg::seed_from_u64(0);
        for _ in 0..20 {
            assert_eq!(m.sample_episode(&mut rng), Some(0));
        }
        let slots = m.sample(50, &mut rng);
        assert_eq!(slots.len(), 50);
        assert!(slots.iter().all(|&(ep, t)| ep == 0 && t < 3));
        // A truncated episode's last next observation is not a death.
        assert_eq!(m.transition((0, 2)), (3, -3.0, false));
    }

    #[test]
    fn an_episode_longer_than_the_memory_keeps_its_newest_steps() {
        let mut m = EpisodeReplay::new(3, 1, 2);
        play(&mut m, 0.0, 10, true);
        assert_eq!((m.len(), m.episodes(), m.steps(0)), (3, 1, 3));
        assert_eq!(m.find_episode(0), None, "a trimmed episode is a new one");
        assert_eq!(m.find_episode(m.episode_id(0)), Some(0));
        assert_eq!(input(&m, 0, 0), [7.0, 7.0]);
        assert_eq!(input(&m, 0, 3), [9.0, 10.0]);
        let id = m.begin(&[11.0]);
        let mut latest = Vec::new();
        m.write_latest_input(id, &mut latest);
        assert_eq!(latest, [11.0, 11.0]);
    }

    #[test]
    fn a_memory_that_does_not_hold_together_fails_its_check() {
        let mut good = EpisodeReplay::new(10, 1, 2);
        play(&mut good, 0.0, 3, true);
        let id = good.begin(&[5.0]);
        good.push(id, 1, 0.0, &[6.0], false, false);
        // `play` records action t at step t: four actions here.
        assert_eq!(good.check(4), Ok(()));
        let damaged = |f: fn(&mut EpisodeReplay<f32>)| {
            let mut m = good.clone();
            f(&mut m);
            m.check(4).unwrap_err()
        };
        assert!(damaged(|m| m.obs_len = 0).contains("observations of 0 elements"));
        assert!(damaged(|m| m.capacity = 0).contains("capacity 0"));
        assert!(damaged(|m| m.episodes[0].obs.push(9.0)).contains("episode 0 holds 3 actions"));
        assert!(damaged(|m| m.episodes[1].rewards.clear()).contains("episode 1 holds 1 actions"));
        assert!(damaged(|m| m.episodes[0].actions[2] = 4).contains("action 4"));
        assert!(damaged(|m| m.episodes[1].id = 0).contains("has id 0"));
        assert!(damaged(|m| m.next_id = 1).contains("next 1"));
        assert!(damaged(|m| m.transitions = 3).contains("counts 3 transitions"));
        assert!(damaged(|m| m.episodes[1].open = false).contains("hold 4 (4)"));
        assert!(damaged(|m| m.capacity = 3).contains("capacity is 3"));
    }

    #[test]
    fn frames_read_as_unit_pixels_and_round_trip_through_postcard() {
        let mut m = EpisodeReplay::<u8>::new(10, 2, 1);
        let id = m.begin(&[0, 255]);
        m.push(id, 1, 0.5, &[51, 102], true, true);
        let unit = |p: u8| p as f32 * (1.0 / 255.0);
        assert_eq!(input_u8(&m, 0, 1), [unit(51), unit(102)]);
        assert!((unit(51) - 0.2).abs() < 1e-6);
        let bytes = postcard::to_stdvec(&m).unwrap();
        let back: EpisodeReplay<u8> = postcard::from_bytes(&bytes).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn frames_are_written_as_postcard_writes_a_sequence_of_bytes() {
        // Checkpoints written before frames were written as byte strings read the same.
        #[derive(Serialize)]
        struct PerElement {
            id: u64,
            obs: Vec<u8>,
            actions: Vec<u8>,
            rewards: Vec<f32>,
            terminal: bool,
            open: bool,
        }
        let mut m = EpisodeReplay::<u8>::new(10, 300, 2);
        let id = m.begin(&[7; 300]);
        m.push(id, 1, 0.5, &[200; 300], true, true);
        let e = &m.episodes[0];
        let old = PerElement {
            id: e.id,
            obs: e.obs.clone(),
            actions: e.actions.clone(),
            rewards: e.rewards.clone(),
            terminal: e.terminal,
            open: e.open,
        };
        let bytes = postcard::to_stdvec(e).unwrap();
        assert_eq!(bytes, postcard::to_stdvec(&old).unwrap());
        assert_eq!(postcard::from_bytes::<Episode<u8>>(&bytes).unwrap(), *e);
        // A self-describing format reads its own sequences too.
        let json = serde_json::to_string(e).unwrap();
        assert_eq!(serde_json::from_str::<Episode<u8>>(&json).unwrap(), *e);
    }

    #[test]
    fn episodes_played_side_by_side_are_kept_apart() {
        let mut m = EpisodeReplay::new(6, 1, 1);
        let (a, b) = (m.begin(&[0.0]), m.begin(&[100.0]));
        m.push(a, 0, 0.0, &[1.0], false, false);
        m.push(b, 1, 0.0, &[101.0], false, false);
        m.push(a, 0, 0.0, &[2.0], true, true); // a ends while b plays on
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        assert_eq!(m.sample_episode(&mut rng), Some(0));
        assert!(m.sample(20, &mut rng).iter().all(|&(ep, _)| ep == 0));
        let mut latest = Vec::new();
        m.write_latest_input(b, &mut latest);
        assert_eq!(latest, [101.0]);
        // Over capacity, the finished episode goes, not the one being played.
        for k in 2..=5 {
            m.push(b, 1, 0.0, &[100.0 + k as f32], false, false);
        }
        assert_eq!((m.len(), m.episodes()), (5, 1));
        assert_eq!(m.sample_episode(&mut rng), None);
        // Only b is left, open and longer than the memory: it loses its oldest steps.
        m.push(b, 1, 0.0, &[106.0], false, false);
        m.push(b, 1, 0.0, &[107.0], false, false);
        assert_eq!(m.len(), 6);
        m.push(b, 1, 0.0, &[108.0], false, true);
        assert_eq!((m.len(), m.steps(0)), (6, 6));
        assert_eq!(input(&m, 0, 6), [108.0]);
    }

    fn input_u8(m: &EpisodeReplay<u8>, ep: usize, t: usize) -> Vec<f32> {
        let mut v = Vec::new();
        m.write_input(ep, t, &mut v);
        v
    }
}
