//! `flapai experiment seeds`: a preset on several seeds, each its own process and run folder;
//! the report (per seed and across seeds); an interrupted experiment resumes with the same
//! command; another plan in the same folder is refused.

mod common;

use common::ok;

use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

/// The paper preset on seeds 0, 1, 2, two at a time, into `out`.
fn command(out: &Path, extra: &[&str]) -> Command {
    let mut c = flapai();
    c.args(["experiment", "seeds", "--preset", "paper"])
        .args(["--seeds", "3", "--jobs", "2"])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn seeds(out: &Path, extra: &[&str]) -> Output {
    command(out, extra).output().unwrap()
}

fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

#[test]
fn every_seed_is_trained_evaluated_and_reported_and_a_rerun_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let text = ok(&seeds(&out, &["--episodes", "300"]));
    assert!(
        text.contains("over 3 seeds") && text.contains("IQM"),
        "{text}"
    );
    let r = report(&out);
    let results = r["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    for (k, x) in results.iter().enumerate() {
        assert_eq!(x["seed"], k as u64);
        assert_eq!(x["status"], "finished");
        assert_eq!(
            x["episode"], 300,
            "no periodic evaluation: the newest checkpoint"
        );
        // Its env steps: those of the run's 300 episodes (the column `train/steps`).
        let metrics =
            std::fs::read_to_string(out.join(format!("seed-{k}")).join("metrics.csv")).unwrap();
        let steps: u64 = metrics
            .lines()
            .skip(1)
            .map(|line| line.split(',').nth(1).unwrap().parse::<u64>().unwrap())
            .sum();
        assert!(steps > 300, "{steps}");
        assert_eq!(x["env_steps_to_chosen"], steps);
        // The protocol evaluation is the same as `flapai eval` of the run.
        let eval = flapai()
            .args(["eval", "--json"])
            .arg(out.join(format!("seed-{k}")))
            .output()
            .unwrap();
        let eval: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
        assert_eq!(x["protocol"]["mean"], eval["mean"]);
        // So is that of its exported model (the policy alone).
        let model = out.join("models").join(format!("seed-{k}"));
        let exported = flapai()
            .args(["eval", "--json"])
            .arg(&model)
            .output()
            .unwrap();
        let exported: serde_json::Value = serde_json::from_slice(&exported.stdout).unwrap();
        assert_eq!(exported["mean"], eval["mean"], "{}", model.display());
    }
    // Three seeds, three different runs.
    let means: Vec<f64> = results
        .iter()
        .map(|x| x["protocol"]["mean"].as_f64().unwrap())
        .collect();
    assert!(means[0] != means[1] || means[1] != means[2], "{means:?}");
    let a = &r["aggregate"];
    assert_eq!(a["runs"], 3);
    let iqm = &a["iqm"];
    assert!(
        iqm["low"].as_f64() <= iqm["value"].as_f64()
            && iqm["value"].as_f64() <= iqm["high"].as_f64()
    );
    assert!(out.join("curves.png").is_file() && out.join("report.md").is_file());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("flapai experiment seeds --preset "), "{md}");
    // Where each run's time went: a row a seed, the run's last evaluation and the chosen
    // model's protocol evaluation timed.
    assert!(md.contains("Where the time went"), "{md}");
    assert!(md.contains("| other | chosen model | in all |"), "{md}");
    // The seeds table's minutes are training's, and say so: the time table has the whole.
    assert!(
        md.contains("| env steps to it | training minutes to it | training minutes |")
            && md.contains("Training minutes count to the chosen model's episode"),
        "{md}"
    );
    for x in results {
        assert!(
            x["time"]["seconds"]["protocol"].as_f64().unwrap() > 0.0,
            "{x}"
        );
        assert!(x["protocol_seconds"].as_f64().unwrap() > 0.0, "{x}");
    }
    assert_eq!(r["command"].as_str().unwrap().lines().count(), 1);
    // The same command again: nothing to train, the same report.
    let again = seeds(&out, &["--episodes", "300"]);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("seed 2: finished earlier"));
    assert_eq!(report(&out), r);
    // Moved elsewhere, it still has nothing to play again: the same figures.
    let moved = tmp.path().join("moved");
    std::fs::rename(&out, &moved).unwrap();
    let there = seeds(&moved, &["--episodes", "300"]);
    ok(&there);
    let err = String::from_utf8_lossy(&there.stderr);
    assert!(!err.contains("evaluating its chosen model"), "{err}");
    let (a, b) = (&report(&moved)["results"], &r["results"]);
    for k in 0..3 {
        assert_eq!(a[k]["protocol"], b[k]["protocol"]);
    }
    std::fs::rename(&moved, &out).unwrap();
    ok(&seeds(&out, &["--episodes", "300"]));
    assert_eq!(report(&out), r);
    // Another plan in the same folder is refused, and changes nothing.
    let other = seeds(&out, &["--episodes", "400"]);
    assert!(!other.status.success());
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(err.contains("it holds another experiment"), "{err}");
    assert_eq!(report(&out), r);
    // An experiment started when the preset was another recipe: its runs (which train on their
    // own saved configs) still report, but a run not yet started would train today's recipe,
    // and is refused.
    let manifest = out.join("experiment.json");
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    assert!(m["preset_config"].is_object(), "{m}");
    m["preset_config"]["seed"] = serde_json::json!(99);
    std::fs::write(&manifest, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    ok(&seeds(&out, &["--episodes", "300"]));
    assert_eq!(report(&out), r);
    std::fs::remove_dir_all(out.join("seed-2")).unwrap();
    let changed = seeds(&out, &["--episodes", "300"]);
    assert!(!changed.status.success());
    let err = String::from_utf8_lossy(&changed.stderr);
    assert!(
        err.contains("--preset paper has changed since this experiment started"),
        "{err}"
    );
    assert!(!out.join("seed-2").exists(), "nothing started");
}

