//! Experiments that train many runs and report on them together: the paper's Table 1
//! ([`paper`]: every row, in parallel threads), one preset over many seeds ([`seeds`]: each run
//! a task, `flapai experiment run OUT --task K`, run by a local pool, a Slurm job array or any
//! engine; resumable, with statistics across runs from [`crate::stats`]), and variants of a preset
//! over the same seeds compared with it ([`sweep`]).

pub mod paper;
pub mod seeds;
pub mod sweep;

use std::path::Path;
use std::rc::Rc;

use crate::config::RunConfig;
use crate::error::Result;
use seeds::{RunStatus, TaskOutcome, Unit};

pub use paper::{
    PROTOCOL_NOTES, PaperRow, RowResult, default_out, markdown, paper_rows, run_paper,
};

/// Runs task `task` of the experiment in `out`, a seeds experiment or a sweep (the unit of work
/// of every executor: [`seeds::run_task`]); the task that finishes a sweep's last run writes the
/// sweep's report.
pub fn run_task(
    out: &Path,
    task: usize,
    resolve: &dyn Fn(&[String]) -> Result<RunConfig>,
) -> Result<TaskOutcome> {
    if !sweep::is_sweep(out) {
        return seeds::run_task(out, task, resolve, None);
    }
    let plan = sweep::read_plan(out)?;
    let (variant, dir, k) = sweep::variant_task(out, &plan, task)?;
    let hparams = plan.hparams(variant);
    let mut outcome = seeds::run_task(&dir, k, resolve, Some((&variant.name, &hparams)))?;
    if let TaskOutcome::Finished { report, .. } = &mut outcome
        && report.is_some()
        && sweep::finished(out, &plan)?
    {
        sweep::write_reports(out, &plan, &[])?;
        *report = Some(out.join("report.md"));
    }
    Ok(outcome)
}

/// The runs of the experiment in `out` (a seeds experiment or a sweep), as its tasks.
pub(crate) fn units(out: &Path) -> Result<Vec<Unit>> {
    if sweep::is_sweep(out) {
        sweep::units(out, &sweep::read_plan(out)?)
    } else {
        let manifest = Rc::new(seeds::read_manifest(out)?);
        Ok(Unit::of(out, &manifest, ""))
    }
}

/// Where each run of the experiment in `out` stands (`flapai experiment status`).
pub fn status(out: &Path) -> Result<Vec<RunStatus>> {
    seeds::status_of(out, &units(out)?)
}

/// The report of the experiment in `out` now (`flapai experiment report`): every run finished
/// and evaluated counts, the others are listed with where they stand. Trains and evaluates
/// nothing.
pub fn report_now(out: &Path) -> Result<Report> {
    let runs = status(out)?;
    let units = units(out)?;
    let mut left = Vec::new();
    for (unit, run) in units.iter().zip(&runs) {
        if !unit.evaluated()? {
            let status = match run.state {
                seeds::RunState::Finished => format!(
                    "trained, not yet evaluated (`flapai experiment run {} --task {}` \
                     evaluates it)",
                    out.display(),
                    unit.task
                ),
                _ => {
                    let state = serde_json::to_value(&run.state).expect("a state serializes");
                    format!(
                        "not finished: {}",
                        state.as_str().unwrap_or("?").replace('_', " ")
                    )
                }
            };
            left.push((unit.task, status));
        }
    }
    if sweep::is_sweep(out) {
        let plan = sweep::read_plan(out)?;
        return Ok(Report::Sweep(sweep::write_reports(out, &plan, &left)?));
    }
    let manifest = seeds::read_manifest(out)?;
    let left: Vec<(u64, String)> = left
        .into_iter()
        .map(|(task, s)| (units[task].seed, s))
        .collect();
    Ok(Report::Seeds(seeds::write_report(
        &manifest.plan,
        out,
        &left,
    )?))
}

/// A report of either kind of experiment.
pub enum Report {
    /// A seeds experiment's report.
    Seeds(seeds::SeedsReport),
    /// A sweep's report.
    Sweep(sweep::SweepReport),
}
