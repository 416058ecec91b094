//! Nothing lost on bad input: damaged checkpoints and run folders, bad arguments, a loss that
//! blows up, and a disk that refuses a checkpoint each give one clear error line naming the file
//! and the problem, a non-zero exit, and leave every file of the run as it was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

/// Runs flapai, which must fail; its stderr.
fn fails(args: &[&str]) -> String {
    let out = flapai().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} succeeded: {err}");
    err
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    files
}

fn train(dir: &Path, args: &[&str]) {
    let out = flapai()
        .args([
            "train",
            "--quiet",
            "--eval-episodes",
            "2",
            "--eval-max-score",
            "5",
        ])
        .args(args)
        .arg("--run-dir")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const FFNN: &[&str] = &[
    "--agent",
    "ffnn",
    "--backend",
    "ndarray",
    "--episodes",
    "10",
    "--checkpoint-every",
    "5",
    "--learning-starts",
    "50",
];

/// Resumes the run in `dir` to `episodes`, which must succeed.
fn resumes(dir: &Path, episodes: u64) {
    let out = flapai()
        .args(["train", "--quiet", "--resume"])
        .arg(dir)
        .args(["--episodes", &episodes.to_string()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The one `error:` line of a failure, which must name `what`.
fn one_error_line(err: &str, what: &str) -> String {
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line, got: {err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    assert!(lines[0].contains(what), "{what} not in: {err}");
    lines[0].to_string()
}

#[test]
fn damaged_checkpoints_are_named_errors_that_touch_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (ffnn, tab, linear) = (
        tmp.path().join("ffnn"),
        tmp.path().join("tab"),
        tmp.path().join("linear"),
    );
    train(&ffnn, FFNN);
    train(&tab, &["--episodes", "10", "--checkpoint-every", "5"]);
    let mut linear_args = FFNN.to_vec();
    linear_args[1] = "linear";
    train(&linear, &linear_args);
    let name = "episode-00000010.ckpt";
    let ck = ffnn.join("checkpoints").join(name);
    let good = std::fs::read(&ck).unwrap();
    let mut newer = good.clone();
    newer[8..12].copy_from_slice(&99u32.to_le_bytes());
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x40;
    let mut noise = good.clone();
    let mut x = 0x9e37_79b9_u32;
    for b in noise.iter_mut() {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        *b = x as u8;
    }
    let tabular = std::fs::read(tab.join("checkpoints").join(name)).unwrap();
    let other_net = std::fs::read(linear.join("checkpoints").join(name)).unwrap();
    let cases: [(&str, Vec<u8>, &str); 8] = [
        ("0 bytes", Vec::new(), "truncated checkpoint: 0 bytes"),
        ("header only", good[..28].to_vec(), "the header promises"),
        ("half", good[..good.len() / 2].to_vec(), "truncated"),
        ("random bytes", noise, "not a flapai checkpoint"),
        ("a flipped bit", flipped, "checksum mismatch"),
        ("a newer format", newer, "newer than this flapai reads"),
        ("a tabular agent's", tabular, "a tabular checkpoint"),
        ("a linear agent's", other_net, "holds a linear agent"),
    ];
    for (what, bytes, msg) in cases {
        std::fs::write(&ck, &bytes).unwrap();
        let before = snapshot(&ffnn);
        for args in [
            vec!["train", "--resume", ffnn.to_str().unwrap()],
            vec!["eval", ck.to_str().unwrap()],
            vec!["eval", ffnn.to_str().unwrap()],
        ] {
            let line = one_error_line(&fails(&args), name);
            assert!(line.contains(msg), "{what}, {args:?}: {line}");
            assert_eq!(snapshot(&ffnn), before, "{what}, {args:?}: files changed");
        }
    }
    // Restored, the run continues.
    std::fs::write(&ck, &good).unwrap();
    resumes(&ffnn, 12);
}

#[test]
fn a_checkpoint_of_other_network_shapes_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (two, one) = (tmp.path().join("two"), tmp.path().join("one"));
    let cnn = |frames: &'static str| {
        vec![
            "--agent",
            "cnn",
            "--frames",
            frames,
            "--backend",
            "ndarray",
            "--episodes",
            "2",
            "--checkpoint-every",
            "2",
            "--learning-starts",
            "100000",
        ]
    };
    train(&two, &cnn("2"));
    train(&one, &cnn("1"));
    let name = "episode-00000002.ckpt";
    std::fs::copy(
        one.join("checkpoints").join(name),
        two.join("checkpoints").join(name),
    )
    .unwrap();
    let before = snapshot(&two);
    let line = one_error_line(&fails(&["eval", two.to_str().unwrap()]), name);
    assert!(
        line.contains("Frames(1)") && line.contains("Frames(2)"),
        "{line}"
    );
    assert_eq!(snapshot(&two), before);
}

#[test]
fn missing_files_of_a_run_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train(&run, &["--episodes", "10", "--checkpoint-every", "5"]);
    let r = run.to_str().unwrap();

    std::fs::rename(run.join("metrics.csv"), tmp.path().join("m.csv")).unwrap();
    let before = snapshot(&run);
    one_error_line(
        &fails(&["train", "--resume", r, "--episodes", "20"]),
        "metrics.csv",
    );
    assert_eq!(snapshot(&run), before);
    std::fs::rename(tmp.path().join("m.csv"), run.join("metrics.csv")).unwrap();

    std::fs::remove_dir_all(run.join("checkpoints")).unwrap();
    one_error_line(&fails(&["eval", r]), "the run has no checkpoint yet");

    std::fs::remove_file(run.join("config.json")).unwrap();
    let before = snapshot(&run);
    for args in [vec!["eval", r], vec!["train", "--resume", r]] {
        one_error_line(&fails(&args), "not a flapai run folder (no config.json)");
    }
    assert_eq!(snapshot(&run), before);
    std::fs::write(
        run.join("config.json"),
        b"{\"flapai\": \"0.1.0\", \"format\"",
    )
    .unwrap();
    one_error_line(&fails(&["eval", r]), "config.json");
}

#[test]
fn bad_arguments_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("r");
    let r = run.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--agent", "dqn"], "invalid value 'dqn'"),
        (&["--backend", "cuda"], "invalid value 'cuda'"),
        (&["--episodes=-5"], "invalid value '-5'"),
        (&["--episodes", "0"], "--episodes must be positive"),
        (
            &["--agent", "ffnn", "--batch-size", "0"],
            "--batch-size must be positive",
        ),
        (
            &["--agent", "ffnn", "--replay-capacity", "0"],
            "--replay-capacity must be positive",
        ),
        (
            &["--agent", "ffnn", "--net-lr", "0"],
            "--net-lr must be positive",
        ),
        (
            &["--agent", "ffnn", "--net-lr=-1e-3"],
            "--net-lr must be positive",
        ),
        (
            &["--agent", "ffnn", "--net-lr", "NaN"],
            "--net-lr must be positive",
        ),
        (&["--lr", "0"], "--lr must be in (0, 1]"),
        (&["--epsilon", "1.5"], "--epsilon must be in [0, 1]"),
        (&["--epsilon=-0.1"], "--epsilon must be in [0, 1]"),
        (
            &["--agent", "ffnn", "--epsilon-start", "2"],
            "--epsilon-start must be in [0, 1]",
        ),
        (
            &["--agent", "ffnn", "--target-tau", "1.5"],
            "--target-tau must be in [0, 1]",
        ),
        (
            &["--agent", "ffnn", "--net-lr-final", "0"],
            "--net-lr-final must be positive",
        ),
        (
            &["--agent", "cnn", "--frames", "0"],
            "--frames must be in 1..=8",
        ),
        (
            &[
                "--agent",
                "ffnn",
                "--mode",
                "dqn",
                "--advantage-alpha",
                "0.9",
            ],
            "--advantage-alpha is for --mode ebu",
        ),
        (
            &["--agent", "ffnn", "--advantage-alpha", "1.5"],
            "--advantage-alpha must be in [0, 1]",
        ),
        (
            &["--agent", "cnn", "--feature-scale", "gap"],
            "--feature-scale is for the networks of features",
        ),
        (
            &["--agent", "ffnn", "--feature-scale", "pixels"],
            "invalid value 'pixels'",
        ),
        (&["--discretization", "0"], "not 0"),
        (&["--discretization", "ten"], "--discretization"),
        (
            &["--checkpoint-every", "0"],
            "--checkpoint-every must be positive",
        ),
        (
            &["--checkpoint-minutes=-1"],
            "--checkpoint-minutes must be >= 0",
        ),
        (&["--reward-death", "inf"], "--reward-death must be finite"),
        (
            &["--frame-skip", "0"],
            "--frame-skip must be 1 to 8 frames a step, not 0",
        ),
        (&["--frame-skip", "9"], "not 9"),
        (
            &["--agent", "ffnn", "--augment-shift", "2"],
            "--augment-shift is for the CNN in --mode ebu, not ffnn in --mode ebu",
        ),
        (
            &["--agent", "cnn", "--augment-shift", "9"],
            "--augment-shift must be at most 8 pixels, not 9",
        ),
        (
            &["--agent", "cnn", "--frame-pool", "3"],
            "--frame-pool must be one of [1, 2, 4], not 3",
        ),
        (
            &["--agent", "ffnn", "--frame-pool", "2"],
            "--frame-pool is for the CNN, not ffnn",
        ),
    ];
    for (args, msg) in cases {
        let mut full = vec!["train", "--run-dir", r];
        full.extend_from_slice(args);
        let err = fails(&full);
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(!run.exists(), "{args:?} created the run folder");
    }
    // An existing run is never overwritten by a new one.
    train(&run, &["--episodes", "5"]);
    let before = snapshot(&run);
    let err = fails(&["train", "--episodes", "7", "--run-dir", r]);
    assert!(err.contains("the folder exists"), "{err}");
    assert_eq!(snapshot(&run), before);
    // A resume of a folder that holds no run.
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let err = fails(&["train", "--resume", empty.to_str().unwrap()]);
    assert!(err.contains("not a flapai run folder"), "{err}");
    let err = fails(&["train", "--resume", "/nonexistent/run"]);
    assert!(err.contains("no such run folder"), "{err}");
}

