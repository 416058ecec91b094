//! The one training loop, for every agent (CleanRL's `dqn.py` read top to bottom): play to the
//! agent's next stopping point, record the episodes that ended, evaluate and checkpoint when
//! due, show progress; on Ctrl-C, checkpoint and stop. Starting a run ([`train_new`]) and
//! continuing one ([`train_resume`]) differ only in where the agent and its counters come from.

mod episode_log;

use std::fs;
use std::io::IsTerminal;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

use crate::platform::signal::{STOP, install_stop_handler};
pub use episode_log::TrainOutcome;

use crate::agents::net::{NetAgent, Replay};
use crate::agents::tabular::TabularAgent;
use crate::agents::{Agent, Contents, Counters, Ended};
use crate::config::{AgentConfig, RunConfig, Schedule};
use crate::error::{Error, Result};
use crate::eval::{EVAL_SEED_BASE, EvalReport, evaluate};
use crate::metrics::{EpisodeRow, EvalRow, read_rows, rewrite_rows};
use crate::run::{FolderLock, RunDir, validate_finalists};
use crate::timing::{Part, Stopwatch, Timings, time};
use episode_log::{EpisodeLog, Saved, progress_bar};

/// Starts a new run in `dir` (refused if it exists and is not empty).
pub fn train_new(config: &RunConfig, dir: &Path, show_progress: bool) -> Result<TrainOutcome> {
    config.validate()?;
    check_memory(config)?;
    let (agent, counters, pending) = agent_of(config, None)?;
    fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let _held = FolderLock::acquire(dir, "flapai train")?;
    let run = RunDir::create(dir, config)?;
    run_loop(&run, config, agent, counters, pending, show_progress)
}

/// A run's length as asked for (`--episodes`, `--total-steps`): the totals to reach, each over
/// the run's own config's where not given. A resume's new length, and a seeds experiment's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Length {
    /// Training episodes (none: the config's).
    pub episodes: Option<u64>,
    /// Env steps of the finished episodes (`--total-steps`; none: the config's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub total_steps: Option<u64>,
}

impl Length {
    /// The `flapai train` flags of a length, in the order [`Length::flags`] writes them.
    pub const FLAGS: [&str; 2] = ["--episodes", "--total-steps"];

    /// The length that asks for exactly `schedule`.
    pub fn of(schedule: &Schedule) -> Length {
        Length {
            episodes: Some(schedule.episodes),
            total_steps: schedule.total_steps,
        }
    }

    /// `n` episodes in total.
    pub fn episodes(n: u64) -> Length {
        Length {
            episodes: Some(n),
            total_steps: None,
        }
    }

    /// `schedule` with this length's totals over its own.
    pub fn applied_to(self, schedule: &Schedule) -> Schedule {
        Schedule {
            episodes: self.episodes.unwrap_or(schedule.episodes),
            total_steps: self.total_steps.or(schedule.total_steps),
        }
    }

    /// The `flapai train` flags that ask for this length.
    pub fn flags(self) -> Vec<String> {
        let mut flags = Vec::new();
        for (name, value) in Self::FLAGS
            .into_iter()
            .zip([self.episodes, self.total_steps])
        {
            if let Some(n) = value {
                flags.extend([name.to_owned(), n.to_string()]);
            }
        }
        flags
    }
}

/// In words, for messages: "1500 episodes", "2000000 env steps", "the preset's length".
impl std::fmt::Display for Length {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.episodes, self.total_steps) {
            (None, None) => write!(f, "the preset's length"),
            (Some(e), None) => write!(f, "{e} episodes"),
            (None, Some(n)) => write!(f, "{n} env steps"),
            (Some(e), Some(n)) => write!(f, "{n} env steps (at most {e} episodes)"),
        }
    }
}

/// Continues the run in `dir` up to `length` in total (or its config's).
pub fn train_resume(dir: &Path, length: Length, show_progress: bool) -> Result<TrainOutcome> {
    let (run, mut config) = RunDir::open(dir)?;
    // Before anything is touched: a live trainer's files are its own.
    let _held = FolderLock::acquire(dir, "flapai train --resume")?;
    let schedule = length.applied_to(&config.schedule);
    let relength = schedule != config.schedule;
    if relength {
        config.schedule = schedule;
        config.validate()?;
    }
    check_memory(&config)?;
    run.remove_interrupted_writes()?;
    let latest = run.latest_checkpoint()?;
    let (agent, counters, pending) = agent_of(&config, latest.as_ref().map(|l| l.1.as_path()))?;
    // Rows written after the checkpoint belong to episodes that will be played again.
    let n = counters.episode;
    let rows: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
    // Metrics reach the disk before the checkpoint that covers them: fewer is damage.
    let before = rows.iter().filter(|r| r.episode <= n).count() as u64;
    if before < n {
        return Err(Error::invalid(format!(
            "{}: {before} rows for the {n} episodes of the newest checkpoint: the metrics \
             file was deleted, truncated or replaced; restore it, or start a new run",
            run.metrics_path().display()
        )));
    }
    if rows.iter().any(|r| r.episode > n) || rows.len() as u64 != n {
        let kept: Vec<EpisodeRow> = rows.into_iter().filter(|r| r.episode <= n).collect();
        rewrite_rows(&run.metrics_path(), &kept)?;
    }
    for path in [run.eval_path(), run.finalists_path()] {
        let evals: Vec<EvalRow> = read_rows(&path)?;
        if evals.iter().any(|r| r.episode > n) {
            let kept: Vec<EvalRow> = evals.into_iter().filter(|r| r.episode <= n).collect();
            rewrite_rows(&path, &kept)?;
        }
    }
    // The run's config says how long it is: a later plain --resume, `flapai eval` and the
    // exported models read the new length.
    if relength {
        run.save_config(&config)?;
    }
    run_loop(&run, &config, agent, counters, pending, show_progress)
}

