//! `flapai experiment seeds`: one preset trained on N seeds, each an independent `flapai train`
//! process in its own run folder, as many at once as `jobs`; then every run's chosen model (its
//! best on the validation courses, else its newest) evaluated on the protocol's courses, and a
//! report across seeds (Markdown, JSON, a PNG of every seed's curve).
//!
//! ```text
//! OUT/experiment.json   what was asked (preset, seeds, episodes): a rerun must ask the same
//! OUT/seed-K/           seed K's run folder (and protocol.json, its chosen model's evaluation)
//! OUT/logs/seed-K.log   its output
//! OUT/models/seed-K/    its chosen model, exported (the policy only: small enough to commit)
//! OUT/report.md, report.json, curves.png
//! ```
//!
//! Nothing is lost on a crash or Ctrl-C: the runs checkpoint, and the same command again resumes
//! the unfinished ones and skips the finished ones.

mod export;
mod folder;
mod report;
pub mod slurm;
mod status;
mod task;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::config::Preset;
use crate::error::{Error, Result};
use crate::named::Named;
use crate::platform::signal::{STOP, install_stop_handler};
use crate::run::FolderLock;
use crate::timing::Stopwatch;
use crate::train::Length;
pub use export::export;
pub(crate) use folder::{Manifest, Stage, open, read as read_manifest};
use folder::{
    after_training, check_recipe, episodes_done, last_line, resume_point, stage, steps_done,
};
pub use report::{
    LEARNING_MARKS, Mark, ProtocolScore, SeedResult, SeedsReport, markdown, pool, threshold,
};
pub(crate) use report::{cell, write as write_report};
pub(crate) use status::status_of;
pub use status::{RunState, RunStatus, status_table};
pub use task::{TaskOutcome, run_task};

/// What a seeds experiment trains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedsPlan {
    /// The recipe every run trains.
    pub preset: Preset,
    /// One run per seed, in task order.
    pub seeds: Vec<u64>,
    /// Each run's length (none given: the preset's).
    #[serde(flatten)]
    pub length: Length,
    /// More `flapai train` flags of every run, over the preset's (a variant, for ablations).
    #[serde(default)]
    pub flags: Vec<String>,
}

impl SeedsPlan {
    /// The `flapai train` arguments of one of its runs (`argv[0]` the program's name), seed
    /// `seed` (none: the flags shared by every run); the experiment gives the run folder.
    pub fn train_argv(&self, seed: Option<u64>) -> Vec<String> {
        let mut argv = vec![
            "flapai".to_owned(),
            "--preset".into(),
            self.preset.name().into(),
        ];
        argv.extend(self.length.flags());
        argv.extend(self.flags.iter().cloned());
        if let Some(seed) = seed {
            argv.extend(["--seed".to_owned(), seed.to_string()]);
        }
        argv
    }

    /// The command line of this plan (for the report; the output folder left out).
    pub fn command(&self) -> String {
        let first = self.seeds.first().copied().unwrap_or(0);
        let mut c = format!(
            "flapai experiment seeds --preset {} --seeds {}",
            self.preset.name(),
            self.seeds.len()
        );
        if first != 0 {
            c += &format!(" --first-seed {first}");
        }
        for flag in self.length.flags() {
            c += &format!(" {flag}");
        }
        if !self.flags.is_empty() {
            c += &format!(" -- {}", self.flags.join(" "));
        }
        c
    }
}

/// How a call to [`run_seeds`] ended.
pub enum SeedsOutcome {
    /// Every run ended (finished or failed): the report.
    Done(SeedsReport),
    /// Stopped (Ctrl-C or SIGTERM): the runs checkpointed; the same command resumes them.
    Interrupted,
}

/// How a rerun may differ from the experiment already in its folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rerun {
    /// Only the same plan (it resumes the unfinished runs).
    Same,
    /// The same plan but for a longer length (`episodes`, `total_steps`): every run continues
    /// to it.
    Extend,
}

/// Writes the plan into `out` (or checks it against the one there) and trains nothing: another
/// engine runs its tasks ([`run_task`]).
pub fn write_plan(plan: &SeedsPlan, out: &Path, rerun: Rerun) -> Result<()> {
    open(out, plan, rerun).map(|_| ())
}

