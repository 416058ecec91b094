//! Kill at any instant: real `flapai train` processes (tabular Q-learning, an FFNN and a CNN on
//! ndarray) are killed with SIGKILL at random moments, many of them while a checkpoint is being
//! written, and resumed each time. After every kill the newest checkpoint must load, the metrics
//! may run ahead of it by at most one checkpoint interval, and when the run finally ends its
//! metrics must equal, row for row, those of a run never interrupted, and (tabular, FFNN) its
//! finalists and chosen model too.
//!
//! `FLAPAI_KILLS=N` sets the kills per agent (default 150 tabular, 60 FFNN, 25 CNN); the counts are
//! printed (`cargo test --release --test kill -- --nocapture`).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use flapai::metrics::{DeterministicRow, EvalRow, deterministic_rows, read_rows};
use flapai::run::RunDir;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

fn rows(dir: &Path) -> Vec<DeterministicRow> {
    deterministic_rows(dir).unwrap()
}

#[derive(Default, Debug)]
struct Tally {
    /// Runs trained to their end through the kills.
    runs: usize,
    kills: usize,
    /// Kills that left a `.tmp` checkpoint behind: they landed while one was being written
    /// (the resume deletes it).
    mid_checkpoint: usize,
    /// Kills before the run folder had its config (the run is started again, not resumed).
    before_config: usize,
    max_lost: u64,
}

/// Kills runs of `args` until `kills` kills were made: a run that ends first (a fast machine)
/// is checked, and the next one is trained with the next seed.
fn survive(args: &[&str], episodes: u64, every: u64, kills: usize, max_delay_ms: u64) -> Tally {
    let mut tally = Tally::default();
    for seed in 0.. {
        if tally.kills >= kills {
            break;
        }
        let mut args = args.to_vec();
        let seed = seed.to_string();
        args.extend(["--seed", &seed]);
        survive_one(&args, episodes, every, kills, max_delay_ms, &mut tally);
        tally.runs += 1;
    }
    tally
}

/// Trains `args` in a fresh folder, killing it at random moments in `0..max_delay_ms` until
/// `tally` counts `kills` (or the run ends), resuming after each, then lets it finish and
/// compares it with a run never interrupted.
fn survive_one(
    args: &[&str],
    episodes: u64,
    every: u64,
    kills: usize,
    max_delay_ms: u64,
    tally: &mut Tally,
) {
    let tmp = tempfile::tempdir().unwrap();
    let (reference, dir) = (tmp.path().join("reference"), tmp.path().join("killed"));
    let new_run = |dir: &Path| {
        let mut c = flapai();
        c.args(["train", "--quiet", "--episodes", &episodes.to_string()])
            .args(["--checkpoint-every", &every.to_string()])
            .args(["--eval-episodes", "3", "--eval-max-score", "50"])
            .args(args)
            .arg("--run-dir")
            .arg(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        c
    };
    let out = new_run(&reference).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = rows(&reference);
    assert_eq!(want.len() as u64, episodes);

    let mut rng = Pcg64Mcg::seed_from_u64((kills + 1000 * tally.runs) as u64);
    let start = |tally: &mut Tally| {
        let mut c = if dir.join("config.json").exists() {
            let mut c = flapai();
            c.args(["train", "--quiet", "--resume"]).arg(&dir);
            c.stdout(Stdio::null()).stderr(Stdio::piped());
            c
        } else {
            if dir.exists() {
                tally.before_config += 1;
            }
            new_run(&dir)
        };
        c.spawn().unwrap()
    };
    while tally.kills < kills {
        let had_tmp = has_tmp(&dir);
        let mut child = start(tally);
        let delay = Duration::from_millis(rng.random_range(0..max_delay_ms));
        if rng.random::<bool>() {
            // Aim at a checkpoint being written: kill as soon as its temporary file appears.
            let t = std::time::Instant::now();
            while t.elapsed() < 4 * delay && !has_tmp(&dir) {
                std::thread::sleep(Duration::from_micros(100));
            }
        } else {
            std::thread::sleep(delay);
        }
        if child.try_wait().unwrap().is_some() {
            break; // it finished before the kill: too few kills for this run's length
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        tally.kills += 1;
        // Counted only when no earlier kill's temporary file was there (a resume deletes it).
        if !had_tmp && has_tmp(&dir) {
            tally.mid_checkpoint += 1;
        }
        if !dir.join("config.json").exists() {
            continue;
        }
        // The newest checkpoint loads, and the metrics lead it by at most one interval.
        let (run, _) = RunDir::open(&dir).unwrap();
        let latest = run.latest_checkpoint().unwrap();
        let checkpointed = latest.as_ref().map_or(0, |c| c.0);
        if latest.is_some() {
            flapai::run::load_policy(&dir, None)
                .unwrap_or_else(|e| panic!("after kill {}: {e}", tally.kills));
        }
        let written = rows(&dir);
        for (i, r) in written.iter().enumerate() {
            assert_eq!(
                r.0,
                i as u64 + 1,
                "metrics rows in order, none twice or missing"
            );
        }
        let lost = (written.len() as u64).saturating_sub(checkpointed);
        assert!(
            lost <= every,
            "{lost} episodes after the checkpoint, interval {every}"
        );
        tally.max_lost = tally.max_lost.max(lost);
    }
    // Let it finish.
    loop {
        let out = start(tally).wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        if rows(&dir).len() as u64 == episodes {
            break;
        }
    }
    assert_eq!(
        rows(&dir),
        want,
        "the killed run's metrics equal the uninterrupted run's"
    );
    assert_eq!(
        choice(&dir),
        choice(&reference),
        "the killed run's finalists and chosen model are the uninterrupted run's"
    );
    assert!(
        !has_tmp(&dir),
        "the interrupted checkpoint writes were cleaned up"
    );
}

/// A checkpoint's temporary file exists: one is being written (or a kill interrupted it).
fn has_tmp(dir: &Path) -> bool {
    ["checkpoints", "checkpoints/finalists"].iter().any(|d| {
        std::fs::read_dir(dir.join(d)).is_ok_and(|mut d| {
            d.any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "tmp")))
        })
    })
}

