//! Slurm as an experiment's executor. The plan's unfinished runs are submitted as one job array,
//! `sbatch --array=K1,K2,...%P OUT/slurm/array.sh`, whose task K runs `flapai experiment run OUT
//! --task K` (the unit of work, [`super::run_task`]); the script stays in the folder for a user to
//! read and resubmit by hand.
//!
//! ```text
//! OUT/slurm/array.sh       the job script (#SBATCH lines: the scheduler's options)
//! OUT/slurm/jobs.json      every submission: its array job and the tasks it holds
//! OUT/logs/slurm-A_K.log   task K's output (appended to when it is requeued)
//! ```
//!
//! A task asks for SIGUSR1 some minutes before its time limit (`--signal=B:USR1@S`; the script
//! `exec`s flapai, so the batch shell is flapai itself): it checkpoints, then requeues itself
//! (`scontrol requeue`) and resumes where it stopped. A task killed outright (`scancel`, a node
//! lost) loses the episodes since its last checkpoint: `--requeue` makes Slurm requeue it after
//! a node failure, and the same command again submits it otherwise. The same command again
//! submits only the runs that are neither finished nor queued (`squeue`; `sacct` is not needed),
//! and a run folder is held by one trainer at a time, so no two tasks ever train one run.
//! The experiment folder is the only shared state: every write in it is a whole file renamed
//! into place.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::folder::{Stage, check_recipe, open, stage};
use super::report::{self, SeedsReport};
use super::{Rerun, SeedsPlan, Unit};
use crate::checkpoint::write_atomic;
use crate::error::{Error, Result};
use crate::platform::signal::{STOP, install_stop_handler};
use crate::run::FolderLock;
use std::rc::Rc;

/// The scheduler's options of a submission (the command's flags).
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    /// `--partition` (none: the cluster's default).
    pub partition: Option<String>,
    /// `--time`, in any of Slurm's forms ("90", "2:00:00", "1-00:00:00"; none: the partition's).
    pub time: Option<String>,
    /// `--cpus-per-task`: each run's threads.
    pub cpus_per_task: usize,
    /// `--mem` (none: the cluster's default).
    pub mem: Option<String>,
    /// Tasks running at once (`--array=...%P`; none: as many as the cluster gives).
    pub max_running: Option<usize>,
    /// Seconds before its time limit at which a task checkpoints and requeues itself.
    pub signal_seconds: u32,
    /// More `sbatch` options, each one `#SBATCH` line (`--account=lab`, `--qos=long`).
    pub sbatch_args: Vec<String>,
}

const SLURM_DIR: &str = "slurm";
const SCRIPT_FILE: &str = "array.sh";
const JOBS_FILE: &str = "jobs.json";

/// One `sbatch` of the experiment: its array job and the task indices it holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Submission {
    job: String,
    tasks: Vec<usize>,
    /// Seconds since the Unix epoch.
    submitted: u64,
}

/// What a submission did.
pub struct Submitted {
    /// The new array job and its tasks (none: nothing was left to submit).
    pub job: Option<(String, Vec<usize>)>,
    /// Runs already queued or running, with their Slurm job (`ARRAY_TASK`).
    pub queued: Vec<(String, String)>,
    /// Runs already finished.
    pub finished: Vec<String>,
}

/// Submits every run of `plan` in `out` that is neither finished nor queued, as one job array
/// of the `flapai` executable `exe` (a path the cluster's nodes can run).
pub fn submit(
    plan: &SeedsPlan,
    out: &Path,
    rerun: Rerun,
    exe: &Path,
    options: &SlurmOptions,
) -> Result<Submitted> {
    check_options(options)?;
    let manifest = Rc::new(open(out, plan, rerun)?);
    let units = Unit::of(out, &manifest, "");
    submit_units(out, &plan.command(), &units, exe, options)
}

