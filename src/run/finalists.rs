//! A run's finalists (`--finalists K`): the policies of its K best periodic evaluations, kept
//! while it trains (`checkpoints/finalists/`) and validated again when it ends, on the same
//! validation courses at a higher cap (`finalists.csv`), in one round or, with
//! `--finalist-cut K`, two (the best K of the first play the second). The best of the last
//! round is the run's chosen model. Nothing here touches the protocol's courses.

use std::path::PathBuf;

use super::RunDir;
use super::load::{Choice, load_from};
use crate::config::{EVAL_SEED_BASE, Finalists, RunConfig};
use crate::error::Result;
use crate::eval::evaluate;
use crate::metrics::{CsvLog, EvalRow, read_rows};

/// The periodic validations among `evals` (the rows on the validation courses from
/// `first_course`; rows of older versions name no course: the protocol's), as (episode, mean).
pub fn validations(evals: &[EvalRow], first_course: u64) -> Vec<(u64, f64)> {
    evals
        .iter()
        .filter(|r| r.first_course.unwrap_or(EVAL_SEED_BASE) == first_course)
        .map(|r| (r.episode, r.mean))
        .collect()
}

/// The episodes of the `count` best validations (episode, mean): the higher mean first, and of equal means
/// the earlier (as `best.ckpt` keeps the first of equal bests).
pub fn ranked(validations: &[(u64, f64)], count: u32) -> Vec<u64> {
    let mut ranked = validations.to_vec();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    ranked.iter().take(count as usize).map(|v| v.0).collect()
}

/// The rows of `finalists.csv` that are one round of this run's second validation: its block
/// of courses, `courses` of them, at the finalists' cap.
fn round_rows(
    run: &RunDir,
    config: &RunConfig,
    f: Finalists,
    courses: u32,
) -> Result<Vec<EvalRow>> {
    let first_course = config.evaluation.first_course;
    let rows: Vec<EvalRow> = read_rows(&run.finalists_path())?;
    Ok(rows
        .into_iter()
        .filter(|r| {
            r.first_course == Some(first_course) && r.episodes == courses && r.cap == f.max_score
        })
        .collect())
}

/// Where a run's second validation stands: the round to play next (its number, its courses and
/// the finalists that have not played it), or the last round's rows of the finalists that
/// played it (of every finalist without `--finalist-cut`, else of the cut's best).
enum Standing {
    Playing {
        round: usize,
        courses: u32,
        todo: Vec<(u64, PathBuf)>,
    },
    Done(Vec<((u64, PathBuf), EvalRow)>),
}

fn standing(run: &RunDir, config: &RunConfig, f: Finalists) -> Result<Standing> {
    let mut playing = run.finalists()?;
    let mut done: Vec<((u64, PathBuf), EvalRow)> = Vec::new();
    for (round, (courses, best)) in f.rounds(config.evaluation.episodes).into_iter().enumerate() {
        if let Some(best) = best {
            let means: Vec<(u64, f64)> = done.iter().map(|((n, _), r)| (*n, r.mean)).collect();
            let kept = ranked(&means, best);
            playing.retain(|(n, _)| kept.contains(n));
        }
        let rows = round_rows(run, config, f, courses)?;
        let mut todo = Vec::new();
        done.clear();
        for finalist in &playing {
            match rows.iter().find(|r| r.episode == finalist.0) {
                Some(row) => done.push((finalist.clone(), row.clone())),
                None => todo.push(finalist.clone()),
            }
        }
        if !todo.is_empty() {
            return Ok(Standing::Playing {
                round,
                courses,
                todo,
            });
        }
    }
    Ok(Standing::Done(done))
}

/// How far a run's second validation has gone: its finalists' plays so far and in all, over
/// its rounds (a cut's round plays the best `cut` of those kept); none for a run without
/// finalists.
pub fn finalist_plays(run: &RunDir, config: &RunConfig) -> Result<Option<(u32, u32)>> {
    let Some(f) = config.evaluation.finalists else {
        return Ok(None);
    };
    let kept = run.finalists()?.len() as u32;
    let sizes: Vec<u32> = f
        .rounds(config.evaluation.episodes)
        .iter()
        .map(|(_, best)| best.map_or(kept, |b| b.min(kept)))
        .collect();
    let plays = sizes.iter().sum();
    let played = match standing(run, config, f)? {
        Standing::Playing { round, todo, .. } => {
            sizes[..=round].iter().sum::<u32>() - todo.len() as u32
        }
        Standing::Done(_) => plays,
    };
    Ok(Some((played, plays)))
}

/// Validates again every finalist that `finalists.csv` does not hold yet, appending its row
/// (so a second validation that was stopped goes on where it stopped, and a lengthened run
/// plays only its new finalists); with `--finalist-cut K`, all of them in a first round, then
/// the best K in the second. `stop` is asked before each finalist. Returns whether every
/// finalist has been validated again (so: true for a run without finalists).
pub fn validate_finalists(
    run: &RunDir,
    config: &RunConfig,
    stop: impl Fn() -> bool,
) -> Result<bool> {
    let Some(f) = config.evaluation.finalists else {
        return Ok(true);
    };
    let e = &config.evaluation;
    let rounds = f.rounds(e.episodes).len();
    let env = config.train_env();
    // Each pass plays one round's finalists to the end, so the rounds take as many passes.
    for _ in 0..rounds {
        let Standing::Playing {
            round,
            courses,
            todo,
        } = standing(run, config, f)?
        else {
            break;
        };
        let mut log = CsvLog::append(&run.finalists_path())?;
        let of_round = if rounds > 1 {
            format!(", round {} of {rounds}", round + 1)
        } else {
            String::new()
        };
        for (i, (episode, path)) in todo.iter().enumerate() {
            if stop() {
                return Ok(false);
            }
            let loaded = load_from(config.clone(), path.clone(), Choice::Given, None)?;
            let report = evaluate(&loaded.policy, &env, e.first_course, courses, f.max_score);
            log.write(&report.row(*episode))?;
            log.sync()?;
            eprintln!(
                "finalist {} of {}{of_round} (episode {episode}): mean {:.2} on {} validation courses at cap {}",
                i + 1,
                todo.len(),
                report.mean,
                courses,
                f.max_score
            );
        }
    }
    Ok(true)
}

/// The finalist whose second validation is the best (of equal means, the earlier), with that
/// validation (its last round's) and how many finalists there were; none if the run has no
/// finalists or its second validation has not ended yet (nor the run).
pub fn chosen_finalist(
    run: &RunDir,
    config: &RunConfig,
) -> Result<Option<(PathBuf, EvalRow, usize)>> {
    let Some(f) = config.evaluation.finalists else {
        return Ok(None);
    };
    let Standing::Done(played) = standing(run, config, f)? else {
        return Ok(None);
    };
    let of = run.finalists()?.len();
    let mut best: Option<(PathBuf, EvalRow)> = None;
    // Finalists come oldest first: a later finalist must beat the best so far.
    for ((_, path), row) in played {
        if best.as_ref().is_none_or(|(_, b)| row.mean > b.mean) {
            best = Some((path, row));
        }
    }
    Ok(best.map(|(p, r)| (p, r, of)))
}
