//! A seeds experiment's results: each finished run's chosen model evaluated on the protocol's
//! courses (once: the figures are kept beside the run) and exported, the figures across seeds,
//! the report files (Markdown, JSON, every seed's curve), and the pool of several experiments.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SeedsPlan;
use super::count;
use super::folder::{MODELS_DIR, seed_dir};
use crate::checkpoint::write_atomic;
use crate::config::{EVAL_EPISODES, EVAL_MAX_SCORE, EVAL_SEED_BASE, Preset, RunConfig};
use crate::error::{Error, Result};
use crate::eval::{EvalReport, evaluate};
use crate::metrics::{EVAL_FILE, EpisodeRow, EvalRow, env_steps, read_rows};
use crate::named::Named;
use crate::plot::comparison_plot;
use crate::run::{RunDir, load_chosen, validations};
use crate::stats::{Aggregate, Estimate, aggregate};
use crate::timing::{Part, Stopwatch, Timings};

/// How one seed's run went, and its chosen model's evaluation on the protocol's courses.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SeedResult {
    /// The run's seed.
    pub seed: u64,
    /// "finished", or why not.
    pub status: String,
    /// The chosen checkpoint and why it was chosen.
    pub checkpoint: Option<String>,
    /// How its model was chosen.
    pub choice: Option<String>,
    /// Training episodes of the chosen model.
    pub episode: Option<u64>,
    /// Training minutes to the chosen model, and of the whole run (`time/wall_s`: inflated
    /// where the run shared its cores).
    pub minutes_to_chosen: Option<f64>,
    /// Minutes of training in all.
    pub minutes_total: Option<f64>,
    /// Env steps to the chosen model: its training's length on any machine, shared or not.
    #[serde(default)]
    pub env_steps_to_chosen: Option<u64>,
    /// Its chosen model on the protocol's courses.
    pub protocol: Option<ProtocolScore>,
    /// That evaluation's wall seconds (none where an older flapai evaluated it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol_seconds: Option<f64>,
    /// Where the run's time went (its `timings.json`; none for a run of an older flapai).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<Timings>,
    /// Its best periodic validation by each of [`LEARNING_MARKS`] of its env steps: what it
    /// learned per env step, whatever its clock (empty for a run without periodic
    /// validations).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub best_validation_by: Vec<Mark>,
}

/// Shares of a run's env steps by which the report reads its best periodic validation: its
/// budget's (`--total-steps`; else the env steps it ended at), the last one the run's end.
pub const LEARNING_MARKS: [f64; 4] = [0.05, 0.2, 0.4, 1.0];

/// A run's best periodic validation by an env-step mark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mark {
    /// Env steps of the training episodes finished by then.
    pub env_steps: u64,
    /// The highest mean of the validations run by then (none before the first).
    pub best: Option<f64>,
}

/// The best of `validations` (episode, mean) by each of [`LEARNING_MARKS`] of `budget` env
/// steps, each validation at the env steps of the episodes `rows` had finished when it ran; the
/// last mark counts every validation (a run ends at the first episode end past its budget).
/// Empty without validations.
fn best_validation_by(rows: &[EpisodeRow], validations: &[(u64, f64)], budget: u64) -> Vec<Mark> {
    if validations.is_empty() {
        return Vec::new();
    }
    // The env steps done at the end of each episode (rows are in episode order).
    let mut done = 0;
    let at: Vec<(u64, u64)> = rows
        .iter()
        .map(|r| {
            done += r.steps;
            (r.episode, done)
        })
        .collect();
    let steps_at = |episode: u64| match at.binary_search_by_key(&episode, |a| a.0) {
        Ok(i) => at[i].1,
        // Before the first episode's row (an evaluation of the untrained policy): none yet.
        Err(0) => 0,
        Err(i) => at[i - 1].1,
    };
    let end = done.max(budget);
    LEARNING_MARKS
        .iter()
        .map(|&share| {
            let env_steps = if share >= 1.0 {
                end
            } else {
                (share * budget as f64).round() as u64
            };
            let best = validations
                .iter()
                .filter(|v| steps_at(v.0) <= env_steps)
                .map(|v| v.1)
                .reduce(f64::max);
            Mark { env_steps, best }
        })
        .collect()
}

