//! One writer per run folder: a second `flapai train` on a folder that another is training
//! refuses, naming the holder, and leaves the first's run whole; a lock left by a process that
//! is gone is taken over.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

/// Waits until the run in `dir` holds its lock and has recorded an episode.
fn wait_until_training(child: &mut Child, dir: &Path) {
    let start = Instant::now();
    while !(dir.join("lock.json").is_file()
        && std::fs::read_to_string(dir.join("metrics.csv")).is_ok_and(|t| t.lines().count() > 2))
    {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the first run ended early"
        );
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no episode in 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_second_trainer_on_a_folder_refuses_and_the_first_finishes_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let episodes = "8000";
    let mut first = flapai()
        .args([
            "train",
            "--episodes",
            episodes,
            "--checkpoint-every",
            "200",
            "--quiet",
        ])
        .arg("--run-dir")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until_training(&mut first, &dir);
    for args in [
        vec!["train", "--episodes", episodes, "--resume"],
        vec!["train", "--episodes", "10", "--run-dir"],
    ] {
        let second = flapai().args(&args).arg(&dir).output().unwrap();
        assert!(!second.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&second.stderr);
        let holder = format!("pid {}", first.id());
        assert!(
            err.contains("held by flapai train") && err.contains(&holder),
            "{args:?}: {err}"
        );
    }
    assert!(first.wait().unwrap().success());
    // The first run's rows: every episode once, in order; the lock is gone with it.
    let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let episodes: Vec<u64> = metrics
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(episodes, (1..=8000).collect::<Vec<u64>>());
    assert!(!dir.join("lock.json").exists());
}

#[cfg(unix)]
#[test]
fn a_lock_left_by_a_killed_trainer_is_taken_over_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let mut first = flapai()
        .args([
            "train",
            "--episodes",
            "8000",
            "--checkpoint-every",
            "100",
            "--quiet",
        ])
        .arg("--run-dir")
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until_training(&mut first, &dir);
    first.kill().unwrap(); // SIGKILL: the lock stays behind
    first.wait().unwrap();
    assert!(dir.join("lock.json").is_file());
    let resumed = flapai()
        .args(["train", "--episodes", "8000", "--quiet", "--resume"])
        .arg(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&resumed.stderr);
    // (A kill before the first checkpoint leaves nothing to resume: that is its own error.)
    if dir.join("checkpoints").read_dir().unwrap().next().is_some() {
        assert!(resumed.status.success(), "{err}");
    }
    assert!(
        err.contains("taking over the lock of flapai train"),
        "{err}"
    );
    assert!(
        err.contains(&format!("its process {} has ended", first.id())),
        "{err}"
    );
}
