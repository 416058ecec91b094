//! Ctrl-C / SIGTERM: `flapai train` finishes the episode, writes a checkpoint and exits 0, and the
//! run resumes from there.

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