#[test]
fn a_loss_that_blows_up_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    // With the squared error, a death worth -3e38 makes the loss overflow to infinity.
    let out = flapai()
        .args([
            "train",
            "--quiet",
            "--agent",
            "ffnn",
            "--backend",
            "ndarray",
            "--mse",
            "--reward-death",
            "-3e38",
            "--episodes",
            "50",
            "--checkpoint-every",
            "1",
            "--learning-starts",
            "200",
            "--eval-episodes",
            "2",
        ])
        .arg("--run-dir")
        .arg(&run)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("the loss became") && err.contains("last good checkpoint"),
        "{err}"
    );
    // The newest checkpoint predates the blow-up: its network gives finite Q-values.
    let loaded = flapai::run::load_policy(&run, None).unwrap();
    assert!(loaded.episode > 0);
    let flapai::agents::AnyPolicy::Net(policy) = loaded.policy else {
        panic!("a network agent")
    };
    let q = policy.q_values_f32(&[0.5, 0.1, -0.2, 0.0, 0.0, 0.0], 2);
    assert!(q.iter().all(|v| v.is_finite()), "{q:?}");
}

#[test]
fn a_disk_that_refuses_a_checkpoint_is_a_clear_error_and_the_previous_one_stays() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train(&run, FFNN);
    let ckdir = run.join("checkpoints");
    let good = std::fs::read(ckdir.join("episode-00000010.ckpt")).unwrap();
    // Files may not grow past the size of this checkpoint (bash's ulimit -f counts KB), which
    // the next one outgrows: its write fails midway, as on a full disk. SIGXFSZ is ignored so
    // that the write returns an error instead of killing the process.
    let limit_kb = good.len() / 1024;
    assert!(std::fs::metadata(run.join("metrics.csv")).unwrap().len() < 512 * limit_kb as u64);
    let script = format!(
        "trap '' XFSZ; ulimit -f {limit_kb}; exec {} train --quiet --resume {} --episodes 20",
        assert_cmd::cargo::cargo_bin("flapai").display(),
        run.display()
    );
    let out = Command::new("bash").args(["-c", &script]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    one_error_line(&err, "episode-00000015.ckpt");
    assert!(err.contains("File too large"), "{err}");
    assert_eq!(
        std::fs::read(ckdir.join("episode-00000010.ckpt")).unwrap(),
        good
    );
    flapai::run::load_policy(&run, None).unwrap();
    resumes(&run, 20);
}