/// Every run of an experiment trains with the binary that started it, though a rebuild replaces
/// its file meanwhile: here the file is gone before the first run starts.
#[cfg(target_os = "linux")]
#[test]
fn every_run_trains_with_the_binary_that_started_the_experiment() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = tmp.path().join("flapai");
    std::fs::copy(assert_cmd::cargo::cargo_bin("flapai"), &exe).unwrap();
    let out = tmp.path().join("exp");
    let child = Command::new(&exe)
        .args(["experiment", "seeds", "--preset", "paper", "--seeds", "2"])
        .args(["--jobs", "1", "--episodes", "50"])
        .arg("--out")
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::fs::remove_file(&exe).unwrap();
    let text = ok(&child.wait_with_output().unwrap());
    assert!(text.contains("over 2 seeds"), "{text}");
    assert_eq!(report(&out)["results"][1]["status"], "finished");
}

/// The metrics of every run of an experiment, less the wall-clock columns.
fn training_rows(out: &Path, seeds: u64) -> Vec<Vec<String>> {
    (0..seeds)
        .map(|k| {
            let path = out.join(format!("seed-{k}")).join("metrics.csv");
            common::rows_less_wall_clock(&std::fs::read_to_string(path).unwrap())
        })
        .collect()
}

#[test]
fn extend_continues_every_run_to_the_longer_length_of_a_fresh_experiment() {
    let tmp = tempfile::tempdir().unwrap();
    let short = tmp.path().join("short");
    ok(&seeds(&short, &["--episodes", "200"]));
    // A longer --episodes alone is another plan; the error says how to extend.
    let refused = seeds(&short, &["--episodes", "300"]);
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("add --extend"), "{err}");
    // --extend never shortens.
    let shorter = seeds(&short, &["--extend", "--episodes", "100"]);
    assert!(!shorter.status.success());
    let err = String::from_utf8_lossy(&shorter.stderr);
    assert!(err.contains("--extend only lengthens"), "{err}");
    let text = ok(&seeds(&short, &["--extend", "--episodes", "300"]));
    assert!(text.contains("--episodes 300"), "{text}");
    // The extended runs are the runs of an experiment asked for 300 episodes from the start.
    let fresh = tmp.path().join("fresh");
    ok(&seeds(&fresh, &["--episodes", "300"]));
    let extended = training_rows(&short, 3);
    assert_eq!(extended[0].len(), 301, "a header and 300 episodes");
    assert_eq!(extended, training_rows(&fresh, 3));
    let (a, b) = (report(&short), report(&fresh));
    for (x, y) in a["results"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["results"].as_array().unwrap())
    {
        assert_eq!(x["episode"], y["episode"]);
        assert_eq!(x["protocol"], y["protocol"]);
    }
    // Each run's config (and its exported model's) records the length it was trained to.
    for dir in ["seed-0", "models/seed-0"] {
        let config: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(short.join(dir).join("config.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(config["config"]["schedule"]["episodes"], 300, "{dir}");
    }
    // The manifest records the new length: the same command again has nothing to train.
    let again = seeds(&short, &["--episodes", "300"]);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("seed 2: finished earlier"));
}

