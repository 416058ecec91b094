//! The checkpoint of a network run, and the reading of format-1 checkpoints (whose replay
//! memory stored every transition with both of its observations).

use std::collections::VecDeque;
use std::path::Path;

use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::input::{Input, Replay};
use super::learn::EbuCursor;
use crate::checkpoint::{self, Kind};
use crate::config::{AgentKind, LearnMode};
use crate::error::Result;
use crate::learner::LearnerRecord;
use crate::replay::Transition;
use crate::sim::Course;

/// Everything a network run needs to continue exactly where it stopped.
#[derive(Debug, Deserialize)]
pub struct NetCheckpoint {
    pub agent: AgentKind,
    pub mode: LearnMode,
    pub input: Input,
    pub episode: u64,
    pub total_steps: u64,
    pub updates: u64,
    pub wall_s: f64,
    pub learner: LearnerRecord,
    pub rng: Pcg64Mcg,
    pub course: Course,
    pub replay: Replay,
    pub ebu: EbuCursor,
}

/// A [`NetCheckpoint`] written from borrowed parts (the replay memory is not copied); the
/// same fields in the same order.
#[derive(Serialize)]
pub struct NetCheckpointRef<'a> {
    pub agent: AgentKind,
    pub mode: LearnMode,
    pub input: Input,
    pub episode: u64,
    pub total_steps: u64,
    pub updates: u64,
    pub wall_s: f64,
    pub learner: LearnerRecord,
    pub rng: &'a Pcg64Mcg,
    pub course: &'a Course,
    pub replay: &'a Replay,
    pub ebu: &'a EbuCursor,
}

/// Format 1: features only, transitions with both observations.
#[derive(Deserialize)]
struct NetCheckpointV1 {
    agent: AgentKind,
    mode: LearnMode,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    learner: LearnerRecord,
    rng: Pcg64Mcg,
    course: Course,
    replay: ReplayV1,
    #[allow(dead_code)] // its targets were copies of the old memory's; a new episode is drawn
    ebu: EbuCursorV1,
}

#[derive(Deserialize)]
struct ReplayV1 {
    capacity: usize,
    transitions: VecDeque<Transition<[f32; 3]>>,
    episodes: VecDeque<usize>,
    open: bool,
}

#[derive(Deserialize)]
#[allow(dead_code)]
struct EbuCursorV1 {
    obs: Vec<f32>,
    actions: Vec<i64>,
    targets: Vec<f32>,
    left: usize,
}

impl ReplayV1 {
    fn upgrade(self) -> Replay {
        let mut replay = Replay::new(Input::Features, self.capacity);
        let Replay::Features(m) = &mut replay else {
            unreachable!("a features memory")
        };
        let mut rest = self.transitions.iter();
        let n_episodes = self.episodes.len();
        for (k, &len) in self.episodes.iter().enumerate() {
            let open = self.open && k + 1 == n_episodes;
            for i in 0..len {
                let t = rest.next().expect("episode lengths sum to the transitions");
                if i == 0 {
                    m.begin(&t.state);
                }
                let end = i + 1 == len && !open;
                m.push(t.action, t.reward, &t.next_state, t.terminal, end);
            }
        }
        replay
    }
}

/// Reads a network checkpoint of this or the previous format.
pub fn load(path: &Path) -> Result<NetCheckpoint> {
    checkpoint::load_with(path, Kind::Network, |version, payload| {
        if version >= 2 {
            return postcard::from_bytes(payload);
        }
        let old: NetCheckpointV1 = postcard::from_bytes(payload)?;
        Ok(NetCheckpoint {
            agent: old.agent,
            mode: old.mode,
            input: Input::Features,
            episode: old.episode,
            total_steps: old.total_steps,
            updates: old.updates,
            wall_s: old.wall_s,
            learner: old.learner,
            rng: old.rng,
            course: old.course,
            replay: old.replay.upgrade(),
            ebu: EbuCursor::default(),
        })
    })
}