/// The one error line of an OS failure, which names `what` and gives the OS's reason once.
fn one_os_error(err: &str, what: &str, reason: &str) {
    let line = one_error_line(err, what);
    assert_eq!(line.matches(reason).count(), 1, "the reason once: {line}");
}

/// What a new user runs into: places that cannot be written, a file that is no run, and a
/// replay memory larger than the machine; each one line, a non-zero exit, nothing created.
#[test]
fn a_new_users_mistakes_get_one_clear_line() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "not a folder").unwrap();
    // A run folder that cannot be made (inside a file: refused even for root, unlike a
    // read-only folder).
    let inside = file.join("run");
    let err = fails(&[
        "train",
        "--quiet",
        "--episodes",
        "5",
        "--run-dir",
        inside.to_str().unwrap(),
    ]);
    one_os_error(&err, "a-file/run", "Not a directory");
    // A GIF into a folder that does not exist.
    let run = tmp.path().join("run");
    train(&run, &["--episodes", "5", "--checkpoint-every", "5"]);
    let gif = tmp.path().join("missing").join("out.gif");
    let err = fails(&[
        "watch",
        run.to_str().unwrap(),
        "--gif",
        gif.to_str().unwrap(),
        "--max-score",
        "1",
    ]);
    one_os_error(&err, "missing/out.gif", "No such file or directory");
    // PNG frames go into a new or empty folder only: never among other files, and never over
    // an earlier episode's frames.
    let frames = tmp.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let watch = |out: &Path| {
        let args = [
            "watch",
            run.to_str().unwrap(),
            "--gif",
            out.to_str().unwrap(),
        ];
        flapai()
            .args(args)
            .args(["--max-score", "1"])
            .output()
            .unwrap()
    };
    let first = watch(&frames);
    assert!(first.status.success(), "{first:?}");
    let pngs = std::fs::read_dir(&frames).unwrap().count();
    assert!(pngs > 10, "{pngs} frames");
    std::fs::write(tmp.path().join("notes.txt"), "mine").unwrap();
    for busy in [
        frames.clone(),
        tmp.path().join("notes.txt"),
        tmp.path().to_path_buf(),
    ] {
        let args = [
            "watch",
            run.to_str().unwrap(),
            "--gif",
            busy.to_str().unwrap(),
        ];
        let line = one_error_line(&fails(&args), busy.to_str().unwrap());
        assert!(line.contains("is not an empty folder"), "{line}");
    }
    assert_eq!(std::fs::read_dir(&frames).unwrap().count(), pngs);
    assert_eq!(
        std::fs::read_to_string(tmp.path().join("notes.txt")).unwrap(),
        "mine"
    );
    // A file that is no checkpoint of a run folder.
    for args in [
        vec!["eval", "/etc/passwd"],
        vec!["eval", file.to_str().unwrap()],
    ] {
        let line = one_error_line(&fails(&args), args[1]);
        assert!(
            line.contains("not a run folder, nor a checkpoint file in one"),
            "{line}"
        );
    }
    // 100 billion frames of 6400 bytes: refused before any folder is made, with the figures.
    let big = tmp.path().join("big");
    let err = fails(&[
        "train",
        "--quiet",
        "--agent",
        "cnn",
        "--replay-capacity",
        "100000000000",
        "--run-dir",
        big.to_str().unwrap(),
    ]);
    let line = one_error_line(&err, "--replay-capacity 100000000000");
    assert!(
        line.contains("GiB of memory when full") && line.contains("this machine has"),
        "{line}"
    );
    assert!(!big.exists());
    // A flag of the other family, and a resume given a hyperparameter.
    let line = one_error_line(&fails(&["train", "--agent", "ffnn", "--lr", "0.5"]), "--lr");
    assert!(line.contains("does not apply to a ffnn agent"), "{line}");
    let line = one_error_line(
        &fails(&["train", "--resume", run.to_str().unwrap(), "--seed", "3"]),
        "--seed",
    );
    assert!(
        line.contains("only --episodes and --total-steps may be given"),
        "{line}"
    );
}

