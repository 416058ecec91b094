//! A seeds experiment's folder on disk: its manifest (what was asked, and the preset's recipe
//! then) and where each seed's run stands (to start, to resume, done), read from its run folder.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Rerun, SeedsPlan};
use crate::checkpoint::write_atomic;
use crate::config::{EVAL_SEED_BASE, RunConfig, Schedule};
use crate::error::{Error, Result};
use crate::metrics::{EpisodeRow, env_steps, read_rows};
use crate::named::Named;
use crate::run::{RunDir, is_empty_dir};

#[derive(Serialize, Deserialize)]
pub(crate) struct Manifest {
    pub(crate) flapai: String,
    pub(crate) plan: SeedsPlan,
    /// The preset's config when the experiment started: the plan names the preset, and a
    /// flapai whose preset has changed since must not start the remaining runs on another
    /// recipe (manifests before it: not checked).
    #[serde(default)]
    pub(crate) preset_config: Option<RunConfig>,
}

impl Manifest {
    /// The schedule a run of this experiment trains to, whose config's own is `own`: the plan's
    /// length over the experiment's preset's, as a fresh run of the plan gets it (so that an
    /// extended plan's runs are those of a fresh experiment), or over the run's own where the
    /// manifest predates the recorded preset.
    pub(crate) fn schedule(&self, own: &Schedule) -> Schedule {
        let base = self.preset_config.as_ref().map_or(own, |c| &c.schedule);
        self.plan.length.applied_to(base)
    }
}

/// Where each seed's chosen model is exported (`OUT/models/seed-N`, a run folder of its own).
pub(crate) const MODELS_DIR: &str = "models";

/// The folder of seed `seed`'s run.
pub(crate) fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
}

/// The manifest of the experiment in `out`, which must hold one.
pub(crate) fn read(out: &Path) -> Result<Manifest> {
    let manifest = out.join(MANIFEST_FILE);
    let text = match fs::read_to_string(&manifest) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(Error::invalid(format!(
                "{}: no experiment here (no {MANIFEST_FILE})",
                out.display()
            )));
        }
        Err(e) => return Err(Error::io(&manifest, e)),
    };
    serde_json::from_str(&text).map_err(|e| Error::invalid(format!("{}: {e}", manifest.display())))
}

/// The experiment's manifest in its folder.
pub(crate) const MANIFEST_FILE: &str = "experiment.json";

/// Refuses to start a run of an experiment whose preset has changed since it began: the run
/// would train another recipe than its siblings.
pub(crate) fn check_recipe(out: &Path, experiment: &Manifest) -> Result<()> {
    let plan = &experiment.plan;
    if experiment
        .preset_config
        .as_ref()
        .is_some_and(|c| *c != plan.preset.config())
    {
        return Err(Error::invalid(format!(
            "{}: --preset {} has changed since this experiment started (with flapai {}): \
             the runs not yet started would train another recipe; resume it with that \
             flapai, or pick another --out",
            out.display(),
            plan.preset.name(),
            experiment.flapai
        )));
    }
    Ok(())
}

/// The file that says why seed `seed`'s task failed (removed when it starts again).
pub(crate) fn failure_path(out: &Path, seed: u64) -> PathBuf {
    out.join("logs").join(format!("seed-{seed}.failed"))
}

/// The experiment folder: created, or an earlier one of the same plan (with [`Rerun::Extend`],
/// one whose runs were shorter: its manifest then records the new length). Returns its manifest.
pub(crate) fn open(out: &Path, plan: &SeedsPlan, rerun: Rerun) -> Result<Manifest> {
    let manifest = out.join(MANIFEST_FILE);
    if manifest.is_file() {
        let text = fs::read_to_string(&manifest).map_err(|e| Error::io(&manifest, e))?;
        let found: Manifest = serde_json::from_str(&text)
            .map_err(|e| Error::invalid(format!("{}: {e}", manifest.display())))?;
        if found.plan == *plan {
            return Ok(found);
        }
        let same_but_length = SeedsPlan {
            length: plan.length,
            ..found.plan.clone()
        } == *plan;
        if rerun == Rerun::Extend && same_but_length {
            let extended = Manifest {
                plan: plan.clone(),
                ..found
            };
            // Lengthens only: a run already past the new length would report a model chosen
            // after it.
            for &seed in &plan.seeds {
                if let Some(past) = past_length(out, &extended, seed)? {
                    return Err(Error::invalid(format!(
                        "{}: seed {seed}'s run is past {} ({past}); --extend only lengthens \
                         the runs",
                        out.display(),
                        plan.length
                    )));
                }
            }
            eprintln!(
                "{}: extending every run from {} to {}",
                out.display(),
                found.plan.length,
                plan.length
            );
            let json = serde_json::to_vec_pretty(&extended).expect("a plan always serializes");
            write_atomic(&manifest, &json)?;
            return Ok(extended);
        }
        let hint = if same_but_length {
            "; add --extend to continue its runs to the new length"
        } else {
            ""
        };
        return Err(Error::invalid(format!(
            "{}: it holds another experiment ({:?}); rerun it with the same arguments to \
             resume it, or pick another --out{hint}",
            out.display(),
            found.plan
        )));
    }
    if out.exists() && !is_empty_dir(out)? {
        return Err(Error::invalid(format!(
            "{}: the folder exists and holds no experiment; pick another --out",
            out.display()
        )));
    }
    let logs = out.join("logs");
    fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;
    let m = Manifest {
        flapai: env!("CARGO_PKG_VERSION").into(),
        plan: plan.clone(),
        preset_config: Some(plan.preset.config()),
    };
    let json = serde_json::to_vec_pretty(&m).expect("a plan always serializes");
    write_atomic(&manifest, &json)?;
    Ok(m)
}

