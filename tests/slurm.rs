//! `--executor slurm` on a real Slurm cluster: the runs submitted as one job array, each task
//! `flapai experiment run OUT --task K`. `.ci/run` starts a one-node cluster on this machine
//! (`.ci/slurm-up`); where no cluster answers `sinfo`, every test here says so and skips.
//!
//! Run for run, the figures equal the local executor's; a task killed outright, or signalled
//! as at its time limit (SIGUSR1 to its batch shell, as `--signal=B:USR1@S` sends it), resumes
//! from its checkpoint to the same figures; the same command again submits only what is not
//! finished or queued; a second command on a folder that one is waiting on refuses.

mod common;

use common::{figures, ok};

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The cluster has the machine's CPUs: one test submits at a time.
static CLUSTER: Mutex<()> = Mutex::new(());

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

/// Whether a Slurm cluster answers; if not, the test says so loudly and skips.
fn cluster(test: &str) -> bool {
    let up = Command::new("sinfo")
        .args(["-h", "-o", "%T"])
        .output()
        .is_ok_and(|o| {
            let text = String::from_utf8_lossy(&o.stdout);
            o.status.success()
                && text
                    .lines()
                    .any(|l| ["idle", "mixed", "allocated"].contains(&l.trim()))
        });
    if !up {
        eprintln!(
            "SKIPPED {test}: no Slurm cluster answers `sinfo` (start one with `.ci/slurm-up DIR` \
             and `export SLURM_CONF=DIR/slurm.conf`)"
        );
    }
    up
}

