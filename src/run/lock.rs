//! One writer per folder: a run folder is held by the process that trains it, an experiment
//! folder by the command that runs it, through a lock file that names its holder (host, pid and,
//! under Slurm, the job).
//!
//! The file is made whole in a temporary file and then hard-linked to its name: `link` fails if
//! the name exists, atomically on a local disk and on NFS alike (the classic NFS-safe lock, see
//! `open(2)` on `O_EXCL`), and the lock is never seen half written. No `flock`/`fcntl` lock is
//! used: NFS may not honor them. A lock whose holder is gone (its process ended on this host, or
//! its Slurm job is no longer running, or it is an earlier run of this same Slurm job, requeued)
//! is stale: it is taken over, and a line says so. A holder on another host, outside Slurm,
//! cannot be checked from here: it is refused, and the message says how to free it by hand.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The lock's name in the folder it holds.
pub const LOCK_FILE: &str = "lock.json";

/// Who holds a lock.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Holder {
    /// The host the holder runs on.
    pub host: String,
    /// Its process id there.
    pub pid: u32,
    /// The process's start time (clock ticks since boot, `/proc/PID/stat`): a pid reused by a
    /// later process is not the holder.
    #[serde(default)]
    pub started: Option<u64>,
    /// The Slurm job (`JOB` or, for an array task, `ARRAY_TASK`), where it runs under Slurm.
    #[serde(default)]
    pub slurm_job: Option<String>,
    /// What it is doing ("flapai train", "flapai experiment seeds").
    pub what: String,
}

impl Holder {
    /// This process, doing `what`.
    fn me(what: &str) -> Holder {
        Holder {
            host: host_name(),
            pid: std::process::id(),
            started: process_start(std::process::id()),
            slurm_job: slurm_job(),
            what: what.to_owned(),
        }
    }
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (pid {} on {}", self.what, self.pid, self.host)?;
        if let Some(job) = &self.slurm_job {
            write!(f, ", Slurm job {job}")?;
        }
        write!(f, ")")
    }
}

/// A held lock; dropping it frees the folder.
#[derive(Debug)]
pub struct FolderLock {
    path: PathBuf,
    holder: Holder,
}

impl FolderLock {
    /// Takes the lock of `dir` (which must exist) for this process, doing `what`; refused, with
    /// the holder named, while another live process holds it.
    pub fn acquire(dir: &Path, what: &str) -> Result<FolderLock> {
        let path = dir.join(LOCK_FILE);
        let me = Holder::me(what);
        let json = serde_json::to_vec_pretty(&me).expect("a holder always serializes");
        // A name of this process's own beside the lock, so that two takers never share it.
        let tmp = dir.join(format!(".{LOCK_FILE}.{}.tmp", me.pid));
        fs::write(&tmp, &json).map_err(|e| Error::io(&tmp, e))?;
        let result = (|| {
            // Two tries: the second after a stale lock was removed.
            for _ in 0..2 {
                match fs::hard_link(&tmp, &path) {
                    Ok(()) => {
                        return Ok(FolderLock {
                            path: path.clone(),
                            holder: me.clone(),
                        });
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                    Err(e) => return Err(Error::io(&path, e)),
                }
                let Some((text, holder)) = read_holder(&path)? else {
                    continue; // freed in between
                };
                match gone(&holder, &me) {
                    None => {
                        return Err(Error::invalid(format!(
                            "{}: held by {holder}: one process writes a folder at a time; \
                             wait for it to end, or stop it (if it is gone, delete {})",
                            dir.display(),
                            path.display()
                        )));
                    }
                    Some(why) => {
                        eprintln!("{}: taking over the lock of {holder}: {why}", dir.display());
                        remove_if_unchanged(&path, &text)?;
                    }
                }
            }
            Err(Error::invalid(format!(
                "{}: its lock changed hands twice while it was taken; try again",
                dir.display()
            )))
        })();
        let _ = fs::remove_file(&tmp);
        result
    }

    /// The live holder of `dir`'s lock, if any (a stale lock is no holder; nothing is changed).
    pub fn live_holder(dir: &Path) -> Result<Option<Holder>> {
        let me = Holder::me("");
        Ok(read_holder(&dir.join(LOCK_FILE))?
            .map(|(_, h)| h)
            .filter(|h| gone(h, &me).is_none()))
    }

    /// Who holds the folder: this process.
    pub fn holder(&self) -> &Holder {
        &self.holder
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Only our own: a lock taken over from us (we were judged gone) is the new holder's.
        if let Ok(Some((_, holder))) = read_holder(&self.path)
            && holder == self.holder
        {
            let _ = fs::remove_file(&self.path);
        }
    }
}

/// The holder of the lock at `path`, with the file's text (none: there is no lock). A lock
/// that cannot be read is reported, not taken over: it may be a newer flapai's.
pub fn read_holder(path: &Path) -> Result<Option<(String, Holder)>> {
    let text = match fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(path, e)),
    };
    let holder = serde_json::from_str(&text).map_err(|e| {
        Error::invalid(format!(
            "{}: not a lock this flapai reads ({e}); delete it if no process holds the folder",
            path.display()
        ))
    })?;
    Ok(Some((text, holder)))
}

