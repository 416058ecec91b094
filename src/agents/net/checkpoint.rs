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
use crate::agents::{AgentKind, Ended, FeatureScale, Input};
use crate::checkpoint::{self, Kind};
use crate::error::{Error, Result};
use crate::replay::Transition;
use crate::sim::Course;

/// Everything a network run needs to continue exactly where it stopped (format 3).
#[derive(Debug, Deserialize)]
pub struct NetCheckpoint {
    /// Which network agent wrote it.
    pub agent: AgentKind,
    /// How the networks learn.
    pub mode: LearnMode,
    /// What the networks read of a game.
    pub input: Input,
    /// Training episodes recorded.
    pub episode: u64,
    /// Env steps played in every env ([`crate::agents::Counters::env_steps`]).
    pub total_steps: u64,
    /// Gradient updates made.
    pub updates: u64,
    /// Training seconds, resumes included.
    pub wall_s: f64,
    /// The online and target networks and Adam's state.
    pub learner: LearnerRecord,
    /// The exploration and sampling generator.
    pub rng: Pcg64Mcg,
    /// The replay memory (emptied in a policy's checkpoint).
    pub replay: Replay,
    /// Where the episode being replayed backward stands.
    pub ebu: EbuCursor,
    /// The games in progress (empty in older formats).
    pub players: Vec<Player>,
    /// Rows of episodes that ended past the run's target.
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
    /// Which network agent writes it.
    pub agent: AgentKind,
    /// How the networks learn.
    pub mode: LearnMode,
    /// What the networks read of a game.
    pub input: Input,
    /// Training episodes recorded.
    pub episode: u64,
    /// Env steps played in every env.
    pub total_steps: u64,
    /// Gradient updates made.
    pub updates: u64,
    /// Training seconds, resumes included.
    pub wall_s: f64,
    /// The online and target networks and Adam's state.
    pub learner: LearnerRecord,
    /// The exploration and sampling generator.
    pub rng: &'a Pcg64Mcg,
    /// The replay memory.
    pub replay: &'a Replay,
    /// Where the episode being replayed backward stands.
    pub ebu: &'a EbuCursor,
    /// The games in progress, one per env.
    pub players: &'a [Player],
    /// Rows of episodes that ended past the run's target.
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
    /// The memory in today's layout; an error where the old one does not hold together.
    fn upgrade(self) -> postcard::Result<Replay> {
        let lengths: usize = self.episodes.iter().sum();
        if self.capacity == 0 || lengths != self.transitions.len() {
            return Err(postcard::Error::DeserializeBadEncoding);
        }
        let mut replay = Replay::new(Input::Features(FeatureScale::Screen), self.capacity);
        let Replay::Features(_, m) = &mut replay else {
            unreachable!("a features memory")
        };
        let mut rest = self.transitions.iter();
        let n_episodes = self.episodes.len();
        for (k, &len) in self.episodes.iter().enumerate() {
            let open = self.open && k + 1 == n_episodes;
            let mut id = 0;
            for (i, t) in rest.by_ref().take(len).enumerate() {
                if i == 0 {
                    id = m.begin(&t.state);
                }
                let end = i + 1 == len && !open;
                m.push(id, t.action, t.reward, &t.next_state, t.terminal, end);
            }
        }
        Ok(replay)
    }
}

/// Reads a network checkpoint of this or an older format, checked to hold together
/// ([`NetCheckpoint::check`]).
pub fn load(path: &Path) -> Result<NetCheckpoint> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    from_bytes(&bytes, path)
}

/// [`load`] of a checkpoint's bytes (where there are no files, as in a web page); `path` names
/// them in errors.
pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<NetCheckpoint> {
    let ck = decode(bytes, path)?;
    ck.check()
        .map_err(|e| Error::invalid(format!("{}: corrupt checkpoint: {e}", path.display())))?;
    Ok(ck)
}

impl NetCheckpoint {
    /// What a checkpoint that decoded must still hold true before a trainer or player uses it
    /// (a damaged file can decode to anything): its memory stores its input and holds together,
    /// the backward-update cursor fits the memory, and each game in progress plays its own open
    /// episode. The networks are checked as they are loaded.
    pub fn check(&self) -> std::result::Result<(), String> {
        self.replay.check(self.input)?;
        self.ebu.check(&self.replay)?;
        let mut episodes: Vec<u64> = self.players.iter().map(Player::episode).collect();
        for &id in &episodes {
            if self
                .replay
                .index_of(id)
                .is_some_and(|ep| !self.replay.is_open(ep))
            {
                return Err(format!(
                    "a game in progress plays the finished episode {id}"
                ));
            }
        }
        episodes.sort_unstable();
        if episodes.windows(2).any(|w| w[0] == w[1]) {
            return Err("two games in progress play the same episode".into());
        }
        Ok(())
    }

    /// The checkpoint to write again, with `learner`, `replay` and `ebu` in place of its own.
    pub fn written_with<'a>(
        &'a self,
        learner: LearnerRecord,
        replay: &'a Replay,
        ebu: &'a EbuCursor,
    ) -> NetCheckpointRef<'a> {
        NetCheckpointRef {
            agent: self.agent,
            mode: self.mode,
            input: self.input,
            episode: self.episode,
            total_steps: self.total_steps,
            updates: self.updates,
            wall_s: self.wall_s,
            learner,
            rng: &self.rng,
            replay,
            ebu,
            players: &self.players,
            pending: &self.pending,
        }
    }
}

fn decode(bytes: &[u8], path: &Path) -> Result<NetCheckpoint> {
    checkpoint::decode_with(bytes, path, Kind::Network, |version, payload| {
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
                input: Input::Features(FeatureScale::Screen),
                episode: v1.episode,
                total_steps: v1.total_steps,
                updates: v1.updates,
                wall_s: v1.wall_s,
                learner: v1.learner,
                rng: v1.rng,
                course: v1.course,
                replay: v1.replay.upgrade()?,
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
    // A copy (a few hundred KB): the checkpoint's other parts are written as they are.
    let record = ck.learner.clone();
    let learner = if target_network {
        record.target_as_policy().ok_or_else(|| {
            Error::invalid(format!(
                "{}: the checkpoint holds no target network",
                src.display()
            ))
        })?
    } else {
        record.policy_only()
    };
    let (replay, ebu) = (ck.replay.emptied(), EbuCursor::default());
    let small = ck.written_with(learner, &replay, &ebu);
    checkpoint::save(dst, Kind::Network, &small)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agents::net::{NetAgent, NetConfig};
    use crate::agents::{Agent, Counters};
    use crate::sim::EnvConfig;

    #[test]
    fn a_checkpoint_that_decodes_but_does_not_hold_together_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.ckpt");
        let config = NetConfig {
            envs: 2,
            ..NetConfig::default()
        };
        let agent = NetAgent::new(AgentKind::Ffnn, &config, &EnvConfig::default(), 3, 0.1).unwrap();
        agent
            .save(
                &path,
                &Counters::default(),
                &[],
                crate::agents::Contents::Resumable,
            )
            .unwrap();
        assert_eq!(load(&path).unwrap().check(), Ok(()));
        let refused = |f: fn(&mut NetCheckpoint)| {
            let mut ck = load(&path).unwrap();
            f(&mut ck);
            ck.check().unwrap_err()
        };
        let frames = refused(|ck| ck.replay = Replay::new(Input::Frames(4), 10));
        assert!(frames.contains("stores Frames(4)"), "{frames}");
        let twice = refused(|ck| ck.players[1] = ck.players[0].clone());
        assert!(twice.contains("the same episode"), "{twice}");
    }
}
