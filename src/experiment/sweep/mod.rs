//! `flapai experiment sweep`: variants of one preset (named sets of `flapai train` flags) trained
//! over the same seeds, each variant a seeds experiment of its own in the sweep's folder, then
//! compared in one report: per variant the figures across seeds, and each paired per seed with
//! the baseline (the preset as it is).
//!
//! ```text
//! OUT/sweep.json        what was asked (preset, seeds, length, the variants' flags)
//! OUT/VARIANT/          the variant's seeds experiment (VARIANT/seed-K/: a run folder)
//! OUT/report.md, report.json, iqm.png (every variant's IQM with its interval), curves.png
//! ```
//!
//! Its runs are tasks of one list, variant by variant (task `v * seeds + k`: variant v's k-th
//! seed), so that one Slurm array, or any engine, runs a whole sweep (`flapai experiment run OUT
//! --task K`).

mod report;

use std::fs;
use std::path::{Path, PathBuf};
use std::rc::Rc;

use serde::{Deserialize, Serialize};

use std::time::Duration;

use super::seeds::slurm::{self, SlurmOptions, Submitted};
use super::seeds::{Manifest, Rerun, SeedsPlan, Unit, open};
use crate::checkpoint::write_atomic;
use crate::config::Preset;
use crate::error::{Error, Result};
use crate::run::{FolderLock, is_empty_dir};
use crate::tensorboard::HParam;
use crate::train::Length;
pub use report::{Paired, SweepReport, VariantResult, markdown};

/// The baseline's name: the preset with no flags of its own.
pub const BASELINE: &str = "baseline";

/// A named set of `flapai train` flags over the preset.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Variant {
    /// Its name: its folder in the sweep.
    pub name: String,
    /// The `flapai train` flags it adds to the preset.
    pub flags: Vec<String>,
}

impl Variant {
    /// `NAME=FLAGS` (the flags split at whitespace): `slow-lr=--lr 0.0001 --gamma 0.9`.
    pub fn parse(spec: &str) -> Result<Variant> {
        let Some((name, flags)) = spec.split_once('=') else {
            return Err(Error::invalid(format!(
                "--variant {spec:?}: expected NAME=FLAGS, e.g. slow-lr='--lr 0.0001'"
            )));
        };
        Ok(Variant {
            name: name.trim().to_owned(),
            flags: flags.split_whitespace().map(str::to_owned).collect(),
        })
    }

    /// The variants of a grid: one per combination of the values of each `--FLAG=V1,V2,...`,
    /// named `FLAG-V` joined with `_` (`lr-0.001_batch-size-64`).
    pub fn grid(specs: &[String]) -> Result<Vec<Variant>> {
        let mut all = vec![Variant {
            name: String::new(),
            flags: Vec::new(),
        }];
        for spec in specs {
            let bad = || {
                Error::invalid(format!(
                    "--grid {spec:?}: expected --FLAG=V1,V2,..., e.g. --grid=--lr=0.001,0.0003"
                ))
            };
            let (flag, values) = spec.split_once('=').ok_or_else(bad)?;
            let name = flag
                .strip_prefix("--")
                .filter(|n| !n.is_empty())
                .ok_or_else(bad)?;
            let values: Vec<&str> = values.split(',').map(str::trim).collect();
            if values.iter().any(|v| v.is_empty()) {
                return Err(bad());
            }
            all = all
                .iter()
                .flat_map(|v| {
                    values.iter().map(move |value| {
                        let this = format!("{name}-{value}");
                        Variant {
                            name: match v.name.as_str() {
                                "" => this,
                                before => format!("{before}_{this}"),
                            },
                            flags: [v.flags.clone(), vec![flag.to_owned(), (*value).to_owned()]]
                                .concat(),
                        }
                    })
                })
                .collect();
        }
        Ok(all.into_iter().filter(|v| !v.name.is_empty()).collect())
    }