/// `flapai experiment seeds` of the paper's preset on 3 seeds into `out`, with `extra` flags.
fn seeds(out: &Path, extra: &[&str]) -> Command {
    let mut c = flapai();
    c.args(["experiment", "seeds", "--preset", "paper", "--seeds", "3"])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn status(out: &Path) -> serde_json::Value {
    let o = flapai()
        .args(["experiment", "status", "--json"])
        .arg(out)
        .output()
        .unwrap();
    serde_json::from_str(&ok(&o)).unwrap()
}

/// Polls `until` on the experiment's status every 200 ms, for at most `limit`.
fn wait_for(out: &Path, limit: Duration, what: &str, until: impl Fn(&serde_json::Value) -> bool) {
    let start = Instant::now();
    loop {
        let s = status(out);
        if until(&s) {
            return;
        }
        assert!(
            start.elapsed() < limit,
            "{what}: not within {limit:?}: {s:#}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// A requeued job waits about two minutes (its begin time) before Slurm starts it again; the
/// test lets it start now.
fn start_requeued_now(job: &str) {
    for _ in 0..50 {
        let o = Command::new("squeue")
            .args(["-h", "-o", "%T %r", "-j", job])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        if text.contains("BeginTime") {
            let o = Command::new("scontrol")
                .args(["update", &format!("JobId={job}"), "StartTime=now"])
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            return;
        }
        if !text.contains("PENDING") && !text.trim().is_empty() && !text.contains("RUNNING") {
            return;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `flapai experiment sweep` of the paper's preset and one variant on 3 seeds into `out`.
fn sweep(out: &Path, extra: &[&str]) -> Command {
    let mut c = flapai();
    c.args(["experiment", "sweep", "--preset", "paper", "--seeds", "3"])
        .args(["--episodes", "300", "--grid=--lr=0.5"])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

#[test]
fn a_sweep_through_slurm_gives_the_local_figures_run_for_run_and_a_rerun_submits_nothing() {
    if !cluster("a_sweep_through_slurm_gives_the_local_figures") {
        return;
    }
    let _one = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let (local, slurm) = (tmp.path().join("local"), tmp.path().join("slurm"));
    ok(&sweep(&local, &["--jobs", "2"]).output().unwrap());
    let text = ok(
        &sweep(&slurm, &["--executor", "slurm", "--jobs", "2", "--wait"])
            .output()
            .unwrap(),
    );
    assert!(
        text.contains("submitted 6 runs as Slurm job array"),
        "{text}"
    );
    assert!(
        text.contains("A sweep of `--preset paper` over 3 seeds"),
        "the report: {text}"
    );
    for variant in ["baseline", "lr-0.5"] {
        assert_eq!(
            figures(&slurm.join(variant), 3),
            figures(&local.join(variant), 3),
            "{variant}"
        );
    }
    // The same report but for timings: every variant's figures and its paired difference.
    let strip = |r: serde_json::Value| -> Vec<serde_json::Value> {
        r["variants"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                let results: Vec<_> = v["results"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| {
                        (
                            x["seed"].clone(),
                            x["episode"].clone(),
                            x["protocol"].clone(),
                        )
                    })
                    .collect();
                serde_json::json!([
                    v["name"],
                    v["flags"],
                    results,
                    v["aggregate"],
                    v["paired"],
                    v["env_steps_to_chosen"]
                ])
            })
            .collect()
    };
    assert_eq!(strip(report(&slurm)), strip(report(&local)));
    assert!(slurm.join("iqm.png").is_file() && slurm.join("curves.png").is_file());
    // The job script stays for a user to read and resubmit.
    let script = std::fs::read_to_string(slurm.join("slurm/array.sh")).unwrap();
    assert!(script.contains("#SBATCH --signal=B:USR1@300"), "{script}");
    assert!(script.contains("experiment run"), "{script}");
    // The same command again: every run finished, nothing submitted.
    let text = ok(&sweep(&slurm, &["--executor", "slurm"]).output().unwrap());
    assert!(text.contains("nothing to submit"), "{text}");
    let s = status(&slurm);
    assert_eq!(s.as_array().unwrap().len(), 6);
    assert!(
        s.as_array()
            .unwrap()
            .iter()
            .all(|r| r["state"] == "finished"),
        "{s:#}"
    );
}

/// A tabular run long enough to be caught mid-run (it checkpoints every 500 episodes).
const LONG: [&str; 4] = ["--episodes", "10000", "--", "--checkpoint-every=500"];

#[test]
fn a_task_killed_or_signalled_at_its_time_limit_resumes_to_the_uninterrupted_figures() {
    if !cluster("a_task_killed_or_signalled_at_its_time_limit") {
        return;
    }
    let _one = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let (reference, out) = (tmp.path().join("reference"), tmp.path().join("slurm"));
    ok(&seeds(&reference, &["--jobs", "2"])
        .args(LONG)
        .output()
        .unwrap());
    let submit = |extra: &[&str]| {
        let o = seeds(&out, &["--executor", "slurm", "--jobs", "1"])
            .args(extra)
            .args(LONG)
            .output()
            .unwrap();
        ok(&o)
    };
    let text = submit(&[]);
    let job = text
        .split("Slurm job array ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .unwrap_or_else(|| panic!("{text}"))
        .to_owned();
    // Task 0, caught past its first checkpoint: killed outright.
    let past_checkpoint = |s: &serde_json::Value, k: usize| {
        s[k]["state"] == "running" && s[k]["episode"].as_u64().unwrap_or(0) > 700
    };
    wait_for(
        &out,
        Duration::from_secs(120),
        "task 0 past a checkpoint",
        |s| past_checkpoint(s, 0),
    );
    let kill = Command::new("scancel")
        .args(["--signal=KILL", &format!("{job}_0")])
        .output()
        .unwrap();
    assert!(
        kill.status.success(),
        "{}",
        String::from_utf8_lossy(&kill.stderr)
    );
    // Task 1 (the array runs one at a time), signalled as its time limit would.
    wait_for(
        &out,
        Duration::from_secs(120),
        "task 1 past a checkpoint",
        |s| past_checkpoint(s, 1),
    );
    let usr1 = Command::new("scancel")
        .args(["--batch", "--signal=USR1", &format!("{job}_1")])
        .output()
        .unwrap();
    assert!(
        usr1.status.success(),
        "{}",
        String::from_utf8_lossy(&usr1.stderr)
    );
    start_requeued_now(&format!("{job}_1"));
    // While the array runs, the same command submits only the killed task; another one, which
    // waits on the folder, and then any command on it, refuse.
    let text = submit(&[]);
    assert!(text.contains("submitted 1 run"), "{text}");
    let waiting = seeds(&out, &["--executor", "slurm", "--jobs", "1", "--wait"])
        .args(LONG)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let second = seeds(&out, &["--jobs", "1"]).args(LONG).output().unwrap();
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains("held by flapai experiment --executor slurm --wait"),
        "{err}"
    );
    let text = ok(&waiting.wait_with_output().unwrap());
    assert!(text.contains("over 3 seeds"), "{text}");
    assert_eq!(figures(&out, 3), figures(&reference, 3));
    // Task 1's log: stopped before its limit, requeued, resumed.
    let logs: String = std::fs::read_dir(out.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(&format!("slurm-{job}_1")))
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    assert!(logs.contains("requeued before its time limit"), "{logs}");
}
