//! Where each run of an experiment stands (`flapai experiment status OUT`), read from the
//! experiment folder alone, and from `squeue` where the experiment was submitted to Slurm.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::folder::{Stage, episodes_done, failure_path, seed_dir};
use super::slurm::live_tasks;
use super::{Unit, duration_words};
use crate::config::EVAL_SEED_BASE;
use crate::error::Result;
use crate::metrics::{EpisodeRow, EvalRow, env_steps, read_rows};
use crate::run::FolderLock;

/// The span of a run's training clock over which `status` measures its rate: its newest ten
/// minutes (the rate of a CNN run drifts as its birds live longer and validations grow).
const RATE_WINDOW_S: f64 = 600.0;

/// A run's state.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    /// No run folder yet, and no task queued for it.
    NotStarted,
    /// Its Slurm task waits in the queue.
    Pending,
    /// A trainer holds its folder (or its Slurm task runs).
    Running,
    /// Stopped before its end (a signal, a kill): the same command resumes it.
    Stopped,
    /// Trained to its length, its final evaluation recorded.
    Finished,
    /// Its last task failed (why: `error`).
    Failed,
}

/// One run's line of the status.
#[derive(Clone, Debug, Serialize)]
pub struct RunStatus {
    /// The run's task number (`flapai experiment run OUT --task K`).
    pub task: usize,
    /// "seed K", or in a sweep "VARIANT seed K".
    pub run: String,
    /// The run's seed.
    pub seed: u64,
    /// Where it stands.
    pub state: RunState,
    /// Episodes in its metrics.
    pub episode: usize,
    /// Env steps of those episodes, where its metrics have them.
    pub env_steps: Option<u64>,
    /// The env steps the run trains for, where its length is in env steps.
    pub total_steps: Option<u64>,
    /// Env steps a second over the newest ten minutes of its training clock (all of it in a
    /// younger run).
    pub env_steps_per_s: Option<f64>,
    /// A running run's training time left at that rate (its finalists and protocol evaluation
    /// come after).
    pub training_left_s: Option<f64>,
    /// The mean of its newest periodic validation.
    pub last_validation: Option<f64>,
    /// The Slurm job of its queued or running task (`ARRAY_TASK`), or the holder of its folder.
    pub held_by: Option<String>,
    /// Why it failed, if it did.
    pub error: Option<String>,
}

/// The status of `units`, the runs of the experiment folder `root`, in task order.
pub(crate) fn status_of(root: &Path, units: &[Unit]) -> Result<Vec<RunStatus>> {
    // Never submitted to Slurm: no squeue needed (nor asked).
    let live = if root.join("slurm").is_dir() {
        live_tasks(root)?
    } else {
        Default::default()
    };
    let mut all = Vec::new();
    for unit in units {
        let (out, seed, task) = (unit.out.as_path(), unit.seed, unit.task);
        let dir = seed_dir(out, seed);
        let holder = FolderLock::live_holder(&dir).ok().flatten();
        let failed = std::fs::read_to_string(failure_path(out, seed)).ok();
        let slurm = live.get(&task);
        let state = match unit.stage()? {
            Stage::Done => RunState::Finished,
            _ if slurm.is_some_and(|(_, s)| s == "PENDING") => RunState::Pending,
            _ if slurm.is_some() || holder.is_some() => RunState::Running,
            _ if failed.is_some() => RunState::Failed,
            Stage::Resume(_) => RunState::Stopped,
            Stage::Start => RunState::NotStarted,
        };
        let evals: Vec<EvalRow> = read_rows(&dir.join(crate::run::EVAL_FILE)).unwrap_or_default();
        let rows: Option<Vec<EpisodeRow>> = read_rows(&dir.join(crate::run::METRICS_FILE)).ok();
        let env_steps = rows.as_deref().map(env_steps);
        let total_steps = unit.length().total_steps;
        let rate = rows.as_deref().and_then(recent_rate);
        let training_left_s = match (state == RunState::Running, env_steps, total_steps, rate) {
            (true, Some(done), Some(total), Some(rate)) => {
                Some(total.saturating_sub(done) as f64 / rate)
            }
            _ => None,
        };
        all.push(RunStatus {
            task,
            run: unit.label.clone(),
            seed,
            episode: episodes_done(out, seed),
            env_steps,
            total_steps,
            env_steps_per_s: rate,
            training_left_s,
            last_validation: evals
                .iter()
                .rev()
                .find(|e| e.first_course != Some(EVAL_SEED_BASE))
                .map(|e| e.mean),
            held_by: slurm
                .map(|(job, _)| format!("Slurm job {job}"))
                .or(holder.map(|h| h.to_string())),
            error: failed
                .filter(|_| state == RunState::Failed)
                .map(|e| e.trim().to_owned()),
            state,
        });
    }
    Ok(all)
}