/// Submits the `units` of the experiment folder `root` (made by `command`) that are neither
/// finished nor queued, as one job array; `options` were checked ([`check_options`]) before
/// the folder was written.
pub(crate) fn submit_units(
    root: &Path,
    command: &str,
    units: &[Unit],
    exe: &Path,
    options: &SlurmOptions,
) -> Result<Submitted> {
    // Two submissions at once would both see a run unqueued.
    let _held = FolderLock::acquire(root, "flapai experiment --executor slurm (submitting)")?;
    let live = live_tasks(root)?;
    let mut submitted = Submitted {
        job: None,
        queued: Vec::new(),
        finished: Vec::new(),
    };
    let mut tasks = Vec::new();
    for unit in units {
        let s = unit.stage()?;
        if matches!(s, Stage::Done) {
            submitted.finished.push(unit.label.clone());
        } else if let Some((job, _)) = live.get(&unit.task) {
            submitted.queued.push((unit.label.clone(), job.clone()));
        } else {
            if matches!(s, Stage::Start) {
                check_recipe(&unit.out, &unit.manifest)?;
            }
            tasks.push(unit.task);
        }
    }
    if tasks.is_empty() {
        return Ok(submitted);
    }
    let dir = root.join(SLURM_DIR);
    // Slurm opens each task's output there: a task without the folder fails before it runs.
    for d in [dir.clone(), root.join("logs")] {
        fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    let script = dir.join(SCRIPT_FILE);
    write_atomic(
        &script,
        job_script(command, units.len(), root, exe, options)?.as_bytes(),
    )?;
    let mut array = array_list(&tasks);
    if let Some(p) = options.max_running {
        array += &format!("%{p}");
    }
    let output = Command::new("sbatch")
        .args(["--parsable", &format!("--array={array}")])
        .arg(&script)
        .output()
        .map_err(|e| slurm_missing("sbatch", e))?;
    if !output.status.success() {
        return Err(Error::invalid(format!(
            "sbatch refused the job array: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    // `--parsable`: "JOB" or "JOB;CLUSTER".
    let text = String::from_utf8_lossy(&output.stdout);
    let job = text.trim().split(';').next().unwrap_or("").to_owned();
    if job.is_empty() || !job.bytes().all(|b| b.is_ascii_digit()) {
        return Err(Error::invalid(format!(
            "sbatch answered {text:?}, not a job id"
        )));
    }
    let mut jobs = submissions(root)?;
    jobs.push(Submission {
        job: job.clone(),
        tasks: tasks.clone(),
        submitted: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    });
    let json = serde_json::to_vec_pretty(&jobs).expect("submissions always serialize");
    write_atomic(&dir.join(JOBS_FILE), &json)?;
    submitted.job = Some((job, tasks));
    Ok(submitted)
}

/// Bad options named before anything is written.
pub(crate) fn check_options(o: &SlurmOptions) -> Result<()> {
    if o.cpus_per_task == 0 || o.max_running == Some(0) {
        return Err(Error::invalid(
            "--cpus-per-task and --max-running must be positive",
        ));
    }
    let one_line = |what: &str, v: &str| {
        if v.is_empty() || v.contains(['\n', '\r']) {
            Err(Error::invalid(format!(
                "{what} {v:?}: an sbatch option is one non-empty line"
            )))
        } else {
            Ok(())
        }
    };
    for (what, v) in [
        ("--partition", &o.partition),
        ("--time", &o.time),
        ("--mem", &o.mem),
    ] {
        if let Some(v) = v {
            one_line(what, v)?;
        }
    }
    for a in &o.sbatch_args {
        one_line("--sbatch-arg", a)?;
        if !a.starts_with('-') {
            return Err(Error::invalid(format!(
                "--sbatch-arg {a:?}: an sbatch option starts with '-' (e.g. --account=lab)"
            )));
        }
        let name = a.split('=').next().unwrap_or(a);
        if ["--array", "-a", "--output", "-o", "--signal", "--open-mode"].contains(&name) {
            return Err(Error::invalid(format!(
                "--sbatch-arg {a}: the experiment sets {name} itself"
            )));
        }
    }
    Ok(())
}

/// The job script of the experiment in `out` (made by `command`, of `tasks` runs): `#SBATCH`
/// lines, then its task `$SLURM_ARRAY_TASK_ID`.
fn job_script(
    command: &str,
    tasks: usize,
    out: &Path,
    exe: &Path,
    o: &SlurmOptions,
) -> Result<String> {
    let out = absolute(out)?;
    let exe = absolute(exe)?;
    let name = out
        .file_name()
        .map_or("experiment".into(), |n| n.to_string_lossy().into_owned());
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# flapai: {command}\n# Array task K trains (or resumes) run K of the experiment in {} \
         and evaluates its chosen model.\n# Resubmit by hand with `sbatch --array=0-{} {}` (a \
         finished run's task ends at once),\n# or run the command above again: it submits only \
         the runs neither finished nor queued.\n",
        out.display(),
        tasks - 1,
        out.join(SLURM_DIR).join(SCRIPT_FILE).display()
    );
    let mut sbatch = vec![
        format!(
            "--job-name=flapai-{}",
            name.replace(char::is_whitespace, "_")
        ),
        format!("--output={}/logs/slurm-%A_%a.log", out.display()),
        "--open-mode=append".into(),
        "--requeue".into(),
        format!("--signal=B:USR1@{}", o.signal_seconds),
        format!("--cpus-per-task={}", o.cpus_per_task),
    ];
    for (flag, v) in [
        ("--partition", &o.partition),
        ("--time", &o.time),
        ("--mem", &o.mem),
    ] {
        if let Some(v) = v {
            sbatch.push(format!("{flag}={v}"));
        }
    }
    sbatch.extend(o.sbatch_args.iter().cloned());
    for line in sbatch {
        s += &format!("#SBATCH {line}\n");
    }
    s += "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n";
    s += &format!(
        "exec {} experiment run {} --task \"$SLURM_ARRAY_TASK_ID\"\n",
        quote(&exe),
        quote(&out)
    );
    Ok(s)
}

/// `path` from the root (the nodes start the script in another folder).
fn absolute(path: &Path) -> Result<PathBuf> {
    fs::canonicalize(path).map_err(|e| Error::io(path, e))
}

/// `path` as one shell word.
fn quote(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

/// Indices as an `--array` list: runs of consecutive ones as ranges ("0-3,5,7-8").
fn array_list(tasks: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < tasks.len() {
        let mut end = k;
        while end + 1 < tasks.len() && tasks[end + 1] == tasks[end] + 1 {
            end += 1;
        }
        parts.push(match end - k {
            0 => tasks[k].to_string(),
            _ => format!("{}-{}", tasks[k], tasks[end]),
        });
        k = end + 1;
    }
    parts.join(",")
}

/// The experiment's submissions so far.
fn submissions(out: &Path) -> Result<Vec<Submission>> {
    let path = out.join(SLURM_DIR).join(JOBS_FILE);
    match fs::read_to_string(&path) {
        Ok(t) => {
            serde_json::from_str(&t).map_err(|e| Error::invalid(format!("{}: {e}", path.display())))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(Error::io(&path, e)),
    }
}

/// States of a job that has ended (anything else is queued or running).
const ENDED: [&str; 10] = [
    "COMPLETED",
    "CANCELLED",
    "FAILED",
    "TIMEOUT",
    "NODE_FAIL",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
    "OUT_OF_MEMORY",
    "REVOKED",
];

/// The experiment's array tasks still queued or running, by task index: their Slurm job
/// (`ARRAY_TASK`) and state, from `squeue` (nothing if the experiment was never submitted).
pub(super) fn live_tasks(out: &Path) -> Result<BTreeMap<usize, (String, String)>> {
    let mut live = BTreeMap::new();
    for s in submissions(out)? {
        let output = Command::new("squeue")
            .args(["-h", "-r", "-o", "%i %T", "-j", &s.job])
            .output()
            .map_err(|e| slurm_missing("squeue", e))?;
        let text = String::from_utf8_lossy(&output.stdout);
        if !output.status.success() {
            let err = String::from_utf8_lossy(&output.stderr);
            // A job that has left the queue is "invalid": none of its tasks is live.
            if err.contains("Invalid job id") {
                continue;
            }
            return Err(Error::invalid(format!(
                "squeue could not say whether job {} still runs: {}",
                s.job,
                err.trim()
            )));
        }
        for line in text.lines() {
            let mut words = line.split_whitespace();
            let (Some(id), Some(state)) = (words.next(), words.next()) else {
                continue;
            };
            let Some(task) = id
                .strip_prefix(&format!("{}_", s.job))
                .and_then(|k| k.parse::<usize>().ok())
            else {
                continue;
            };
            if !ENDED.contains(&state) {
                live.insert(task, (id.to_owned(), state.to_owned()));
            }
        }
    }
    Ok(live)
}

fn slurm_missing(command: &str, e: std::io::Error) -> Error {
    Error::invalid(format!(
        "{command}: {e}: --executor slurm needs Slurm's commands (sbatch, squeue) on this \
         machine's PATH"
    ))
}

/// Asks Slurm to requeue the job this process runs in (after a checkpoint on SIGUSR1, the
/// signal of its coming time limit); false outside Slurm.
pub fn requeue_self() -> Result<bool> {
    let Some(job) = std::env::var("SLURM_JOB_ID").ok().filter(|j| !j.is_empty()) else {
        return Ok(false);
    };
    let output = Command::new("scontrol")
        .args(["requeue", &job])
        .output()
        .map_err(|e| slurm_missing("scontrol", e))?;
    if !output.status.success() {
        return Err(Error::invalid(format!(
            "scontrol requeue {job}: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    Ok(true)
}

/// Waits until none of the tasks of the experiment in `root` is queued or running (a line of
/// where they stand each `every`); false if Ctrl-C stopped the waiting (the tasks go on in the
/// cluster). The caller holds the folder's lock: a second waiter would write the report twice.
pub(crate) fn wait(root: &Path, every: Duration) -> Result<bool> {
    install_stop_handler();
    let mut last = Instant::now();
    loop {
        let live = live_tasks(root)?;
        if live.is_empty() {
            return Ok(true);
        }
        if STOP.load(Ordering::Relaxed) {
            eprintln!("stopped waiting: the tasks go on in the cluster");
            return Ok(false);
        }
        if last.elapsed() >= every {
            eprintln!("{}", queue_line(&live));
            last = Instant::now();
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// Where the live tasks stand, by state: "2 running (25_6, 25_7), 3 pending (25_8, 25_9, and
/// 1 more)".
fn queue_line(live: &BTreeMap<usize, (String, String)>) -> String {
    let mut by_state: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
    for (job, state) in live.values() {
        by_state
            .entry(state.as_str())
            .or_default()
            .push(job.as_str());
    }
    let parts: Vec<String> = by_state
        .iter()
        .rev()
        .map(|(state, jobs)| {
            let shown = jobs.iter().take(4).copied().collect::<Vec<_>>().join(", ");
            let more = match jobs.len() {
                0..=4 => String::new(),
                n => format!(", and {} more", n - 4),
            };
            format!("{} {} ({shown}{more})", jobs.len(), state.to_lowercase())
        })
        .collect();
    parts.join(", ")
}

/// [`wait`] for the seeds experiment in `out`, then its report if every run finished.
pub fn wait_seeds(plan: &SeedsPlan, out: &Path, every: Duration) -> Result<Option<SeedsReport>> {
    let _held = FolderLock::acquire(out, "flapai experiment --executor slurm --wait")?;
    if !wait(out, every)? {
        return Ok(None);
    }
    let manifest = super::folder::read(out)?;
    for &seed in &plan.seeds {
        if !matches!(stage(out, &manifest, seed)?, Stage::Done) {
            return Ok(None);
        }
    }
    Ok(Some(report::write(plan, out, &[])?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_array_list_joins_consecutive_tasks_into_ranges() {
        assert_eq!(array_list(&[0, 1, 2, 3, 5, 7, 8]), "0-3,5,7-8");
        assert_eq!(array_list(&[4]), "4");
        assert_eq!(array_list(&[0, 2, 4]), "0,2,4");
    }

    #[test]
    fn the_queue_line_counts_tasks_by_state_and_names_a_few() {
        let mut live = BTreeMap::new();
        for k in 0..7 {
            let state = if k < 2 { "RUNNING" } else { "PENDING" };
            live.insert(k, (format!("25_{k}"), state.to_owned()));
        }
        assert_eq!(
            queue_line(&live),
            "2 running (25_0, 25_1), 5 pending (25_2, 25_3, 25_4, 25_5, and 1 more)"
        );
    }

    #[test]
    fn a_path_with_a_quote_stays_one_shell_word() {
        assert_eq!(quote(Path::new("/a b/it's")), r"'/a b/it'\''s'");
    }

    #[test]
    fn sbatch_options_that_the_experiment_sets_or_that_break_the_script_are_refused() {
        let base = SlurmOptions {
            cpus_per_task: 1,
            signal_seconds: 300,
            ..SlurmOptions::default()
        };
        assert!(check_options(&base).is_ok());
        let with = |a: &str| SlurmOptions {
            sbatch_args: vec![a.into()],
            ..base.clone()
        };
        for (arg, says) in [
            ("--array=0-3", "sets --array itself"),
            ("--output=x", "sets --output itself"),
            ("account=lab", "starts with '-'"),
            ("--qos=a\n#SBATCH --x", "one non-empty line"),
        ] {
            let msg = check_options(&with(arg)).unwrap_err().to_string();
            assert!(msg.contains(says), "{arg}: {msg}");
        }
        let zero = SlurmOptions {
            cpus_per_task: 0,
            ..base
        };
        assert!(check_options(&zero).is_err());
    }
}