/// How a finished run chose its model: its finalists (episode, second validation's mean) and
/// the chosen model's episode.
fn choice(dir: &Path) -> (Vec<(u64, f64)>, u64) {
    let (run, _) = RunDir::open(dir).unwrap();
    let rows: Vec<EvalRow> = read_rows(&run.finalists_path()).unwrap();
    let finalists = run
        .finalists()
        .unwrap()
        .iter()
        .map(|&(n, _)| {
            let row = rows.iter().find(|r| r.episode == n);
            (
                n,
                row.unwrap_or_else(|| panic!("episode {n}: {rows:?}")).mean,
            )
        })
        .collect();
    (
        finalists,
        flapai::run::load_chosen(dir, None).unwrap().episode,
    )
}

fn kills(default: usize) -> usize {
    std::env::var("FLAPAI_KILLS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

#[test]
fn a_tabular_run_survives_sigkill_at_any_instant() {
    let n = kills(150);
    let args = [
        "--agent",
        "qlearning",
        "--eval-every",
        "500",
        "--finalists",
        "3",
        "--finalist-max-score",
        "100",
    ];
    let t = survive(&args, 20_000, 1_000, n, 120);
    println!("tabular: {t:?}");
    assert_eq!(t.kills, n);
}

#[test]
fn a_network_run_survives_sigkill_at_any_instant() {
    let n = kills(60);
    let args = [
        "--agent",
        "ffnn",
        "--backend",
        "ndarray",
        "--learning-starts",
        "100",
        "--checkpoint-minutes",
        "0",
        "--eval-every",
        "25",
        "--finalists",
        "3",
        "--finalist-max-score",
        "100",
    ];
    let t = survive(&args, 600, 10, n, 250);
    println!("ffnn: {t:?}");
    assert_eq!(t.kills, n);
}

/// The CNN from frames, small (one frame, a replay memory of 2000 frames, checkpointed with
/// every checkpoint: ~13 MB files, long enough to be killed while they are written).
#[test]
fn a_cnn_run_survives_sigkill_at_any_instant() {
    let n = kills(25);
    let args = [
        "--agent",
        "cnn",
        "--backend",
        "ndarray",
        "--frames",
        "1",
        "--replay-capacity",
        "2000",
        "--batch-size",
        "8",
        "--train-every",
        "8",
        "--learning-starts",
        "50",
        "--checkpoint-minutes",
        "0",
    ];
    let t = survive(&args, 60, 5, n, 400);
    println!("cnn: {t:?}");
    assert_eq!(t.kills, n);
}
