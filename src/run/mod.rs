//! A run folder: the resolved config, the metrics, the evaluations and the checkpoints.
//!
//! ```text
//! DIR/config.json            {"flapai": version, "format": 2, "config": {...}}
//! DIR/metrics.csv            one row per training episode
//! DIR/eval.csv               one row per evaluation
//! DIR/checkpoints/episode-00008000.ckpt   the last few checkpoints, named by episode
//! DIR/checkpoints/best.ckpt               the best periodic evaluation's model (--eval-every)
//! DIR/checkpoints/finalists/episode-00006250.ckpt   the best few evaluations' (--finalists)
//! DIR/finalists.csv          their second validation, at the run's end
//! ```

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::checkpoint::write_atomic;
use crate::config::{LegacyConfig, RunConfig};
use crate::error::{Error, Result};
pub use crate::metrics::{EVAL_FILE, METRICS_FILE};

mod carry;
mod finalists;
mod load;
mod lock;
pub use carry::{Carried, PACKED_EXTENSION, pack_folder, unpack_folder};
pub(crate) use carry::{Walk, copy_file, copy_tree, new_folder, removed_on_error};
pub use finalists::{chosen_finalist, finalist_plays, ranked, validate_finalists, validations};
pub use load::{
    Choice, Loaded, checkpoint_in, export, load_chosen, load_policy, policy_from_bytes,
};
pub use lock::{FolderLock, Holder, LOCK_FILE, read_holder};

/// The resolved config, written before the first episode.
pub const CONFIG_FILE: &str = "config.json";
/// The checkpoints' folder.
pub const CHECKPOINT_DIR: &str = "checkpoints";
/// The finalists' policies, in the checkpoint folder.
const FINALIST_DIR: &str = "finalists";
/// The finalists' second validation.
pub const FINALISTS_FILE: &str = "finalists.csv";
/// Checkpoints kept besides the newest.
const KEEP_OLD_CHECKPOINTS: usize = 2;
/// The run-folder format this build writes: 2 has the config in parts; 1 (read) a flat one.
const RUN_FORMAT: u32 = 2;

#[derive(Serialize)]
struct Manifest<'a> {
    flapai: &'a str,
    format: u32,
    config: &'a RunConfig,
}

/// A manifest of any format, its config not yet read.
#[derive(Deserialize)]
struct AnyManifest {
    format: u32,
    config: serde_json::Value,
}

pub use crate::checkpoint::is_empty_dir;

/// A run's `config.json` as this build writes it.
pub fn config_json(config: &RunConfig) -> String {
    let manifest = Manifest {
        flapai: env!("CARGO_PKG_VERSION"),
        format: RUN_FORMAT,
        config,
    };
    serde_json::to_string_pretty(&manifest).expect("a config always serializes")
}

/// The config of a run's `config.json` text, of any format this build reads, validated; `path`
/// names it in errors.
pub fn parse_config(text: &str, path: &Path) -> Result<RunConfig> {
    let bad = |e: String| Error::invalid(format!("{}: {e}", path.display()));
    let manifest: AnyManifest = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    let config: RunConfig = match manifest.format {
        1 => serde_json::from_value::<LegacyConfig>(manifest.config)
            .map(RunConfig::from)
            .map_err(|e| bad(e.to_string()))?,
        RUN_FORMAT => serde_json::from_value(manifest.config).map_err(|e| bad(e.to_string()))?,
        n => {
            return Err(bad(format!(
                "run format {n} is {} this flapai reads (1 to {RUN_FORMAT})",
                if n > RUN_FORMAT {
                    "newer than"
                } else {
                    "not one"
                }
            )));
        }
    };
    config.validate().map_err(|e| bad(e.to_string()))?;
    Ok(config)
}