    /// The variants of a JSON file: `{"variants": [{"name": "slow-lr", "flags": "--lr 0.0001"},
    /// ...]}`, the flags a string (split at whitespace) or a list of arguments.
    pub fn from_file(path: &Path) -> Result<Vec<Variant>> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            variants: Vec<Entry>,
        }
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Entry {
            name: String,
            flags: Flags,
        }
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Flags {
            Line(String),
            List(Vec<String>),
        }
        let text = fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let file: File = serde_json::from_str(&text).map_err(|e| {
            Error::invalid(format!(
                "{}: {e} (expected {{\"variants\": [{{\"name\": \"...\", \"flags\": \"--flag \
                 value\"}}]}})",
                path.display()
            ))
        })?;
        Ok(file
            .variants
            .into_iter()
            .map(|e| Variant {
                name: e.name,
                flags: match e.flags {
                    Flags::Line(l) => l.split_whitespace().map(str::to_owned).collect(),
                    Flags::List(l) => l,
                },
            })
            .collect())
    }
}

/// What a sweep trains: every variant (the baseline first) on every seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepPlan {
    /// The recipe every variant changes.
    pub preset: Preset,
    /// The seeds of every variant.
    pub seeds: Vec<u64>,
    /// Every run's length.
    #[serde(flatten)]
    pub length: Length,
    /// The baseline first, then the variants.
    pub variants: Vec<Variant>,
}

impl SweepPlan {
    /// A plan of the baseline and `variants`, refused if a name is empty, not a plain folder
    /// name, the baseline's, or given twice, or if two variants have the same flags.
    pub fn new(
        preset: Preset,
        seeds: Vec<u64>,
        length: Length,
        variants: Vec<Variant>,
    ) -> Result<SweepPlan> {
        if variants.is_empty() {
            return Err(Error::invalid(
                "a sweep needs a variant besides the baseline: --variant, --grid or --variants",
            ));
        }
        let mut all = vec![Variant {
            name: BASELINE.into(),
            flags: Vec::new(),
        }];
        for v in variants {
            let plain = v
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "._+-,".contains(c));
            if v.name.is_empty() || !plain || v.name.starts_with('.') {
                return Err(Error::invalid(format!(
                    "variant {:?}: a name is letters, digits and . _ + - , (it names a folder)",
                    v.name
                )));
            }
            if ["logs", "slurm", "models"].contains(&v.name.as_str()) {
                return Err(Error::invalid(format!(
                    "variant {:?}: the sweep's folder uses that name",
                    v.name
                )));
            }
            if let Some(same) = all.iter().find(|w| w.name == v.name) {
                return Err(Error::invalid(format!(
                    "variant {:?} is given twice{}",
                    v.name,
                    if same.name == BASELINE {
                        " (the baseline is the preset as it is)"
                    } else {
                        ""
                    }
                )));
            }
            if let Some(same) = all.iter().find(|w| w.flags == v.flags) {
                return Err(Error::invalid(format!(
                    "variants {:?} and {:?} have the same flags ({})",
                    same.name,
                    v.name,
                    v.flags.join(" ")
                )));
            }
            all.push(v);
        }
        Ok(SweepPlan {
            preset,
            seeds,
            length,
            variants: all,
        })
    }

    /// The seeds experiment of variant `v`.
    pub fn variant_plan(&self, v: &Variant) -> SeedsPlan {
        SeedsPlan {
            preset: self.preset,
            seeds: self.seeds.clone(),
            length: self.length,
            flags: v.flags.clone(),
        }
    }

    /// A variant's hyperparameters for TensorBoard: its name, and every flag that any variant
    /// gives, with this one's value ("preset" where it leaves the flag to the preset; "on" for
    /// a flag without a value).
    pub fn hparams(&self, v: &Variant) -> Vec<(String, HParam)> {
        let mut all = vec![("variant".to_owned(), HParam::Text(v.name.clone()))];
        let mut names: Vec<String> = Vec::new();
        for w in &self.variants {
            for (name, _) in flag_values(&w.flags) {
                if !names.contains(&name) {
                    names.push(name);
                }
            }
        }
        let mine = flag_values(&v.flags);
        for name in names {
            let value = mine
                .iter()
                .find(|(n, _)| *n == name)
                .map_or("preset".to_owned(), |(_, value)| value.clone());
            all.push((name, HParam::Text(value)));
        }
        all
    }

    /// The command that runs (or resumes) the sweep, the output folder left out.
    pub fn command(&self) -> String {
        let seeds = self.variant_plan(&self.variants[0]).command();
        let rest = seeds
            .strip_prefix("flapai experiment seeds")
            .unwrap_or(&seeds);
        let mut c = format!("flapai experiment sweep{rest}");
        for v in &self.variants[1..] {
            c += &format!(" --variant '{}={}'", v.name, v.flags.join(" "));
        }
        c
    }
}

