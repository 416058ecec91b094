//! The checkpoint of a network run, and the reading of older formats: 1 (a replay memory of
//! transitions with both observations, one env) and 2 (one env, its course).

use std::collections::VecDeque;
use std::path::Path;

use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::LearnMode;
use super::agent::Player;
use super::ebu::EbuCursor;
use super::learner::LearnerRecord;
use super::replay::Replay;
use crate::agents::{AgentKind, Ended, Input};
use crate::checkpoint::{self, Kind};
use crate::error::{Error, Result};
use crate::replay::Transition;
use crate::sim::Course;

/// Everything a network run needs to continue exactly where it stopped (format 3).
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
    pub replay: Replay,
    pub ebu: EbuCursor,
    /// The games in progress (empty in older formats).
    pub players: Vec<Player>,
    pub pending: Vec<Ended>,
    /// Older formats: the one env's course, before its next episode.
    #[serde(skip)]
    pub legacy_course: Option<Course>,
}

/// Format 2: one env, checkpointed at an episode's end.
#[derive(Deserialize)]
struct NetCheckpointV2 {
    agent: AgentKind,
    mode: LearnMode,
    input: Input,
    episode: u64,
    total_steps: u64,
    updates: u64,
    wall_s: f64,
    learner: LearnerRecord,
    rng: Pcg64Mcg,
    course: Course,
    replay: Replay,
    ebu: EbuCursor,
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
    pub replay: &'a Replay,
    pub ebu: &'a EbuCursor,
    pub players: &'a [Player],
    pub pending: &'a [Ended],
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
            let mut id = 0;
            for i in 0..len {
                let t = rest.next().expect("episode lengths sum to the transitions");
                if i == 0 {
                    id = m.begin(&t.state);
                }
                let end = i + 1 == len && !open;
                m.push(id, t.action, t.reward, &t.next_state, t.terminal, end);
            }
        }
        replay
    }
}

/// Reads a network checkpoint of this or an older format.
pub fn load(path: &Path) -> Result<NetCheckpoint> {
    checkpoint::load_with(path, Kind::Network, |version, payload| {
        if version >= 3 {
            return postcard::from_bytes(payload);
        }
        let old = if version == 2 {
            postcard::from_bytes::<NetCheckpointV2>(payload)?
        } else {
            let v1: NetCheckpointV1 = postcard::from_bytes(payload)?;
            NetCheckpointV2 {
                agent: v1.agent,
                mode: v1.mode,
                input: Input::Features,
                episode: v1.episode,
                total_steps: v1.total_steps,
                updates: v1.updates,
                wall_s: v1.wall_s,
                learner: v1.learner,
                rng: v1.rng,
                course: v1.course,
                replay: v1.replay.upgrade(),
                ebu: EbuCursor::default(),
            }
        };
        Ok(NetCheckpoint {
            agent: old.agent,
            mode: old.mode,
            input: old.input,
            episode: old.episode,
            total_steps: old.total_steps,
            updates: old.updates,
            wall_s: old.wall_s,
            learner: old.learner,
            rng: old.rng,
            replay: old.replay,
            ebu: old.ebu,
            players: Vec::new(),
            pending: Vec::new(),
            legacy_course: Some(old.course),
        })
    })
}

/// Rewrites the network checkpoint `src` as `dst` with one network only, the online one or with
/// `target_network` the target: no replay memory, other network or optimizer state (a few KB
/// for the FFNN, ~130 KB for the CNN). It evaluates and plays like the original's policy; a
/// resume from it starts with an empty memory, the target as a copy of the online network, and
/// fresh Adam moments.
pub fn write_policy_only(src: &Path, dst: &Path, target_network: bool) -> Result<()> {
    let ck = load(src)?;
    let learner = if target_network {
        ck.learner.target_as_policy().ok_or_else(|| {
            Error::invalid(format!(
                "{}: the checkpoint holds no target network",
                src.display()
            ))
        })?
    } else {
        ck.learner.policy_only()
    };
    let (replay, ebu) = (ck.replay.emptied(), EbuCursor::default());
    let small = NetCheckpointRef {
        agent: ck.agent,
        mode: ck.mode,
        input: ck.input,
        episode: ck.episode,
        total_steps: ck.total_steps,
        updates: ck.updates,
        wall_s: ck.wall_s,
        learner,
        rng: &ck.rng,
        replay: &replay,
        ebu: &ebu,
        players: &ck.players,
        pending: &ck.pending,
    };
    checkpoint::save(dst, Kind::Network, &small)
}
