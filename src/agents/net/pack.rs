//! Packed checkpoints: a network checkpoint without its replay memory's observations, which are
//! played again from the memory's actions on the course they came from.
//!
//! A CNN run's checkpoint is ~1.3 GB, almost all of it the 200,000 frames of its memory; packed,
//! it is its networks, Adam's state, the memory's actions and rewards and one count per episode
//! (a few MB), small enough to carry to another machine or keep in git. The frames are the
//! simulator's own rendering of the games the memory recorded, so they can be made again: an
//! env's episodes are played one after another on its one course, each from where the one
//! before it left the course's generator, and the env's game in progress says where its newest
//! one stands. A pack finds, for each episode, newest first, the env that played it and the
//! generator draws it made (by playing it again and comparing every observation with the
//! memory's), and an unpack rewinds each env's course by those counts and plays the episodes
//! again. The unpacked checkpoint is checked against the original's length
//! and checksum, so it is the original, byte for byte, or no file at all.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::checkpoint::{NetCheckpoint, NetCheckpointRef};
use super::replay::Replay;
use crate::agents::FeatureScale;
use crate::checkpoint::{self, FORMAT_VERSION, Kind};
use crate::error::{Error, Result};
use crate::replay::{Element, EpisodeReplay};
use crate::sim::{Action, Course, Env, EnvConfig, FRAME_LEN, Game, render_frame};

/// What a packed checkpoint holds beside the checkpoint without its observations.
#[derive(Debug, Serialize, Deserialize)]
struct Origin {
    /// Frames a step played (the games' envs leave it out of checkpoints).
    frame_skip: u32,
    /// The env that played each stored episode, oldest first.
    envs: Vec<u32>,
    /// Generator draws of each stored episode: from its env's course before its game began to
    /// the course after its last step (an env's newest: its game in progress as it stands).
    draws: Vec<u64>,
    /// The original checkpoint's payload length and CRC-32: what the unpacked one must match.
    len: u64,
    crc: u32,
}

#[derive(Serialize)]
struct PackedRef<'a> {
    origin: &'a Origin,
    checkpoint: NetCheckpointRef<'a>,
}

#[derive(Deserialize)]
struct Packed {
    origin: Origin,
    checkpoint: NetCheckpoint,
}

/// What [`pack`] and [`unpack`] did.
#[derive(Clone, Copy, Debug)]
pub struct PackSummary {
    /// Episodes in the replay memory.
    pub episodes: usize,
    /// Transitions in the replay memory.
    pub transitions: usize,
    /// Bytes of the whole checkpoint file.
    pub full_bytes: u64,
}

/// Packs the network checkpoint `src` (this flapai's format, on random courses) into
/// `dst`: every observation of its memory is played again from the course and compared before
/// anything is written. `frame_skip` is the run's (its config's `env.frame_skip`). None, with
/// nothing written, for a checkpoint whose memory is empty (an export's policy): there is
/// nothing to pack, and the file is small as it is.
pub fn pack(src: &Path, dst: &Path, frame_skip: u32) -> Result<Option<PackSummary>> {
    let bytes = std::fs::read(src).map_err(|e| Error::io(src, e))?;
    let bad = |what: String| Error::invalid(format!("{}: {what}", src.display()));
    let (version, len, crc) = checkpoint::header(&bytes)
        .ok_or_else(|| bad("not a flapai checkpoint (wrong magic bytes or too short)".into()))?;
    if version != FORMAT_VERSION {
        return Err(bad(format!(
            "checkpoint format {version}: only format {FORMAT_VERSION} can be packed (resume the \
             run once with this flapai to rewrite it)"
        )));
    }
    let mut ck = super::checkpoint::from_bytes(&bytes, src)?;
    if ck.replay.is_empty() {
        return Ok(None);
    }
    let full_bytes = bytes.len() as u64;
    drop(bytes);
    let config = game_config(&ck, frame_skip).map_err(bad)?;
    let (envs, draws) = match &ck.replay {
        Replay::Features(scale, m) => count_draws(m, &config, &ck, &features_of(*scale)),
        Replay::Frames(m) => count_draws(m, &config, &ck, &frame_of),
    }
    .map_err(bad)?;
    let summary = PackSummary {
        episodes: ck.replay.episodes(),
        transitions: ck.replay.len(),
        full_bytes,
    };
    match &mut ck.replay {
        Replay::Features(_, m) => m.drop_observations(),
        Replay::Frames(m) => m.drop_observations(),
    }
    let origin = Origin {
        frame_skip,
        envs,
        draws,
        len,
        crc,
    };
    let packed = PackedRef {
        origin: &origin,
        checkpoint: borrowed(&ck),
    };
    refuse_existing(dst)?;
    checkpoint::save(dst, Kind::PackedNetwork, &packed)?;
    Ok(Some(summary))
}