/// A variant's flags as (name without dashes, value): `--lr 0.5`, `--lr=0.5`, and a flag without
/// a value (`--lr-decay`: "on").
fn flag_values(flags: &[String]) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < flags.len() {
        let flag = flags[k].trim_start_matches('-');
        match flag.split_once('=') {
            Some((name, value)) => out.push((name.to_owned(), value.to_owned())),
            None => match flags.get(k + 1).filter(|next| !next.starts_with("--")) {
                Some(value) => {
                    out.push((flag.to_owned(), value.clone()));
                    k += 1;
                }
                None => out.push((flag.to_owned(), "on".to_owned())),
            },
        }
        k += 1;
    }
    out
}

const MANIFEST_FILE: &str = "sweep.json";

#[derive(Serialize, Deserialize)]
struct SweepManifest {
    flapai: String,
    plan: SweepPlan,
}

/// Whether `out` holds a sweep.
pub fn is_sweep(out: &Path) -> bool {
    out.join(MANIFEST_FILE).is_file()
}

/// The folder of variant `name`.
fn variant_dir(out: &Path, name: &str) -> PathBuf {
    out.join(name)
}

/// The sweep folder: created with every variant's experiment, or an earlier one of the same
/// plan (with [`Rerun::Extend`], of a shorter length: every variant is extended).
pub fn open_sweep(out: &Path, plan: &SweepPlan, rerun: Rerun) -> Result<()> {
    let manifest = out.join(MANIFEST_FILE);
    if manifest.is_file() {
        let found = read_plan(out)?;
        let same_but_length = SweepPlan {
            length: plan.length,
            ..found.clone()
        } == *plan;
        if found != *plan && !(rerun == Rerun::Extend && same_but_length) {
            let hint = if same_but_length {
                "; add --extend to continue its runs to the new length"
            } else {
                ""
            };
            return Err(Error::invalid(format!(
                "{}: it holds another sweep ({}); rerun it with the same arguments to resume \
                 it, or pick another --out{hint}",
                out.display(),
                found.command()
            )));
        }
    } else if out.exists() && !is_empty_dir(out)? {
        return Err(Error::invalid(format!(
            "{}: the folder exists and holds no sweep; pick another --out",
            out.display()
        )));
    }
    fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    // The variants' experiments first (each checks its runs against the new length), then the
    // sweep's manifest: a sweep whose manifest is there has all its variants.
    for v in &plan.variants {
        open(&variant_dir(out, &v.name), &plan.variant_plan(v), rerun)?;
    }
    let m = SweepManifest {
        flapai: env!("CARGO_PKG_VERSION").into(),
        plan: plan.clone(),
    };
    let json = serde_json::to_vec_pretty(&m).expect("a plan always serializes");
    write_atomic(&manifest, &json)
}

/// The plan of the sweep in `out`.
pub fn read_plan(out: &Path) -> Result<SweepPlan> {
    let path = out.join(MANIFEST_FILE);
    let text = fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let m: SweepManifest = serde_json::from_str(&text)
        .map_err(|e| Error::invalid(format!("{}: {e}", path.display())))?;
    Ok(m.plan)
}