/// The protocol's figures of one model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProtocolScore {
    /// The mean score.
    pub mean: f64,
    /// The standard deviation (over n).
    pub std: f64,
    /// The median score.
    pub median: f64,
    /// The best score.
    pub max: u32,
    /// The share of courses capped.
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
    /// The recipe.
    pub preset: Preset,
    /// The flags beside the preset (a variant).
    pub flags: Vec<String>,
    /// Runs planned.
    pub seeds: usize,
    /// Courses of the protocol's evaluation.
    pub protocol_courses: u32,
    /// The protocol's score cap.
    pub protocol_cap: u32,
    /// Every run's result, in seed order.
    pub results: Vec<SeedResult>,
    /// Across the finished runs (none if no run finished).
    pub aggregate: Option<Aggregate>,
}
/// A chosen model's protocol evaluation, kept beside its run (`protocol.json`) so that a second
/// report does not play it again.
#[derive(Serialize, Deserialize)]
struct Cached {
    checkpoint: String,
    episode: u64,
    score: ProtocolScore,
    /// The evaluation's wall seconds (absent in the files of an older flapai).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    seconds: Option<f64>,
}

/// A run's chosen model's protocol evaluation, beside the run.
const PROTOCOL_FILE: &str = "protocol.json";

/// Whether seed `seed`'s run has had its chosen model evaluated on the protocol (by its task).
pub(crate) fn evaluated(out: &Path, seed: u64) -> bool {
    seed_dir(out, seed).join(PROTOCOL_FILE).is_file()
}

pub(super) fn result_of(out: &Path, seed: u64) -> Result<SeedResult> {
    let dir = seed_dir(out, seed);
    let loaded = load_chosen(&dir, None)?;
    // Named from the experiment's folder: a report says nothing of the machine that wrote it.
    let checkpoint = loaded
        .checkpoint
        .strip_prefix(out)
        .unwrap_or(&loaded.checkpoint)
        .display()
        .to_string();
    let cache = dir.join(PROTOCOL_FILE);
    let cached: Option<Cached> = fs::read_to_string(&cache)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        // The same file of this run, wherever the experiment's folder has moved since.
        .filter(|c: &Cached| {
            Path::new(&c.checkpoint).file_name() == loaded.checkpoint.file_name()
                && c.episode == loaded.episode
        });
    let fresh = cached.is_none();
    let evaluated = match cached {
        Some(c) => c,
        None => {
            eprintln!("seed {seed}: evaluating its chosen model on the protocol's courses");
            let env = loaded.config.train_env();
            let start = Stopwatch::start();
            let report = evaluate(
                &loaded.policy,
                &env,
                EVAL_SEED_BASE,
                EVAL_EPISODES,
                EVAL_MAX_SCORE,
            );
            Cached {
                checkpoint: checkpoint.clone(),
                episode: loaded.episode,
                score: ProtocolScore::from(&report),
                seconds: Some(start.seconds()),
            }
        }
    };
    // The chosen model alone (the policy, no replay memory): small enough to commit. Exported
    // again whenever the chosen model changed (a resumed run chose another). Exported before
    // the score is written: a run is "evaluated" for the other tasks only once both are there,
    // so the task that writes the report never exports a model its own task is exporting.
    let model = out.join(MODELS_DIR).join(format!("seed-{seed}"));
    if fresh && model.exists() {
        fs::remove_dir_all(&model).map_err(|e| Error::io(&model, e))?;
    }
    if !model.exists() {
        // Whole or not at all: into a temporary folder, then renamed.
        let tmp = out
            .join(MODELS_DIR)
            .join(format!(".seed-{seed}.{}.tmp", std::process::id()));
        if tmp.exists() {
            fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
        }
        crate::run::export(&dir, &tmp, None)?;
        fs::rename(&tmp, &model).map_err(|e| Error::io(&model, e))?;
    }
    if fresh {
        let json = serde_json::to_vec_pretty(&evaluated).expect("a score always serializes");
        write_atomic(&cache, &json)?;
    }
    let (score, protocol_seconds) = (evaluated.score, evaluated.seconds);
    let rows: Vec<EpisodeRow> = read_rows(&dir.join(crate::run::METRICS_FILE))?;
    // The chosen model's row (rows are in episode order): its time, and the env steps up to it.
    let chosen = rows.iter().position(|r| r.episode == loaded.episode);
    let config = &loaded.config;
    let evals: Vec<EvalRow> = read_rows(&dir.join(EVAL_FILE))?;
    let budget = config.schedule.total_steps.unwrap_or(env_steps(&rows));
    let learned = validations(&evals, config.evaluation.first_course);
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
        protocol_seconds,
        time: Timings::read(&dir)?,
        best_validation_by: best_validation_by(&rows, &learned, budget),
    })
}

