//! `flapai experiment paper`: every row of the paper's Table 1, trained and evaluated with
//! flapai's protocol, written as Markdown, CSV and curves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::agents::AgentKind;
use crate::agents::tabular::Discretization;
use crate::config::{AgentConfig, RunConfig};
use crate::error::{Error, Result};
use crate::eval::EvalReport;
use crate::metrics::{EpisodeRow, read_rows};
use crate::named::Named;
use crate::plot::{comparison_plot, training_plot};
use crate::replay::Order;
use crate::run::{RunDir, is_empty_dir};
use crate::train::train_new;

/// One row of the paper's Table 1 and its reported result.
#[derive(Clone, Debug)]
pub struct PaperRow {
    /// The row as the paper's Table 1 names it.
    pub label: String,
    /// The row's folder name.
    pub slug: String,
    /// The run config of the row.
    pub config: RunConfig,
    /// The paper's mean, standard deviation and max score.
    pub paper: (f64, f64, u32),
}

/// A row of Table 1: agent, discretization, order, epsilon, and the paper's mean, std and max.
type Table1Row = (AgentKind, Option<u32>, Order, f64, (f64, f64, u32));

/// The 13 rows of Table 1, each trained for `episodes` from `seed`.
pub fn paper_rows(base: &RunConfig) -> Vec<PaperRow> {
    use AgentKind::{Qlearning, Random, Sarsa};
    use Order::{Backward, Forward};
    let rows: [Table1Row; 13] = [
        (Random, None, Backward, 0.0, (0.130, 0.357, 2)),
        (Qlearning, Some(10), Backward, 0.0, (209.298, 216.967, 1491)),
        (Qlearning, Some(10), Backward, 0.1, (159.398, 162.553, 1224)),
        (Qlearning, Some(10), Forward, 0.0, (67.210, 69.067, 582)),
        (Qlearning, Some(10), Forward, 0.1, (63.480, 63.346, 448)),
        (Qlearning, None, Backward, 0.0, (0.507, 0.796, 4)),
        (Qlearning, None, Backward, 0.1, (0.772, 0.942, 5)),
        (Qlearning, None, Forward, 0.0, (0.386, 0.644, 4)),
        (Qlearning, None, Forward, 0.1, (0.316, 0.593, 3)),
        (Qlearning, Some(5), Backward, 0.0, (36.236, 41.438, 438)),
        (Qlearning, Some(50), Backward, 0.0, (80.486, 77.624, 622)),
        (Sarsa, Some(10), Forward, 0.0, (87.553, 87.310, 530)),
        (Sarsa, Some(10), Forward, 0.1, (117.317, 112.998, 811)),
    ];
    rows.into_iter()
        .map(|(agent, r, order, epsilon, paper)| {
            let d = Discretization(r);
            let (label, slug) = if agent == Random {
                // Section 6.1: the baseline flaps with p = 0.5.
                ("Baseline (p = 0.5)".to_string(), "baseline".to_string())
            } else {
                let name = if agent == Sarsa {
                    "SARSA"
                } else {
                    "Q-learning"
                };
                (
                    format!("{name}, r = {d}, {}, eps = {epsilon}", order.name()),
                    format!("{}-r{d}-{}-eps{epsilon}", agent.name(), order.name()),
                )
            };
            let mut tabular = base.tabular().cloned().unwrap_or_default();
            (tabular.discretization, tabular.order, tabular.epsilon) = (d, order, epsilon);
            let config = RunConfig {
                agent,
                flap_prob: if agent == Random { 0.5 } else { base.flap_prob },
                family: AgentConfig::Tabular(tabular),
                ..base.clone()
            };
            PaperRow {
                label,
                slug,
                config,
                paper,
            }
        })
        .collect()
}

/// A row's result.
#[derive(Clone, Debug, Serialize)]
pub struct RowResult {
    /// The row as Table 1 names it.
    pub row: String,
    /// The agent.
    pub agent: &'static str,
    /// The discretization r, or `none`.
    pub discretization: String,
    /// Forward or backward updates.
    pub order: &'static str,
    /// The exploration rate.
    pub epsilon: f64,
    /// Training episodes.
    pub train_episodes: u64,
    /// Seconds of training.
    pub train_seconds: f64,
    /// flapai's mean score on the protocol's courses.
    pub mean: f64,
    /// flapai's standard deviation.
    pub std: f64,
    /// flapai's median score.
    pub median: f64,
    /// flapai's best score.
    pub max: u32,
    /// The share of courses capped.
    pub capped: f64,
    /// The paper's mean.
    pub paper_mean: f64,
    /// The paper's standard deviation.
    pub paper_std: f64,
    /// The paper's best score.
    pub paper_max: u32,
}

/// What differs from the paper's protocol, printed with the table.
pub const PROTOCOL_NOTES: &str = "\
Differences from the paper's protocol:
- Evaluation: the greedy policy on 100 fixed courses (seeds 1000000000..) capped at score 10,000,
  after training; the paper played 1000 greedy test games from a seeded env (no cap stated).