/// The config's agent, fresh or from the checkpoint at `from`, with its counters and the rows
/// of episodes that ended past the run's target.
type Resumed = (Box<dyn Agent>, Counters, Vec<Ended>);

fn agent_of(config: &RunConfig, from: Option<&Path>) -> Result<Resumed> {
    let (agent, env, seed, p) = (
        config.agent,
        config.train_env(),
        config.seed,
        config.flap_prob,
    );
    let fresh = Counters::default();
    Ok(match (&config.family, from) {
        (AgentConfig::Tabular(t), None) => (
            Box::new(TabularAgent::new(agent, t, &env, seed, p)?),
            fresh,
            Vec::new(),
        ),
        (AgentConfig::Tabular(t), Some(path)) => {
            let (a, counters) = TabularAgent::load(path, agent, t, &env, p)?;
            (Box::new(a), counters, Vec::new())
        }
        (AgentConfig::Network(n), None) => (
            Box::new(NetAgent::new(agent, n, &env, seed, p)?),
            fresh,
            Vec::new(),
        ),
        (AgentConfig::Network(n), Some(path)) => {
            let (a, counters, pending) = NetAgent::load(path, agent, n, &env, seed, p)?;
            (Box::new(a), counters, pending)
        }
    })
}

/// Refuses a run whose replay memory, when full, cannot fit in this machine's memory (it would
/// die hours later), with the figures.
fn check_memory(config: &RunConfig) -> Result<()> {
    let Some(n) = config.net() else {
        return Ok(());
    };
    let need = Replay::bytes_when_full(n.input(config.agent), n.replay_capacity);
    let Some(have) = memory_bytes() else {
        return Ok(());
    };
    if need > have {
        let gb = |b: u64| b as f64 / (1u64 << 30) as f64;
        return Err(Error::invalid(format!(
            "--replay-capacity {} needs {:.1} GiB of memory when full, and this machine has {:.1} \
             GiB: choose a smaller --replay-capacity",
            n.replay_capacity,
            gb(need),
            gb(have)
        )));
    }
    Ok(())
}

/// This machine's memory (`MemTotal` in `/proc/meminfo`), where it can be read.
fn memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The run's own evaluation of its policy: `evaluation.episodes` courses capped at
/// `evaluation.max_score`, from `first_course` (periodic: the validation block; final: the
/// protocol's courses).
fn evaluate_now(agent: &dyn Agent, config: &RunConfig, first_course: u64) -> EvalReport {
    let e = &config.evaluation;
    let env = config.train_env();
    evaluate(&agent.policy(), &env, first_course, e.episodes, e.max_score)
}

/// Writes the agent's checkpoint of this moment (and prunes old ones), or the policy of the
/// run's best model so far (`checkpoints/best.ckpt`, kept beside the latest) or of a finalist.
fn save(
    run: &RunDir,
    agent: &dyn Agent,
    counters: &Counters,
    pending: &[Ended],
    saved: Saved,
) -> Result<()> {
    run.ensure_checkpoint_dir()?;
    match saved {
        Saved::Best => {
            let path = run.best_checkpoint_path();
            return agent.save(&path, counters, pending, Contents::Policy);
        }
        Saved::Finalist => {
            run.ensure_finalist_dir()?;
            let path = run.finalist_path(counters.episode);
            return agent.save(&path, counters, pending, Contents::Policy);
        }
        Saved::Latest => {}
    }
    agent.save(
        &run.checkpoint_path(counters.episode),
        counters,
        pending,
        Contents::Resumable,
    )?;
    run.prune_checkpoints()
}