/// Evaluates every finished run and writes `report.md`, `report.json` and `curves.png`.
/// `left`: the runs that did not finish, with their status ("failed: why", "not finished:
/// running"); every other run is finished.
pub(crate) fn write(plan: &SeedsPlan, out: &Path, left: &[(u64, String)]) -> Result<SeedsReport> {
    let mut results = Vec::new();
    let mut curves = Vec::new();
    for &seed in &plan.seeds {
        if let Some((_, status)) = left.iter().find(|f| f.0 == seed) {
            results.push(SeedResult {
                seed,
                status: status.clone(),
                checkpoint: None,
                choice: None,
                episode: None,
                minutes_to_chosen: None,
                minutes_total: None,
                env_steps_to_chosen: None,
                protocol: None,
                protocol_seconds: None,
                time: None,
                best_validation_by: Vec::new(),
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
        Preset::Cnn | Preset::CnnFull => 200.0,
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
        "| seed | status | chosen model | mean | std | median | max | capped | env steps to it | training minutes to it | training minutes |"
    );
    let _ = writeln!(s, "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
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
            cell(x.minutes_to_chosen),
            cell(x.minutes_total),
        );
    }
    if r.results.iter().any(|x| x.minutes_total.is_some()) {
        let _ = writeln!(
            s,
            "\nTraining minutes count to the chosen model's episode and to the run's last episode; \
             the finalists' second validation and the evaluations after training come on top (the \
             table of where the time went has the whole)."
        );
    }
    if let Some(a) = &r.aggregate {
        // One run has no spread to resample: its figure alone, not an interval of one point.
        let e = |e: Estimate| match a.runs {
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
    learning_table(&mut s, &r.results);
    time_table(&mut s, &r.results);
    s
}

/// A figure of a report's table to two decimals, or "-" where there is none.
pub(crate) fn cell(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.2}"))
}

/// The report's table of each run's best periodic validation by [`LEARNING_MARKS`] of its env
/// steps, headed by the first such run's marks.
fn learning_table(s: &mut String, results: &[SeedResult]) {
    let marked: Vec<&SeedResult> = results
        .iter()
        .filter(|x| !x.best_validation_by.is_empty())
        .collect();
    let Some(first) = marked.first() else {
        return;
    };
    let _ = writeln!(
        s,
        "\nLearning per env step: each run's best periodic validation (its mean on the \
         validation courses) by these shares of its env-step budget, the last at the run's end:\n"
    );
    let head: Vec<String> = LEARNING_MARKS
        .iter()
        .zip(&first.best_validation_by)
        .map(|(share, m)| format!("{:.0}% ({} env steps)", share * 100.0, m.env_steps))
        .collect();
    let _ = writeln!(s, "| seed | {} |", head.join(" | "));
    let _ = writeln!(s, "|---:|{}", "---:|".repeat(head.len()));
    for x in marked {
        let cells: Vec<String> = x.best_validation_by.iter().map(|m| cell(m.best)).collect();
        let _ = writeln!(s, "| {} | {} |", x.seed, cells.join(" | "));
    }
}

/// The report's table of where each run's time went, in minutes and as shares of the run.
/// "other" is the loop's time that no part covers (its bookkeeping; the whole play of a tabular
/// agent); "chosen model" is the protocol evaluation of the run's chosen model (100 courses at
/// the cap), which the experiment plays after the run. A run resumed from a run of an older
/// flapai is timed from that episode on (the seed's cell says so).
fn time_table(s: &mut String, results: &[SeedResult]) {
    let timed: Vec<(&SeedResult, &Timings)> = results
        .iter()
        .filter_map(|x| x.time.as_ref().map(|t| (x, t)))
        .collect();
    if timed.is_empty() {
        return;
    }
    let parts = <Part as clap::ValueEnum>::value_variants();
    let _ = writeln!(
        s,
        "\nWhere the time went (`timings.json`, and the chosen model's evaluation on the \
         protocol's {EVAL_EPISODES} courses at cap {EVAL_MAX_SCORE}: minutes, and the share of \
         the whole; \"protocol\" is the run's own last evaluation):\n"
    );
    let head: Vec<&str> = parts.iter().map(|p| p.name()).collect();
    let _ = writeln!(
        s,
        "| seed | {} | other | chosen model | in all |",
        head.join(" | ")
    );
    let _ = writeln!(s, "|---:|{}---:|---:|---:|", "---:|".repeat(parts.len()));
    for (x, t) in timed {
        // The loop's wall time, from the first episode (or the resume) timed to the run's end.
        let timed: f64 = t.seconds.values().sum();
        let other = (t.wall_s - timed).max(0.0);
        let chosen = x.protocol_seconds.unwrap_or(0.0);
        let total = timed + other + chosen;
        let cell = |sec: f64| format!("{:.1} ({:.0}%)", sec / 60.0, 100.0 * sec / total);
        let cells: Vec<String> = parts.iter().map(|&p| cell(t.of(p))).collect();
        let since = match t.since_episode {
            0 => String::new(),
            e => format!(" (from episode {e})"),
        };
        let chosen = x.protocol_seconds.map_or("-".into(), cell);
        let _ = writeln!(
            s,
            "| {}{since} | {} | {} | {chosen} | {:.1} |",
            x.seed,
            cells.join(" | "),
            cell(other),
            total / 60.0
        );
    }
}
