//! Carrying a run to another machine: `flapai pack` copies a run folder (or an experiment's
//! folder of runs) with each run's newest checkpoint packed ([`crate::agents::net::pack`]: a
//! CNN run's 1.3 GB becomes a few MB) and its older ones left out; `flapai unpack` gives the
//! folder back with that checkpoint whole, ready to resume where it stopped, exactly.
//!
//! Every other file is copied as it is, but for a folder's lock (the new folder has no writer
//! yet) and interrupted writes (`*.tmp`).

use std::fs;
use std::path::{Path, PathBuf};

use super::{LOCK_FILE, RunDir};
use crate::agents::net::pack::{PackSummary, pack, unpack};
use crate::error::{Error, Result};

/// What a packed checkpoint's file name ends with.
pub const PACKED_EXTENSION: &str = "packed";

/// One checkpoint packed or unpacked on the way.
#[derive(Clone, Debug)]
pub struct Carried {
    /// The file written.
    pub path: PathBuf,
    /// What its memory held.
    pub summary: PackSummary,
}

/// Copies the run or experiment folder `src` to the new folder `out`, each run's newest network
/// checkpoint packed (`checkpoints/episode-N.packed`) and its older checkpoints left out.
pub fn pack_folder(src: &Path, out: &Path) -> Result<Vec<Carried>> {
    new_folder(src, out)?;
    let packed = pack_into(src, out).and_then(|carried| {
        if carried.is_empty() {
            return Err(Error::invalid(format!(
                "{}: no network run with a checkpoint in it: nothing to pack (a tabular run's \
                 checkpoints are small: copy its folder)",
                src.display()
            )));
        }
        Ok(carried)
    });
    removed_on_error(out, packed)
}

fn pack_into(src: &Path, out: &Path) -> Result<Vec<Carried>> {
    let mut carried = Vec::new();
    copy_tree(src, out, &mut |from, to| {
        if from.file_name().is_some_and(|n| n == "checkpoints") && from.is_dir() {
            let run = from.parent().unwrap_or(from);
            let (dir, config) = RunDir::open(run)?;
            let Some((_, newest)) = dir.latest_checkpoint()? else {
                return Ok(Walk::Into);
            };
            fs::create_dir_all(to).map_err(|e| Error::io(to, e))?;
            let name = newest.file_name().expect("a checkpoint file");
            let path = to.join(name).with_extension(PACKED_EXTENSION);
            let packed = if config.agent.is_network() {
                pack(&newest, &path, config.train_env().frame_skip)?
            } else {
                None
            };
            match packed {
                Some(summary) => carried.push(Carried { path, summary }),
                // A table, or an export's policy (`flapai export`, an experiment's
                // `models/seed-K`: no memory): small, and copied as it is.
                None => copy_file(&newest, &to.join(name))?,
            }
            // The rest of the folder (best.ckpt, finalists): copied.
            return Ok(Walk::Files(Box::new(|f: &Path| !is_episode_checkpoint(f))));
        }
        Ok(Walk::Into)
    })?;
    Ok(carried)
}

/// Copies the folder `src` that [`pack_folder`] wrote to the new folder `out`, each packed
/// checkpoint unpacked whole.
pub fn unpack_folder(src: &Path, out: &Path) -> Result<Vec<Carried>> {
    new_folder(src, out)?;
    removed_on_error(out, unpack_into(src, out))
}

fn unpack_into(src: &Path, out: &Path) -> Result<Vec<Carried>> {
    let mut carried = Vec::new();
    let mut found = false;
    copy_tree(src, out, &mut |from, to| {
        if from.extension().is_some_and(|e| e == PACKED_EXTENSION) {
            found = true;
            let path = to.with_extension("ckpt");
            let summary = unpack(from, &path)?;
            carried.push(Carried { path, summary });
            return Ok(Walk::Skip);
        }
        Ok(Walk::Into)
    })?;
    if !found {
        return Err(Error::invalid(format!(
            "{}: no packed checkpoint (*.{PACKED_EXTENSION}) in it: not a folder `flapai pack` wrote",
            src.display()
        )));
    }
    Ok(carried)
}

