//! Where a training run's time goes: the wall time of each part of the loop, summed over the
//! process (atomics: a part may be timed from any thread), and `timings.json` in the run folder,
//! which adds up the processes that trained it (each resume goes on from the file as the last
//! checkpoint left it, so the time of work that a crash made the run do again is not counted
//! twice).
//!
//! The parts are disjoint: no timed part runs inside another. What no part covers (the loop's
//! own bookkeeping, the tabular agents' play) is `wall_s` minus their sum. Time the process
//! spent stopped (SIGSTOP, Ctrl-Z: a run paused for a benchmark) is in no part and not in
//! `wall_s` ([`Stopwatch`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use clap::ValueEnum;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The file in a run folder.
pub const TIMINGS_FILE: &str = "timings.json";

/// A part of a training run.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// Choosing the actions: reading each env's input from the replay memory and the batched
    /// forward pass of the online network.
    Act,
    /// The games' steps.
    Game,
    /// Writing each step into the replay memory, and drawing the learning batches from it
    /// (DQN's uniform sample, the paper's one transition).
    Memory,
    /// The episodic backward update's sweep: the target network over an episode's states and
    /// the targets computed backward.
    Targets,
    /// The gradient steps: forward, backward and Adam, and the target network's update.
    Update,
    /// The periodic validations.
    Validation,
    /// The finalists' second validation at the run's end.
    Finalists,
    /// The run's last evaluation: on the protocol's courses, as many and at the cap of its
    /// validations (`flapai experiment seeds` evaluates the chosen model on all 100 at the
    /// protocol's cap after the run, timed apart).
    Protocol,
    /// Writing checkpoints (`best.ckpt`, the finalists' and the periodic ones) and pruning them.
    Checkpoint,
    /// Writing `metrics.csv`, `eval.csv`, TensorBoard and the progress line.
    Logging,
}

impl crate::named::Named for Part {}

const PARTS: usize = 10;
static NANOS: [AtomicU64; PARTS] = [const { AtomicU64::new(0) }; PARTS];

/// Runs `f`, adding its wall time to `part` (less any time the process was stopped in it).
#[inline]
pub fn time<T>(part: Part, f: impl FnOnce() -> T) -> T {
    // No clock in a web page (std's `Instant` panics on wasm32-unknown-unknown): untimed.
    #[cfg(target_arch = "wasm32")]
    {
        let _ = part;
        f()
    }
    #[cfg(not(target_arch = "wasm32"))]
    {
        let watch = Stopwatch::start();
        let out = f();
        NANOS[part as usize].fetch_add(watch.nanos(), Ordering::Relaxed);
        out
    }
}

/// Wall time since it started, less the time the process spent stopped in it (SIGSTOP,
/// Ctrl-Z), as far as [`crate::platform::signal::watch_pauses`] saw: the time a run worked.
#[derive(Clone, Copy, Debug)]
pub struct Stopwatch {
    start: std::time::Instant,
    stopped: u64,
}

impl Stopwatch {
    /// A stopwatch started now.
    pub fn start() -> Stopwatch {
        Stopwatch {
            start: std::time::Instant::now(),
            stopped: crate::platform::signal::stopped_nanos(),
        }
    }

    /// Nanoseconds worked since the start.
    pub fn nanos(&self) -> u64 {
        let wall = u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let stopped = crate::platform::signal::stopped_nanos().saturating_sub(self.stopped);
        wall.saturating_sub(stopped)
    }

    /// Seconds worked since the start.
    pub fn seconds(&self) -> f64 {
        self.nanos() as f64 * 1e-9
    }

    /// The time worked since the start.
    pub fn elapsed(&self) -> std::time::Duration {
        std::time::Duration::from_nanos(self.nanos())
    }
}

/// Seconds per part of a run, as `timings.json` holds them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timings {
    /// Seconds in each part (a part never timed: 0 or absent).
    pub seconds: BTreeMap<Part, f64>,
    /// The training loop's wall seconds that the parts were timed in (what no part covers is
    /// this minus their sum).
    #[serde(default)]
    pub wall_s: f64,
    /// The episode the timing began at: 0, or where a run of an older flapai was resumed.
    #[serde(default)]
    pub since_episode: u64,
}

impl Timings {
    /// The seconds of `part`.
    pub fn of(&self, part: Part) -> f64 {
        self.seconds.get(&part).copied().unwrap_or(0.0)
    }

    /// These timings plus this process's since its totals were `zero` ([`Timings::process`]),
    /// `wall_s` seconds of the loop ago.
    pub fn plus_process(&self, zero: &Timings, wall_s: f64) -> Timings {
        let now = Timings::process();
        Timings {
            seconds: Part::value_variants()
                .iter()
                .map(|&p| (p, self.of(p) + now.of(p) - zero.of(p)))
                .collect(),
            wall_s: self.wall_s + wall_s,
            since_episode: self.since_episode,
        }
    }

    /// This process's totals so far.
    pub fn process() -> Timings {
        Timings {
            seconds: Part::value_variants()
                .iter()
                .map(|&p| (p, NANOS[p as usize].load(Ordering::Relaxed) as f64 * 1e-9))
                .collect(),
            ..Timings::default()
        }
    }

    /// The run folder's `timings.json`; none if it has none (a run of an older flapai).
    pub fn read(run: &Path) -> Result<Option<Timings>> {
        let path = run.join(TIMINGS_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => serde_json::from_str(&text)
                .map(Some)
                .map_err(|e| Error::invalid(format!("{}: {e}", path.display()))),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(Error::io(&path, e)),
        }
    }

    /// Writes the run folder's `timings.json` (atomically).
    pub fn write(&self, run: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(self).expect("timings always serialize");
        crate::checkpoint::write_atomic(&run.join(TIMINGS_FILE), &json)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_s_time_is_added_and_carried_over_a_resume() {
        let zero = Timings::process();
        let slept = time(Part::Logging, || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            7
        });
        assert_eq!(slept, 7);
        let before = Timings {
            seconds: [(Part::Logging, 1.5), (Part::Update, 2.0)].into(),
            wall_s: 10.0,
            since_episode: 40,
        };
        let after = before.plus_process(&zero, 0.5);
        assert!(after.of(Part::Logging) >= 1.52, "{after:?}");
        assert_eq!((after.wall_s, after.since_episode), (10.5, 40));
        assert_eq!(after.seconds.len(), Part::value_variants().len());
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(Timings::read(dir.path()).unwrap(), None);
        after.write(dir.path()).unwrap();
        assert_eq!(Timings::read(dir.path()).unwrap(), Some(after));
    }
}