/// Writes the checkpoint packed in `src` to `dst` (which must not exist), whole: its memory's
/// observations played again, the result checked against the original's length and checksum.
pub fn unpack(src: &Path, dst: &Path) -> Result<PackSummary> {
    let bad = |what: String| Error::invalid(format!("{}: {what}", src.display()));
    let Packed {
        origin,
        checkpoint: mut ck,
    } = checkpoint::load(src, Kind::PackedNetwork)?;
    let config = game_config(&ck, origin.frame_skip).map_err(bad)?;
    let episodes = ck.replay.episodes();
    let players = ck.players.len();
    if origin.draws.len() != episodes
        || origin.envs.len() != episodes
        || origin.envs.iter().any(|&i| i as usize >= players)
    {
        return Err(bad(format!(
            "corrupt packed checkpoint: {} draw counts and {} envs for {episodes} episodes of \
             {players} envs",
            origin.draws.len(),
            origin.envs.len()
        )));
    }
    let games = Games::of(&ck);
    match &mut ck.replay {
        Replay::Features(scale, m) => regenerate(m, &config, games, &origin, &features_of(*scale)),
        Replay::Frames(m) => regenerate(m, &config, games, &origin, &frame_of),
    }
    .map_err(bad)?;
    ck.check()
        .map_err(|e| bad(format!("the unpacked memory does not hold together: {e}")))?;
    let bytes = checkpoint::encode(Kind::Network, &borrowed(&ck))?;
    let (_, len, crc) = checkpoint::header(&bytes).expect("a checkpoint just encoded");
    if (len, crc) != (origin.len, origin.crc) {
        return Err(bad(format!(
            "unpacked, it is not the checkpoint that was packed ({len} bytes, CRC {crc:08x}; \
             the original: {} bytes, CRC {:08x})",
            origin.len, origin.crc
        )));
    }
    refuse_existing(dst)?;
    checkpoint::write_atomic(dst, &bytes)?;
    Ok(PackSummary {
        episodes: ck.replay.episodes(),
        transitions: ck.replay.len(),
        full_bytes: bytes.len() as u64,
    })
}

fn refuse_existing(dst: &Path) -> Result<()> {
    if dst.exists() {
        return Err(Error::invalid(format!(
            "{} exists: give a new file",
            dst.display()
        )));
    }
    Ok(())
}

/// The env the checkpoint's games are played in, and a check that a pack can replay them:
/// random courses, each game in progress an open episode of the memory.
fn game_config(ck: &NetCheckpoint, frame_skip: u32) -> std::result::Result<EnvConfig, String> {
    let Some(first) = ck.players.first() else {
        return Err("the checkpoint holds no game in progress (an older format)".into());
    };
    for p in &ck.players {
        if p.env().course().list_len().is_some() {
            return Err(
                "the run trains on a list of gaps: only random courses can be packed".into(),
            );
        }
        if ck
            .replay
            .index_of(p.episode())
            .is_none_or(|ep| !ck.replay.is_open(ep))
        {
            return Err("a game in progress plays no open episode of the memory".into());
        }
    }
    let mut env = first.env().clone();
    env.set_frame_skip(frame_skip);
    Ok(env.config().clone())
}

/// Each env's course and game as they stand, and the open episode it plays.
struct Games {
    ends: Vec<Course>,
    games: Vec<Game>,
    open: Vec<u64>,
}

impl Games {
    fn of(ck: &NetCheckpoint) -> Games {
        Games {
            ends: ck
                .players
                .iter()
                .map(|p| p.env().course().clone())
                .collect(),
            games: ck.players.iter().map(|p| p.env().game().clone()).collect(),
            open: ck.players.iter().map(|p| p.episode()).collect(),
        }
    }

    /// The env whose game in progress is episode `id`, if one is.
    fn playing(&self, id: u64) -> Option<usize> {
        self.open.iter().position(|&o| o == id)
    }
}

/// The checkpoint to write as it is.
fn borrowed(ck: &NetCheckpoint) -> NetCheckpointRef<'_> {
    ck.written_with(ck.learner.clone(), &ck.replay, &ck.ebu)
}

/// Appends the game's features, scaled as the memory stores them, to `out`.
fn features_of(scale: FeatureScale) -> impl Fn(&Game, &mut Vec<f32>) {
    move |game, out| out.extend_from_slice(&scale.scale(game.features()))
}

/// Appends the game's 80 x 80 frame to `out`.
fn frame_of(game: &Game, out: &mut Vec<u8>) {
    let n = out.len();
    out.resize(n + FRAME_LEN, 0);
    render_frame(game, &mut out[n..]);
}

/// An episode played again.
struct Played<E> {
    obs: Vec<E>,
    rewards: Vec<f32>,
    terminal: bool,
    env: Env,
}

