//! `flapai trace` and the other simulator commands, run as a user would.

use assert_cmd::Command;

fn flapai() -> Command {
    Command::cargo_bin("flapai").expect("the flapai binary is built")
}

fn lines(out: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(out)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is one JSON object"))
        .collect()
}

#[test]
fn trace_prints_one_json_object_per_step() {
    let out = flapai()
        .args([
            "trace",
            "--physics",
            "ple",
            "--gaps",
            "144,160,178",
            "--actions",
            "1,0,0,1",
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let text = String::from_utf8(out.clone()).unwrap();
    assert!(
        text.starts_with(r#"{"t":1,"action":1,"y":248.0,"vel":-8.0,"score":0,"terminated":false,"x_diff":305.0,"y_diff":-4.0"#),
        "{text}"
    );
    let l = lines(&out);
    assert_eq!(l.len(), 4);
    let ys: Vec<f64> = l.iter().map(|v| v["y"].as_f64().unwrap()).collect();
    // Flap at t=4 while falling at -6: vel 0, then -8 on the next update... PLE applies the
    // flap in the same update: vel 0 + 1 - 9 = -8.
    assert_eq!(ys, [248.0, 240.0, 233.0, 225.0]);
}

#[test]
fn trace_stops_after_the_terminating_step() {
    let idle = vec!["0"; 60].join(" ");
    let out = flapai()
        .args(["trace", "--gaps", "144 160 178", "--actions", &idle])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let l = lines(&out);
    assert_eq!(l.len(), 33);
    assert_eq!(l[32]["terminated"], true);
    assert_eq!(l[32]["t"], 33);
}

#[test]
fn trace_reads_actions_and_gaps_from_files() {
    let dir = tempfile::tempdir().unwrap();
    let (a, g) = (dir.path().join("actions.txt"), dir.path().join("gaps.txt"));
    std::fs::write(&a, "1\n0\n0\n0, 1\n").unwrap();
    std::fs::write(&g, "144\n160\n178\n").unwrap();
    let out = flapai()
        .arg("trace")
        .arg("--actions-file")
        .arg(&a)
        .arg("--gaps-file")
        .arg(&g)
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    assert_eq!(lines(&out).len(), 5);
}

#[test]
fn trace_classic_uses_the_top_edge_convention() {
    let out = flapai()
        .args([
            "trace",
            "--physics",
            "classic",
            "--gaps",
            "100,110,120",
            "--actions",
            "0,1",
        ])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let l = lines(&out);
    assert_eq!(
        (l[0]["y"].as_f64(), l[0]["vel"].as_f64()),
        (Some(236.0), Some(-8.0))
    );
    assert_eq!(
        (l[1]["y"].as_f64(), l[1]["vel"].as_f64()),
        (Some(227.0), Some(-9.0))
    );
}

/// Actions of the demo controller that keep the bird alive for `n` steps on gaps all `gap`.
fn surviving_actions(gap: u32, n: usize) -> String {
    use flapai::sim::{Action, CourseSpec, Env, EnvConfig};
    let config = EnvConfig {
        course: CourseSpec::List(vec![gap; 10]),
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    let mut obs = env.features();
    let mut actions = vec![];
    for _ in 0..n {
        let a = flapai::demo::heuristic(obs, 30.0);
        let s = env.step(a);
        assert!(!s.terminated);
        obs = s.observation;
        actions.push(if a == Action::Flap { "1" } else { "0" });
    }
    actions.join(",")
}

fn assert_fails(args: &[&str], message: &str) {
    let out = flapai().args(args).assert().failure().get_output().clone();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(message), "stderr {err:?} lacks {message:?}");
}

#[test]
fn trace_rejects_bad_input_with_a_clear_error() {
    assert_fails(
        &["trace", "--gaps", "144,160,178", "--actions", "1,0,x"],
        "action 3 is `x`: expected a non-negative integer",
    );
    assert_fails(
        &["trace", "--gaps", "144,160,178", "--actions", "1,2"],
        "action 2 is 2: expected 1 (flap) or 0 (idle)",
    );
    assert_fails(
        &["trace", "--gaps", "144,abc", "--actions", "1"],
        "gap 2 is `abc`",
    );
    assert_fails(
        &["trace", "--gaps", "144,999,100", "--actions", "1"],
        "gap 2 is 999",
    );
    assert_fails(
        &["trace", "--gaps", "", "--actions", "1"],
        "the course ran out of gaps at step 0",
    );
    let survive = surviving_actions(150, 120);
    assert_fails(
        &["trace", "--gaps", "150,150,150", "--actions", &survive],
        "the course ran out of gaps at step 100: it has 3 gap(s) and the game needed gap 4",
    );
    assert_fails(
        &["trace", "--physics", "atari", "--actions", "1"],
        "invalid value 'atari'",
    );
    assert_fails(
        &["trace", "--actions-file", "/nonexistent/actions"],
        "cannot read /nonexistent/actions",
    );
    assert_fails(&["trace"], "--actions");
}

#[test]
fn demo_plays_and_saves_a_gif() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("demo.gif");
    flapai()
        .args(["demo", "--seed", "1", "--max-score", "2", "--gif"])
        .arg(&gif)
        .assert()
        .success();
    let bytes = std::fs::read(&gif).unwrap();
    assert_eq!(&bytes[..6], b"GIF89a");
}

#[test]
fn bench_prints_one_json_object() {
    let out = flapai()
        .args(["bench", "--seconds", "0.05"])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let l = lines(&out);
    assert_eq!(l.len(), 1);
    for key in [
        "feature_steps_per_s",
        "frame_steps_per_s",
        "vec_feature_steps_per_s",
    ] {
        assert!(l[0][key].as_f64().unwrap() > 0.0, "{key}");
    }
    assert_fails(&["bench", "--seconds", "0"], "not a positive number");
}
