//! The small export of a finished seeds experiment (`flapai experiment export OUT --to DIR`):
//! what a repository keeps of it. The report (`report.md`, `report.json`, `curves.png`), each
//! seed's chosen model (`models/seed-K`, the policy only), and each seed's config, periodic
//! evaluations, finalists and time table (`config-seed-K.json`, `eval-seed-K.csv`,
//! `finalists-seed-K.csv`, `timings-seed-K.json`); none of the runs' checkpoints, replay
//! memories or metrics. `flapai experiment pool` reads the folder as it reads the experiment's.

use std::path::{Path, PathBuf};

use super::folder::{MODELS_DIR, read as read_manifest, seed_dir};
use crate::error::{Error, Result};
use crate::run::{Walk, copy_file, copy_tree, new_folder, removed_on_error};

/// The report's files (the first two required: the report must have been written).
const REPORT_FILES: [&str; 3] = ["report.json", "report.md", "curves.png"];

/// Each seed's files, as (the name in its run folder, the export's name before `-seed-K`).
const SEED_FILES: [(&str, &str); 4] = [
    (crate::run::CONFIG_FILE, "config"),
    (crate::run::EVAL_FILE, "eval"),
    ("finalists.csv", "finalists"),
    ("timings.json", "timings"),
];

/// Writes the export of the experiment in `out` to the new folder `to`; returns the files
/// written. Refused, with nothing written, where `out` is not an experiment, has no report yet,
/// or `to` exists.
pub fn export(out: &Path, to: &Path) -> Result<Vec<PathBuf>> {
    let manifest = read_manifest(out)?;
    for name in &REPORT_FILES[..2] {
        if !out.join(name).is_file() {
            return Err(Error::invalid(format!(
                "{}: no {name} yet: export an experiment whose report is written (`flapai \
                 experiment report` writes it from the runs finished so far)",
                out.display()
            )));
        }
    }
    new_folder(out, to)?;
    let written = (|| {
        let mut written = Vec::new();
        std::fs::create_dir_all(to).map_err(|e| Error::io(to, e))?;
        let mut copy = |from: PathBuf, name: String| -> Result<()> {
            if from.is_file() {
                copy_file(&from, &to.join(&name))?;
                written.push(to.join(name));
            }
            Ok(())
        };
        for name in REPORT_FILES {
            copy(out.join(name), name.to_owned())?;
        }
        for &seed in &manifest.plan.seeds {
            let dir = seed_dir(out, seed);
            for (file, stem) in SEED_FILES {
                let ext = Path::new(file).extension().and_then(|e| e.to_str());
                copy(
                    dir.join(file),
                    format!("{stem}-seed-{seed}.{}", ext.unwrap_or("")),
                )?;
            }
        }
        let models = out.join(MODELS_DIR);
        if models.is_dir() {
            copy_tree(&models, &to.join(MODELS_DIR), &mut |from, to| {
                if from.is_file() {
                    written.push(to.to_owned());
                }
                Ok(Walk::Into)
            })?;
        }
        Ok(written)
    })();
    removed_on_error(to, written)
}
