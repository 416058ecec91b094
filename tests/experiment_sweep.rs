//! `flapai experiment sweep`: variants of a preset over the same seeds, each a seeds experiment
//! of the sweep's folder; its report per variant and paired with the baseline; its variants
//! from the command line (explicit and a grid) and from a file, every one checked before
//! anything starts; the same command resumes, another plan is refused; the tasks of one list.

mod common;

use common::ok;
use std::path::Path;
use std::process::{Command, Output};

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

fn sweep(out: &Path, extra: &[&str]) -> Output {
    flapai()
        .args(["experiment", "sweep", "--preset", "paper", "--seeds", "2"])
        .args(["--episodes", "200", "--jobs", "2"])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn refused(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_sweep_trains_each_variant_as_its_own_experiment_and_compares_it_with_the_baseline() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let args = ["--grid=--lr=0.5,0.2", "--variant", "g9=--gamma 0.9"];
    let text = ok(&sweep(&out, &args));
    assert!(
        text.contains("A sweep of `--preset paper` over 2 seeds"),
        "{text}"
    );
    let r = json(&out.join("report.json"));
    let names: Vec<&str> = r["variants"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["baseline", "g9", "lr-0.5", "lr-0.2"]);
    for v in r["variants"].as_array().unwrap() {
        let name = v["name"].as_str().unwrap();
        // Each variant is a seeds experiment of its own, with its report, whose figures the
        // sweep's report repeats.
        let own = json(&out.join(name).join("report.json"));
        assert_eq!(v["aggregate"], own["aggregate"], "{name}");
        assert_eq!(v["flags"], own["flags"], "{name}");
        for k in 0..2 {
            let (_, config) =
                flapai::run::RunDir::open(&out.join(name).join(format!("seed-{k}"))).unwrap();
            assert_eq!(config.seed, k);
            // Named from the experiment's folder, not by this machine's path to it.
            let checkpoint = own["results"][k as usize]["checkpoint"].as_str().unwrap();
            assert!(
                checkpoint.starts_with(&format!("seed-{k}/")),
                "{checkpoint}"
            );
            let t = config.tabular().unwrap();
            match name {
                "lr-0.5" => assert_eq!(t.lr, 0.5),
                "lr-0.2" => assert_eq!(t.lr, 0.2),
                "g9" => assert_eq!(t.gamma, 0.9),
                _ => assert_eq!(t.lr, 0.95),
            }
        }
        // The paired difference is that of the per-seed means.
        if name != "baseline" {
            let base = json(&out.join("baseline/report.json"));
            let d: f64 = (0..2)
                .map(|k| {
                    own["results"][k]["protocol"]["mean"].as_f64().unwrap()
                        - base["results"][k]["protocol"]["mean"].as_f64().unwrap()
                })
                .sum::<f64>()
                / 2.0;
            let got = v["paired"]["difference"]["value"].as_f64().unwrap();
            assert!((got - d).abs() < 1e-9, "{name}: {got} vs {d}");
            assert_eq!(v["paired"]["seeds"], 2);
        } else {
            assert!(v["paired"].is_null());
        }
    }
    assert!(out.join("iqm.png").is_file() && out.join("curves.png").is_file());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| lr-0.5 | `--lr 0.5` |"), "{md}");
    // The same command again: nothing to train, the same report.
    let again = sweep(&out, &args);
    ok(&again);
    assert!(String::from_utf8_lossy(&again.stderr).contains("lr-0.2 seed 1: finished earlier"));
    assert_eq!(json(&out.join("report.json")), r);
    // The report's command runs the same sweep.
    assert!(
        r["command"]
            .as_str()
            .unwrap()
            .contains("--variant 'lr-0.5=--lr 0.5'"),
        "{r}"
    );
    // Another plan in the folder is refused and changes nothing.
    let err = refused(&sweep(&out, &["--grid=--lr=0.5"]));
    assert!(err.contains("it holds another sweep"), "{err}");
    assert_eq!(json(&out.join("report.json")), r);
    // Its runs are the tasks of one list, variant by variant: task 3 is g9's seed 1, done.
    let task = flapai()
        .args(["experiment", "run"])
        .arg(&out)
        .args(["--task", "3"])
        .output()
        .unwrap();
    assert!(ok(&task).contains("seed 1 finished"));
    let err = refused(
        &flapai()
            .args(["experiment", "run"])
            .arg(&out)
            .args(["--task", "8"])
            .output()
            .unwrap(),
    );
    assert!(
        err.contains("no task 8: the sweep has 8 runs (tasks 0 to 7)"),
        "{err}"
    );
}

#[test]
fn the_report_compares_how_much_each_variant_learned_per_env_step() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    ok(&sweep(&out, &["--grid=--eval-every=20,40"]));
    let r = json(&out.join("report.json"));
    let variants = r["variants"].as_array().unwrap();
    // The baseline validates only at the end: nothing to read per env step.
    assert_eq!(variants[0]["name"], "baseline");
    assert!(variants[0].get("best_validation_by").is_none(), "{r}");
    for v in &variants[1..] {
        let name = v["name"].as_str().unwrap();
        let own = json(&out.join(name).join("report.json"));
        let means = v["best_validation_by"].as_array().unwrap();
        assert_eq!(means.len(), 4, "{name}");
        for (i, mean) in means.iter().enumerate() {
            // The mean of its runs' own figures by that mark, where both runs had one.
            let bests: Vec<Option<f64>> = (0..2)
                .map(|k| own["results"][k]["best_validation_by"][i]["best"].as_f64())
                .collect();
            match (bests[0], bests[1]) {
                (Some(a), Some(b)) => {
                    let got = mean.as_f64().unwrap();
                    assert!((got - (a + b) / 2.0).abs() < 1e-9, "{name} {i}: {got}");
                }
                _ => assert!(mean.is_null(), "{name} {i}: {mean}"),
            }
        }
        assert!(
            means[3].is_number(),
            "{name}: every run validated by its end"
        );
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("Learning per env step") && md.contains("| eval-every-20 |"),
        "{md}"
    );
}