/// Every run of the sweep in `out`, as tasks of the sweep (variant by variant), named
/// "VARIANT seed K".
pub(crate) fn units(out: &Path, plan: &SweepPlan) -> Result<Vec<Unit>> {
    let n = plan.seeds.len();
    let mut all = Vec::new();
    for (v, variant) in plan.variants.iter().enumerate() {
        let dir = variant_dir(out, &variant.name);
        let manifest: Rc<Manifest> = Rc::new(super::seeds::read_manifest(&dir)?);
        for mut unit in Unit::of(&dir, &manifest, &format!("{} ", variant.name)) {
            unit.task += v * n;
            all.push(unit);
        }
    }
    Ok(all)
}

/// Task `task` of the sweep `plan` in `out`: its variant, the variant's folder and the run's
/// task there.
pub(crate) fn variant_task<'a>(
    out: &Path,
    plan: &'a SweepPlan,
    task: usize,
) -> Result<(&'a Variant, PathBuf, usize)> {
    let n = plan.seeds.len();
    let total = n * plan.variants.len();
    if task >= total {
        return Err(Error::invalid(format!(
            "{}: no task {task}: the sweep has {total} runs (tasks 0 to {})",
            out.display(),
            total - 1
        )));
    }
    let variant = &plan.variants[task / n];
    Ok((variant, variant_dir(out, &variant.name), task % n))
}

/// Whether every run of the sweep is finished and evaluated by its task.
pub(crate) fn finished(out: &Path, plan: &SweepPlan) -> Result<bool> {
    for unit in units(out, plan)? {
        if !unit.evaluated()? {
            return Ok(false);
        }
    }
    Ok(true)
}

/// Writes every variant's report (each of its finished runs evaluated once) and the sweep's.
/// `left`: the sweep's tasks that did not finish, with their status ("failed: why").
pub fn write_reports(
    out: &Path,
    plan: &SweepPlan,
    left: &[(usize, String)],
) -> Result<SweepReport> {
    let n = plan.seeds.len();
    let mut variants = Vec::new();
    for (v, variant) in plan.variants.iter().enumerate() {
        let left_here: Vec<(u64, String)> = left
            .iter()
            .filter(|(task, _)| task / n == v)
            .map(|(task, why)| (plan.seeds[task % n], why.clone()))
            .collect();
        let dir = variant_dir(out, &variant.name);
        let r = super::seeds::write_report(&plan.variant_plan(variant), &dir, &left_here)?;
        variants.push((variant.clone(), r));
    }
    report::write(out, plan, variants)
}

/// Trains every run of the sweep `plan` in `out` on this machine (`jobs` at once: tasks of
/// `exe`), then writes the reports; none if it was stopped (the same command resumes).
pub fn run_local(
    plan: &SweepPlan,
    out: &Path,
    jobs: usize,
    rerun: Rerun,
    exe: &Path,
) -> Result<Option<SweepReport>> {
    open_sweep(out, plan, rerun)?;
    let _held = FolderLock::acquire(out, "flapai experiment sweep")?;
    let units = units(out, plan)?;
    let Some(failed) = super::seeds::run_units(out, &units, jobs, exe)? else {
        return Ok(None);
    };
    let failed: Vec<(usize, String)> = failed
        .into_iter()
        .map(|(task, why)| (task, format!("failed: {why}")))
        .collect();
    Ok(Some(write_reports(out, plan, &failed)?))
}

/// Submits every run of the sweep that is neither finished nor queued as one Slurm job array.
pub fn submit(
    plan: &SweepPlan,
    out: &Path,
    rerun: Rerun,
    exe: &Path,
    options: &SlurmOptions,
) -> Result<Submitted> {
    slurm::check_options(options)?;
    open_sweep(out, plan, rerun)?;
    let units = units(out, plan)?;
    slurm::submit_units(out, &plan.command(), &units, exe, options)
}

/// Waits for the sweep's Slurm tasks to end, then writes the reports if every run finished.
pub fn wait(plan: &SweepPlan, out: &Path, every: Duration) -> Result<Option<SweepReport>> {
    let _held = FolderLock::acquire(out, "flapai experiment --executor slurm --wait")?;
    if !slurm::wait(out, every)? || !finished(out, plan)? {
        return Ok(None);
    }
    Ok(Some(write_reports(out, plan, &[])?))
}
