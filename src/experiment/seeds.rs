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

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::stats::{Aggregate, aggregate};
use crate::checkpoint::write_atomic;
use crate::config::{EVAL_EPISODES, EVAL_MAX_SCORE, EVAL_SEED_BASE, Preset, RunConfig, Schedule};
use crate::error::{Error, Result};
use crate::eval::{EvalReport, evaluate};
use crate::metrics::{EpisodeRow, env_steps, read_rows};
use crate::plot::comparison_plot;
use crate::run::{RunDir, load_chosen};
use crate::train::{Length, STOP, install_stop_handler};

/// What a seeds experiment trains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedsPlan {
    pub preset: Preset,
    pub seeds: Vec<u64>,
    /// Each run's length (none given: the preset's).
    #[serde(flatten)]
    pub length: Length,
    /// More `flapai train` flags of every run, over the preset's (a variant, for ablations).
    #[serde(default)]
    pub flags: Vec<String>,
}

impl SeedsPlan {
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

#[derive(Serialize, Deserialize)]
struct Manifest {
    flapai: String,
    plan: SeedsPlan,
    /// The preset's config when the experiment started: the plan names the preset, and a
    /// flapai whose preset has changed since must not start the remaining runs on another
    /// recipe (manifests before it: not checked).
    #[serde(default)]
    preset_config: Option<RunConfig>,
}

impl Manifest {
    /// The schedule a run of this experiment trains to, whose config's own is `own`: the plan's
    /// length over the experiment's preset's, as a fresh run of the plan gets it (so that an
    /// extended plan's runs are those of a fresh experiment), or over the run's own where the
    /// manifest predates the recorded preset.
    fn schedule(&self, own: &Schedule) -> Schedule {
        let base = self.preset_config.as_ref().map_or(own, |c| &c.schedule);
        self.plan.length.applied_to(base)
    }
}

/// How one seed's run went, and its chosen model's evaluation on the protocol's courses.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedResult {
    pub seed: u64,
    /// "finished", or why not.
    pub status: String,
    /// The chosen checkpoint and why it was chosen.
    pub checkpoint: Option<String>,
    pub choice: Option<String>,
    /// Training episodes of the chosen model.
    pub episode: Option<u64>,
    /// Training minutes to the chosen model, and of the whole run (`time/wall_s`: inflated
    /// where the run shared its cores).
    pub minutes_to_chosen: Option<f64>,
    pub minutes_total: Option<f64>,
    /// Env steps to the chosen model: its training's length on any machine, shared or not.
    #[serde(default)]
    pub env_steps_to_chosen: Option<u64>,
    pub protocol: Option<ProtocolScore>,
}

/// The protocol's figures of one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProtocolScore {
    pub mean: f64,
    pub std: f64,
    pub median: f64,
    pub max: u32,
    pub capped: f64,
}

impl From<&EvalReport> for ProtocolScore {
    fn from(r: &EvalReport) -> Self {
        ProtocolScore {
            mean: r.mean,
            std: r.std,
            median: r.median,
            max: r.max,
            capped: r.capped,
        }
    }
}

/// What `report.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct SeedsReport {
    /// The command that runs (or resumes) the experiment.
    pub command: String,
    pub preset: Preset,
    /// The flags beside the preset (a variant).
    pub flags: Vec<String>,
    pub seeds: usize,
    pub protocol_courses: u32,
    pub protocol_cap: u32,
    pub results: Vec<SeedResult>,
    /// Across the finished runs (none if no run finished).
    pub aggregate: Option<Aggregate>,
}

/// How a call to [`run_seeds`] ended.
pub enum SeedsOutcome {
    Done(SeedsReport),
    /// Stopped (Ctrl-C or SIGTERM): the runs checkpointed; the same command resumes them.
    Interrupted,
}

/// The folder of seed `seed`'s run.
/// Where each seed's chosen model is exported (`OUT/models/seed-N`, a run folder of its own).
const MODELS_DIR: &str = "models";

