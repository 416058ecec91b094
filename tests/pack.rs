//! `flapai pack` and `flapai unpack`, as a user carries a run to another machine: a CNN run's
//! folder packed (its newest checkpoint without its replay memory's frames), unpacked to the
//! same checkpoint byte for byte, and resumed to the same end as the run that never moved; runs
//! of several envs and of features too; and every bad input refused with nothing written.

use std::fs;
use std::path::Path;
use std::process::Command;

use flapai::metrics::deterministic_rows;

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("flapai runs");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{cmd:?} failed:\n{stdout}\n{stderr}");
    stdout
}

fn run_err(cmd: &mut Command) -> String {
    let out = cmd.output().expect("flapai runs");
    assert!(!out.status.success(), "{cmd:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A small CNN run of `episodes`: a memory of 600 transitions (episodes are evicted), a
/// checkpoint every 10 episodes.
fn train_cnn(run: &Path, episodes: &str, extra: &[&str]) {
    run_ok(
        flapai()
            .args(["train", "--quiet", "--agent", "cnn", "--backend", "ndarray"])
            .args([
                "--replay-capacity",
                "600",
                "--batch-size",
                "4",
                "--train-every",
                "16",
            ])
            .args(["--learning-starts", "50", "--episodes", episodes])
            .args([
                "--eval-every",
                "10",
                "--eval-episodes",
                "2",
                "--eval-max-score",
                "2",
            ])
            .args(["--checkpoint-every", "10", "--checkpoint-minutes", "0"])
            .args(extra)
            .arg("--run-dir")
            .arg(run),
    );
}

fn newest_checkpoint(run: &Path) -> std::path::PathBuf {
    let (dir, _) = flapai::run::RunDir::open(run).unwrap();
    dir.latest_checkpoint().unwrap().expect("a checkpoint").1
}

/// Packs `run` and unpacks it again (both beside it, under `tmp`): its newest checkpoint comes
/// back byte for byte.
fn assert_round_trip(tmp: &Path, run: &Path) {
    let (packed, back) = (tmp.join("packed"), tmp.join("back"));
    run_ok(flapai().arg("pack").arg(run).arg("--out").arg(&packed));
    run_ok(flapai().arg("unpack").arg(&packed).arg("--out").arg(&back));
    let original = newest_checkpoint(run);
    let name = original.file_name().unwrap();
    assert!(fs::read(back.join("checkpoints").join(name)).unwrap() == fs::read(&original).unwrap());
}

#[test]
fn a_packed_cnn_run_unpacks_to_the_same_bytes_and_resumes_to_the_same_end() {
    let tmp = tempfile::tempdir().unwrap();
    let (run, packed, back) = (
        tmp.path().join("run"),
        tmp.path().join("packed"),
        tmp.path().join("back"),
    );
    train_cnn(&run, "30", &["--frames", "2"]);
    let original = newest_checkpoint(&run);
    let name = original.file_name().unwrap().to_owned();

    let said = run_ok(flapai().arg("pack").arg(&run).arg("--out").arg(&packed));
    assert!(said.contains("packed ("), "{said}");
    let packed_file = packed
        .join("checkpoints")
        .join(&name)
        .with_extension("packed");
    let (small, whole) = (
        fs::metadata(&packed_file).unwrap().len(),
        fs::metadata(&original).unwrap().len(),
    );
    assert!(small * 4 < whole, "packed {small} bytes, whole {whole}");
    // Only the newest checkpoint goes, packed; no lock.
    let kept: Vec<String> = fs::read_dir(packed.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        !kept
            .iter()
            .any(|n| n.starts_with("episode-") && n.ends_with(".ckpt")),
        "{kept:?}"
    );
    assert!(!packed.join(flapai::run::LOCK_FILE).exists());

    run_ok(flapai().arg("unpack").arg(&packed).arg("--out").arg(&back));
    let unpacked = back.join("checkpoints").join(&name);
    assert!(
        fs::read(&unpacked).unwrap() == fs::read(&original).unwrap(),
        "not the same bytes"
    );
    for file in ["config.json", "metrics.csv", "eval.csv"] {
        assert_eq!(
            fs::read(run.join(file)).unwrap(),
            fs::read(back.join(file)).unwrap(),
            "{file}"
        );
    }

    // Both go on to 45 episodes: the same rows.
    for dir in [&run, &back] {
        run_ok(
            flapai()
                .args(["train", "--quiet", "--episodes", "45", "--resume"])
                .arg(dir),
        );
    }
    let (a, b) = (
        deterministic_rows(&run).unwrap(),
        deterministic_rows(&back).unwrap(),
    );
    assert_eq!(a.len(), 45);
    assert_eq!(a, b, "the unpacked run went on differently");
}

#[test]
fn packing_and_unpacking_refuse_bad_input_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (run, packed, back) = (
        tmp.path().join("run"),
        tmp.path().join("packed"),
        tmp.path().join("back"),
    );
    train_cnn(&run, "12", &["--frames", "1"]);
    let err = run_err(
        flapai()
            .arg("pack")
            .arg(&run)
            .arg("--out")
            .arg(run.join("p")),
    );
    assert!(err.contains("is inside"), "{err}");
    assert!(!run.join("p").exists());
    let err = run_err(
        flapai()
            .arg("pack")
            .arg(tmp.path().join("nothing"))
            .arg("--out")
            .arg(&packed),
    );
    assert!(err.contains("no such folder"), "{err}");
    let err = run_err(flapai().arg("unpack").arg(&run).arg("--out").arg(&back));
    assert!(err.contains("no packed checkpoint"), "{err}");
    let tabular = tmp.path().join("tabular");
    run_ok(
        flapai()
            .args([
                "train",
                "--quiet",
                "--episodes",
                "20",
                "--checkpoint-every",
                "10",
            ])
            .arg("--run-dir")
            .arg(&tabular),
    );
    let err = run_err(flapai().arg("pack").arg(&tabular).arg("--out").arg(&packed));
    assert!(err.contains("nothing to pack"), "{err}");
    assert!(!packed.exists());
    assert!(!back.exists(), "a refused unpack leaves no folder");

    run_ok(flapai().arg("pack").arg(&run).arg("--out").arg(&packed));
    let err = run_err(flapai().arg("pack").arg(&run).arg("--out").arg(&packed));
    assert!(err.contains("exists: give a new folder"), "{err}");

    // A damaged pack: the container's checksum names it, and no folder is left.
    let file = fs::read_dir(packed.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "packed"))
        .unwrap();
    let mut bytes = fs::read(&file).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    fs::write(&file, &bytes).unwrap();
    let err = run_err(flapai().arg("unpack").arg(&packed).arg("--out").arg(&back));
    assert!(err.contains("checksum mismatch"), "{err}");
    assert!(!back.exists(), "a failed unpack leaves no folder");

    // A resume of a packed checkpoint says what to do with it.
    let ck = run.join("checkpoints").join("renamed.ckpt");
    fs::copy(&file, &ck).unwrap();
    let err = run_err(flapai().args(["eval"]).arg(&ck));
    assert!(err.contains("flapai unpack"), "{err}");
}