/// `result`, with the folder `out` (new: nothing in it was there before) removed where it is an
/// error: a half-copied folder is never left to be mistaken for a whole one.
pub(crate) fn removed_on_error<T>(out: &Path, result: Result<T>) -> Result<T> {
    if result.is_err() {
        let _ = fs::remove_dir_all(out);
    }
    result
}

/// Refuses a missing source or an existing destination (nothing is ever written over).
pub(crate) fn new_folder(src: &Path, out: &Path) -> Result<()> {
    if !src.is_dir() {
        return Err(Error::invalid(format!("{}: no such folder", src.display())));
    }
    if out.exists() {
        return Err(Error::invalid(format!(
            "{} exists: give a new folder",
            out.display()
        )));
    }
    // The new folder's nearest existing ancestor, which must not be in the source.
    let src_abs = src.canonicalize().map_err(|e| Error::io(src, e))?;
    let within = out
        .ancestors()
        .skip(1)
        .map(|a| {
            if a.as_os_str().is_empty() {
                Path::new(".")
            } else {
                a
            }
        })
        .find_map(|a| a.canonicalize().ok())
        .is_some_and(|a| a.starts_with(&src_abs));
    if within {
        return Err(Error::invalid(format!(
            "{} is inside {}: give a folder outside it",
            out.display(),
            src.display()
        )));
    }
    Ok(())
}

/// What to do with an entry of the tree being copied.
pub(crate) enum Walk<'a> {
    /// Copy a file, or go into a folder.
    Into,
    /// Handled already (or left out).
    Skip,
    /// A folder: copy the files that pass the filter (no deeper).
    Files(Box<dyn Fn(&Path) -> bool + 'a>),
}

/// Copies `src` into `dst`, asking `visit` about each entry first; locks and interrupted
/// writes are left out. Entries are visited in name order.
pub(crate) fn copy_tree(
    src: &Path,
    dst: &Path,
    visit: &mut dyn FnMut(&Path, &Path) -> Result<Walk<'static>>,
) -> Result<()> {
    fs::create_dir_all(dst).map_err(|e| Error::io(dst, e))?;
    let mut entries: Vec<PathBuf> = fs::read_dir(src)
        .map_err(|e| Error::io(src, e))?
        .map(|e| e.map(|e| e.path()).map_err(|e| Error::io(src, e)))
        .collect::<Result<_>>()?;
    entries.sort();
    for from in entries {
        let name = from.file_name().expect("a folder entry");
        if name == LOCK_FILE || from.extension().is_some_and(|e| e == "tmp") {
            continue;
        }
        let to = dst.join(name);
        match visit(&from, &to)? {
            Walk::Skip => {}
            Walk::Files(keep) => {
                for f in fs::read_dir(&from).map_err(|e| Error::io(&from, e))? {
                    let f = f.map_err(|e| Error::io(&from, e))?.path();
                    if f.is_file() && keep(&f) {
                        copy_file(&f, &to.join(f.file_name().expect("a file")))?;
                    } else if f.is_dir() && f.file_name().is_some_and(|n| n != "checkpoints") {
                        copy_tree(&f, &to.join(f.file_name().expect("a folder")), visit)?;
                    }
                }
            }
            Walk::Into if from.is_dir() => copy_tree(&from, &to, visit)?,
            Walk::Into => copy_file(&from, &to)?,
        }
    }
    Ok(())
}

pub(crate) fn copy_file(from: &Path, to: &Path) -> Result<()> {
    fs::copy(from, to)
        .map(|_| ())
        .map_err(|e| Error::io(from, e))
}

/// `episode-N.ckpt`: a resumable checkpoint (best.ckpt and the finalists are policies).
fn is_episode_checkpoint(f: &Path) -> bool {
    let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
    name.starts_with("episode-") && name.ends_with(".ckpt")
}