/// A plan of env steps: each run ends at the first episode end past them, however long its
/// bird lives; an experiment of episodes extends to one of env steps as if asked for it.
#[test]
fn a_plan_of_total_steps_ends_each_run_there_and_extends_like_a_fresh_one() {
    let tmp = tempfile::tempdir().unwrap();
    let (short, fresh) = (tmp.path().join("short"), tmp.path().join("fresh"));
    // The new length alone: the old plan's --episodes 200 no longer ends the runs.
    let length = ["--total-steps", "30000"];
    ok(&seeds(&short, &["--episodes", "200"]));
    let text = ok(&seeds(&short, &[&["--extend"][..], &length].concat()));
    assert!(text.contains("--total-steps 30000"), "{text}");
    ok(&seeds(&fresh, &length));
    let extended = training_rows(&short, 3);
    assert_eq!(extended, training_rows(&fresh, 3));
    for rows in &extended {
        let steps: Vec<u64> = rows[1..]
            .iter()
            .map(|r| r.split(',').nth(1).unwrap().parse().unwrap())
            .collect();
        let total: u64 = steps.iter().sum();
        assert!(
            total >= 30_000 && total - steps.last().unwrap() < 30_000,
            "{total}"
        );
    }
    // A run already past a length cannot be extended to it.
    let past = seeds(&short, &["--extend", "--total-steps", "1000"]);
    assert!(!past.status.success());
    let err = String::from_utf8_lossy(&past.stderr);
    assert!(err.contains("--extend only lengthens"), "{err}");
    let err = String::from_utf8_lossy(&seeds(&short, &["--extend"]).stderr).into_owned();
    assert!(err.contains("--extend needs the new length"), "{err}");
    // Nor to a length without env steps: a resumed run would keep its own and end there.
    let longer = seeds(&short, &["--extend", "--episodes", "8000"]);
    assert!(!longer.status.success());
    let err = String::from_utf8_lossy(&longer.stderr);
    assert!(err.contains("ends at --total-steps 30000"), "{err}");
    assert!(
        report(&short)["command"]
            .as_str()
            .unwrap()
            .contains("--total-steps 30000")
    );
}