/// Several envs interleave their episodes in one memory, each env's on its own course: the
/// pack finds which env played each, and the unpack gives back the same bytes.
#[test]
fn a_run_of_several_envs_packs_and_unpacks_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_cnn(&run, "16", &["--frames", "2", "--envs", "3"]);
    assert_round_trip(tmp.path(), &run);
}

/// A memory smaller than an episode keeps only its newest steps: that episode cannot be played
/// again from its start, and the pack says why.
#[test]
fn a_memory_cut_by_its_bound_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    run_ok(
        flapai()
            .args(["train", "--quiet", "--agent", "ffnn", "--episodes", "20"])
            .args(["--replay-capacity", "5", "--learning-starts", "1"])
            .args(["--checkpoint-every", "10", "--checkpoint-minutes", "0"])
            .arg("--run-dir")
            .arg(&run),
    );
    let out = tmp.path().join("packed");
    let err = run_err(flapai().arg("pack").arg(&run).arg("--out").arg(&out));
    assert!(err.contains("cut by its bound"), "{err}");
    assert!(!out.exists());
}

/// The features memory (the FFNN) packs and unpacks too, byte for byte.
/// A small FFNN run of `episodes` in `run`, checkpointed every 20 episodes.
fn train_ffnn(run: &Path, episodes: &str) {
    run_ok(
        flapai()
            .args([
                "train",
                "--quiet",
                "--agent",
                "ffnn",
                "--episodes",
                episodes,
            ])
            .args(["--replay-capacity", "500", "--checkpoint-every", "20"])
            .args(["--checkpoint-minutes", "0"])
            .arg("--run-dir")
            .arg(run),
    );
}

#[test]
fn an_ffnn_run_packs_and_unpacks_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train_ffnn(&run, "60");
    assert_round_trip(tmp.path(), &run);
}

/// A folder that holds a run and an export of it (as an experiment's `models/seed-K` beside its
/// `seed-K`) packs: the run's checkpoint packed, the export's policy copied as it is.
#[test]
fn an_export_beside_a_run_is_copied_as_it_is() {
    let tmp = tempfile::tempdir().unwrap();
    let folder = tmp.path().join("experiment");
    let (run, model) = (folder.join("seed-0"), folder.join("models").join("seed-0"));
    train_ffnn(&run, "40");
    run_ok(flapai().arg("export").arg(&run).arg("--out").arg(&model));
    let (packed, back) = (tmp.path().join("packed"), tmp.path().join("back"));
    run_ok(flapai().arg("pack").arg(&folder).arg("--out").arg(&packed));
    run_ok(flapai().arg("unpack").arg(&packed).arg("--out").arg(&back));
    for dir in [&run, &model] {
        let original = newest_checkpoint(dir);
        let rel = original.strip_prefix(&folder).unwrap();
        assert!(
            fs::read(back.join(rel)).unwrap() == fs::read(&original).unwrap(),
            "{rel:?}"
        );
    }
    assert!(
        packed
            .join("models/seed-0/checkpoints")
            .read_dir()
            .unwrap()
            .all(|e| { e.unwrap().path().extension().is_some_and(|x| x == "ckpt") })
    );
}

/// Every run carried in the repository (`docs/results/in-progress/`, each a folder `flapai pack`
/// wrote) still unpacks, byte-checked, with this flapai: the runs left to finish stay resumable.
#[test]
fn every_committed_packed_run_still_unpacks() {
    let carried = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results/in-progress");
    let runs: Vec<_> = fs::read_dir(&carried)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    if runs.is_empty() {
        eprintln!("SKIPPED: no packed run under {}", carried.display());
        return;
    }
    for run in runs {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let said = run_ok(flapai().arg("unpack").arg(&run).arg("--out").arg(&out));
        assert!(said.contains("unpacked"), "{}: {said}", run.display());
    }
}