/// Plays `actions` in a new game on `course`, recording each observation; `None` where the game
/// ends before the actions do, or where `expect` is given and an observation differs from it
/// (stopped there: most wrong courses differ within a few frames).
fn play<E: Element>(
    config: &EnvConfig,
    course: Course,
    actions: &[u8],
    observe: &impl Fn(&Game, &mut Vec<E>),
    expect: Option<&[E]>,
) -> Option<Played<E>> {
    let mut env = Env::from_course(config.clone(), course);
    let mut obs = Vec::with_capacity(expect.map_or(0, <[E]>::len));
    // Whether the observation just appended (from `from` on) differs from the expected one.
    let differs = |obs: &[E], from: usize| {
        expect.is_some_and(|x| x.get(from..obs.len()) != Some(&obs[from..]))
    };
    observe(env.game(), &mut obs);
    if differs(&obs, 0) {
        return None;
    }
    let (mut rewards, mut terminal) = (Vec::with_capacity(actions.len()), false);
    for &a in actions {
        if env.is_over() {
            return None;
        }
        let step = env.step(Action::from_index(a as usize));
        rewards.push(step.reward);
        terminal = step.terminated;
        let from = obs.len();
        observe(env.game(), &mut obs);
        if differs(&obs, from) {
            return None;
        }
    }
    Some(Played {
        obs,
        rewards,
        terminal,
        env,
    })
}

/// Whether an episode played again is the one the memory holds: the same rewards and death, over
/// where the memory closed it, and (the game in progress) the same game.
fn matches<E>(p: &Played<E>, memory: &EpisodeReplay<E>, ep: usize, game: Option<&Game>) -> bool
where
    E: Element,
{
    let (_, rewards, terminal) = memory.record(ep);
    let finished = !memory.is_open(ep);
    p.rewards == rewards
        && p.terminal == terminal
        && p.env.is_over() == finished
        && game.is_none_or(|g| p.env.game() == g)
}

/// The env and generator draws of each episode of `memory`, found newest first from the
/// courses of the games in progress: for each, the env and rewind whose replay gives back every
/// observation and ends at the course that env's next episode began from.
fn count_draws<E: Element>(
    memory: &EpisodeReplay<E>,
    config: &EnvConfig,
    ck: &NetCheckpoint,
    observe: &impl Fn(&Game, &mut Vec<E>),
) -> std::result::Result<(Vec<u32>, Vec<u64>), String> {
    let mut games = Games::of(ck);
    let (mut envs, mut draws) = (vec![0; memory.episodes()], vec![0; memory.episodes()]);
    for ep in (0..memory.episodes()).rev() {
        let (actions, _, _) = memory.record(ep);
        let frames = actions.len() as u64 * u64::from(config.frame_skip);
        // Three gaps for the first pipes, at most one a frame after, a few rejected draws.
        let most = 3 + frames + 64;
        // A game in progress is its env's; a finished episode may be any env's.
        let playing = games.playing(memory.episode_id(ep));
        let candidates: Vec<usize> = match playing {
            Some(i) => vec![i],
            None => (0..games.ends.len()).collect(),
        };
        let expect = Some(memory.observations(ep));
        let found = candidates.into_iter().find_map(|i| {
            let end = &games.ends[i];
            let game = playing.map(|i| &games.games[i]);
            (3..=most).find_map(|j| {
                let start = end.rewound(j)?;
                let p = play(config, start.clone(), actions, observe, expect)?;
                let ok = p.env.course() == end && matches(&p, memory, ep, game);
                ok.then_some((i, j, start))
            })
        });
        let Some((i, j, start)) = found else {
            return Err(format!(
                "replay episode {ep} of {} (of {} steps) is not a game of its course played again: \
                 the memory was cut by its bound, or written by another build of the game",
                memory.episodes(),
                actions.len()
            ));
        };
        (envs[ep], draws[ep]) = (i as u32, j);
        games.ends[i] = start;
    }
    Ok((envs, draws))
}

/// Gives every episode of `memory` its observations again, played from its env's course as the
/// games in progress left it, rewound by the draws of that env's later episodes and its own.
fn regenerate<E: Element>(
    memory: &mut EpisodeReplay<E>,
    config: &EnvConfig,
    mut games: Games,
    origin: &Origin,
    observe: &impl Fn(&Game, &mut Vec<E>),
) -> std::result::Result<(), String> {
    for ep in (0..memory.episodes()).rev() {
        let i = origin.envs[ep] as usize;
        let end = &games.ends[i];
        let start = end
            .rewound(origin.draws[ep])
            .ok_or("corrupt packed checkpoint: a rewind")?;
        let (actions, _, _) = memory.record(ep);
        let game = games
            .playing(memory.episode_id(ep))
            .map(|k| &games.games[k]);
        let played = play(config, start.clone(), actions, observe, None)
            .filter(|p| p.env.course() == end && matches(p, memory, ep, game))
            .ok_or_else(|| format!("replay episode {ep} does not play again as it was recorded"))?;
        memory.set_observations(ep, played.obs)?;
        games.ends[i] = start;
    }
    Ok(())
}