#[test]
fn the_report_reads_each_runs_best_validation_by_shares_of_its_env_steps() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    ok(&seeds(
        &out,
        &["--total-steps", "20000", "--", "--eval-every", "40"],
    ));
    let r = report(&out);
    for (k, x) in r["results"].as_array().unwrap().iter().enumerate() {
        let dir = out.join(format!("seed-{k}"));
        // The env steps done at each episode's end (`metrics.csv`), and each validation's mean
        // at the env steps of its episode (`eval.csv`, the validation courses' rows).
        let metrics = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let (mut done, mut at) = (0u64, std::collections::HashMap::new());
        for line in metrics.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            done += f[1].parse::<u64>().unwrap();
            at.insert(f[0].parse::<u64>().unwrap(), done);
        }
        let eval = std::fs::read_to_string(dir.join("eval.csv")).unwrap();
        let validations: Vec<(u64, f64)> = eval
            .lines()
            .skip(1)
            .map(|line| line.split(',').collect::<Vec<_>>())
            .filter(|f| f[8] == "2000000000")
            .map(|f| (at[&f[0].parse::<u64>().unwrap()], f[2].parse().unwrap()))
            .collect();
        assert!(validations.len() >= 4, "{validations:?}");
        let marks = x["best_validation_by"].as_array().unwrap();
        let at_marks = [1000, 4000, 8000, done];
        assert_eq!(marks.len(), at_marks.len(), "{x}");
        for (m, steps) in marks.iter().zip(at_marks) {
            assert_eq!(m["env_steps"], steps, "{m}");
            let best = validations
                .iter()
                .filter(|v| v.0 <= steps)
                .map(|v| v.1)
                .reduce(f64::max);
            assert_eq!(m["best"].as_f64(), best, "seed {k} by {steps}");
        }
        // Before the first validation there is none to read.
        assert!(marks[0]["best"].is_null(), "{x}");
        assert!(marks[3]["best"].is_number(), "{x}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("Learning per env step")
            && md.contains("| seed | 5% (1000 env steps) | 20% (4000 env steps) |"),
        "{md}"
    );
    // A run without periodic validations has no such table.
    let plain = tmp.path().join("plain");
    ok(&seeds(&plain, &["--episodes", "50"]));
    let md = std::fs::read_to_string(plain.join("report.md")).unwrap();
    assert!(!md.contains("Learning per env step"), "{md}");
    assert!(
        report(&plain)["results"][0]
            .get("best_validation_by")
            .is_none()
    );
}