- Simulator: flapai's PLE preset (velocity reset to 0 between episodes; flapai's own seeded
  courses), not gym-ple itself.
- One learning rate for every row (see the header; the paper does not state its eta, its code
  defaults to 0.1 on the command line and 0.9 in the trainer); ties broken with flap
  probability 0.1. The default 0.95 is tuned for epsilon 0: rows with epsilon 0.1 do better
  with `--lr 0.5`.
- Training episodes are truncated at score 10,000 (bootstrapped, not a death).
- One seeded run per row; the paper's numbers are from one run each as well.";

/// Trains and evaluates every row into `out`, in parallel, and writes the table and figures.
pub fn run_paper(base: &RunConfig, out: &Path) -> Result<Vec<RowResult>> {
    if out.exists() && !is_empty_dir(out)? {
        return Err(Error::invalid(format!(
            "{}: the folder exists and is not empty; pick another --out",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let rows = paper_rows(base);
    let results: Vec<Result<(RowResult, Vec<EpisodeRow>)>> = rows
        .par_iter()
        .map(|row| {
            let dir = out.join(&row.slug);
            let started = Instant::now();
            let outcome = train_new(&row.config, &dir, false)?;
            let report: EvalReport = outcome.eval.expect("a finished run is evaluated");
            let run = RunDir::open(&dir)?.0;
            let episodes: Vec<EpisodeRow> = read_rows(&run.metrics_path())?;
            training_plot(
                &episodes,
                &read_rows(&run.eval_path())?,
                &row.label,
                &dir.join("training.png"),
            )?;
            eprintln!(
                "{:<45} mean {:>9.2}  max {:>6}  ({:.1} s)",
                row.label,
                report.mean,
                report.max,
                started.elapsed().as_secs_f64()
            );
            let c = &row.config;
            let t = c.tabular().expect("Table 1's agents are tabular");
            Ok((
                RowResult {
                    row: row.label.clone(),
                    agent: c.agent.name(),
                    discretization: t.discretization.to_string(),
                    order: t.order.name(),
                    epsilon: t.epsilon,
                    train_episodes: outcome.episodes,
                    train_seconds: outcome.wall_s,
                    mean: report.mean,
                    std: report.std,
                    median: report.median,
                    max: report.max,
                    capped: report.capped,
                    paper_mean: row.paper.0,
                    paper_std: row.paper.1,
                    paper_max: row.paper.2,
                },
                episodes,
            ))
        })
        .collect();
    let mut table = Vec::new();
    let mut curves = Vec::new();
    for r in results {
        let (row, episodes) = r?;
        curves.push((row.row.clone(), episodes));
        table.push(row);
    }
    write_outputs(&table, &curves, base, out)?;
    Ok(table)
}

fn write_outputs(
    table: &[RowResult],
    curves: &[(String, Vec<EpisodeRow>)],
    base: &RunConfig,
    out: &Path,
) -> Result<()> {
    let csv_path = out.join("paper-table.csv");
    let mut w = csv::Writer::from_path(&csv_path)
        .map_err(|e| Error::invalid(format!("{}: {e}", csv_path.display())))?;
    for r in table {
        w.serialize(r)
            .map_err(|e| Error::invalid(format!("{}: {e}", csv_path.display())))?;
    }
    w.flush().map_err(|e| Error::io(&csv_path, e))?;
    std::fs::write(out.join("paper-table.md"), markdown(table, base))
        .map_err(|e| Error::io(&out.join("paper-table.md"), e))?;
    comparison_plot(
        curves,
        "Paper Table 1 rows: training curves",
        &out.join("curves.png"),
    )
}

/// The table beside the paper's numbers.
pub fn markdown(table: &[RowResult], base: &RunConfig) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# The paper's Table 1, rerun by flapai\n\n{} training episodes per row, seed {}, physics {}, \
         learning rate {}; evaluation: {} greedy episodes capped at {}.\n",
        base.schedule.episodes,
        base.seed,
        base.env.physics.name(),
        base.tabular().map_or(f64::NAN, |t| t.lr),
        base.evaluation.episodes,
        base.evaluation.max_score
    );
    let _ = writeln!(
        s,
        "| Row | flapai mean | std | median | max | capped | paper mean | paper std | paper max | train s |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in table {
        let _ = writeln!(
            s,
            "| {} | {:.2} | {:.2} | {} | {} | {:.0}% | {:.3} | {:.3} | {} | {:.1} |",
            r.row,
            r.mean,
            r.std,
            r.median,
            r.max,
            r.capped * 100.0,
            r.paper_mean,
            r.paper_std,
            r.paper_max,
            r.train_seconds
        );
    }
    let _ = writeln!(s, "\n{PROTOCOL_NOTES}");
    s
}

/// Where `flapai experiment paper` writes by default.
pub fn default_out() -> PathBuf {
    PathBuf::from("checkpoints/experiment-paper")
}
