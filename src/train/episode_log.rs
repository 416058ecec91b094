//! The record the training loop keeps around its episodes ([`EpisodeLog`]): the metrics and
//! evaluation files and their TensorBoard scalars, the recent scores, when to evaluate and
//! checkpoint, and the progress shown. (The stop requests it heeds are `platform::signal`'s;
//! the finalists' ranking is `run::ranked`.)

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

use crate::agents::Counters;
use crate::config::{EVAL_SEED_BASE, RunConfig};
use crate::error::Result;
use crate::eval::EvalReport;
use crate::metrics::{CsvLog, EpisodeRow, EvalRow, Recent, env_steps, read_rows};
use crate::run::RunDir;
use crate::tensorboard::{EventFile, row_scalars};

/// Which checkpoint the training loop's `save` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Saved {
    /// The agent's whole state, named by its episode (older ones pruned).
    Latest,
    /// The policy alone, as `best.ckpt`.
    Best,
    /// The policy alone, as a finalist (`checkpoints/finalists/`).
    Finalist,
}

/// How often the metrics' rows are pushed to the file between checkpoints.
const FLUSH_EVERY: Duration = Duration::from_secs(2);

/// How a call to [`super::train_new`] or [`super::train_resume`] ended.
#[derive(Debug)]
pub struct TrainOutcome {
    /// Episodes completed in total.
    pub episodes: u64,
    /// Stopped by Ctrl-C before reaching the target.
    pub interrupted: bool,
    /// The final evaluation (None when interrupted).
    pub eval: Option<EvalReport>,
    /// Training seconds in total.
    pub wall_s: f64,
    /// Env steps played in all, in every env ([`Counters::env_steps`]).
    pub env_steps: u64,
}

/// The metrics and evaluation files of a run, the recent scores, and when to evaluate and
/// checkpoint.
pub(super) struct EpisodeLog {
    metrics: CsvLog,
    evals: CsvLog,
    /// Both as TensorBoard scalars.
    events: EventFile,
    pub recent: Recent,
    /// Env steps of the episodes recorded (what `--total-steps` counts).
    pub played: u64,
    /// The periodic evaluations so far, (episode, mean): the best one's model is
    /// `checkpoints/best.ckpt`, the best few's the finalists.
    validations: Vec<(u64, f64)>,
    run: RunDir,
    /// When this process last wrote a checkpoint (for `--checkpoint-minutes`).
    last_save: Instant,
    /// When the metrics' buffered rows were last pushed to the file.
    last_flush: Instant,
}

impl EpisodeLog {
    pub fn open(run: &RunDir, config: &RunConfig) -> Result<EpisodeLog> {
        // Only the periodic evaluations' courses choose (rows of older versions: the
        // protocol's).
        let validations = crate::run::validations(
            &read_rows::<EvalRow>(&run.eval_path())?,
            config.evaluation.first_course,
        );
        // A resumed run's finalists are those of the evaluations it kept (the later ones'
        // models are trained again).
        if let Some(f) = config.evaluation.finalists {
            run.prune_finalists(&crate::run::ranked(&validations, f.count))?;
        }
        // A resumed run's recent figures go on from the episodes already recorded.
        let mut recent = Recent::new(100);
        let rows: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
        for r in rows.iter().rev().take(100).rev() {
            recent.push(r.score);
        }
        // TensorBoard's view of the rows kept (a resumed run dropped those past its checkpoint).
        let evals: Vec<EvalRow> = read_rows(&run.eval_path())?;
        let mut scalars: Vec<(u64, Vec<(String, f32)>)> = rows
            .iter()
            .map(|r| (r.episode, row_scalars(r, str::to_owned)))
            .chain(evals.iter().map(|r| (r.episode, eval_scalars(r))))
            .collect();
        scalars.sort_by_key(|s| s.0);
        Ok(EpisodeLog {
            metrics: CsvLog::append(&run.metrics_path())?,
            evals: CsvLog::append(&run.eval_path())?,
            events: EventFile::rewrite(run.path(), &scalars)?,
            recent,
            played: env_steps(&rows),
            validations,
            run: run.clone(),
            last_save: Instant::now(),
            last_flush: Instant::now(),
        })
    }

    /// Writes a finished episode's row.
    pub fn record(&mut self, row: &EpisodeRow) -> Result<()> {
        self.metrics.write(row)?;
        self.events
            .write(row.episode, &row_scalars(row, str::to_owned))?;
        self.recent.push(row.score);
        self.played += row.steps;
        Ok(())
    }

