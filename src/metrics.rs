//! What a run records: one row per training episode (`metrics.csv`) and one per evaluation
//! (`eval.csv`). Column names are namespaced: `train/...` describe the episode, `time/...` the
//! clock, `eval/...` an evaluation.

use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::checkpoint::write_atomic;
use crate::error::{Error, Result};

/// The file of a run folder with one row per training episode.
pub const METRICS_FILE: &str = "metrics.csv";
/// The file of a run folder with one row per evaluation.
pub const EVAL_FILE: &str = "eval.csv";

/// One training episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// 1-based episode number.
    pub episode: u64,
    /// Frames played in the episode.
    #[serde(rename = "train/steps")]
    pub steps: u64,
    /// Pipes passed.
    #[serde(rename = "train/score")]
    pub score: u32,
    /// Sum of rewards.
    #[serde(rename = "train/return")]
    pub ret: f64,
    /// Epsilon used in the episode.
    #[serde(rename = "train/epsilon")]
    pub epsilon: f64,
    /// Learning rate used for the episode's updates.
    #[serde(rename = "train/lr")]
    pub lr: f64,
    /// Tabular agents: states in the Q-table after the updates.
    #[serde(rename = "train/table_states")]
    pub table_states: u64,
    /// The episode ended by truncation (training score cap), not death.
    #[serde(rename = "train/truncated")]
    pub truncated: bool,
    /// Networks: mean loss of the gradient updates made during the episode (empty if none).
    #[serde(rename = "train/loss")]
    pub loss: Option<f64>,
    /// Networks: gradient updates so far.
    #[serde(rename = "train/updates")]
    pub updates: u64,
    /// Training seconds since the run started (resumes included).
    #[serde(rename = "time/wall_s")]
    pub wall_s: f64,
    /// Frames per second over this episode (acting and updates).
    #[serde(rename = "time/sps")]
    pub sps: f64,
}

/// An episode row's columns that a seeded run reproduces exactly (all but the clock), floats as
/// their bits: episode, steps, score, return, epsilon, lr, table states, truncated, loss, updates.
pub type DeterministicRow = (u64, u64, u32, u64, u64, u64, u64, bool, Option<u64>, u64);

/// The deterministic columns of every whole row of a run folder's `metrics.csv`.
pub fn deterministic_rows(run: &Path) -> Result<Vec<DeterministicRow>> {
    let rows: Vec<EpisodeRow> = read_rows(&run.join(METRICS_FILE))?;
    Ok(rows.iter().map(EpisodeRow::deterministic).collect())
}

/// The env steps played by these episodes, in all.
pub fn env_steps(rows: &[EpisodeRow]) -> u64 {
    rows.iter().map(|r| r.steps).sum()
}

impl EpisodeRow {
    /// The columns that a seeded run reproduces exactly (all but the clock).
    pub fn deterministic(&self) -> DeterministicRow {
        (
            self.episode,
            self.steps,
            self.score,
            self.ret.to_bits(),
            self.epsilon.to_bits(),
            self.lr.to_bits(),
            self.table_states,
            self.truncated,
            self.loss.map(f64::to_bits),
            self.updates,
        )
    }
}

/// One evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Training episodes done when it ran.
    pub episode: u64,
    /// Courses played.
    #[serde(rename = "eval/episodes")]
    pub episodes: u32,
    /// The mean score.
    #[serde(rename = "eval/mean_score")]
    pub mean: f64,
    /// The standard deviation (over n).
    #[serde(rename = "eval/std_score")]
    pub std: f64,
    /// The median score.
    #[serde(rename = "eval/median_score")]
    pub median: f64,
    /// The best score.
    #[serde(rename = "eval/max_score")]
    pub max: u32,
    /// Share of episodes that reached the cap.
    #[serde(rename = "eval/capped")]
    pub capped: f64,
    /// Each course's score cap.
    #[serde(rename = "eval/cap")]
    pub cap: u32,
    /// Seed of the first course (empty in files of older versions: the protocol's courses).
    #[serde(rename = "eval/first_course", default)]
    pub first_course: Option<u64>,
}

