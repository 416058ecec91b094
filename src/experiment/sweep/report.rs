//! A sweep's report: per variant the per-seed protocol means, the mean, median and IQM with 95%
//! bootstrap intervals, the share past the preset's threshold, the env steps and minutes to the
//! chosen models, and the difference from the baseline paired per seed; one plot of every
//! variant's IQM with its interval, and one of every run's curve.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::{SweepPlan, Variant};
use crate::checkpoint::write_atomic;
use crate::config::{EVAL_EPISODES, EVAL_MAX_SCORE, Preset};
use crate::error::Result;
use crate::experiment::seeds::{LEARNING_MARKS, SeedResult, SeedsReport, cell, threshold};
use crate::metrics::{EpisodeRow, read_rows};
use crate::named::Named;
use crate::plot::{comparison_plot, interval_plot};
use crate::stats::{Aggregate, Estimate, bootstrap, mean};

/// A variant's difference from the baseline, over the seeds both finished: the mean of the
/// per-seed differences of their protocol means, with its 95% bootstrap interval.
#[derive(Clone, Debug, Serialize)]
pub struct Paired {
    /// Seeds paired.
    pub seeds: usize,
    /// The mean difference of the per-seed means, with its interval.
    pub difference: Estimate,
}

/// One variant's line of the report.
#[derive(Clone, Debug, Serialize)]
pub struct VariantResult {
    /// The variant's name.
    pub name: String,
    /// Its flags.
    pub flags: Vec<String>,
    /// Every run's result, in seed order.
    pub results: Vec<SeedResult>,
    /// The figures across its finished runs.
    pub aggregate: Option<Aggregate>,
    /// Means over its finished runs.
    pub env_steps_to_chosen: Option<f64>,
    /// The median minutes of training to the chosen models.
    pub minutes_to_chosen: Option<f64>,
    /// Against the baseline (none for the baseline itself, or with no seed finished by both).
    pub paired: Option<Paired>,
    /// The mean over its finished runs of their best periodic validation by each of
    /// [`LEARNING_MARKS`] of their env steps (none at a mark that a run reached without a
    /// validation; empty where its runs validate only at the end).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub best_validation_by: Vec<Option<f64>>,
}

/// [`VariantResult::best_validation_by`] of these runs.
fn mean_learning(results: &[SeedResult]) -> Vec<Option<f64>> {
    let finished: Vec<&SeedResult> = results.iter().filter(|x| x.protocol.is_some()).collect();
    if finished.is_empty() || finished.iter().any(|x| x.best_validation_by.is_empty()) {
        return Vec::new();
    }
    (0..LEARNING_MARKS.len())
        .map(|i| {
            let bests: Option<Vec<f64>> = finished
                .iter()
                .map(|x| x.best_validation_by[i].best)
                .collect();
            bests.map(|b| mean(&b))
        })
        .collect()
}

/// What the sweep's `report.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// The command that runs the sweep.
    pub command: String,
    /// The recipe.
    pub preset: Preset,
    /// The seeds of every variant.
    pub seeds: Vec<u64>,
    /// The score a run should pass.
    pub threshold: f64,
    /// Courses of the protocol's evaluation.
    pub protocol_courses: u32,
    /// The protocol's score cap.
    pub protocol_cap: u32,
    /// The baseline first, then the variants.
    pub variants: Vec<VariantResult>,
}

/// The seed's protocol mean in `results`, if that run finished.
fn score_of(results: &[SeedResult], seed: u64) -> Option<f64> {
    results
        .iter()
        .find(|r| r.seed == seed)
        .and_then(|r| r.protocol.as_ref())
        .map(|p| p.mean)
}

fn mean_of(values: impl Iterator<Item = f64>) -> Option<f64> {
    let v: Vec<f64> = values.collect();
    (!v.is_empty()).then(|| mean(&v))
}