/// The experiment started in the background, once each of `seeds` has recorded 100 episodes
/// (or a minute has passed).
fn spawn_until_rows(out: &Path, args: &[&str], seeds: &[u64]) -> std::process::Child {
    let child = command(out, args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    let has_rows = |k: &u64| {
        std::fs::read_to_string(out.join(format!("seed-{k}/metrics.csv")))
            .is_ok_and(|t| t.lines().count() > 100)
    };
    while !seeds.iter().all(has_rows) && started.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

#[cfg(unix)]
#[test]
fn an_interrupted_experiment_resumes_with_the_same_command() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let args = ["--episodes", "20000"];
    // Once both runs have recorded episodes, stop the experiment as a scheduler would.
    let child = spawn_until_rows(&out, &args, &[0, 1]);
    assert!(
        Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let stopped = child.wait_with_output().unwrap();
    let text = ok(&stopped);
    assert!(text.contains("stopped"), "{text}");
    assert!(!out.join("report.json").exists());
    // Each run saved its checkpoint on the way out; none finished.
    let mut saved = Vec::new();
    for k in 0..2 {
        let dir = out.join(format!("seed-{k}"));
        let run = flapai::run::RunDir::open(&dir).unwrap().0;
        let (episode, _) = run.latest_checkpoint().unwrap().expect("a checkpoint");
        assert!(episode < 20_000, "seed {k} stopped early: {episode}");
        saved.push(episode);
    }
    // The same command finishes the experiment, and says where each run resumed.
    let done = seeds(&out, &args);
    ok(&done);
    let said = String::from_utf8_lossy(&done.stderr);
    for (k, episode) in saved.iter().enumerate() {
        let line = format!("seed {k}: resumed from its checkpoint of episode {episode}");
        assert!(said.contains(&line), "{said}");
    }
    assert!(said.contains("seed 2: started"), "{said}");
    let r = report(&out);
    let results = r["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    assert!(results.iter().all(|x| x["status"] == "finished"), "{r}");
    let log = std::fs::read_to_string(out.join("logs/seed-0.log")).unwrap();
    assert!(log.contains("stopped at episode"), "{log}");
}

/// The pid of the process whose command line holds `needle` (Linux's /proc).
fn pid_of(needle: &str) -> Option<u32> {
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
        let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        text.contains(needle).then_some(pid)
    })
}

/// One run's process stopped on its own (a signal to it alone) checkpoints and exits 0 before
/// its end: the experiment stops as on Ctrl-C instead of reporting that run as finished.
#[test]
fn a_run_stopped_on_its_own_is_not_reported_as_finished() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let args = ["--episodes", "20000"];
    let child = spawn_until_rows(&out, &args, &[0]);
    let metrics = out.join("seed-0/metrics.csv");
    // Seed 0's task: `flapai experiment run OUT --task 0`.
    let task = format!("experiment run {} --task 0 ", out.display());
    let pid = pid_of(&task).expect("seed 0's training process");
    let kill = Command::new("kill")
        .args(["-INT", &pid.to_string()])
        .status();
    assert!(kill.unwrap().success());
    let stopped = child.wait_with_output().unwrap();
    let text = ok(&stopped);
    let err = String::from_utf8_lossy(&stopped.stderr);
    assert!(err.contains("seed 0: stopped at episode"), "{err}");
    assert!(!err.contains("seed 0: finished"), "{err}");
    assert!(text.contains("stopped"), "{text}");
    assert!(!out.join("report.json").exists());
    // The same command finishes it, seed 0 resumed.
    let done = seeds(&out, &args);
    ok(&done);
    let r = report(&out);
    let results = r["results"].as_array().unwrap();
    assert!(results.iter().all(|x| x["status"] == "finished"), "{r}");
    let rows = std::fs::read_to_string(&metrics).unwrap().lines().count();
    assert_eq!(rows, 20_001, "seed 0 ran to its end");
}

/// A variant of a preset (flags after `--`) reaches every run, and is checked before any starts.
#[test]
fn a_variant_passes_its_flags_to_every_run() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    ok(&seeds(&out, &["--episodes", "50", "--", "--lr", "0.5"]));
    for k in 0..3 {
        let (_, config) = flapai::run::RunDir::open(&out.join(format!("seed-{k}"))).unwrap();
        assert_eq!(config.tabular().unwrap().lr, 0.5);
        assert_eq!(config.seed, k);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("--preset paper --lr 0.5"), "{md}");
    for (flags, msg) in [
        (["--", "--seed", "3"], "--seed is the experiment's to set"),
        (
            ["--", "--total-steps", "50"],
            "--total-steps is the experiment's to set",
        ),
        (["--", "--batch-size", "8"], "--batch-size does not apply"),
    ] {
        let other = tmp.path().join("other");
        let mut args = vec!["--episodes", "50"];
        args.extend(flags);
        let failed = seeds(&other, &args);
        assert!(!failed.status.success());
        let err = String::from_utf8_lossy(&failed.stderr);
        assert!(err.contains(msg), "{err}");
        assert!(!other.exists(), "nothing made");
    }
}

/// The paper preset on `seeds` seeds from `first`, for `episodes`, into `out`.
fn experiment(out: &Path, first: u64, seeds: u64, episodes: u64) {
    let mut c = flapai();
    c.args(["experiment", "seeds", "--preset", "paper", "--jobs", "2"])
        .args(["--first-seed", &first.to_string()])
        .args(["--seeds", &seeds.to_string()])
        .args(["--episodes", &episodes.to_string()])
        .arg("--out")
        .arg(out);
    ok(&c.output().unwrap());
}

fn pool(dirs: &[&Path]) -> Output {
    let mut c = flapai();
    c.args(["experiment", "pool", "--json"]).args(dirs);
    c.output().unwrap()
}