fn seed_dir(out: &Path, seed: u64) -> PathBuf {
    out.join(format!("seed-{seed}"))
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

/// The experiment folder: created, or an earlier one of the same plan (with [`Rerun::Extend`],
/// one whose runs were shorter: its manifest then records the new length). Returns its manifest.
fn open(out: &Path, plan: &SeedsPlan, rerun: Rerun) -> Result<Manifest> {
    let manifest = out.join("experiment.json");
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
    if out.exists()
        && fs::read_dir(out)
            .map_err(|e| Error::io(out, e))?
            .next()
            .is_some()
    {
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
enum Stage {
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
fn stage(out: &Path, experiment: &Manifest, seed: u64) -> Result<Stage> {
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
    let manifest = open(out, plan, rerun)?;
    install_stop_handler();
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let threads = (cores / jobs).max(1);
    // Each run's length, for the progress lines: the preset's under the plan's (an experiment
    // from before the preset was recorded: the plan's alone).
    let length = match &manifest.preset_config {
        Some(c) => Length::of(&manifest.schedule(&c.schedule)),
        None => plan.length,
    };
    let mut queue: Vec<(u64, Stage)> = Vec::new();
    for &seed in &plan.seeds {
        match stage(out, &manifest, seed)? {
            Stage::Done => eprintln!("seed {seed}: finished earlier"),
            s => queue.push((seed, s)),
        }
    }
    // A run that has not started would train today's preset: it must be the experiment's.
    let recipe_changed = manifest
        .preset_config
        .as_ref()
        .is_some_and(|c| *c != plan.preset.config());
    if recipe_changed && queue.iter().any(|(_, s)| matches!(s, Stage::Start)) {
        return Err(Error::invalid(format!(
            "{}: --preset {} has changed since this experiment started (with flapai {}): \
             the runs not yet started would train another recipe; resume it with that \
             flapai, or pick another --out",
            out.display(),
            plan.preset.name(),
            manifest.flapai
        )));
    }
    queue.reverse();
    let mut running: Vec<InFlight> = Vec::new();
    let mut failed: Vec<(u64, String)> = Vec::new();
    let mut last_progress = Instant::now();
    loop {
        if STOP.load(Ordering::Relaxed) {
            // Each run checkpoints and exits, as on Ctrl-C (which a terminal sends them too).
            for run in &running {
                crate::model::signal::terminate(run.child.id());
            }
            for mut run in running {
                let seed = run.seed;
                match run.child.wait() {
                    Ok(status) if status.success() => {
                        eprintln!("seed {seed}: stopped, its checkpoint saved")
                    }
                    // A second signal (to the run's own process too, say) exits at once: its
                    // newest checkpoint on disk is the one it resumes from.
                    _ => eprintln!(
                        "seed {seed}: stopped without a checkpoint of where it was (it had \
                         another signal); it resumes from its newest checkpoint"
                    ),
                }
            }
            return Ok(SeedsOutcome::Interrupted);
        }
        while running.len() < jobs
            && let Some((seed, stage)) = queue.pop()
        {
            // Read before the run starts: a resumed run drops its rows past its checkpoint.
            let (how, steps_then) = match stage {
                Stage::Resume(_) => match resume_point(out, seed)? {
                    (Some(episode), steps) => (
                        format!("resumed from its checkpoint of episode {episode}"),
                        steps,
                    ),
                    (None, _) => ("started again (it had no checkpoint yet)".to_string(), 0),
                },
                _ => ("started".to_string(), 0),
            };
            let child = spawn(exe, out, plan, seed, &stage, threads)?;
            eprintln!("seed {seed}: {how} ({})", count(threads, "thread"));
            running.push(InFlight {
                seed,
                child,
                started: Instant::now(),
                steps_then,
            });
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut k = 0;
        while k < running.len() {
            let status = running[k].child.try_wait().map_err(|e| Error::io(exe, e))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let InFlight { seed, started, .. } = running.swap_remove(k);
            let minutes = started.elapsed().as_secs_f64() / 60.0;
            if status.success() && !matches!(stage(out, &manifest, seed)?, Stage::Done) {
                // Its own process was stopped (a signal to it alone): it checkpointed and left
                // before its end. The experiment stops as on Ctrl-C, to be resumed; a report
                // now would count an unfinished run.
                let done = episodes_done(out, seed);
                eprintln!("seed {seed}: stopped at episode {done}, its checkpoint saved");
                STOP.store(true, Ordering::Relaxed);
            } else if status.success() {
                eprintln!("seed {seed}: finished ({minutes:.1} min in this session)");
            } else {
                let why = last_line(&out.join("logs").join(format!("seed-{seed}.log")));
                eprintln!("seed {seed}: FAILED ({status}): {why}");
                failed.push((seed, why));
            }
        }
        if last_progress.elapsed() > Duration::from_secs(60) {
            let line: Vec<String> = running
                .iter()
                .map(|run| {
                    let seed = run.seed;
                    let at = format!("seed {seed} at episode {}", episodes_done(out, seed));
                    // How far along its length: env steps where it has them (the rows are a
                    // few MB at most), else episodes.
                    match (length.total_steps, length.episodes) {
                        (Some(n), _) => match steps_done(out, seed) {
                            Some(played) => format!(
                                "{at} ({played} of {n} env steps, {:.0}%{})",
                                100.0 * played as f64 / n as f64,
                                run.time_left(played, n)
                                    .map_or(String::new(), |t| format!(", {t} left at this rate"))
                            ),
                            None => at,
                        },
                        (None, Some(e)) => format!("{at} of {e}"),
                        (None, None) => at,
                    }
                })
                .collect();
            eprintln!("{}", line.join(", "));
            last_progress = Instant::now();
        }
    }
    Ok(SeedsOutcome::Done(report(plan, out, &failed)?))
}

/// A run of the experiment in flight: its process, when this experiment started it, and the
/// env steps its run had played then (a resumed run's earlier steps do not count in its rate).
struct InFlight {
    seed: u64,
    child: Child,
    started: Instant,
    steps_then: u64,
}

impl InFlight {
    /// The time until `played` reaches `total` env steps at the run's rate since it started
    /// here; none before it has played a step here.
    fn time_left(&self, played: u64, total: u64) -> Option<String> {
        let here = played.checked_sub(self.steps_then)?;
        time_left(here, total.saturating_sub(played), self.started.elapsed())
    }
}

/// `left` steps at the rate of `done` in `elapsed`, as "1 h 05 min" or "12 min" (rounded up);
/// none without a rate.
fn time_left(done: u64, left: u64, elapsed: Duration) -> Option<String> {
    if done == 0 || elapsed.is_zero() {
        return None;
    }
    let seconds = left as f64 * elapsed.as_secs_f64() / done as f64;
    let minutes = (seconds / 60.0).ceil() as u64;
    Some(match minutes {
        0..60 => format!("{minutes} min"),
        _ => format!("{} h {:02} min", minutes / 60, minutes % 60),
    })
}

fn spawn(
    exe: &Path,
    out: &Path,
    plan: &SeedsPlan,
    seed: u64,
    stage: &Stage,
    threads: usize,
) -> Result<Child> {
    let dir = seed_dir(out, seed);
    let mut c = Command::new(exe);
    match stage {
        Stage::Resume(schedule) => {
            c.args(["train", "--quiet", "--resume"]).arg(&dir);
            // The run's length in the experiment, which --extend may have made longer than
            // its config's.
            c.args(Length::of(schedule).flags());
        }
        _ => {
            let preset = plan.preset.name();
            c.args([
                "train",
                "--quiet",
                "--preset",
                preset,
                "--seed",
                &seed.to_string(),
            ])
            .arg("--run-dir")
            .arg(&dir);
            c.args(plan.length.flags());
            c.args(&plan.flags);
        }
    }
    let log_path = out.join("logs").join(format!("seed-{seed}.log"));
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

/// The last non-empty line of a log (why a run failed).
fn last_line(path: &Path) -> String {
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
fn steps_done(out: &Path, seed: u64) -> Option<u64> {
    let path = seed_dir(out, seed).join(crate::run::METRICS_FILE);
    let rows: Vec<EpisodeRow> = read_rows(&path).ok()?;
    Some(env_steps(&rows))
}

/// Where seed `seed`'s run resumes: its newest checkpoint's episode (none: it has none, and
/// starts again) and the env steps played by then.
fn resume_point(out: &Path, seed: u64) -> Result<(Option<u64>, u64)> {
    let run = RunDir::open(&seed_dir(out, seed))?.0;
    let episode = run.latest_checkpoint()?.map(|(e, _)| e);
    let rows: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
    let by_then = rows.partition_point(|r| Some(r.episode) <= episode);
    Ok((episode, env_steps(&rows[..by_then])))
}

/// Episodes recorded so far by seed `seed`'s run.
fn episodes_done(out: &Path, seed: u64) -> usize {
    let path = seed_dir(out, seed).join(crate::run::METRICS_FILE);
    fs::read_to_string(path).map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// A chosen model's protocol evaluation, kept beside its run (`protocol.json`) so that a second
/// report does not play it again.
#[derive(Serialize, Deserialize)]
struct Cached {
    checkpoint: String,
    episode: u64,
    score: ProtocolScore,
}

fn result_of(out: &Path, seed: u64) -> Result<SeedResult> {
    let dir = seed_dir(out, seed);
    let loaded = load_chosen(&dir, None)?;
    let checkpoint = loaded.checkpoint.display().to_string();
    let cache = dir.join("protocol.json");
    let cached: Option<Cached> = fs::read_to_string(&cache)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        // The same file of this run, wherever the experiment's folder has moved since.
        .filter(|c: &Cached| {
            Path::new(&c.checkpoint).file_name() == loaded.checkpoint.file_name()
                && c.episode == loaded.episode
        });
    let fresh = cached.is_none();
    let score = match cached {
        Some(c) => c.score,
        None => {
            eprintln!("seed {seed}: evaluating its chosen model on the protocol's courses");
            let env = loaded.config.train_env();
            let report = evaluate(
                &loaded.policy,
                &env,
                EVAL_SEED_BASE,
                EVAL_EPISODES,
                EVAL_MAX_SCORE,
            );
            let c = Cached {
                checkpoint: checkpoint.clone(),
                episode: loaded.episode,
                score: ProtocolScore::from(&report),
            };
            let json = serde_json::to_vec_pretty(&c).expect("a score always serializes");
            write_atomic(&cache, &json)?;
            c.score
        }
    };
    // The chosen model alone (the policy, no replay memory): small enough to commit.
    // Exported again whenever the chosen model changed (a resumed run chose another).
    let model = out.join(MODELS_DIR).join(format!("seed-{seed}"));
    if fresh && model.exists() {
        fs::remove_dir_all(&model).map_err(|e| Error::io(&model, e))?;
    }
    if !model.exists() {
        crate::run::export(&dir, &model, None)?;
    }
    let rows: Vec<EpisodeRow> = read_rows(&dir.join(crate::run::METRICS_FILE))?;
    // The chosen model's row (rows are in episode order): its time, and the env steps up to it.
    let chosen = rows.iter().position(|r| r.episode == loaded.episode);
    Ok(SeedResult {
        seed,
        status: "finished".into(),
        checkpoint: Some(checkpoint),
        choice: Some(loaded.choice.describe()),
        episode: Some(loaded.episode),
        minutes_to_chosen: chosen.map(|i| rows[i].wall_s / 60.0),
        minutes_total: rows.last().map(|r| r.wall_s / 60.0),
        env_steps_to_chosen: chosen.map(|i| env_steps(&rows[..=i])),
        protocol: Some(score),
    })
}

/// Evaluates every finished run and writes `report.md`, `report.json` and `curves.png`.
fn report(plan: &SeedsPlan, out: &Path, failed: &[(u64, String)]) -> Result<SeedsReport> {
    let mut results = Vec::new();
    let mut curves = Vec::new();
    for &seed in &plan.seeds {
        if let Some((_, why)) = failed.iter().find(|f| f.0 == seed) {
            results.push(SeedResult {
                seed,
                status: format!("failed: {why}"),
                checkpoint: None,
                choice: None,
                episode: None,
                minutes_to_chosen: None,
                minutes_total: None,
                env_steps_to_chosen: None,
                protocol: None,
            });
            continue;
        }
        results.push(result_of(out, seed)?);
        let rows: Vec<EpisodeRow> = read_rows(&seed_dir(out, seed).join(crate::run::METRICS_FILE))?;
        curves.push((format!("seed {seed}"), rows));
    }
    let report = SeedsReport {
        command: plan.command(),
        preset: plan.preset,
        flags: plan.flags.clone(),
        seeds: plan.seeds.len(),
        protocol_courses: EVAL_EPISODES,
        protocol_cap: EVAL_MAX_SCORE,
        aggregate: aggregate_of(&results, plan.preset),
        results,
    };
    let json = serde_json::to_vec_pretty(&report).expect("a report always serializes");
    write_atomic(&out.join("report.json"), &json)?;
    write_atomic(&out.join("report.md"), markdown(&report).as_bytes())?;
    if !curves.is_empty() {
        let variant: String = plan.flags.iter().map(|f| format!(" {f}")).collect();
        let title = format!(
            "--preset {}{variant}: every seed's training curve",
            plan.preset.name()
        );
        comparison_plot(&curves, &title, &out.join("curves.png"))?;
    }
    Ok(report)
}

/// What [`pool`] reads of a `report.json`.
#[derive(Deserialize)]
struct StoredReport {
    preset: Preset,
    protocol_courses: u32,
    protocol_cap: u32,
    results: Vec<SeedResult>,
}

/// One report across the seeds of several experiments of one recipe (their `report.json`s and
/// exported models; nothing is trained, evaluated or written): every seed's result, in seed
/// order, and the aggregate figures over all of them, with the same bootstrap as a single
/// experiment's report. Refused: experiments of other presets or protocols, runs whose
/// configs differ in anything but their seeds (their exported models' `config.json`), a seed
/// in two experiments.
pub fn pool(dirs: &[PathBuf]) -> Result<SeedsReport> {
    if dirs.len() < 2 {
        return Err(Error::invalid("pool needs two experiment folders or more"));
    }
    let refuse = |dir: &Path, why: String, at: &Path| {
        Error::invalid(format!(
            "{}: {why} (against {}): only runs of one recipe pool",
            dir.display(),
            at.display()
        ))
    };
    // The first experiment's preset and protocol, and the first finished run's config (seed
    // 0), with the folders they came from: what every other must share.
    let mut protocol: Option<((Preset, u32, u32), &Path)> = None;
    let mut recipe: Option<(RunConfig, &Path)> = None;
    let mut results: Vec<SeedResult> = Vec::new();
    for dir in dirs {
        let path = dir.join("report.json");
        let text = fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let report: StoredReport = serde_json::from_str(&text)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
        let this = (report.preset, report.protocol_courses, report.protocol_cap);
        match protocol {
            None => protocol = Some((this, dir)),
            Some((want, at)) if want.0 != this.0 => {
                let why = format!("--preset {}, not {}", this.0.name(), want.0.name());
                return Err(refuse(dir, why, at));
            }
            Some((want, at)) if want != this => {
                return Err(refuse(dir, "another protocol".into(), at));
            }
            Some(_) => {}
        }
        for r in &report.results {
            if results.iter().any(|x| x.seed == r.seed) {
                return Err(Error::invalid(format!(
                    "{}: seed {} is in an earlier experiment too",
                    dir.display(),
                    r.seed
                )));
            }
            if r.protocol.is_none() {
                continue;
            }
            let model = dir.join(MODELS_DIR).join(format!("seed-{}", r.seed));
            let (_, mut config) = RunDir::open(&model)?;
            config.seed = 0;
            match &recipe {
                None => recipe = Some((config, dir)),
                Some((want, at)) if *want != config => {
                    let why = format!("seed {}'s config is another recipe", r.seed);
                    return Err(refuse(dir, why, at));
                }
                Some(_) => {}
            }
        }
        results.extend(report.results);
    }
    let ((preset, courses, cap), _) = protocol.expect("two folders or more were read");
    // In seed order, as one experiment's report has them (the bootstrap resamples by index).
    results.sort_by_key(|r| r.seed);
    let Some(aggregate) = aggregate_of(&results, preset) else {
        return Err(Error::invalid("no finished run in these experiments"));
    };
    let names: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    Ok(SeedsReport {
        command: format!("flapai experiment pool {}", names.join(" ")),
        preset,
        flags: Vec::new(),
        seeds: results.len(),
        protocol_courses: courses,
        protocol_cap: cap,
        results,
        aggregate: Some(aggregate),
    })
}

/// The figures across the finished runs of `results` (none if no run finished).
fn aggregate_of(results: &[SeedResult], preset: Preset) -> Option<Aggregate> {
    let scores: Vec<f64> = results
        .iter()
        .filter_map(|r| r.protocol.as_ref().map(|p| p.mean))
        .collect();
    (!scores.is_empty()).then(|| aggregate(&scores, threshold(preset)))
}

/// The score a run of the preset should pass (`docs/results.md`: issue "Learning that holds on
/// every seed").
pub fn threshold(preset: Preset) -> f64 {
    match preset {
        Preset::Paper => 200.0,
        Preset::Solved => 10_000.0,
        Preset::Ffnn => 1000.0,
        Preset::Cnn => 200.0,
    }
}

/// `n` things, in the singular for one.
fn count(n: usize, thing: &str) -> String {
    match n {
        1 => format!("1 {thing}"),
        n => format!("{n} {thing}s"),
    }
}

/// The report for people.
pub fn markdown(r: &SeedsReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# `--preset {}{}` over {}\n\nEach seed's chosen model (its best periodic \
         evaluation on the validation courses, or with `--finalists` the best of its finalists \
         validated again there; else its newest checkpoint), evaluated on the protocol's {} \
         courses capped at {}.\n",
        r.preset.name(),
        r.flags.iter().map(|f| format!(" {f}")).collect::<String>(),
        count(r.seeds, "seed"),
        r.protocol_courses,
        r.protocol_cap
    );
    let _ = writeln!(
        s,
        "```\n{}\n```\n\nEach seed's chosen model, exported: `models/seed-N` (`flapai eval \
         models/seed-N` evaluates it again).\n",
        r.command
    );
    let _ = writeln!(
        s,
        "| seed | status | chosen model | mean | std | median | max | capped | env steps to it | minutes to it | minutes in all |"
    );
    let _ = writeln!(s, "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let opt = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    for x in &r.results {
        let chosen = match (x.episode, &x.choice) {
            (Some(e), Some(c)) => format!("episode {e}: {c}"),
            _ => "-".into(),
        };
        let p = x.protocol.as_ref();
        let _ = writeln!(
            s,
            "| {} | {} | {chosen} | {} | {} | {} | {} | {} | {} | {} | {} |",
            x.seed,
            x.status,
            p.map_or("-".into(), |p| format!("{:.2}", p.mean)),
            p.map_or("-".into(), |p| format!("{:.2}", p.std)),
            p.map_or("-".into(), |p| format!("{}", p.median)),
            p.map_or("-".into(), |p| format!("{}", p.max)),
            p.map_or("-".into(), |p| format!("{:.0}%", p.capped * 100.0)),
            x.env_steps_to_chosen.map_or("-".into(), |n| n.to_string()),
            opt(x.minutes_to_chosen),
            opt(x.minutes_total),
        );
    }
    if let Some(a) = &r.aggregate {
        // One run has no spread to resample: its figure alone, not an interval of one point.
        let e = |e: super::stats::Estimate| match a.runs {
            1 => format!("{:.2}", e.value),
            _ => format!("{:.2} [{:.2}, {:.2}]", e.value, e.low, e.high),
        };
        let across = match a.runs {
            1 => "the one finished run (no interval: that takes two runs or more)".to_string(),
            n => format!("the {n} finished runs (95% bootstrap confidence intervals over runs)"),
        };
        let _ = writeln!(
            s,
            "\nAcross {across}:\n\n\
             - mean {}\n- median {}\n- IQM {}\n- runs with a mean of {} or more: {:.0}%",
            e(a.mean),
            e(a.median),
            e(a.iqm),
            a.threshold,
            a.share_past * 100.0
        );
    } else {
        let _ = writeln!(s, "\nNo run finished.");
    }
    s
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

    #[test]
    fn a_run_resumes_at_its_checkpoint_with_the_steps_played_by_then() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        let dir = seed_dir(out, 3);
        let run = RunDir::create(&dir, &crate::config::Preset::Paper.config()).unwrap();
        let row = |episode, steps| EpisodeRow {
            episode,
            steps,
            score: 0,
            ret: 0.0,
            epsilon: 0.0,
            lr: 0.0,
            table_states: 0,
            truncated: false,
            loss: None,
            updates: 0,
            wall_s: 0.0,
            sps: 0.0,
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
}
