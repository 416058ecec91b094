//! What `eval`, `watch`, `export` and the examples load from a run folder: the greedy policy of
//! one of its checkpoints, with the run's config.

use std::path::{Path, PathBuf};

use super::finalists::chosen_finalist;
use super::{CHECKPOINT_DIR, FINALIST_DIR, RunDir};
use crate::agents::net::{self, NetAgent, PolicyNet};
use crate::agents::{Agent, AnyPolicy, tabular};
use crate::checkpoint;
use crate::config::EVAL_SEED_BASE;
use crate::config::{AgentConfig, RunConfig};
use crate::error::{Error, Result};
use crate::named::Named as _;

/// A policy loaded from a run folder.
pub struct Loaded {
    /// Its greedy policy.
    pub policy: AnyPolicy,
    /// The run's config (its `policy_net` says which network plays).
    pub config: RunConfig,
    /// Training episodes of the checkpoint.
    pub episode: u64,
    /// The checkpoint it came from.
    pub checkpoint: PathBuf,
    /// Why that checkpoint.
    pub choice: Choice,
}

/// Which checkpoint of a run was taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Choice {
    /// The file named on the command line.
    Given,
    /// `best.ckpt`, the best periodic evaluation's policy, chosen on the courses from
    /// `first_course`.
    Best {
        /// The first validation course.
        first_course: u64,
    },
    /// The finalist with the best second validation, on `courses` courses from `first_course`
    /// at cap `max_score`, among `of` finalists; with `--finalist-cut`, the best of the `cut`
    /// that the first round (on the periodic evaluations' courses) kept.
    Finalist {
        /// The first course of the second validation.
        first_course: u64,
        /// The courses of its last round.
        courses: u32,
        /// Its score cap.
        max_score: u32,
        /// The finalists it chose among.
        of: usize,
        /// The finalists the first of two rounds kept (`--finalist-cut`).
        cut: Option<u32>,
    },
    /// The newest checkpoint (the run has no `best.ckpt`).
    Newest,
}

impl Choice {
    /// A few words for people.
    pub fn describe(self) -> String {
        match self {
            Choice::Given => "the checkpoint given".into(),
            Choice::Best { first_course } if first_course == EVAL_SEED_BASE => {
                "best.ckpt, the best periodic evaluation, chosen on the protocol's courses \
                 (an older run: a figure on them is partly chosen on itself)"
                    .into()
            }
            Choice::Best { first_course } => format!(
                "best.ckpt, the best periodic evaluation on the validation courses from \
                 {first_course}"
            ),
            Choice::Finalist {
                first_course,
                courses,
                max_score,
                of,
                cut: None,
            } => format!(
                "the best of its {of} finalists: its best periodic evaluations, validated again \
                 on {courses} validation courses from {first_course} at cap {max_score}"
            ),
            Choice::Finalist {
                first_course,
                courses,
                max_score,
                of,
                cut: Some(cut),
            } => format!(
                "the best of its {of} finalists in two rounds: its best periodic evaluations, \
                 validated again on the validation courses from {first_course} at cap \
                 {max_score}, then the best {cut} of them on {courses} courses from there"
            ),
            Choice::Newest => "the newest checkpoint".into(),
        }
    }
}

/// The run folder, its config and the checkpoint that `run_or_checkpoint` names: a run folder
/// (its newest checkpoint) or one checkpoint file in one (`RUN/checkpoints/NAME.ckpt`, or a
/// finalist's, `RUN/checkpoints/finalists/NAME.ckpt`).
pub fn checkpoint_in(run_or_checkpoint: &Path) -> Result<(RunDir, RunConfig, PathBuf)> {
    let path = run_or_checkpoint;
    if path.is_file() {
        let named = |d: &Path, name: &str| d.file_name().is_some_and(|n| n == name);
        let mut dir = path
            .parent()
            .filter(|_| path.extension().is_some_and(|x| x == "ckpt"));
        if dir.is_some_and(|d| named(d, FINALIST_DIR)) {
            dir = dir.and_then(Path::parent);
        }
        let dir = dir
            .filter(|d| named(d, CHECKPOINT_DIR))
            .and_then(Path::parent);
        let Some(dir) = dir else {
            return Err(Error::invalid(format!(
                "{}: not a run folder, nor a checkpoint file in one (RUN/{CHECKPOINT_DIR}/*.ckpt)",
                path.display()
            )));
        };
        let (run, config) = RunDir::open(dir)?;
        return Ok((run, config, path.to_owned()));
    }
    let (run, config) = RunDir::open(path)?;
    match run.latest_checkpoint()? {
        Some((_, p)) => Ok((run, config, p)),
        None => Err(Error::invalid(format!(
            "{}: the run has no checkpoint yet",
            path.display()
        ))),
    }
}

