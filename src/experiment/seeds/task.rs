//! The unit of work of an experiment: one run, trained (or resumed) to its length in the
//! experiment, then its chosen model evaluated on the protocol's courses and exported; the
//! report is written by whichever task finishes the experiment's last run. It is one command,
//! `flapai experiment run OUT --task K` (task K: the run of the plan's K-th seed), and every
//! executor runs it: the local process pool, a Slurm job array (array index K), or any engine
//! that starts a command with a number (`docs/cluster.md`). The command is idempotent: a finished
//! run is evaluated once and then skipped at once, an unfinished one resumes from its newest
//! checkpoint, and a run folder held by a live trainer is refused (`run::FolderLock`).

use std::fs;
use std::path::{Path, PathBuf};

use super::folder::{self, Manifest, Stage, check_recipe, failure_path, seed_dir, stage};
use super::report::{self, SeedResult};
use crate::checkpoint::write_atomic;
use crate::config::RunConfig;
use crate::error::{Error, Result};
use crate::run::FolderLock;
use crate::tensorboard::{HParam, write_hparams};
use crate::train::{Length, train_new, train_resume};

/// How a task ended.
pub enum TaskOutcome {
    /// The run is finished and its chosen model evaluated; `report`: the report it wrote, when
    /// it was the experiment's last run.
    Finished {
        /// The run's result.
        result: Box<SeedResult>,
        /// The report this task wrote, when it was the experiment's last run.
        report: Option<PathBuf>,
    },
    /// Stopped (a signal) after its checkpoint: the same task again resumes it.
    Stopped {
        /// The episode of that checkpoint.
        episode: u64,
    },
}

/// Runs task `task` of the experiment in `out`. `resolve` turns `flapai train` arguments into
/// the config they train (the command line's parser). A failure is also written beside the
/// run's log (`logs/seed-K.failed`), for `flapai experiment status` to tell.
///
/// `hparams`: the run's hyperparameters for TensorBoard, with the session group they belong to
/// (a sweep's variant), written into the run's `tensorboard/` before it trains.
pub fn run_task(
    out: &Path,
    task: usize,
    resolve: &dyn Fn(&[String]) -> Result<RunConfig>,
    hparams: Option<(&str, &[(String, HParam)])>,
) -> Result<TaskOutcome> {
    let experiment = folder::read(out)?;
    let seeds = &experiment.plan.seeds;
    let Some(&seed) = seeds.get(task) else {
        return Err(Error::invalid(format!(
            "{}: no task {task}: the experiment has {} runs (tasks 0 to {})",
            out.display(),
            seeds.len(),
            seeds.len() - 1
        )));
    };
    let failed = failure_path(out, seed);
    match fs::remove_file(&failed) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::io(&failed, e)),
    }
    if let Some((group, hparams)) = hparams {
        write_hparams(&seed_dir(out, seed), group, hparams)?;
    }
    let outcome = train_and_evaluate(out, &experiment, seed, resolve);
    if let Err(e) = &outcome {
        // The error is also the command's: a failure to record it is not worth a second one.
        let _ = write_atomic(&failed, format!("{e}\n").as_bytes());
    }
    outcome
}

fn train_and_evaluate(
    out: &Path,
    experiment: &Manifest,
    seed: u64,
    resolve: &dyn Fn(&[String]) -> Result<RunConfig>,
) -> Result<TaskOutcome> {
    let dir = seed_dir(out, seed);
    let trained = match stage(out, experiment, seed)? {
        Stage::Done => None,
        Stage::Resume(schedule) => Some(train_resume(&dir, Length::of(&schedule), false)?),
        Stage::Start => {
            check_recipe(out, experiment)?;
            let config = resolve(&experiment.plan.train_argv(Some(seed)))?;
            Some(train_new(&config, &dir, false)?)
        }
    };
    if let Some(t) = trained.filter(|t| t.interrupted) {
        return Ok(TaskOutcome::Stopped {
            episode: t.episodes,
        });
    }
    // The evaluation writes into the run folder (protocol.json): held as training is.
    let result = {
        let _held = FolderLock::acquire(&dir, "flapai experiment run (the protocol evaluation)")?;
        report::result_of(out, seed)?
    };
    // The last: every run finished and evaluated by its own task (a run still being evaluated
    // is its task's to report, not this one's to evaluate beside it).
    // (The cheap test first: most tasks stop at a run not yet evaluated.)
    let mut all = true;
    for &s in &experiment.plan.seeds {
        if !report::evaluated(out, s) || !matches!(stage(out, experiment, s)?, Stage::Done) {
            all = false;
            break;
        }
    }
    let written = match all {
        true => {
            report::write(&experiment.plan, out, &[])?;
            Some(out.join("report.md"))
        }
        false => None,
    };
    Ok(TaskOutcome::Finished {
        result: Box::new(result),
        report: written,
    })
}
