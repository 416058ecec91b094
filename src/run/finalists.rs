//! A run's finalists (`--finalists K`): the policies of its K best periodic evaluations, kept
//! while it trains (`checkpoints/finalists/`) and validated again when it ends, on the same
//! validation courses at a higher cap (`finalists.csv`). The best of them is the run's chosen
//! model. Nothing here touches the protocol's courses.

use std::path::PathBuf;

use super::RunDir;
use super::load::{Choice, load_from};
use crate::config::{Finalists, RunConfig};
use crate::error::Result;
use crate::eval::evaluate;
use crate::metrics::{CsvLog, EvalRow, read_rows};

/// The episodes of the `count` best validations (episode, mean): the higher mean first, and of equal means
/// the earlier (as `best.ckpt` keeps the first of equal bests).
pub fn ranked(validations: &[(u64, f64)], count: u32) -> Vec<u64> {
    let mut ranked = validations.to_vec();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    ranked.iter().take(count as usize).map(|v| v.0).collect()
}

/// The rows of `finalists.csv` that are this run's second validation (its courses and cap).
fn second_validations(run: &RunDir, config: &RunConfig, f: Finalists) -> Result<Vec<EvalRow>> {
    let e = &config.evaluation;
    let rows: Vec<EvalRow> = read_rows(&run.finalists_path())?;
    Ok(rows
        .into_iter()
        .filter(|r| {
            r.first_course == Some(e.first_course)
                && r.episodes == f.courses(e.episodes)
                && r.cap == f.max_score
        })
        .collect())
}

/// Validates again every finalist that `finalists.csv` does not hold yet, appending its row
/// (so a second validation that was stopped goes on where it stopped, and a lengthened run
/// plays only its new finalists). `stop` is asked before each finalist. Returns whether every
/// finalist has been validated again (so: true for a run without finalists).
pub fn validate_finalists(
    run: &RunDir,
    config: &RunConfig,
    stop: impl Fn() -> bool,
) -> Result<bool> {
    let Some(f) = config.evaluation.finalists else {
        return Ok(true);
    };
    let done = second_validations(run, config, f)?;
    let todo: Vec<(u64, PathBuf)> = run
        .finalists()?
        .into_iter()
        .filter(|(n, _)| !done.iter().any(|r| r.episode == *n))
        .collect();
    let e = &config.evaluation;
    let courses = f.courses(e.episodes);
    let mut log = CsvLog::append(&run.finalists_path())?;
    let env = config.train_env();
    for (i, (episode, path)) in todo.iter().enumerate() {
        if stop() {
            return Ok(false);
        }
        let loaded = load_from(config.clone(), path.clone(), Choice::Given, None)?;
        let report = evaluate(&loaded.policy, &env, e.first_course, courses, f.max_score);
        log.write(&report.row(*episode))?;
        log.sync()?;
        eprintln!(
            "finalist {} of {} (episode {episode}): mean {:.2} on {} validation courses at cap {}",
            i + 1,
            todo.len(),
            report.mean,
            courses,
            f.max_score
        );
    }
    Ok(true)
}

/// The finalist whose second validation is the best (of equal means, the earlier), with that
/// validation and how many finalists there were; none if the run has no finalists or one of
/// them has not been validated again yet (the run has not ended).
pub fn chosen_finalist(
    run: &RunDir,
    config: &RunConfig,
) -> Result<Option<(PathBuf, EvalRow, usize)>> {
    let Some(f) = config.evaluation.finalists else {
        return Ok(None);
    };
    let files = run.finalists()?;
    let rows = second_validations(run, config, f)?;
    let mut best: Option<(PathBuf, EvalRow)> = None;
    for (n, path) in &files {
        let Some(row) = rows.iter().find(|r| r.episode == *n) else {
            return Ok(None);
        };
        // Files come oldest first: a later finalist must beat the best so far.
        if best.as_ref().is_none_or(|(_, b)| row.mean > b.mean) {
            best = Some((path.clone(), row.clone()));
        }
    }
    Ok(best.map(|(p, r)| (p, r, files.len())))
}