/// Where seed `seed`'s run stands: done, to resume (to its schedule under the plan), or to
/// start.
pub(crate) enum Stage {
    Done,
    Resume(Schedule),
    Start,
}

/// A run's length, its episodes' rows and its evaluations.
type RunRows = (Schedule, Vec<EpisodeRow>, Vec<crate::metrics::EvalRow>);

/// Seed `seed`'s run folder, if it has one: its length in the experiment, its rows, its
/// evaluations. Refused where a resume could not reach that length: a run keeps its own
/// `--total-steps` where the plan names none.
fn run_rows(out: &Path, experiment: &Manifest, seed: u64) -> Result<Option<RunRows>> {
    let dir = seed_dir(out, seed);
    if !dir.join(crate::run::CONFIG_FILE).is_file() {
        return Ok(None);
    }
    let (run, config) = RunDir::open(&dir)?;
    let schedule = experiment.schedule(&config.schedule);
    if let (None, Some(n)) = (schedule.total_steps, config.schedule.total_steps) {
        return Err(Error::invalid(format!(
            "{}: seed {seed}'s run ends at --total-steps {n}, which {} does not name; a run \
             keeps its --total-steps: name one",
            out.display(),
            experiment.plan.length
        )));
    }
    Ok(Some((
        schedule,
        read_rows(&run.metrics_path())?,
        read_rows(&run.eval_path())?,
    )))
}

/// The episodes at which a run of `schedule` ends, given its rows (none: not yet).
fn end_of(schedule: &Schedule, rows: &[EpisodeRow]) -> Option<u64> {
    let mut played = 0;
    (1..=rows.len() as u64).find(|&k| {
        played += rows[k as usize - 1].steps;
        schedule.reached(k, played)
    })
}

/// Where seed `seed`'s run went past the plan's length ("episode E of N"), if it did.
fn past_length(out: &Path, experiment: &Manifest, seed: u64) -> Result<Option<String>> {
    Ok(run_rows(out, experiment, seed)?.and_then(|(schedule, rows, _)| past_end(&schedule, &rows)))
}

/// How a run's rows went past the end of `schedule` ("it ends at episode E and has N"), if
/// they did.
fn past_end(schedule: &Schedule, rows: &[EpisodeRow]) -> Option<String> {
    end_of(schedule, rows)
        .filter(|&end| end < rows.len() as u64)
        .map(|end| format!("it ends at episode {end} and has {}", rows.len()))
}

/// A run is finished at its length in the experiment ([`Manifest::schedule`]), with the final
/// evaluation recorded.
pub(crate) fn stage(out: &Path, experiment: &Manifest, seed: u64) -> Result<Stage> {
    let Some((schedule, rows, evals)) = run_rows(out, experiment, seed)? else {
        return Ok(Stage::Start);
    };
    if let Some(past) = past_end(&schedule, &rows) {
        return Err(Error::invalid(format!(
            "{}: seed {seed}'s run is past {} ({past}): it was trained on past it, and its \
             chosen model may come from after its end; pick another --out",
            out.display(),
            experiment.plan.length
        )));
    }
    let n = rows.len() as u64;
    let finished = end_of(&schedule, &rows) == Some(n)
        && evals
            .last()
            .is_some_and(|e| e.episode == n && e.first_course == Some(EVAL_SEED_BASE));
    Ok(if finished {
        Stage::Done
    } else {
        Stage::Resume(schedule)
    })
}

/// What seed `seed`'s run does once it has played its length, for the progress lines: its
/// finalists' second validation ("its finalists validated again, 3 of 7 played"), then its
/// chosen model's evaluation on the protocol's courses.
pub(crate) fn after_training(out: &Path, seed: u64) -> String {
    let plays = RunDir::open(&seed_dir(out, seed))
        .and_then(|(run, config)| crate::run::finalist_plays(&run, &config));
    match plays {
        Ok(Some((played, plays))) if played < plays => {
            format!("its finalists validated again, {played} of {plays} played")
        }
        _ => "its chosen model on the protocol's courses".into(),
    }
}