/// The loop.
fn run_loop(
    run: &RunDir,
    config: &RunConfig,
    mut agent: Box<dyn Agent>,
    mut counters: Counters,
    mut pending: Vec<Ended>,
    show_progress: bool,
) -> Result<TrainOutcome> {
    install_stop_handler();
    let schedule = &config.schedule;
    let mut log = EpisodeLog::open(run, config)?;
    let mut progress = Progress::new(schedule, &counters, log.played, show_progress);
    let (session_start, wall_before) = (Stopwatch::start(), counters.wall_s);
    let mut interrupted = false;
    // Where the time goes: the run's earlier processes' (as of its last checkpoint), and this
    // one's, written beside each checkpoint.
    let timings = Timings::read(run.path())?.unwrap_or(Timings {
        since_episode: counters.episode,
        ..Timings::default()
    });
    let zero = Timings::process();
    let save = |saved, counters: &Counters, pending: &[Ended], agent: &dyn Agent| {
        time(Part::Checkpoint, || {
            save(run, agent, counters, pending, saved)
        })?;
        let wall = session_start.seconds();
        timings.plus_process(&zero, wall).write(run.path())
    };

    while !schedule.reached(counters.episode, log.played) {
        if STOP.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        // Play to the agent's next stopping point (episodes that ended in the step that reached
        // an earlier target come first).
        counters.wall_s = wall_before + session_start.seconds();
        let mut ended = std::mem::take(&mut pending);
        if ended.is_empty() {
            ended = agent.play(&mut counters)?;
        }
        counters.wall_s = wall_before + session_start.seconds();

        // Record the episodes that ended.
        let first = counters.episode;
        for e in ended {
            if schedule.reached(counters.episode, log.played) {
                pending.push(e);
                continue;
            }
            counters.episode += 1;
            let row = EpisodeRow {
                episode: counters.episode,
                wall_s: counters.wall_s,
                sps: e.row.steps as f64 / (counters.wall_s - e.wall_start).max(1e-9),
                ..e.row
            };
            time(Part::Logging, || log.record(&row))?;
        }

        // Evaluate and checkpoint when due.
        if counters.episode > first {
            log.after(
                first,
                counters.episode,
                config,
                || {
                    time(Part::Validation, || {
                        evaluate_now(agent.as_ref(), config, config.evaluation.first_course)
                    })
                },
                |saved| save(saved, &counters, &pending, agent.as_ref()),
            )?;
        }
        time(Part::Logging, || {
            progress.show(&counters, &log, || agent.status(&counters))
        });
    }

    progress.bar.finish_and_clear();
    let mut outcome = log.finish(
        &counters,
        interrupted,
        || {
            time(Part::Protocol, || {
                evaluate_now(agent.as_ref(), config, EVAL_SEED_BASE)
            })
        },
        || save(Saved::Latest, &counters, &pending, agent.as_ref()),
    )?;
    // The run has ended: its finalists play again, and the best of them is its chosen model
    // (stopped before the last, `--resume` plays the rest).
    let stop = || STOP.load(Ordering::Relaxed);
    if !outcome.interrupted && !time(Part::Finalists, || validate_finalists(run, config, stop))? {
        outcome.interrupted = true;
    }
    let wall = session_start.seconds();
    timings.plus_process(&zero, wall).write(run.path())?;
    Ok(outcome)
}

/// The progress bar (on a terminal) or a progress line every 10 s (otherwise), in episodes or,
/// for a run of `--total-steps`, in env steps.
struct Progress {
    bar: ProgressBar,
    schedule: Schedule,
    plain: bool,
    last: Instant,
    last_line: Instant,
    /// Env steps and updates at `last`.
    at_last: (u64, u64),
}

impl Progress {
    fn new(schedule: &Schedule, counters: &Counters, played: u64, show: bool) -> Progress {
        let (start, len, unit) = match schedule.total_steps {
            Some(n) => (played, n, "env steps"),
            None => (counters.episode, schedule.episodes, "episodes"),
        };
        Progress {
            bar: progress_bar(len, start, unit, show),
            schedule: schedule.clone(),
            plain: show && !std::io::stderr().is_terminal(),
            last: Instant::now(),
            last_line: Instant::now(),
            at_last: (counters.env_steps, counters.updates),
        }
    }

    /// Updates the display, at most 4 times a second (and at the end).
    fn show(&mut self, c: &Counters, log: &EpisodeLog, status: impl Fn() -> String) {
        let secs = self.last.elapsed().as_secs_f64();
        let done = self.schedule.reached(c.episode, log.played);
        if secs < 0.25 && !done {
            return;
        }
        let (steps, updates) = (c.env_steps - self.at_last.0, c.updates - self.at_last.1);
        let updates = if c.updates > 0 {
            format!(" | {:.0} updates/s", updates as f64 / secs)
        } else {
            String::new()
        };
        let msg = format!(
            "{:.0} env steps/s{updates} | last-100 mean {:.1} max {} | {}",
            steps as f64 / secs,
            log.recent.mean(),
            log.recent.max(),
            status()
        );
        let (position, of) = match self.schedule.total_steps {
            Some(n) => (
                log.played,
                format!("{}, {}/{n} env steps", c.episode, log.played),
            ),
            None => (
                c.episode,
                format!("{}/{}", c.episode, self.schedule.episodes),
            ),
        };
        self.bar.set_position(position);
        self.bar.set_message(msg.clone());
        if self.plain && (self.last_line.elapsed() > Duration::from_secs(10) || done) {
            eprintln!("episode {of}: {msg}");
            self.last_line = Instant::now();
        }
        (self.last, self.at_last) = (Instant::now(), (c.env_steps, c.updates));
    }
}
