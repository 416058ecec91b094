//! Experiments that train many runs and report on them together: the paper's Table 1
//! ([`paper`]: every row, in parallel threads) and one preset over many seeds ([`seeds`]:
//! independent processes, resumable, with statistics across runs from [`stats`]).

pub mod paper;
pub mod seeds;
pub mod stats;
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
    let (dir, k) = sweep::variant_task(out, task)?;
    let plan = sweep::read_plan(out)?;
    let variant = &plan.variants[task / plan.seeds.len()];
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