/// The last non-empty line of a log (why a run failed).
pub(crate) fn last_line(path: &Path) -> String {
    fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_owned)
        })
        .unwrap_or_else(|| format!("see {}", path.display()))
}

/// Env steps of the episodes recorded so far by seed `seed`'s run (none: unreadable yet).
pub(crate) fn steps_done(out: &Path, seed: u64) -> Option<u64> {
    let path = seed_dir(out, seed).join(crate::run::METRICS_FILE);
    let rows: Vec<EpisodeRow> = read_rows(&path).ok()?;
    Some(env_steps(&rows))
}

/// Where seed `seed`'s run resumes: its newest checkpoint's episode (none: it has none, and
/// starts again) and the env steps played by then.
pub(crate) fn resume_point(out: &Path, seed: u64) -> Result<(Option<u64>, u64)> {
    let run = RunDir::open(&seed_dir(out, seed))?.0;
    let episode = run.latest_checkpoint()?.map(|(e, _)| e);
    let rows: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
    let by_then = rows.partition_point(|r| Some(r.episode) <= episode);
    Ok((episode, env_steps(&rows[..by_then])))
}

/// Episodes recorded so far by seed `seed`'s run.
pub(crate) fn episodes_done(out: &Path, seed: u64) -> usize {
    let path = seed_dir(out, seed).join(crate::run::METRICS_FILE);
    fs::read_to_string(path).map_or(0, |t| t.lines().count().saturating_sub(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_resumes_at_its_checkpoint_with_the_steps_played_by_then() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        let dir = seed_dir(out, 3);
        let run = RunDir::create(&dir, &crate::config::Preset::Paper.config()).unwrap();
        let row = |episode, steps| EpisodeRow {
            episode,
            steps,
            ..EpisodeRow::default()
        };
        let rows = [row(1, 10), row(2, 20), row(3, 40)];
        crate::metrics::rewrite_rows(&run.metrics_path(), &rows).unwrap();
        // No checkpoint yet: the run starts again, from no steps.
        assert_eq!(resume_point(out, 3).unwrap(), (None, 0));
        // Episode 3 was played past the checkpoint of episode 2: it is played again.
        let checkpoint = dir
            .join(crate::run::CHECKPOINT_DIR)
            .join("episode-00000002.ckpt");
        fs::write(checkpoint, b"").unwrap();
        assert_eq!(resume_point(out, 3).unwrap(), (Some(2), 30));
    }

    #[test]
    fn past_its_length_a_run_is_shown_validating_its_finalists_then_on_the_protocol() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        // The preset's periodic evaluations, up to 4 finalists, the best 2 on 100 courses.
        let mut config = crate::config::Preset::Cnn.config();
        config.evaluation.finalists = Some(crate::config::Finalists {
            count: 4,
            max_score: 10_000,
            episodes: Some(100),
            cut: Some(2),
        });
        let run = RunDir::create(&seed_dir(out, 1), &config).unwrap();
        run.ensure_finalist_dir().unwrap();
        // Three finalists kept (of four allowed): three plays, then the cut's two.
        for episode in [100, 200, 300] {
            fs::write(run.finalist_path(episode), b"").unwrap();
        }
        // finalists.csv's first `rows` plays: round 1 on the 20 periodic courses (100 and 300
        // best), then round 2 on 100.
        let words = |rows: usize| {
            let mut csv = "episode,eval/episodes,eval/mean_score,eval/std_score,eval/median_score,\
                           eval/max_score,eval/capped,eval/cap,eval/first_course\n"
                .to_string();
            let plays = [
                (100, 20, 5.0),
                (200, 20, 3.0),
                (300, 20, 4.0),
                (100, 100, 4.5),
                (300, 100, 4.0),
            ];
            for (episode, courses, mean) in &plays[..rows] {
                csv += &format!("{episode},{courses},{mean},1.0,{mean},9,0.0,10000,2000000000\n");
            }
            fs::write(run.finalists_path(), csv).unwrap();
            after_training(out, 1)
        };
        assert_eq!(
            after_training(out, 1),
            "its finalists validated again, 0 of 5 played"
        );
        assert_eq!(words(3), "its finalists validated again, 3 of 5 played");
        assert_eq!(words(5), "its chosen model on the protocol's courses");
        // A run without finalists goes from its training to the protocol.
        RunDir::create(&seed_dir(out, 2), &crate::config::Preset::Paper.config()).unwrap();
        assert!(RunDir::open(&seed_dir(out, 2)).is_ok());
        assert_eq!(
            after_training(out, 2),
            "its chosen model on the protocol's courses"
        );
    }
}