/// The report of the sweep in `out` from its variants' own reports (the baseline first), written
/// as `report.json`, `report.md`, `iqm.png` and `curves.png`.
pub(super) fn write(
    out: &Path,
    plan: &SweepPlan,
    variants: Vec<(Variant, SeedsReport)>,
) -> Result<SweepReport> {
    let baseline = variants[0].1.results.clone();
    let mut lines = Vec::new();
    let mut curves = Vec::new();
    for (variant, r) in variants {
        let diffs: Vec<f64> = plan
            .seeds
            .iter()
            .filter_map(|&s| Some(score_of(&r.results, s)? - score_of(&baseline, s)?))
            .collect();
        let paired = (!lines.is_empty() && !diffs.is_empty()).then(|| Paired {
            seeds: diffs.len(),
            difference: bootstrap(&diffs, mean, 4),
        });
        for x in r.results.iter().filter(|x| x.protocol.is_some()) {
            let dir = out.join(&variant.name).join(format!("seed-{}", x.seed));
            let rows: Vec<EpisodeRow> = read_rows(&dir.join(crate::run::METRICS_FILE))?;
            curves.push((format!("{} seed {}", variant.name, x.seed), rows));
        }
        lines.push(VariantResult {
            name: variant.name,
            flags: variant.flags,
            env_steps_to_chosen: mean_of(
                r.results
                    .iter()
                    .filter_map(|x| x.env_steps_to_chosen.map(|n| n as f64)),
            ),
            minutes_to_chosen: mean_of(r.results.iter().filter_map(|x| x.minutes_to_chosen)),
            aggregate: r.aggregate,
            best_validation_by: mean_learning(&r.results),
            results: r.results,
            paired,
        });
    }
    let report = SweepReport {
        command: plan.command(),
        preset: plan.preset,
        seeds: plan.seeds.clone(),
        threshold: threshold(plan.preset),
        protocol_courses: EVAL_EPISODES,
        protocol_cap: EVAL_MAX_SCORE,
        variants: lines,
    };
    let json = serde_json::to_vec_pretty(&report).expect("a report always serializes");
    write_atomic(&out.join("report.json"), &json)?;
    write_atomic(&out.join("report.md"), markdown(&report).as_bytes())?;
    let points: Vec<(String, f64, f64, f64)> = report
        .variants
        .iter()
        .filter_map(|v| {
            let iqm = v.aggregate.as_ref()?.iqm;
            Some((v.name.clone(), iqm.value, iqm.low, iqm.high))
        })
        .collect();
    if !points.is_empty() {
        let title = format!(
            "--preset {}: each variant's IQM over {} seeds, 95% CI",
            plan.preset.name(),
            plan.seeds.len()
        );
        interval_plot(
            &points,
            &title,
            "protocol mean score (IQM over seeds)",
            &out.join("iqm.png"),
        )?;
    }
    if !curves.is_empty() {
        let title = format!(
            "--preset {} sweep: every run's training curve",
            plan.preset.name()
        );
        comparison_plot(&curves, &title, &out.join("curves.png"))?;
    }
    Ok(report)
}

/// The report for people.
pub fn markdown(r: &SweepReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# A sweep of `--preset {}` over {} seeds\n\nEach run's chosen model evaluated on the \
         protocol's {} courses capped at {}; per variant, the figures across its seeds (95% \
         bootstrap confidence intervals over seeds), and its difference from the baseline \
         (the preset as it is) paired per seed.\n\n```\n{}\n```\n",
        r.preset.name(),
        r.seeds.len(),
        r.protocol_courses,
        r.protocol_cap,
        r.command
    );
    let _ = writeln!(
        s,
        "| variant | flags | per-seed means | mean | median | IQM | past {} | env steps to the chosen | minutes to the chosen | vs baseline (paired) |",
        r.threshold
    );
    let _ = writeln!(s, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|");
    let e = |e: &Estimate| format!("{:.2} [{:.2}, {:.2}]", e.value, e.low, e.high);
    for v in &r.variants {
        let per_seed: Vec<String> = v
            .results
            .iter()
            .map(|x| {
                x.protocol
                    .as_ref()
                    .map_or("-".into(), |p| format!("{:.2}", p.mean))
            })
            .collect();
        let a = v.aggregate.as_ref();
        let flags = match v.flags.is_empty() {
            true => "(the preset)".to_string(),
            false => format!("`{}`", v.flags.join(" ")),
        };
        let _ = writeln!(
            s,
            "| {} | {flags} | {} | {} | {} | {} | {} | {} | {} | {} |",
            v.name,
            per_seed.join(", "),
            a.map_or("-".into(), |a| e(&a.mean)),
            a.map_or("-".into(), |a| e(&a.median)),
            a.map_or("-".into(), |a| e(&a.iqm)),
            a.map_or("-".into(), |a| format!("{:.0}%", a.share_past * 100.0)),
            v.env_steps_to_chosen
                .map_or("-".into(), |n| format!("{n:.0}")),
            v.minutes_to_chosen
                .map_or("-".into(), |m| format!("{m:.2}")),
            match &v.paired {
                Some(p) => format!(
                    "{:+.2} [{:+.2}, {:+.2}] (n={})",
                    p.difference.value, p.difference.low, p.difference.high, p.seeds
                ),
                None => "-".into(),
            },
        );
    }
    learning_table(&mut s, &r.variants);
    let _ = writeln!(
        s,
        "\nEach variant's runs: `VARIANT/report.md`; its chosen models: `VARIANT/models/seed-K`. \
         `iqm.png`: every variant's IQM with its interval; `curves.png`: every run's curve."
    );
    s
}

/// The report's table of how much each variant learned per env step, where its runs validate
/// periodically.
fn learning_table(s: &mut String, variants: &[VariantResult]) {
    let learned: Vec<&VariantResult> = variants
        .iter()
        .filter(|v| !v.best_validation_by.is_empty())
        .collect();
    if learned.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\nLearning per env step: the mean over each variant's finished runs of their best \
         periodic validation (the mean on the validation courses) by these shares of their \
         env-step budget, the last at the runs' end (\"-\": a run had not validated by then):\n"
    );
    let head: Vec<String> = LEARNING_MARKS
        .iter()
        .map(|share| format!("{:.0}%", share * 100.0))
        .collect();
    let _ = writeln!(s, "| variant | {} |", head.join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(head.len()));
    for v in learned {
        let cells: Vec<String> = v.best_validation_by.iter().map(|&b| cell(b)).collect();
        let _ = writeln!(s, "| {} | {} |", v.name, cells.join(" | "));
    }
}