/// Trains every seed of `plan` into `out` (`jobs` runs at once, each on cores / jobs threads),
/// with the `flapai` executable `exe`, then evaluates and reports. `rerun` says how the plan
/// may differ from an experiment already in `out`.
pub fn run_seeds(
    plan: &SeedsPlan,
    out: &Path,
    jobs: usize,
    rerun: Rerun,
    exe: &Path,
) -> Result<SeedsOutcome> {
    if plan.seeds.is_empty() || jobs == 0 {
        return Err(Error::invalid("--seeds and --jobs must be positive"));
    }
    let manifest = Rc::new(open(out, plan, rerun)?);
    // One command runs an experiment at a time (its runs are held each by its own task).
    let _held = FolderLock::acquire(out, "flapai experiment seeds")?;
    let units = Unit::of(out, &manifest, "");
    let failed = match run_units(out, &units, jobs, exe)? {
        None => return Ok(SeedsOutcome::Interrupted),
        Some(failed) => failed,
    };
    let failed: Vec<(u64, String)> = failed
        .into_iter()
        .map(|(task, why)| (units[task].seed, format!("failed: {why}")))
        .collect();
    Ok(SeedsOutcome::Done(report::write(plan, out, &failed)?))
}

/// One run of an experiment as a task of the experiment folder `root` that holds it (a seeds
/// experiment, or a sweep of several): its task index there, its name in messages, the seeds
/// experiment whose run it is, and its seed.
#[derive(Clone)]
pub(crate) struct Unit {
    pub(crate) task: usize,
    pub(crate) label: String,
    pub(crate) out: PathBuf,
    pub(crate) manifest: Rc<Manifest>,
    pub(crate) seed: u64,
}

impl Unit {
    /// The runs of the seeds experiment in `out`, named "PREFIXseed K", their tasks counted
    /// from 0.
    pub(crate) fn of(out: &Path, manifest: &Rc<Manifest>, prefix: &str) -> Vec<Unit> {
        manifest
            .plan
            .seeds
            .iter()
            .enumerate()
            .map(|(task, &seed)| Unit {
                task,
                label: format!("{prefix}seed {seed}"),
                out: out.to_owned(),
                manifest: Rc::clone(manifest),
                seed,
            })
            .collect()
    }

    pub(crate) fn stage(&self) -> Result<Stage> {
        stage(&self.out, &self.manifest, self.seed)
    }

    /// Finished, and its chosen model evaluated on the protocol by its task.
    pub(crate) fn evaluated(&self) -> Result<bool> {
        Ok(matches!(self.stage()?, Stage::Done) && report::evaluated(&self.out, self.seed))
    }

    /// Each run's length, for the progress lines: the preset's under the plan's (an experiment
    /// from before the preset was recorded: the plan's alone).
    pub(crate) fn length(&self) -> Length {
        match &self.manifest.preset_config {
            Some(c) => Length::of(&self.manifest.schedule(&c.schedule)),
            None => self.manifest.plan.length,
        }
    }

    fn log(&self) -> PathBuf {
        self.out
            .join("logs")
            .join(format!("seed-{}.log", self.seed))
    }
}