/// A checkpoint that passes its checksum but holds a course generator stuck at zero (what the
/// fuzzer made) resumes and finishes instead of hanging while it draws the next gaps.
#[test]
fn a_stuck_course_generator_in_a_checkpoint_does_not_hang_the_resume() {
    use flapai::agents::tabular::TabularCheckpoint;
    use flapai::checkpoint::{Kind, load, save};
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    train(&run, &["--episodes", "10", "--checkpoint-every", "10"]);
    let path = run.join("checkpoints/episode-00000010.ckpt");
    let mut ck: TabularCheckpoint = load(&path, Kind::Tabular).unwrap();
    // postcard: physics, the source's variant (0: random), the state (a varint), exhausted.
    let bytes = postcard::to_allocvec(&ck.course).unwrap();
    assert_eq!(bytes[1], 0, "a random course");
    let stuck = [bytes[0], 0, 0, *bytes.last().unwrap()];
    ck.course = postcard::from_bytes(&stuck).unwrap();
    save(&path, Kind::Tabular, &ck).unwrap();
    let mut child = flapai()
        .args(["train", "--quiet", "--resume"])
        .arg(&run)
        .args(["--episodes", "12"])
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("the resume hangs");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn an_unknown_simd_level_is_refused_at_start() {
    let out = flapai()
        .env("FLAPAI_SIMD", "sse9")
        .args(["bench", "--seconds", "0.01"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("FLAPAI_SIMD=\"sse9\": the levels are avx512, avx2, neon and scalar"),
        "{err}"
    );
}

#[test]
fn serve_refuses_a_folder_without_the_page_and_a_bad_address() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_str().unwrap();
    let err = fails(&["serve", dir]);
    assert!(
        err.contains("no index.html: build the page first (web/build.sh)"),
        "{err}"
    );
    let err = fails(&["serve", &format!("{dir}/nothing")]);
    assert!(err.contains("nothing"), "{err}");
    std::fs::write(tmp.path().join("index.html"), "<p>").unwrap();
    let err = fails(&["serve", dir, "--addr", "127.0.0.1:notaport"]);
    assert!(err.contains("cannot listen on 127.0.0.1:notaport"), "{err}");
}