/// A folder that holds no run: nothing, or only an empty `checkpoints/` (a run killed while it
/// was created), besides the lock of the process creating it and the TensorBoard folder that an
/// experiment writes its hyperparameters into before the run starts.
fn holds_no_run(path: &Path) -> Result<bool> {
    let entries: Vec<_> = fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .collect::<std::io::Result<_>>()
        .map_err(|e| Error::io(path, e))?;
    let ck = path.join(CHECKPOINT_DIR);
    let mut rest = entries.iter().filter(|e| {
        let name = e.file_name();
        let name = name.to_string_lossy();
        // (A lock being taken is a temporary `.lock.json.PID.tmp` for a moment.)
        let taking = name.starts_with(&format!(".{LOCK_FILE}.")) && name.ends_with(".tmp");
        name != LOCK_FILE && !taking && name != crate::tensorboard::TENSORBOARD_DIR
    });
    Ok(match (rest.next(), rest.next()) {
        (None, _) => true,
        (Some(only), None) => only.path() == ck && ck.is_dir() && is_empty_dir(&ck)?,
        _ => false,
    })
}

/// An existing or new run folder.
#[derive(Clone, Debug)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Creates a new run folder and saves the config in it. A config that [`RunDir::open`] would
    /// refuse is refused here, before anything is written, and so is a folder that already exists
    /// and is not empty: nothing in it is touched.
    pub fn create(path: &Path, config: &RunConfig) -> Result<RunDir> {
        config.validate()?;
        if path.exists() && !holds_no_run(path)? {
            return Err(Error::invalid(format!(
                "{}: the folder exists; pick a new --run-dir, or continue it with --resume {}",
                path.display(),
                path.display()
            )));
        }
        // The config first: a folder killed before it is written is empty (or holds only an
        // empty checkpoints/), and a folder with it is a run that `--resume` continues.
        fs::create_dir_all(path).map_err(|e| Error::io(path, e))?;
        let run = RunDir {
            path: path.to_owned(),
        };
        run.save_config(config)?;
        let dir = path.join(CHECKPOINT_DIR);
        fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        Ok(run)
    }

    /// Writes the run's config (atomically: the old one stays whole until the new one is).
    pub fn save_config(&self, config: &RunConfig) -> Result<()> {
        write_atomic(&self.config_path(), config_json(config).as_bytes())
    }

    /// Opens an existing run and reads its config.
    pub fn open(path: &Path) -> Result<(RunDir, RunConfig)> {
        let run = RunDir {
            path: path.to_owned(),
        };
        let cfg = run.config_path();
        if !path.is_dir() {
            return Err(Error::invalid(format!(
                "{}: no such run folder",
                path.display()
            )));
        }
        let text = match fs::read_to_string(&cfg) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(Error::invalid(format!(
                    "{}: not a flapai run folder (no {CONFIG_FILE})",
                    path.display()
                )));
            }
            Err(e) => return Err(Error::io(&cfg, e)),
        };
        Ok((run, parse_config(&text, &cfg)?))
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its `config.json`.
    pub fn config_path(&self) -> PathBuf {
        self.path.join(CONFIG_FILE)
    }

    /// Its `metrics.csv`.
    pub fn metrics_path(&self) -> PathBuf {
        self.path.join(METRICS_FILE)
    }

    /// Its `eval.csv`.
    pub fn eval_path(&self) -> PathBuf {
        self.path.join(EVAL_FILE)
    }

    /// The checkpoint of episode `episode`.
    pub fn checkpoint_path(&self, episode: u64) -> PathBuf {
        self.path
            .join(CHECKPOINT_DIR)
            .join(format!("episode-{episode:08}.ckpt"))
    }

    /// Makes sure the checkpoint folder exists (a user may have deleted it).
    pub fn ensure_checkpoint_dir(&self) -> Result<()> {
        let dir = self.path.join(CHECKPOINT_DIR);
        fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))
    }

    /// The best model so far by periodic evaluation (not counted among the episode checkpoints).
    pub fn best_checkpoint_path(&self) -> PathBuf {
        self.path.join(CHECKPOINT_DIR).join("best.ckpt")
    }

    fn finalist_dir(&self) -> PathBuf {
        self.path.join(CHECKPOINT_DIR).join(FINALIST_DIR)
    }

    /// The policy of a finalist, the model of the periodic evaluation after `episode`.
    pub fn finalist_path(&self, episode: u64) -> PathBuf {
        self.finalist_dir()
            .join(format!("episode-{episode:08}.ckpt"))
    }

    /// The finalists' second validation (rows of [`crate::metrics::EvalRow`]).
    pub fn finalists_path(&self) -> PathBuf {
        self.path.join(FINALISTS_FILE)
    }

    /// The finalists kept, oldest first, with their episode numbers.
    pub fn finalists(&self) -> Result<Vec<(u64, PathBuf)>> {
        episode_files(&self.finalist_dir())
    }

    /// Makes sure the finalists' folder exists.
    pub fn ensure_finalist_dir(&self) -> Result<()> {
        let dir = self.finalist_dir();
        fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))
    }

    /// Deletes the finalists of episodes not in `keep`.
    pub fn prune_finalists(&self, keep: &[u64]) -> Result<()> {
        for (n, p) in self.finalists()? {
            if !keep.contains(&n) {
                fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
            }
        }
        Ok(())
    }

    /// Checkpoints in the folder, oldest first, with their episode numbers.
    pub fn checkpoints(&self) -> Result<Vec<(u64, PathBuf)>> {
        episode_files(&self.path.join(CHECKPOINT_DIR))
    }

    /// The newest checkpoint, if any.
    pub fn latest_checkpoint(&self) -> Result<Option<(u64, PathBuf)>> {
        Ok(self.checkpoints()?.pop())
    }

    /// Deletes the temporary files of checkpoints whose writing was interrupted (a crash or a
    /// kill while saving); the finished checkpoints are untouched.
    pub fn remove_interrupted_writes(&self) -> Result<usize> {
        let mut removed = 0;
        for dir in [self.path.join(CHECKPOINT_DIR), self.finalist_dir()] {
            let Ok(entries) = fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries {
                let p = entry.map_err(|e| Error::io(&dir, e))?.path();
                if p.extension().is_some_and(|x| x == "tmp") {
                    fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
                    removed += 1;
                }
            }
        }
        Ok(removed)
    }

    /// Deletes all but the newest few checkpoints.
    pub fn prune_checkpoints(&self) -> Result<()> {
        let all = self.checkpoints()?;
        let old = all.len().saturating_sub(KEEP_OLD_CHECKPOINTS + 1);
        for (_, p) in &all[..old] {
            fs::remove_file(p).map_err(|e| Error::io(p, e))?;
        }
        Ok(())
    }
}

/// The files `episode-N.ckpt` of a folder (none if it does not exist), oldest first.
fn episode_files(dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(dir, e)),
    };
    let mut found = Vec::new();
    for entry in entries {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(n) = name
            .strip_prefix("episode-")
            .and_then(|n| n.strip_suffix(".ckpt"))
            .and_then(|n| n.parse::<u64>().ok())
        {
            found.push((n, p));
        }
    }
    found.sort();
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_that_open_would_refuse_is_refused_before_the_folder_is_made() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let mut config = crate::config::Preset::Cnn.config();
        config.evaluation.every = 0;
        let err = RunDir::create(&dir, &config).unwrap_err().to_string();
        assert!(err.contains("needs periodic evaluations"), "{err}");
        assert!(!dir.exists(), "nothing is written for a refused config");

        config.evaluation.every = crate::config::Preset::Cnn.config().evaluation.every;
        RunDir::create(&dir, &config).unwrap();
        let (_, read) = RunDir::open(&dir).unwrap();
        assert_eq!(config_json(&read), config_json(&config));
    }
}
