//! The training commands run as a user runs them: train, eval --json, watch, plot, experiment.

mod common;

use assert_cmd::Command;

fn flapai() -> Command {
    Command::cargo_bin("flapai").expect("the flapai binary is built")
}

fn stdout_of(args: &[&str]) -> String {
    let out = flapai().args(args).assert().success().get_output().clone();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr_of(args: &[&str]) -> String {
    let out = flapai().args(args).assert().failure().get_output().clone();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// `flapai eval` of a run that decides every K frames plays K frames a decision and says so,
/// in its table and its JSON.
#[test]
fn eval_says_the_runs_frame_skip() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    flapai()
        .args([
            "train",
            "--run-dir",
            run_s,
            "--episodes",
            "20",
            "--frame-skip",
            "3",
        ])
        .args(["--eval-episodes", "2", "--quiet"])
        .assert()
        .success();
    let text = stdout_of(&["eval", run_s, "--episodes", "3"]);
    assert!(
        text.contains("frame-skip=3") && text.contains("a decision every 3 frames"),
        "{text}"
    );
    let json = stdout_of(&["eval", run_s, "--episodes", "3", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["frame_skip"], 3);
}

#[test]
fn train_then_eval_watch_and_plot() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    let out = flapai()
        .args([
            "train",
            "--run-dir",
            run_s,
            "--episodes",
            "300",
            "--seed",
            "3",
            "--eval-episodes",
            "5",
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let text = String::from_utf8_lossy(&out);
    assert!(
        text.contains("trained 300 episodes") && text.contains("evaluation: 5 episodes"),
        "{text}"
    );
    for f in [
        "config.json",
        "metrics.csv",
        "eval.csv",
        "checkpoints/episode-00000300.ckpt",
    ] {
        assert!(run.join(f).exists(), "{f}");
    }

    let out = flapai()
        .args([
            "eval",
            run_s,
            "--json",
            "--episodes",
            "7",
            "--max-score",
            "20",
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    for key in [
        "episodes",
        "mean",
        "std",
        "median",
        "max",
        "capped",
        "max_score",
        "physics",
        "frame_skip",
    ] {
        assert!(!v[key].is_null(), "missing {key}");
    }
    assert_eq!(
        (v["episodes"].as_u64(), v["max_score"].as_u64()),
        (Some(7), Some(20))
    );
    assert_eq!(v["physics"], "ple");
    assert_eq!(v["frame_skip"], 1);
    // One checkpoint file instead of the run folder.
    let ckpt = run.join("checkpoints/episode-00000300.ckpt");
    flapai()
        .arg("eval")
        .arg(&ckpt)
        .args(["--episodes", "2"])
        .assert()
        .success();

    // Resume to a larger total.
    flapai()
        .args(["train", "--resume", run_s, "--episodes", "400", "--quiet"])
        .assert()
        .success();
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 401, "header + 400 rows");
    assert!(
        stderr_of(&["train", "--resume", run_s, "--lr", "0.5"])
            .contains("only --episodes and --total-steps may be given")
    );

    let gif = tmp.path().join("w.gif");
    flapai()
        .args([
            "watch",
            run_s,
            "--max-score",
            "2",
            "--gif",
            gif.to_str().unwrap(),
        ])
        .assert()
        .success();
    assert_eq!(&std::fs::read(&gif).unwrap()[..6], b"GIF89a");

    flapai().args(["plot", run_s]).assert().success();
    assert_eq!(
        &std::fs::read(run.join("training.png")).unwrap()[1..4],
        b"PNG"
    );
}

#[test]
fn bad_arguments_fail_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("r");
    let run_s = run.to_str().unwrap();
    let cases: [(&[&str], &str); 15] = [
        (&["train", "--agent", "dqn"], "invalid value 'dqn'"),
        (
            &["train", "--finalists", "3"],
            "--finalists 3 needs periodic evaluations to choose among: give --eval-every N",
        ),
        (
            &["train", "--finalist-max-score", "500"],
            "--finalist-max-score 500 needs --finalists K",
        ),
        (
            &[
                "train",
                "--eval-every",
                "5",
                "--finalists",
                "2",
                "--finalist-max-score",
                "0",
            ],
            "--finalist-max-score must be positive, not 0",
        ),
        (
            &["train", "--finalist-episodes", "100"],
            "--finalist-episodes 100 needs --finalists K",
        ),
        (
            &[
                "train",
                "--eval-every",
                "5",
                "--finalists",
                "2",
                "--finalist-episodes",
                "0",
            ],
            "--finalist-episodes must be positive, not 0",
        ),
        (
            &["train", "--finalist-cut", "2"],
            "--finalist-cut 2 needs --finalists K",
        ),
        (
            &[
                "train",
                "--eval-every",
                "5",
                "--finalists",
                "3",
                "--finalist-episodes",
                "200",
                "--finalist-cut",
                "3",
            ],
            "--finalist-cut 3 must be from 1 to --finalists 3 less one",
        ),
        (
            &[
                "train",
                "--eval-every",
                "5",
                "--eval-episodes",
                "20",
                "--finalists",
                "3",
                "--finalist-cut",
                "1",
            ],
            "--finalist-cut 1 needs --finalist-episodes above --eval-episodes 20",
        ),
        (&["train", "--lr", "0"], "--lr must be in (0, 1]"),
        (
            &["train", "--epsilon", "1.5"],
            "--epsilon must be in [0, 1]",
        ),
        (&["train", "--discretization", "0"], "not 0"),
        (&["train", "--episodes", "0"], "--episodes must be positive"),
        (&["train", "--physics", "atari"], "invalid value 'atari'"),
        (&["eval", "/nonexistent/run"], "no such run folder"),
    ];
    for (args, msg) in cases {
        let mut full: Vec<&str> = args.to_vec();
        if args[0] == "train" {
            full.extend(["--run-dir", run_s]);
        }
        let err = stderr_of(&full);
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(!run.exists(), "{args:?} created the run folder");
    }
    assert!(
        stderr_of(&["train", "--resume", tmp.path().to_str().unwrap()])
            .contains("not a flapai run folder")
    );
}

#[test]
fn experiment_paper_writes_the_table() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let stdout = flapai()
        .args([
            "experiment",
            "paper",
            "--episodes",
            "40",
            "--eval-episodes",
            "3",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let text = String::from_utf8_lossy(&stdout);
    assert!(
        text.contains("| Q-learning, r = 10, backward, eps = 0 |"),
        "{text}"
    );
    assert!(text.contains("Differences from the paper's protocol"));
    let csv = std::fs::read_to_string(out.join("paper-table.csv")).unwrap();
    assert_eq!(csv.lines().count(), 14, "header + 13 rows");
    assert!(out.join("paper-table.md").exists() && out.join("curves.png").exists());
    assert!(out.join("baseline/training.png").exists());
}

#[test]
fn the_shipped_ffnn_plays_right_after_cloning() {
    let run = plays_right_after_cloning("ffnn", 5, 50, 40.0);
    // export refuses an existing folder and leaves it alone
    let err = flapai()
        .args(["export", &run, "--out", &run])
        .assert()
        .failure()
        .get_output()
        .stderr
        .clone();
    assert!(String::from_utf8_lossy(&err).contains("the folder exists"));
}

/// The CNN through the command line, as a user runs it: train (with 2 envs), eval, watch, plot,
/// export.
#[test]
fn the_cnn_trains_evaluates_and_plays_from_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("cnn");
    let run_s = run.to_str().unwrap();
    flapai()
        .args([
            "train",
            "--quiet",
            "--agent",
            "cnn",
            "--backend",
            "ndarray",
            "--envs",
            "2",
        ])
        .args([
            "--episodes",
            "4",
            "--learning-starts",
            "60",
            "--train-every",
            "16",
        ])
        .args([
            "--batch-size",
            "4",
            "--eval-episodes",
            "2",
            "--eval-max-score",
            "2",
        ])
        .args(["--run-dir", run_s])
        .assert()
        .success();
    let out = flapai()
        .args([
            "eval",
            run_s,
            "--json",
            "--episodes",
            "3",
            "--max-score",
            "2",
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let report: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(report["scores"].as_array().unwrap().len(), 3, "{report}");
    let gif = tmp.path().join("cnn.gif");
    flapai()
        .args(["watch", run_s, "--max-score", "2", "--gif"])
        .arg(&gif)
        .assert()
        .success();
    assert!(std::fs::metadata(&gif).unwrap().len() > 1000);
    flapai().args(["plot", run_s]).assert().success();
    assert!(run.join("training.png").exists());
    let small = tmp.path().join("small");
    flapai()
        .args(["export", run_s, "--out"])
        .arg(&small)
        .assert()
        .success();
    let ckpt = std::fs::read_dir(small.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "ckpt"))
        .unwrap();
    // The online network alone: 31,746 parameters (127 KB), no frames, target or optimizer.
    assert!(std::fs::metadata(&ckpt).unwrap().len() < 200_000);
    flapai()
        .args([
            "eval",
            small.to_str().unwrap(),
            "--episodes",
            "2",
            "--max-score",
            "2",
        ])
        .assert()
        .success();
}

/// The shipped CNN evaluates and plays right after cloning, from pixels.
#[test]
fn the_shipped_cnn_plays_right_after_cloning() {
    // A random policy scores about 0; this network (--preset cnn seed 37, 6383.62 on the
    // protocol, shipped since 2026-12-25) reaches the cap of 50 on all 10 of these courses with
    // the AVX2 kernels. Kernels round differently (AVX-512 and scalar were not measured), and
    // one early near-tie can decide a course, so the bound leaves room for two early deaths.
    plays_right_after_cloning("cnn", 10, 50, 40.0);
}

/// `checkpoints/pretrained/NAME` evaluates (mean at least `min_mean` over `episodes` courses
/// capped at `cap`) and plays into a GIF; its folder.
fn plays_right_after_cloning(name: &str, episodes: u32, cap: u32, min_mean: f64) -> String {
    let run = format!(
        "{}/checkpoints/pretrained/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let (episodes, cap) = (episodes.to_string(), cap.to_string());
    let out = flapai()
        .args([
            "eval",
            &run,
            "--json",
            "--episodes",
            &episodes,
            "--max-score",
            &cap,
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert!(v["mean"].as_f64().unwrap() >= min_mean, "{v}");
    let tmp = tempfile::tempdir().unwrap();
    let gif = tmp.path().join("play.gif");
    flapai()
        .args([
            "watch",
            &run,
            "--max-score",
            "3",
            "--gif",
            gif.to_str().unwrap(),
        ])
        .assert()
        .success();
    run
}

/// A run's rows less the wall clock, and its evaluation rows, trained with `args`.
fn trained_rows(run: &std::path::Path, args: &[&str]) -> (Vec<String>, String) {
    flapai()
        .args(["train", "--quiet", "--seed", "5"])
        .args(args)
        .arg("--run-dir")
        .arg(run)
        .assert()
        .success();
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let rows = common::rows_less_wall_clock(&metrics);
    (rows, std::fs::read_to_string(run.join("eval.csv")).unwrap())
}

/// Periodic evaluations never change training: runs of one seed that evaluate at other
/// episodes, on more courses and to another cap train the same episodes, update for update
/// (losses included). So a variant of the evaluation alone (`--eval-max-score 1000`, say) is a
/// paired ablation of the choice of model, on the same training.
#[test]
fn periodic_evaluations_never_change_training() {
    let tmp = tempfile::tempdir().unwrap();
    for (agent, episodes, evals) in [
        (
            ["--agent", "ffnn", "--learning-starts", "100"].as_slice(),
            "120",
            [["20", "3", "5"], ["30", "7", "50"]],
        ),
        (
            &[
                "--agent",
                "cnn",
                "--envs",
                "2",
                "--learning-starts",
                "60",
                "--train-every",
                "16",
                "--batch-size",
                "4",
            ],
            "4",
            [["2", "2", "2"], ["3", "3", "3"]],
        ),
    ] {
        let runs: Vec<(Vec<String>, String)> = evals
            .iter()
            .enumerate()
            .map(|(k, [every, courses, cap])| {
                let run = tmp.path().join(format!("{}-{k}", agent[1]));
                let mut args = agent.to_vec();
                args.extend(["--episodes", episodes, "--eval-every", every]);
                args.extend(["--eval-episodes", courses, "--eval-max-score", cap]);
                trained_rows(&run, &args)
            })
            .collect();
        assert_ne!(runs[0].1, runs[1].1, "{}: the evaluations differ", agent[1]);
        // A header and a row an episode, some with a loss (updates).
        let rows = &runs[0].0;
        assert_eq!(
            rows.len(),
            episodes.parse::<usize>().unwrap() + 1,
            "{}",
            agent[1]
        );
        assert!(
            rows.iter().skip(1).any(|r| r.split(',').nth(8) != Some("")),
            "{rows:?}"
        );
        assert_eq!(runs[0].0, runs[1].0, "{}", agent[1]);
    }
}

/// The output of a command that must succeed.
fn succeeds(cmd: &mut Command) -> std::process::Output {
    cmd.assert().success().get_output().clone()
}

/// The episodes and means of a run's periodic validations (rows of `eval.csv` on the validation
/// block), in order.
fn validations(run: &std::path::Path) -> Vec<(u64, f64)> {
    let rows: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("eval.csv")).unwrap();
    rows.iter()
        .filter(|r| r.first_course == Some(2_000_000_000))
        .map(|r| (r.episode, r.mean))
        .collect()
}

/// `--finalists K`: the run keeps the policies of its K best validations (of equal means the
/// earlier), validates them again at the end at --finalist-max-score on the same block of
/// courses, --finalist-episodes of them (what `flapai eval` of each plays there), and its chosen
/// model is the best of those.
#[test]
fn finalists_are_the_best_validations_and_the_best_second_validation_is_chosen() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    let args = "--episodes 1500 --eval-every 100 --eval-episodes 4 --eval-max-score 5 \
                --finalists 3 --finalist-max-score 300 --finalist-episodes 6";
    let out = succeeds(
        flapai()
            .args(["train", "--quiet", "--run-dir", run_s, "--seed", "3"])
            .args(args.split_whitespace()),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches("finalist ").count(), 3, "{stderr}");

    // The three best validations, ranked as best.ckpt ranks them.
    let mut ranked = validations(&run);
    assert_eq!(ranked.len(), 15, "{ranked:?}");
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let mut want: Vec<u64> = ranked[..3].iter().map(|v| v.0).collect();
    want.sort();
    let (dir, _) = flapai::run::RunDir::open(&run).unwrap();
    let kept: Vec<u64> = dir.finalists().unwrap().iter().map(|f| f.0).collect();
    assert_eq!(kept, want, "validations {ranked:?}");

    // Their second validation: the block of the first, 6 courses, at the finalists' cap.
    let second: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
    assert_eq!(
        second.iter().map(|r| r.episode).collect::<Vec<_>>(),
        want,
        "{second:?}"
    );
    for r in &second {
        assert_eq!(
            (r.first_course, r.episodes, r.cap),
            (Some(2_000_000_000), 6, 300)
        );
        let file = dir.finalist_path(r.episode);
        let out = succeeds(
            flapai()
                .args(["eval", file.to_str().unwrap(), "--json", "--episodes", "6"])
                .args(["--first-course", "2000000000", "--max-score", "300"]),
        )
        .stdout;
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["mean"].as_f64(), Some(r.mean), "episode {}", r.episode);
    }
    // The cap of 5 ties the first validations; the second, at 300, lets a course pass it.
    assert!(
        second.iter().any(|r| r.max > 5),
        "a finalist passes the periodic cap: {second:?}"
    );

    // The chosen model: the best second validation, of equal means the earlier.
    let best = second
        .iter()
        .reduce(|a, b| if b.mean > a.mean { b } else { a })
        .unwrap();
    let chosen = flapai::run::load_chosen(&run, None).unwrap();
    assert_eq!(chosen.episode, best.episode);
    assert_eq!(chosen.checkpoint, dir.finalist_path(best.episode));
    let out = succeeds(flapai().args(["eval", run_s, "--episodes", "3"])).stdout;
    let text = String::from_utf8_lossy(&out);
    assert!(
        text.contains(&format!("after {} training episodes", best.episode))
            && text.contains("the best of its 3 finalists"),
        "{text}"
    );

    // A resume of the finished run plays no finalist again.
    let out = succeeds(flapai().args(["train", "--quiet", "--resume", run_s]));
    assert!(!String::from_utf8_lossy(&out.stderr).contains("finalist "));
    let again: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
    assert_eq!(again, second);

    // A second validation that was stopped before its last finalist: until it ends, the
    // chosen model is best.ckpt; the resume plays that finalist alone and chooses as before.
    flapai::metrics::rewrite_rows(&run.join("finalists.csv"), &second[..2]).unwrap();
    let fallback = flapai::run::load_chosen(&run, None).unwrap();
    assert_eq!(fallback.checkpoint, dir.best_checkpoint_path());
    let out = succeeds(flapai().args(["train", "--quiet", "--resume", run_s]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches("finalist ").count(), 1, "{stderr}");
    let last = format!("finalist 1 of 1 (episode {})", second[2].episode);
    assert!(stderr.contains(&last), "{stderr}");
    let again: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
    assert_eq!(again, second);
    assert_eq!(
        flapai::run::load_chosen(&run, None).unwrap().episode,
        best.episode
    );
}

/// `--finalist-cut K`: the finalists' second validation in two rounds, every finalist on as many
/// courses as the periodic evaluations, then the best K of those (of equal means the earlier) on
/// all --finalist-episodes; the chosen model is the best of the second round, and a stopped
/// second round goes on where it stopped.
#[test]
fn a_cut_plays_the_first_round_s_best_on_all_the_courses() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let run_s = run.to_str().unwrap();
    let args = "--episodes 1500 --eval-every 100 --eval-episodes 4 --eval-max-score 5 \
                --finalists 3 --finalist-max-score 300 --finalist-episodes 10 --finalist-cut 2";
    let out = succeeds(
        flapai()
            .args(["train", "--quiet", "--run-dir", run_s, "--seed", "3"])
            .args(args.split_whitespace()),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches(", round 1 of 2 (episode").count(),
        3,
        "{stderr}"
    );
    assert_eq!(
        stderr.matches(", round 2 of 2 (episode").count(),
        2,
        "{stderr}"
    );

    let (dir, _) = flapai::run::RunDir::open(&run).unwrap();
    let kept: Vec<u64> = dir.finalists().unwrap().iter().map(|f| f.0).collect();
    assert_eq!(kept.len(), 3);
    let rows: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
    let round = |courses: u32| -> Vec<flapai::metrics::EvalRow> {
        rows.iter()
            .filter(|r| r.episodes == courses)
            .cloned()
            .collect()
    };
    let (first, second) = (round(4), round(10));
    assert_eq!(first.len() + second.len(), rows.len(), "{rows:?}");
    assert_eq!(first.iter().map(|r| r.episode).collect::<Vec<_>>(), kept);
    // Every row is what `flapai eval` of that finalist plays on its courses.
    for r in &rows {
        assert_eq!((r.first_course, r.cap), (Some(2_000_000_000), 300));
        let file = dir.finalist_path(r.episode);
        let out = succeeds(
            flapai()
                .args(["eval", file.to_str().unwrap(), "--json"])
                .args(["--episodes", &r.episodes.to_string()])
                .args(["--first-course", "2000000000", "--max-score", "300"]),
        )
        .stdout;
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["mean"].as_f64(), Some(r.mean), "{r:?}");
    }
    // The second round: the first round's best two.
    let mut by_first = first.clone();
    by_first.sort_by(|a, b| b.mean.total_cmp(&a.mean).then(a.episode.cmp(&b.episode)));
    let mut want: Vec<u64> = by_first[..2].iter().map(|r| r.episode).collect();
    want.sort();
    assert_eq!(
        second.iter().map(|r| r.episode).collect::<Vec<_>>(),
        want,
        "{first:?}"
    );

    // The chosen model: the best of the second round, of equal means the earlier.
    let best = second
        .iter()
        .reduce(|a, b| if b.mean > a.mean { b } else { a })
        .unwrap();
    let chosen = flapai::run::load_chosen(&run, None).unwrap();
    assert_eq!(chosen.checkpoint, dir.finalist_path(best.episode));
    let choice = flapai::run::Choice::Finalist {
        first_course: 2_000_000_000,
        courses: 10,
        max_score: 300,
        of: 3,
        cut: Some(2),
    };
    assert_eq!(chosen.choice, choice);
    assert!(
        choice
            .describe()
            .ends_with("then the best 2 of them on 10 courses from there"),
        "{}",
        choice.describe()
    );

    // Stopped before the second round's last finalist: best.ckpt until it ends; the resume
    // plays that one finalist alone and chooses as before.
    flapai::metrics::rewrite_rows(&run.join("finalists.csv"), &rows[..rows.len() - 1]).unwrap();
    let fallback = flapai::run::load_chosen(&run, None).unwrap();
    assert_eq!(fallback.checkpoint, dir.best_checkpoint_path());
    let out = succeeds(flapai().args(["train", "--quiet", "--resume", run_s]));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.matches("finalist ").count(), 1, "{stderr}");
    let last = format!(
        "finalist 1 of 1, round 2 of 2 (episode {})",
        rows[rows.len() - 1].episode
    );
    assert!(stderr.contains(&last), "{stderr}");
    let again: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
    assert_eq!(again, rows);
    assert_eq!(
        flapai::run::load_chosen(&run, None).unwrap().checkpoint,
        chosen.checkpoint
    );
}

/// A run lengthened after its end (`--resume --episodes N`) has the finalists, their second
/// validations and the chosen model of a run trained to N at once: the rows of finalists that
/// stayed are kept, only the new ones play.
#[test]
fn a_lengthened_run_chooses_as_a_run_of_its_new_length() {
    let tmp = tempfile::tempdir().unwrap();
    let args = "--seed 5 --eval-every 100 --eval-episodes 4 --eval-max-score 5 --finalists 2 \
                --finalist-max-score 300";
    let (whole, part) = (tmp.path().join("whole"), tmp.path().join("part"));
    for (run, episodes) in [(&whole, "1200"), (&part, "600")] {
        flapai()
            .args(["train", "--quiet", "--episodes", episodes, "--run-dir"])
            .arg(run)
            .args(args.split_whitespace())
            .assert()
            .success();
    }
    let out = succeeds(
        flapai()
            .args(["train", "--quiet", "--episodes", "1200", "--resume"])
            .arg(&part),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    let finals = |run: &std::path::Path| {
        let (dir, _) = flapai::run::RunDir::open(run).unwrap();
        let kept: Vec<u64> = dir.finalists().unwrap().iter().map(|f| f.0).collect();
        let rows: Vec<flapai::metrics::EvalRow> =
            flapai::metrics::read_rows(&run.join("finalists.csv")).unwrap();
        let rows: Vec<_> = rows
            .into_iter()
            .filter(|r| kept.contains(&r.episode))
            .collect();
        let chosen = flapai::run::load_chosen(run, None).unwrap();
        (kept, rows, chosen.episode, chosen.choice)
    };
    let (want, got) = (finals(&whole), finals(&part));
    assert_eq!(got, want);
    assert_eq!(validations(&part), validations(&whole));
    // Played again: only the finalists that the first 600 episodes did not have.
    let new = want.0.iter().filter(|&&n| n > 600).count();
    assert!(new > 0, "a finalist from after episode 600: {want:?}");
    assert_eq!(stderr.matches("finalist ").count(), new, "{stderr}");
    let rows: Vec<flapai::metrics::EvalRow> =
        flapai::metrics::read_rows(&part.join("finalists.csv")).unwrap();
    assert_eq!(rows.len(), 2 + new, "{rows:?}");
}
