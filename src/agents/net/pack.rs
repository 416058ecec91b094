//! Packed checkpoints: a network checkpoint without its replay memory's observations, which are
//! played again from the memory's actions on the course they came from.
//!
//! A CNN run's checkpoint is ~1.3 GB, almost all of it the 200,000 frames of its memory; packed,
//! it is its networks, Adam's state, the memory's actions and rewards and one count per episode
//! (a few MB), small enough to carry to another machine or keep in git. The frames are the
//! simulator's own rendering of the games the memory recorded, so they can be made again: one
//! env's episodes are played one after another on one course, each from where the one before it
//! left the course's generator, and the game in progress says where the newest one stands. A
//! pack counts the generator draws each episode made (found by playing it again and comparing
//! every observation with the memory's), and an unpack rewinds the course by those counts and
//! plays the episodes again. The unpacked checkpoint is checked against the original's length
//! and checksum, so it is the original, byte for byte, or no file at all.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::checkpoint::{NetCheckpoint, NetCheckpointRef};
use super::replay::Replay;
use crate::checkpoint::{self, FORMAT_VERSION, Kind};
use crate::error::{Error, Result};
use crate::replay::{Element, EpisodeReplay};
use crate::sim::{Action, Course, Env, EnvConfig, FRAME_LEN, Game, render_frame};

/// What a packed checkpoint holds beside the checkpoint without its observations.
#[derive(Debug, Serialize, Deserialize)]
struct Origin {
    /// Frames a step played (the games' envs leave it out of checkpoints).
    frame_skip: u32,
    /// Generator draws of each stored episode, oldest first: from the course before its game
    /// began to the course after its last step (the newest: the game in progress as it stands).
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
    /// Bytes of the whole checkpoint (its payload).
    pub full_bytes: u64,
}

/// Packs the network checkpoint `src` (this flapai's format, one env on a random course) into
/// `dst`: every observation of its memory is played again from the course and compared before
/// anything is written. `frame_skip` is the run's (its config's `env.frame_skip`).
pub fn pack(src: &Path, dst: &Path, frame_skip: u32) -> Result<PackSummary> {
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
    drop(bytes);
    let config = game_config(&ck, frame_skip).map_err(bad)?;
    let end = ck.players[0].env().course().clone();
    let draws = match &ck.replay {
        Replay::Features(scale, m) => {
            let scale = *scale;
            count_draws(m, &config, end, &ck, &|g: &Game, out: &mut Vec<f32>| {
                out.extend_from_slice(&scale.scale(g.features()))
            })
        }
        Replay::Frames(m) => count_draws(m, &config, end, &ck, &frame_of),
    }
    .map_err(bad)?;
    let summary = PackSummary {
        episodes: ck.replay.episodes(),
        transitions: ck.replay.len(),
        full_bytes: len,
    };
    match &mut ck.replay {
        Replay::Features(_, m) => m.drop_observations(),
        Replay::Frames(m) => m.drop_observations(),
    }
    let origin = Origin {
        frame_skip,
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
    Ok(summary)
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
    if origin.draws.len() != ck.replay.episodes() {
        return Err(bad(format!(
            "corrupt packed checkpoint: {} draw counts for {} episodes",
            origin.draws.len(),
            ck.replay.episodes()
        )));
    }
    let end = ck.players[0].env().course().clone();
    let game = ck.players[0].env().game().clone();
    match &mut ck.replay {
        Replay::Features(scale, m) => {
            let scale = *scale;
            regenerate(m, &config, end, &game, &origin.draws, &|g: &Game, out| {
                out.extend_from_slice(&scale.scale(g.features()))
            })
        }
        Replay::Frames(m) => regenerate(m, &config, end, &game, &origin.draws, &frame_of),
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
        full_bytes: len,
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

/// The env the checkpoint's games are played in, and a check that a pack can replay them: one
/// env, a random course, its game in progress the memory's newest episode.
fn game_config(ck: &NetCheckpoint, frame_skip: u32) -> std::result::Result<EnvConfig, String> {
    let [player] = ck.players.as_slice() else {
        return Err(format!(
            "the checkpoint plays {} envs: only a run of one env (--envs 1) can be packed",
            ck.players.len()
        ));
    };
    let mut env = player.env().clone();
    if env.course().list_len().is_some() {
        return Err("the run trains on a list of gaps: only random courses can be packed".into());
    }
    let newest = ck.replay.episodes().checked_sub(1);
    if newest.map(|ep| ck.replay.episode_id(ep)) != Some(player.episode()) {
        return Err("the game in progress does not play the memory's newest episode".into());
    }
    env.set_frame_skip(frame_skip);
    Ok(env.config().clone())
}

/// The checkpoint to write as it is.
fn borrowed(ck: &NetCheckpoint) -> NetCheckpointRef<'_> {
    ck.written_with(ck.learner.clone(), &ck.replay, &ck.ebu)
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

/// The generator draws of each episode of `memory`, found newest first from the course `end` of
/// the game in progress: for each, the rewind whose replay gives back every observation and ends
/// at the course the next episode began from.
fn count_draws<E: Element>(
    memory: &EpisodeReplay<E>,
    config: &EnvConfig,
    mut end: Course,
    ck: &NetCheckpoint,
    observe: &impl Fn(&Game, &mut Vec<E>),
) -> std::result::Result<Vec<u64>, String> {
    let game = ck.players[0].env().game();
    let newest = memory.episodes() - 1;
    let mut draws = vec![0; memory.episodes()];
    for ep in (0..memory.episodes()).rev() {
        let (actions, _, _) = memory.record(ep);
        let frames = actions.len() as u64 * u64::from(config.frame_skip);
        // Three gaps for the first pipes, at most one a frame after, a few rejected draws.
        let most = 3 + frames + 64;
        let found = (3..=most).find_map(|j| {
            let start = end.rewound(j)?;
            let p = play(
                config,
                start.clone(),
                actions,
                observe,
                Some(memory.observations(ep)),
            )?;
            let ok =
                p.env.course() == &end && matches(&p, memory, ep, (ep == newest).then_some(game));
            ok.then_some((j, start))
        });
        let Some((j, start)) = found else {
            return Err(format!(
                "replay episode {ep} of {} (of {} steps) is not a game of its course played again: \
                 the memory was cut by its bound, or written by another build of the game",
                memory.episodes(),
                actions.len()
            ));
        };
        draws[ep] = j;
        end = start;
    }
    Ok(draws)
}

/// Gives every episode of `memory` its observations again, played from the course `end` of the
/// game in progress rewound by each episode's `draws`.
fn regenerate<E: Element>(
    memory: &mut EpisodeReplay<E>,
    config: &EnvConfig,
    mut end: Course,
    game: &Game,
    draws: &[u64],
    observe: &impl Fn(&Game, &mut Vec<E>),
) -> std::result::Result<(), String> {
    let newest = memory.episodes() - 1;
    for ep in (0..memory.episodes()).rev() {
        let start = end
            .rewound(draws[ep])
            .ok_or("corrupt packed checkpoint: a rewind")?;
        let (actions, _, _) = memory.record(ep);
        let played = play(config, start.clone(), actions, observe, None)
            .filter(|p| {
                p.env.course() == &end && matches(p, memory, ep, (ep == newest).then_some(game))
            })
            .ok_or_else(|| format!("replay episode {ep} does not play again as it was recorded"))?;
        memory.set_observations(ep, played.obs)?;
        end = start;
    }
    Ok(())
}
