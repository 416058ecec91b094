//! Ctrl-C / SIGTERM: `flapai train` finishes the episode, writes a checkpoint and exits 0, and the
//! run resumes from there. A run stopped and continued (SIGSTOP, SIGCONT) leaves the pause out of
//! its time.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn flapai_path() -> std::path::PathBuf {
    assert_cmd::cargo::cargo_bin("flapai")
}

fn stop_with(signal: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let child = Command::new(flapai_path())
        .args([
            "train",
            "--quiet",
            "--episodes",
            "100000000",
            "--checkpoint-every",
            "1000000",
        ])
        .arg("--run-dir")
        .arg(&run)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until training is under way (the metrics file grows).
    let start = Instant::now();
    while std::fs::metadata(run.join("metrics.csv")).map_or(0, |m| m.len()) < 10_000 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "training did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let status = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{signal}: {:?} {stdout}", out.status);
    assert!(stdout.contains("stopped at episode"), "{stdout}");
    let ckpts: Vec<_> = std::fs::read_dir(run.join("checkpoints"))
        .unwrap()
        .collect();
    assert_eq!(ckpts.len(), 1, "one checkpoint, written on the signal");
    // Every metrics row up to the checkpoint is there, none after it.
    let rows = std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let name = ckpts[0]
        .as_ref()
        .unwrap()
        .file_name()
        .into_string()
        .unwrap();
    let episode: usize = name["episode-".len()..name.len() - ".ckpt".len()]
        .parse()
        .unwrap();
    assert_eq!(rows, episode);
    let resumed = Command::new(flapai_path())
        .args([
            "train",
            "--quiet",
            "--episodes",
            &(episode + 50).to_string(),
            "--resume",
        ])
        .arg(&run)
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
}

#[test]
fn ctrl_c_checkpoints_and_exits_zero() {
    stop_with("-INT");
}

#[test]
fn sigterm_checkpoints_and_exits_zero() {
    stop_with("-TERM");
}

/// A run paused for 2 seconds with SIGSTOP counts none of them in its `timings.json`.
#[test]
fn a_pause_is_left_out_of_the_run_s_time() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let spawned = Instant::now();
    let child = Command::new(flapai_path())
        .args(["train", "--quiet", "--episodes", "100000000"])
        .args(["--checkpoint-every", "1000000", "--run-dir"])
        .arg(&run)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    while std::fs::metadata(run.join("metrics.csv")).map_or(0, |m| m.len()) < 10_000 {
        assert!(
            spawned.elapsed() < Duration::from_secs(30),
            "training did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let training = Instant::now();
    let kill = |signal: &str| {
        let status = Command::new("kill")
            .args([signal, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill {signal}");
    };
    std::thread::sleep(Duration::from_millis(300));
    kill("-STOP");
    std::thread::sleep(Duration::from_secs(2));
    kill("-CONT");
    std::thread::sleep(Duration::from_millis(300));
    kill("-TERM");
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (since_spawn, since_training) = (
        spawned.elapsed().as_secs_f64(),
        training.elapsed().as_secs_f64(),
    );
    let timings = flapai::timing::Timings::read(&run).unwrap().unwrap();
    // Its time is at most the process's life less the pause, and at least the training's
    // less the pause (give or take the watch's ticks and the exit).
    assert!(
        timings.wall_s < since_spawn - 1.8,
        "{} s counted of {since_spawn} s with a 2 s pause",
        timings.wall_s
    );
    assert!(
        timings.wall_s > since_training - 2.5,
        "{} s counted of {since_training} s of training with a 2 s pause",
        timings.wall_s
    );
}