/// Env steps a second over the newest rows that span [`RATE_WINDOW_S`] of the run's training
/// clock (`time/wall_s`: resumes carry it on), or over all of them in a younger run; none
/// before two rows.
fn recent_rate(rows: &[EpisodeRow]) -> Option<f64> {
    let last = rows.last()?;
    let from = rows
        .iter()
        .rposition(|r| last.wall_s - r.wall_s >= RATE_WINDOW_S)
        .unwrap_or(0);
    let span = last.wall_s - rows[from].wall_s;
    let steps: u64 = rows[from + 1..].iter().map(|r| r.steps).sum();
    (span > 0.0 && steps > 0).then(|| steps as f64 / span)
}

/// The status as a table for people.
pub fn status_table(runs: &[RunStatus]) -> String {
    let width = runs.iter().map(|r| r.run.len()).max().unwrap_or(0).max(3);
    let mut s = format!(
        "task  {:<width$}  state        episode  env steps  training left  last validation  held by\n",
        "run"
    );
    for r in runs {
        let state = match r.state {
            RunState::NotStarted => "not started",
            RunState::Pending => "pending",
            RunState::Running => "running",
            RunState::Stopped => "stopped",
            RunState::Finished => "finished",
            RunState::Failed => "failed",
        };
        let _ = writeln!(
            s,
            "{:>4}  {:<width$}  {:<11}  {:>7}  {:>9}  {:>13}  {:>15}  {}",
            r.task,
            r.run,
            state,
            r.episode,
            r.env_steps.map_or("-".into(), |n| n.to_string()),
            r.training_left_s.map_or("-".into(), duration_words),
            r.last_validation.map_or("-".into(), |m| format!("{m:.2}")),
            match (&r.held_by, &r.error) {
                (_, Some(e)) => format!("error: {e}"),
                (Some(h), None) => h.clone(),
                (None, None) => "-".into(),
            }
        );
    }
    let done = runs
        .iter()
        .filter(|r| r.state == RunState::Finished)
        .count();
    let _ = write!(s, "{done} of {} runs finished", runs.len());
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(episode: u64, steps: u64, wall_s: f64) -> EpisodeRow {
        EpisodeRow {
            episode,
            steps,
            wall_s,
            ..EpisodeRow::default()
        }
    }

    #[test]
    fn the_rate_is_the_newest_ten_minutes_of_the_training_clock() {
        // 1000 steps a minute for ten minutes, then 100 a minute for twenty.
        let rows: Vec<EpisodeRow> = (1..=30)
            .map(|m| row(m, if m <= 10 { 1000 } else { 100 }, 60.0 * m as f64))
            .collect();
        let rate = recent_rate(&rows).unwrap();
        assert!((rate - 100.0 / 60.0).abs() < 1e-12, "{rate}");
        // A run younger than the window: all of it after its first episode.
        let rate = recent_rate(&rows[..5]).unwrap();
        assert!((rate - 4000.0 / 240.0).abs() < 1e-12, "{rate}");
        assert_eq!(recent_rate(&rows[..1]), None, "one row has no span");
        assert_eq!(recent_rate(&[]), None);
    }
}