/// The greedy policy of a run folder's newest checkpoint, or of one checkpoint file in a run
/// folder. `net` overrides the run's `policy_net` (the config returned says which was used).
pub fn load_policy(run_or_checkpoint: &Path, net: Option<PolicyNet>) -> Result<Loaded> {
    let (_, config, path) = checkpoint_in(run_or_checkpoint)?;
    let choice = if run_or_checkpoint.is_file() {
        Choice::Given
    } else {
        Choice::Newest
    };
    load_from(config, path, choice, net)
}

/// The run's chosen policy: of a run folder, its best finalist where it has validated them
/// again (`--finalists`, at the run's end), else its `best.ckpt` where it has one (the best
/// periodic evaluation), else its newest checkpoint; or the checkpoint file given.
pub fn load_chosen(run_or_checkpoint: &Path, net: Option<PolicyNet>) -> Result<Loaded> {
    if run_or_checkpoint.is_dir() {
        let (run, config) = RunDir::open(run_or_checkpoint)?;
        if let Some((path, row, of)) = chosen_finalist(&run, &config)? {
            let choice = Choice::Finalist {
                first_course: config.evaluation.first_course,
                courses: row.episodes,
                max_score: row.cap,
                of,
                cut: config.evaluation.finalists.and_then(|f| f.cut),
            };
            return load_from(config, path, choice, net);
        }
        let best = run.best_checkpoint_path();
        if best.is_file() {
            let choice = Choice::Best {
                first_course: config.evaluation.first_course,
            };
            return load_from(config, best, choice, net);
        }
    }
    load_policy(run_or_checkpoint, net)
}

pub(super) fn load_from(
    config: RunConfig,
    path: PathBuf,
    choice: Choice,
    net: Option<PolicyNet>,
) -> Result<Loaded> {
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let (policy, config, episode) = policy_from_bytes(config, &bytes, &path, net)?;
    Ok(Loaded {
        policy,
        config,
        episode,
        checkpoint: path,
        choice,
    })
}

/// The greedy policy of a run's checkpoint, given as bytes (`path` names them in errors), the
/// run's config (its `policy_net` replaced by `net`, if given) and the checkpoint's episode: what
/// every loader above reads a file into, and what a web page gives from files dropped on it.
pub fn policy_from_bytes(
    mut config: RunConfig,
    bytes: &[u8],
    path: &Path,
    net: Option<PolicyNet>,
) -> Result<(AnyPolicy, RunConfig, u64)> {
    let (agent, seed, flap_prob, env) = (
        config.agent,
        config.seed,
        config.flap_prob,
        config.train_env(),
    );
    let (policy, episode) = match &mut config.family {
        AgentConfig::Tabular(t) => {
            let (p, episode) = tabular::policy_from_bytes(bytes, path, agent, t, flap_prob)?;
            (AnyPolicy::Tabular(p), episode)
        }
        AgentConfig::Network(n) => {
            if let Some(net) = net {
                n.policy_net = net;
            }
            let ck = net::checkpoint::from_bytes(bytes, path)?;
            let (me, counters, _) =
                NetAgent::from_checkpoint(ck, path, agent, n, &env, seed, flap_prob)?;
            (me.policy(), counters.episode)
        }
    };
    Ok((policy, config, episode))
}

/// Copies a run's config and one checkpoint (the chosen one: [`load_chosen`]) into a new run folder
/// `out`, without the replay memory of a network checkpoint: a small folder to ship or share,
/// that `eval`, `watch` and `--resume` accept. A network's policy is the one `net` names (default:
/// the run's `policy_net`), written as the exported checkpoint's only network.
pub fn export(run_or_checkpoint: &Path, out: &Path, net: Option<PolicyNet>) -> Result<PathBuf> {
    let loaded = load_chosen(run_or_checkpoint, None)?;
    let (config, src) = (loaded.config, loaded.checkpoint);
    let target_network = match config.net() {
        Some(n) => net.unwrap_or(n.policy_net) == PolicyNet::Target,
        None if net == Some(PolicyNet::Target) => {
            return Err(Error::invalid(format!(
                "{}: a {} agent has no target network",
                src.display(),
                config.agent.name()
            )));
        }
        None => false,
    };
    let dst_run = RunDir::create(out, &config)?;
    let dst = dst_run.checkpoint_path(loaded.episode);
    let written = if config.net().is_some() {
        net::checkpoint::write_policy_only(&src, &dst, target_network)
    } else {
        std::fs::read(&src)
            .map_err(|e| Error::io(&src, e))
            .and_then(|bytes| checkpoint::write_atomic(&dst, &bytes))
    };
    if let Err(e) = written {
        // The folder was created (or found empty) just above: leave nothing half-made.
        let _ = std::fs::remove_dir_all(out);
        return Err(e);
    }
    Ok(dst)
}