#[test]
fn pool_reports_seeds_of_several_experiments_as_one_experiment_would() {
    let tmp = tempfile::tempdir().unwrap();
    let [a, b, whole, other] = ["a", "b", "whole", "other"].map(|n| tmp.path().join(n));
    experiment(&a, 0, 2, 300);
    experiment(&b, 2, 1, 300);
    experiment(&whole, 0, 3, 300);
    // One run's report gives its figures alone (no interval of one point), two runs' intervals.
    for (dir, title, across, interval) in [
        (
            &b,
            "over 1 seed\n",
            "Across the one finished run (no interval",
            false,
        ),
        (
            &a,
            "over 2 seeds\n",
            "Across the 2 finished runs (95% bootstrap",
            true,
        ),
    ] {
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(md.contains(title) && md.contains(across), "{md}");
        let iqm = md.lines().find(|l| l.starts_with("- IQM ")).unwrap();
        assert_eq!(iqm.contains('['), interval, "{md}");
    }
    // Seeds 0-1 and 2 pooled: the figures of the one experiment of seeds 0-2.
    let pooled: serde_json::Value = serde_json::from_str(&ok(&pool(&[&b, &a]))).unwrap();
    let one = report(&whole);
    assert_eq!(pooled["aggregate"], one["aggregate"]);
    let seeds = |r: &serde_json::Value| -> Vec<(serde_json::Value, serde_json::Value)> {
        r["results"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| (x["seed"].clone(), x["protocol"].clone()))
            .collect()
    };
    assert_eq!(seeds(&pooled), seeds(&one));
    // A seed in two experiments, or another recipe, is refused.
    let twice = pool(&[&a, &whole]);
    assert!(!twice.status.success());
    let err = String::from_utf8_lossy(&twice.stderr);
    assert!(
        err.contains("seed 0 is in an earlier experiment too"),
        "{err}"
    );
    experiment(&other, 3, 1, 200);
    let mixed = pool(&[&a, &other]);
    assert!(!mixed.status.success());
    let err = String::from_utf8_lossy(&mixed.stderr);
    assert!(err.contains("seed 3's config is another recipe"), "{err}");
}

/// `flapai experiment export`: a finished experiment's report, models and each seed's small
/// files, in a new folder that pools as the experiment does; bad input refused, nothing written.
#[test]
fn an_exported_experiment_holds_its_small_files_and_pools_as_the_experiment() {
    let tmp = tempfile::tempdir().unwrap();
    let [a, b, ea, eb] = ["a", "b", "ea", "eb"].map(|n| tmp.path().join(n));
    experiment(&a, 0, 2, 300);
    experiment(&b, 2, 1, 300);
    let export = |from: &Path, to: &Path| {
        let mut c = flapai();
        c.args(["experiment", "export"])
            .arg(from)
            .arg("--to")
            .arg(to);
        c.output().unwrap()
    };
    ok(&export(&a, &ea));
    ok(&export(&b, &eb));
    for name in ["report.json", "report.md", "curves.png"]
        .into_iter()
        .map(String::from)
        .chain((0..2).flat_map(|k| {
            ["config-seed-{k}.json", "eval-seed-{k}.csv"].map(|f| f.replace("{k}", &k.to_string()))
        }))
    {
        assert!(ea.join(&name).is_file(), "{name}");
    }
    assert!(ea.join("models/seed-1/config.json").is_file());
    let kept: Vec<_> = walk(&ea);
    assert!(
        kept.iter().all(|p| !p.ends_with("metrics.csv")),
        "no metrics: {kept:?}"
    );
    let from_runs: serde_json::Value = serde_json::from_str(&ok(&pool(&[&b, &a]))).unwrap();
    let from_exports: serde_json::Value = serde_json::from_str(&ok(&pool(&[&eb, &ea]))).unwrap();
    assert_eq!(from_exports["results"], from_runs["results"]);
    assert_eq!(from_exports["aggregate"], from_runs["aggregate"]);

    let refused = |from: &Path, to: &Path, why: &str| {
        let o = export(from, to);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(why), "{err}");
    };
    refused(&a, &ea, "exists: give a new folder");
    refused(&a, &a.join("inside"), "is inside");
    refused(tmp.path(), &tmp.path().join("x"), "no experiment here");
    assert!(!a.join("inside").exists() && !tmp.path().join("x").exists());
    std::fs::remove_file(b.join("report.json")).unwrap();
    refused(&b, &tmp.path().join("y"), "no report.json yet");
    assert!(!tmp.path().join("y").exists());
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut all = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            all.extend(walk(&p));
        } else {
            all.push(p);
        }
    }
    all
}