    /// After the rows of episodes `from + 1 ..= to` were recorded: evaluates and checkpoints
    /// when an interval was crossed (or at the end, or on time).
    pub fn after(
        &mut self,
        from: u64,
        to: u64,
        config: &RunConfig,
        evaluate: impl FnOnce() -> EvalReport,
        save: impl Fn(Saved) -> Result<()>,
    ) -> Result<()> {
        let crossed = |every: u64| to / every > from / every;
        let done = config.schedule.reached(to, self.played);
        // The last episode's model is evaluated on the validation courses too (then on the
        // protocol's by `finish`): it is a candidate for best.ckpt like every other, whether or
        // not the run's end (an episode count, or wherever `--total-steps` fell) is a multiple
        // of `--eval-every`.
        if config.evaluation.every > 0 && (crossed(config.evaluation.every) || done) {
            let report = evaluate();
            self.write_eval(&report.row(to))?;
            let best = self.validations.iter().all(|&(_, m)| report.mean > m);
            self.validations.push((to, report.mean));
            if best {
                self.metrics.sync()?;
                save(Saved::Best)?;
            }
            if let Some(f) = config.evaluation.finalists {
                // Saved before the others are pruned, and before the checkpoint of this
                // episode: a resume from it finds every finalist of the rows it keeps.
                let kept = crate::run::ranked(&self.validations, f.count);
                if kept.contains(&to) {
                    self.metrics.sync()?;
                    save(Saved::Finalist)?;
                }
                self.run.prune_finalists(&kept)?;
            }
        }
        let minutes = config.checkpoints.minutes;
        let timed = minutes > 0.0 && self.last_save.elapsed().as_secs_f64() >= 60.0 * minutes;
        if crossed(config.checkpoints.every) || done || timed {
            self.metrics.sync()?;
            save(Saved::Latest)?;
            self.last_save = Instant::now();
        }
        // Rows reach the file within seconds for whoever reads it (a CNN's 8 KB of buffered rows
        // were many minutes of episodes), without a write per episode of a fast tabular run.
        // Not synced: a crash may cut them, and a resume replays the episodes after its
        // checkpoint anyway.
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.metrics.flush()?;
            self.events.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Records an evaluation (synced: a checkpoint may follow that counts on it).
    fn write_eval(&mut self, row: &EvalRow) -> Result<()> {
        self.evals.write(row)?;
        self.evals.sync()?;
        self.events.write(row.episode, &eval_scalars(row))?;
        self.events.flush()
    }

    /// Ends this process's training: on an interrupt, checkpoints; otherwise evaluates and records the final
    /// evaluation (once: a resume of a finished run evaluates again without a second row).
    pub fn finish(
        mut self,
        counters: &Counters,
        interrupted: bool,
        evaluate: impl FnOnce() -> EvalReport,
        save: impl FnOnce() -> Result<()>,
    ) -> Result<TrainOutcome> {
        let Counters {
            episode: episodes,
            wall_s,
            env_steps,
            ..
        } = *counters;
        self.metrics.sync()?;
        self.events.flush()?;
        let eval = if interrupted {
            save()?;
            None
        } else {
            let report = evaluate();
            let recorded: Vec<EvalRow> = read_rows(&self.run.eval_path())?;
            let row = report.row(episodes);
            if recorded
                .last()
                .is_none_or(|r| (r.episode, r.first_course) != (row.episode, row.first_course))
            {
                self.write_eval(&row)?;
            }
            Some(report)
        };
        Ok(TrainOutcome {
            episodes,
            interrupted,
            eval,
            wall_s,
            env_steps,
        })
    }
}

/// An evaluation's scalars: `eval/...` for the periodic validations, `protocol/...` for the
/// protocol's (the run's final evaluation).
fn eval_scalars(row: &EvalRow) -> Vec<(String, f32)> {
    let protocol = row.first_course.unwrap_or(EVAL_SEED_BASE) == EVAL_SEED_BASE;
    row_scalars(row, |name| match (protocol, name.strip_prefix("eval/")) {
        (true, Some(rest)) => format!("protocol/{rest}"),
        _ => name.to_owned(),
    })
    .into_iter()
    // Which courses: a label, not a figure (and past f32's exact integers).
    .filter(|(name, _)| !name.ends_with("/first_course"))
    .collect()
}

/// The progress bar of a training run (hidden when not shown or stderr is not a terminal).
/// It counts `unit`s ("episodes" or "env steps").
pub(super) fn progress_bar(target: u64, start: u64, unit: &str, show: bool) -> ProgressBar {
    if !show || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(target);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit} ({{per_sec}}) {{msg}}"
        ))
        .expect("a valid template")
        .progress_chars("=> "),
    );
    bar.set_position(start);
    bar
}