/// Appends rows to a CSV file, writing the header only when the file is new or empty.
pub struct CsvLog {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
}

impl CsvLog {
    /// Opens `path` for appending, first cutting off a half-written last line.
    pub fn append(path: &Path) -> Result<CsvLog> {
        cut_partial_line(path)?;
        let fresh = std::fs::metadata(path)
            .map(|m| m.len() == 0)
            .unwrap_or(true);
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        let writer = csv::WriterBuilder::new()
            .has_headers(fresh)
            .from_writer(BufWriter::new(file));
        Ok(CsvLog {
            path: path.to_owned(),
            writer,
        })
    }

    /// Writes one row.
    pub fn write<T: Serialize>(&mut self, row: &T) -> Result<()> {
        self.writer
            .serialize(row)
            .map_err(|e| Error::invalid(format!("{}: {e}", self.path.display())))
    }

    /// Pushes buffered rows to the file (to the operating system: readers see them; a crash of
    /// the machine may still lose them).
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().map_err(|e| Error::io(&self.path, e))
    }

    /// Pushes buffered rows to the disk (before a checkpoint refers to them).
    pub fn sync(&mut self) -> Result<()> {
        self.flush()?;
        self.writer
            .get_ref()
            .get_ref()
            .sync_data()
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// Reads every complete row of a CSV file (a missing file has none). A half-written last line,
/// as a kill during a write leaves, is dropped.
pub fn read_rows<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(path, e)),
    };
    // Only lines ended by a newline were written whole.
    let whole = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut rows = Vec::new();
    for (i, r) in csv::Reader::from_reader(whole.as_bytes())
        .deserialize()
        .enumerate()
    {
        rows.push(
            r.map_err(|e| Error::invalid(format!("{}: row {}: {e}", path.display(), i + 1)))?,
        );
    }
    Ok(rows)
}

/// Cuts a half-written last line (a kill during a write) off a CSV file, so that the next row
/// appended starts on a line of its own; [`read_rows`] drops such a line too.
fn cut_partial_line(path: &Path) -> Result<()> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(Error::io(path, e)),
    };
    if bytes.last().is_none_or(|&b| b == b'\n') {
        return Ok(());
    }
    let whole = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let file = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    file.set_len(whole as u64)
        .and_then(|()| file.sync_data())
        .map_err(|e| Error::io(path, e))
}

/// Rewrites a CSV file atomically with exactly `rows`.
pub fn rewrite_rows<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)
            .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
    write_atomic(path, &bytes)
}

/// Mean and max of the last `n` scores.
#[derive(Clone, Debug)]
pub struct Recent {
    n: usize,
    scores: VecDeque<u32>,
    sum: u64,
}

impl Recent {
    /// A window of the last `n` scores.
    pub fn new(n: usize) -> Self {
        Recent {
            n,
            scores: VecDeque::with_capacity(n),
            sum: 0,
        }
    }

    /// Adds a score, dropping the oldest beyond `n`.
    pub fn push(&mut self, score: u32) {
        if self.scores.len() == self.n {
            self.sum -= self.scores.pop_front().unwrap() as u64;
        }
        self.scores.push_back(score);
        self.sum += score as u64;
    }

    /// The mean of the window (0 when empty).
    pub fn mean(&self) -> f64 {
        if self.scores.is_empty() {
            0.0
        } else {
            self.sum as f64 / self.scores.len() as f64
        }
    }

    /// The best score of the window (0 when empty).
    pub fn max(&self) -> u32 {
        self.scores.iter().copied().max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, serde::Deserialize)]
    struct Row {
        episode: u64,
        score: u32,
    }

    #[test]
    fn flushed_rows_are_in_the_file_before_any_sync() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("m.csv");
        let mut log = CsvLog::append(&path).unwrap();
        log.write(&Row {
            episode: 1,
            score: 7,
        })
        .unwrap();
        assert!(read_rows::<Row>(&path).unwrap().is_empty(), "buffered");
        log.flush().unwrap();
        assert_eq!(
            read_rows::<Row>(&path).unwrap(),
            [Row {
                episode: 1,
                score: 7
            }]
        );
    }
}