/// The last run of an experiment left alone on its share of the cores is stopped at a
/// checkpoint and resumed on all of them, and finishes as a run of one process does.
#[cfg(unix)]
#[test]
fn a_run_left_alone_goes_on_with_the_cores_the_others_freed() {
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    if cores < 2 {
        eprintln!(
            "SKIPPED a_run_left_alone_goes_on_with_the_cores_the_others_freed: one core, no \
             threads to give"
        );
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let steps = 150_000u64;
    let command = |jobs: &str| {
        let mut c = flapai();
        c.args(["experiment", "seeds", "--preset", "ffnn", "--seeds", "2"])
            .args(["--jobs", jobs, "--total-steps", &steps.to_string()])
            .arg("--out")
            .arg(&out);
        c
    };
    // Seed 0 alone (one job) to a third of its length, then stopped: seed 1 has not started.
    let child = command("1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    let metrics = out.join("seed-0/metrics.csv");
    let played = || {
        let text = std::fs::read_to_string(&metrics).unwrap_or_default();
        let steps: u64 = text
            .lines()
            .skip(1)
            .filter_map(|line| line.split(',').nth(1)?.parse::<u64>().ok())
            .sum();
        steps
    };
    while played() < steps / 3 && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    assert!(kill.unwrap().success());
    ok(&child.wait_with_output().unwrap());
    assert!(
        !out.join("seed-1").join("metrics.csv").exists(),
        "seed 1 not started"
    );
    // Two jobs: seed 0 resumes and seed 1 starts, a core each. Seed 0 finishes with about a third
    // of seed 1 played: seed 1, still training, goes on with both cores.
    let done = command("2").output().unwrap();
    ok(&done);
    let said = String::from_utf8_lossy(&done.stderr);
    for line in [
        "seed 0: resumed from its checkpoint of episode",
        "seed 1: started (1 thread)",
        "seed 0: finished",
        &format!("seed 1: stopped at a checkpoint, to go on with {cores} threads"),
        "seed 1: resumed from its checkpoint of episode",
        "seed 1: finished",
    ] {
        assert!(said.contains(line), "{line:?} in {said}");
    }
    let r = report(&out);
    let results = r["results"].as_array().unwrap();
    assert!(results.iter().all(|x| x["status"] == "finished"), "{r}");
    // Seed 1 played what one uninterrupted `flapai train` of its seed plays (a run's bits do
    // not depend on its threads or its stops).
    let alone = tmp.path().join("alone");
    let trained = flapai()
        .args(["train", "--preset", "ffnn", "--seed", "1", "--quiet"])
        .args(["--total-steps", &steps.to_string()])
        .arg("--run-dir")
        .arg(&alone)
        .output()
        .unwrap();
    ok(&trained);
    let columns = |dir: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
        let head: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        // Everything but the times.
        let keep: Vec<usize> = (0..head.len())
            .filter(|&i| !head[i].starts_with("time/"))
            .collect();
        text.lines()
            .map(|line| {
                let cells: Vec<&str> = line.split(',').collect();
                keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    assert_eq!(columns(&out.join("seed-1")), columns(&alone));
}