/// Trains `units`, the runs of the experiment folder `root`, `jobs` at once (each task a
/// `flapai experiment run ROOT --task K` process of `exe`, on cores / jobs threads, or more
/// where fewer runs are left than `jobs`). Once no run waits to start, a run still training on
/// fewer threads than its share of the cores now free is stopped at a checkpoint and resumed
/// on its share: the last runs of an experiment do not leave cores idle (a run's bits do not
/// depend on its threads). Returns the tasks that failed, with why; none if it was stopped
/// (Ctrl-C, SIGTERM, or a run stopped by a signal of its own): the same command resumes.
pub(crate) fn run_units(
    root: &Path,
    units: &[Unit],
    jobs: usize,
    exe: &Path,
) -> Result<Option<Vec<(usize, String)>>> {
    install_stop_handler();
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    // Each queued run with the time this command has already worked on it (a run widened onto
    // more threads comes back to the queue with its earlier time).
    let mut queue: Vec<(&Unit, Stage, Option<Stopwatch>)> = Vec::new();
    for unit in units {
        match unit.stage()? {
            Stage::Done => eprintln!("{}: finished earlier", unit.label),
            s => queue.push((unit, s, None)),
        }
    }
    // A run that has not started would train today's preset: it must be the experiment's.
    for (unit, ..) in queue.iter().filter(|(_, s, _)| matches!(s, Stage::Start)) {
        check_recipe(&unit.out, &unit.manifest)?;
    }
    queue.reverse();
    let mut running: Vec<InFlight> = Vec::new();
    let mut failed: Vec<(usize, String)> = Vec::new();
    let mut last_progress = Instant::now();
    loop {
        if STOP.load(Ordering::Relaxed) {
            // Each run checkpoints and exits, as on Ctrl-C (which a terminal sends them too).
            // (A run being widened has had its signal.)
            for run in running.iter().filter(|r| !r.widening) {
                crate::platform::signal::terminate(run.child.id());
            }
            for mut run in running {
                let label = &run.unit.label;
                match run.child.wait() {
                    Ok(status) if status.success() => {
                        eprintln!("{label}: stopped, its checkpoint saved")
                    }
                    // A second signal (to the run's own process too, say) exits at once: its
                    // newest checkpoint on disk is the one it resumes from.
                    _ => eprintln!(
                        "{label}: stopped without a checkpoint of where it was (it had \
                         another signal); it resumes from its newest checkpoint"
                    ),
                }
            }
            return Ok(None);
        }
        while running.len() < jobs
            && let Some((unit, stage, started)) = queue.pop()
        {
            // The cores shared among the runs that can run at once from now on.
            let threads = (cores / jobs.min(running.len() + queue.len() + 1)).max(1);
            // Read before the run starts: a resumed run drops its rows past its checkpoint.
            let (how, steps_then) = match stage {
                Stage::Resume(_) => match resume_point(&unit.out, unit.seed)? {
                    (Some(episode), steps) => (
                        format!("resumed from its checkpoint of episode {episode}"),
                        steps,
                    ),
                    (None, _) => ("started again (it had no checkpoint yet)".to_string(), 0),
                },
                _ => ("started".to_string(), 0),
            };
            let child = spawn(exe, root, unit, threads)?;
            eprintln!("{}: {how} ({})", unit.label, count(threads, "thread"));
            running.push(InFlight {
                unit,
                child,
                started: started.unwrap_or_else(Stopwatch::start),
                resumed: Stopwatch::start(),
                steps_then,
                threads,
                widening: false,
                near_its_end: false,
            });
        }
        if running.is_empty() {
            break;
        }
        if queue.is_empty() {
            let share = (cores / running.len()).max(1);
            for run in running
                .iter_mut()
                .filter(|r| !r.widening && !r.near_its_end && r.threads < share)
            {
                // (Once near its end, a run stays so: its rows are not read again.)
                run.near_its_end = !run.worth_widening();
                if !run.near_its_end {
                    eprintln!(
                        "{}: stopped at a checkpoint, to go on with {} (no run waits to start)",
                        run.unit.label,
                        count(share, "thread")
                    );
                    crate::platform::signal::terminate(run.child.id());
                    run.widening = true;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut k = 0;
        while k < running.len() {
            let status = running[k].child.try_wait().map_err(|e| Error::io(exe, e))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let InFlight {
                unit,
                started,
                widening,
                ..
            } = running.swap_remove(k);
            let (label, minutes) = (&unit.label, started.elapsed().as_secs_f64() / 60.0);
            let stage = unit.stage()?;
            if widening && !matches!(stage, Stage::Done) {
                // Stopped to be widened: back to the queue, to resume at once on more threads
                // from its newest checkpoint (a run signalled while it was still loading one
                // exits at the signal, and has lost nothing).
                queue.push((unit, stage, Some(started)));
            } else if status.success() && !matches!(stage, Stage::Done) {
                // Its own process was stopped (a signal to it alone): it checkpointed and left
                // before its end. The experiment stops as on Ctrl-C, to be resumed; a report
                // now would count an unfinished run.
                let done = episodes_done(&unit.out, unit.seed);
                eprintln!("{label}: stopped at episode {done}, its checkpoint saved");
                STOP.store(true, Ordering::Relaxed);
            } else if status.success() {
                eprintln!("{label}: finished ({minutes:.1} min in this command)");
            } else {
                let why = last_line(&unit.log());
                eprintln!("{label}: FAILED ({status}): {why}");
                failed.push((unit.task, why));
            }
        }
        if last_progress.elapsed() > Duration::from_secs(60) {
            let line: Vec<String> = running.iter().map(InFlight::progress).collect();
            eprintln!("{}", line.join(", "));
            last_progress = Instant::now();
        }
    }
    Ok(Some(failed))
}

/// A run of the experiment in flight: its process, the time this experiment has worked since it
/// started it and since its process started (pauses left out), the env steps its run had played
/// then (a resumed run's earlier steps do not count in its rate), its threads, whether it has
/// been told to stop so as to go on with more, and whether it was found too near its end for
/// that.
struct InFlight<'a> {
    unit: &'a Unit,
    child: Child,
    started: Stopwatch,
    resumed: Stopwatch,
    steps_then: u64,
    threads: usize,
    widening: bool,
    near_its_end: bool,
}

/// The share of a run's length (env steps, else episodes) that must be left for it to be
/// stopped and resumed on more threads: near its end, or past it (its finalists, its last
/// evaluations), the stop would cost more than the threads give.
const WIDEN_MIN_LEFT: f64 = 0.1;

impl InFlight<'_> {
    /// Whether the run is still training, with at least [`WIDEN_MIN_LEFT`] of its length to go.
    fn worth_widening(&self) -> bool {
        let (out, seed) = (&self.unit.out, self.unit.seed);
        let length = self.unit.length();
        let (done, total) = match (length.total_steps, length.episodes) {
            (Some(n), _) => (steps_done(out, seed).unwrap_or(0), n),
            (None, Some(e)) => (episodes_done(out, seed) as u64, e),
            (None, None) => return false,
        };
        (done as f64) < (1.0 - WIDEN_MIN_LEFT) * total as f64
    }

    /// How far along its length the run is: "seed 3 at episode 812 (166387 of 2000000 env
    /// steps, 8%, 2 h 13 min left at this rate)", from env steps where the length has them (the
    /// rows are a few MB at most), else episodes; past its length, what it does then ("(800583
    /// env steps: its finalists validated again, 3 of 7 played)").
    fn progress(&self) -> String {
        let (out, seed) = (&self.unit.out, self.unit.seed);
        let at = format!(
            "{} at episode {}",
            self.unit.label,
            episodes_done(out, seed)
        );
        let length = self.unit.length();
        match (length.total_steps, length.episodes) {
            (Some(n), _) => match steps_done(out, seed) {
                Some(played) if played >= n => {
                    format!("{at} ({played} env steps: {})", after_training(out, seed))
                }
                Some(played) => format!(
                    "{at} ({played} of {n} env steps, {:.0}%{})",
                    100.0 * played as f64 / n as f64,
                    self.time_left(played, n)
                        .map_or(String::new(), |t| format!(", {t} left at this rate"))
                ),
                None => at,
            },
            (None, Some(e)) if episodes_done(out, seed) as u64 >= e => {
                format!("{at} of {e}: {}", after_training(out, seed))
            }
            (None, Some(e)) => format!("{at} of {e}"),
            (None, None) => at,
        }
    }

    /// The time until `played` reaches `total` env steps at the run's rate since it started
    /// here; none before it has played a step here.
    fn time_left(&self, played: u64, total: u64) -> Option<String> {
        let here = played.checked_sub(self.steps_then)?;
        time_left(here, total.saturating_sub(played), self.resumed.elapsed())
    }
}

/// `left` steps at the rate of `done` in `elapsed`, as "1 h 05 min" or "12 min" (rounded up);
/// none without a rate.
fn time_left(done: u64, left: u64, elapsed: Duration) -> Option<String> {
    if done == 0 || elapsed.is_zero() {
        return None;
    }
    Some(duration_words(
        left as f64 * elapsed.as_secs_f64() / done as f64,
    ))
}

/// `seconds` as "1 h 05 min" or "12 min", rounded up to the minute.
pub(crate) fn duration_words(seconds: f64) -> String {
    let minutes = (seconds / 60.0).ceil() as u64;
    match minutes {
        0..60 => format!("{minutes} min"),
        _ => format!("{} h {:02} min", minutes / 60, minutes % 60),
    }
}

/// Starts `unit`'s task, `flapai experiment run ROOT --task K`, its output in its experiment's
/// `logs/seed-N.log`.
fn spawn(exe: &Path, root: &Path, unit: &Unit, threads: usize) -> Result<Child> {
    let mut c = Command::new(exe);
    c.args(["experiment", "run"])
        .arg(root)
        .args(["--task", &unit.task.to_string()]);
    let log_path = unit.log();
    let log = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| Error::io(&log_path, e))?;
    let err = log.try_clone().map_err(|e| Error::io(&log_path, e))?;
    c.env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err);
    // A process group of its own: a terminal's Ctrl-C reaches the experiment only, which then
    // stops each run once (a run that gets two signals exits at once, without its checkpoint).
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        // Its name in its usage and errors, whatever path `exe` is.
        c.process_group(0).arg0("flapai");
    }
    c.spawn().map_err(|e| Error::io(exe, e))
}

/// `n` things, in the singular for one.
fn count(n: usize, thing: &str) -> String {
    match n {
        1 => format!("1 {thing}"),
        n => format!("{n} {thing}s"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_left_is_the_rest_at_the_rate_so_far() {
        let minute = Duration::from_secs(60);
        // 100 steps a minute: 1000 steps left are 10 minutes, 6050 are 1 h 01 min (rounded up).
        assert_eq!(time_left(100, 1000, minute).as_deref(), Some("10 min"));
        assert_eq!(time_left(100, 6050, minute).as_deref(), Some("1 h 01 min"));
        assert_eq!(time_left(100, 0, minute).as_deref(), Some("0 min"));
        // No step played here yet, or no time: no rate.
        assert_eq!(time_left(0, 1000, minute), None);
        assert_eq!(time_left(100, 1000, Duration::ZERO), None);
    }
}