/// Whether `holder` is gone, and why (none: it may be alive).
pub fn gone(holder: &Holder, me: &Holder) -> Option<String> {
    if let Some(job) = &holder.slurm_job {
        if me.slurm_job.as_ref() == Some(job) {
            return Some(format!(
                "it is an earlier run of this Slurm job ({job}), requeued"
            ));
        }
        if let Some(state) = slurm_job_state(job) {
            return match state.as_deref() {
                Some(s) if RUNNING_STATES.contains(&s) => None,
                Some(s) => Some(format!("its Slurm job {job} is {s}")),
                None => Some(format!("its Slurm job {job} has ended")),
            };
        }
    }
    if holder.host != me.host {
        return None;
    }
    if !crate::platform::signal::process_alive(holder.pid) {
        return Some(format!("its process {} has ended", holder.pid));
    }
    match (holder.started, process_start(holder.pid)) {
        (Some(then), Some(now)) if then != now => Some(format!(
            "its process {} has ended (the pid is another process's now)",
            holder.pid
        )),
        _ => None,
    }
}

/// The Slurm states in which a job's processes may still be writing.
const RUNNING_STATES: [&str; 7] = [
    "RUNNING",
    "COMPLETING",
    "CONFIGURING",
    "SUSPENDED",
    "STOPPED",
    "SIGNALING",
    "STAGE_OUT",
];

/// A Slurm job's state from `squeue` (the outer none: squeue cannot be asked; the inner none:
/// the job is not in the queue any more).
fn slurm_job_state(job: &str) -> Option<Option<String>> {
    let out = Command::new("squeue")
        .args(["-h", "-o", "%T", "-j", job])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    if out.status.success() {
        return Some(text.lines().next().map(|l| l.trim().to_owned()));
    }
    // A job that has left the queue: squeue says its id is invalid.
    let err = String::from_utf8_lossy(&out.stderr);
    err.contains("Invalid job id").then_some(None)
}

/// Removes the lock at `path` if it still holds `text` (another taker may have replaced it).
fn remove_if_unchanged(path: &Path, text: &str) -> Result<()> {
    match fs::read_to_string(path) {
        Ok(now) if now == text => match fs::remove_file(path) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
            Err(e) => Err(Error::io(path, e)),
        },
        _ => Ok(()),
    }
}

/// This machine's name.
pub fn host_name() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "localhost".into())
}

/// The Slurm job this process runs in: `ARRAY_TASK` for an array task, else the job id.
pub fn slurm_job() -> Option<String> {
    let var = |name| std::env::var(name).ok().filter(|v: &String| !v.is_empty());
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(array), Some(task)) => Some(format!("{array}_{task}")),
        _ => var("SLURM_JOB_ID"),
    }
}

/// When process `pid` started, in clock ticks since boot (field 22 of `/proc/PID/stat`).
fn process_start(pid: u32) -> Option<u64> {
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let tmp = tempfile::tempdir().unwrap();
        let first = FolderLock::acquire(tmp.path(), "first").unwrap();
        let err = FolderLock::acquire(tmp.path(), "second").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("held by first"), "{msg}");
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        assert!(!tmp.path().join(LOCK_FILE).exists());
        FolderLock::acquire(tmp.path(), "second").unwrap();
    }

    #[test]
    fn a_lock_whose_process_has_ended_is_taken_over() {
        let tmp = tempfile::tempdir().unwrap();
        // A process that has ended: a child reaped.
        let mut child = Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        let dead = Holder {
            pid,
            started: None,
            slurm_job: None,
            ..Holder::me("flapai train")
        };
        let me = Holder::me("me");
        assert!(gone(&dead, &me).unwrap().contains("has ended"));
        fs::write(
            tmp.path().join(LOCK_FILE),
            serde_json::to_vec(&dead).unwrap(),
        )
        .unwrap();
        let lock = FolderLock::acquire(tmp.path(), "me").unwrap();
        assert_eq!(lock.holder().what, "me");
        // A live process on this host, or any on another host, is not gone.
        assert_eq!(gone(&me, &Holder::me("other")), None);
        let elsewhere = Holder {
            host: "another-host".into(),
            ..dead
        };
        assert_eq!(gone(&elsewhere, &me), None);
    }

    #[test]
    fn a_reused_pid_is_not_the_holder() {
        let me = Holder::me("me");
        let earlier = Holder {
            started: me.started.map(|s| s + 1),
            ..me.clone()
        };
        if me.started.is_some() {
            assert!(gone(&earlier, &me).unwrap().contains("another process's"));
        }
    }

    #[test]
    fn an_earlier_run_of_the_same_slurm_job_is_gone() {
        let job = Some("41_3".to_owned());
        let me = Holder {
            slurm_job: job.clone(),
            ..Holder::me("me")
        };
        let before = Holder {
            host: "node-lost".into(),
            pid: 1,
            slurm_job: job,
            ..Holder::me("flapai train")
        };
        assert!(gone(&before, &me).unwrap().contains("requeued"));
    }

    #[test]
    fn a_lock_that_cannot_be_read_is_refused_not_taken() {
        let tmp = tempfile::tempdir().unwrap();
        fs::write(tmp.path().join(LOCK_FILE), b"{not json").unwrap();
        let msg = FolderLock::acquire(tmp.path(), "me")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("not a lock this flapai reads"), "{msg}");
        assert_eq!(fs::read(tmp.path().join(LOCK_FILE)).unwrap(), b"{not json");
    }
}