#[test]
fn variants_from_a_file_are_those_of_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("variants.json");
    std::fs::write(
        &file,
        r#"{"variants": [{"name": "lr-0.5", "flags": "--lr 0.5"}, {"name": "g9", "flags": ["--gamma", "0.9"]}]}"#,
    )
    .unwrap();
    let from_file = tmp.path().join("file");
    ok(&sweep(&from_file, &["--variants", file.to_str().unwrap()]));
    let plan = json(&from_file.join("sweep.json"));
    let variants = &plan["plan"]["variants"];
    assert_eq!(variants[1]["name"], "lr-0.5");
    assert_eq!(variants[2]["flags"], serde_json::json!(["--gamma", "0.9"]));
}

#[test]
fn bad_variants_are_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let bad_file = tmp.path().join("bad.json");
    std::fs::write(&bad_file, r#"{"variants": [{"nom": "x"}]}"#).unwrap();
    for (args, says) in [
        (vec![], "a sweep needs a variant besides the baseline"),
        (vec!["--variant", "--lr 0.5"], "expected NAME=FLAGS"),
        (vec!["--variant", "a/b=--lr 0.5"], "it names a folder"),
        (
            vec!["--variant", "baseline=--lr 0.5"],
            "the baseline is the preset as it is",
        ),
        (
            vec!["--variant", "x=--lr 0.5", "--variant", "y=--lr 0.5"],
            "have the same flags",
        ),
        (
            vec!["--variant", "x=--lr 0.5", "--variant", "x=--lr 0.2"],
            "is given twice",
        ),
        (
            vec!["--variant", "net=--net-lr 0.001"],
            "variant net: --net-lr does not apply",
        ),
        (
            vec!["--variant", "s=--seed 3"],
            "--seed is the experiment's to set",
        ),
        (vec!["--grid", "lr=0.5"], "expected --FLAG=V1,V2"),
        (vec!["--grid=--lr=0.5,"], "expected --FLAG=V1,V2"),
        (
            vec!["--variants", bad_file.to_str().unwrap()],
            "unknown field",
        ),
        (
            vec!["--variants", "/no/such/file.json"],
            "/no/such/file.json",
        ),
        (
            vec![
                "--grid=--lr=0.5",
                "--executor",
                "slurm",
                "--cpus-per-task",
                "0",
            ],
            "must be positive",
        ),
    ] {
        let err = refused(&sweep(&out, &args));
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?}: nothing written");
    }
}

#[test]
fn a_plan_for_other_engines_runs_task_by_task_and_reports_on_demand() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("sweep");
    let text = ok(&sweep(&out, &["--grid=--lr=0.5", "--executor", "none"]));
    assert!(text.contains("wrote the plan of 4 runs"), "{text}");
    let run = |task: &str| {
        let o = flapai()
            .args(["experiment", "run"])
            .arg(&out)
            .args(["--task", task])
            .output()
            .unwrap();
        ok(&o)
    };
    assert!(run("0").contains("task 0: seed 0 finished"));
    assert!(run("3").contains("task 3: seed 1 finished"));
    let status = flapai()
        .args(["experiment", "status", "--json"])
        .arg(&out)
        .output()
        .unwrap();
    let status: serde_json::Value = serde_json::from_str(&ok(&status)).unwrap();
    let states: Vec<&str> = (0..4)
        .map(|k| status[k]["state"].as_str().unwrap())
        .collect();
    assert_eq!(
        states,
        ["finished", "not_started", "not_started", "finished"]
    );
    // The report now: the finished runs, the others listed with where they stand.
    let report = flapai()
        .args(["experiment", "report"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(ok(&report).contains("| baseline | (the preset) |"));
    let base = json(&out.join("baseline/report.json"));
    assert_eq!(base["results"][0]["status"], "finished");
    assert_eq!(base["results"][1]["status"], "not finished: not started");
    assert_eq!(base["aggregate"]["runs"], 1);
    // The last task writes the sweep's report itself.
    run("1");
    assert!(run("2").contains("its experiment's last run: wrote"));
    let r = json(&out.join("report.json"));
    assert_eq!(r["variants"][1]["paired"]["seeds"], 2);
}
