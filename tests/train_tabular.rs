//! Tabular training: resume equals an uninterrupted run, same seed same run, learning happens,
//! and bad run folders and checkpoints are clear errors.

use std::path::Path;

use flapai::agents::{AgentKind, AnyPolicy};
use flapai::config::RunConfig;
use flapai::metrics::read_rows;
use flapai::train::{Length, train_new, train_resume};

fn small(agent: AgentKind, episodes: u64) -> RunConfig {
    let mut c = RunConfig::new(agent);
    c.schedule.episodes = episodes;
    c.checkpoints.every = 50;
    c.evaluation.episodes = 10;
    c.evaluation.max_score = 50;
    c
}

/// `config` trained for `n` episodes.
fn episodes(mut config: RunConfig, n: u64) -> RunConfig {
    config.schedule.episodes = n;
    config
}

fn deterministic(dir: &Path) -> Vec<flapai::metrics::DeterministicRow> {
    flapai::metrics::deterministic_rows(dir).unwrap()
}

fn table(dir: &Path) -> Vec<(u64, [f64; 2])> {
    match flapai::run::load_policy(dir, None).unwrap().policy {
        AnyPolicy::Tabular(t) => t.table.to_sorted_vec(),
        _ => Vec::new(),
    }
}

/// A kill in the middle of writing a metrics row, right after a checkpoint, leaves a
/// half-written last line; the resume must cut it off, not append the next row onto it.
#[test]
fn a_half_written_metrics_line_is_cut_off_on_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
    let config = small(AgentKind::Qlearning, 300);
    train_new(&config, &whole, false).unwrap();
    let first = episodes(config.clone(), 150);
    train_new(&first, &split, false).unwrap();
    use std::io::Write;
    for file in ["metrics.csv", "eval.csv"] {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(split.join(file))
            .unwrap();
        f.write_all(b"151,37,0,1.5").unwrap();
    }
    train_resume(&split, Length::episodes(300), false).unwrap();
    assert_eq!(deterministic(&whole), deterministic(&split));
    // eval.csv: the end-of-run evaluations of both commands (150 and 300), every line whole.
    let evals = read_rows::<flapai::metrics::EvalRow>(&split.join("eval.csv")).unwrap();
    let episodes: Vec<u64> = evals.iter().map(|r| r.episode).collect();
    assert_eq!(episodes, [150, 300]);
    let text = std::fs::read_to_string(split.join("eval.csv")).unwrap();
    assert_eq!(text.lines().count(), 3, "{text}");
}

#[test]
fn a_stopped_and_resumed_run_equals_one_left_alone() {
    for agent in [AgentKind::Qlearning, AgentKind::Sarsa, AgentKind::Random] {
        let tmp = tempfile::tempdir().unwrap();
        let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
        let mut config = small(agent, 400);
        config.tabular_mut().unwrap().epsilon = 0.05;
        train_new(&config, &whole, false).unwrap();
        // Stop after 170 episodes (the last checkpoint is at 150, rows 151..170 are written
        // after it, as a crash would leave them), then resume to 400.
        train_new(&episodes(config.clone(), 170), &split, false).unwrap();
        std::fs::remove_file(split.join("checkpoints/episode-00000170.ckpt")).unwrap();
        let out = train_resume(&split, Length::episodes(400), false).unwrap();
        assert_eq!(out.episodes, 400);
        assert_eq!(deterministic(&whole), deterministic(&split), "{agent:?}");
        assert_eq!(table(&whole), table(&split), "{agent:?}: the same Q-table");
    }
}

#[test]
fn same_seed_same_run_other_seed_other_run() {
    let tmp = tempfile::tempdir().unwrap();
    let config = small(AgentKind::Qlearning, 200);
    let a = train_new(&config, &tmp.path().join("a"), false).unwrap();
    let b = train_new(&config, &tmp.path().join("b"), false).unwrap();
    assert_eq!(
        deterministic(&tmp.path().join("a")),
        deterministic(&tmp.path().join("b"))
    );
    assert_eq!(a.eval.unwrap().scores, b.eval.unwrap().scores);
    let other = RunConfig { seed: 1, ..config };
    train_new(&other, &tmp.path().join("c"), false).unwrap();
    assert_ne!(
        deterministic(&tmp.path().join("a")),
        deterministic(&tmp.path().join("c"))
    );
}

#[test]
fn q_learning_learns_to_pass_pipes() {
    // A random agent almost never scores; 4000 episodes of the default Q-learning pass tens of
    // pipes (evaluation capped at 50).
    let tmp = tempfile::tempdir().unwrap();
    let learned = train_new(
        &small(AgentKind::Qlearning, 4000),
        &tmp.path().join("q"),
        false,
    )
    .unwrap()
    .eval
    .unwrap();
    let random = train_new(&small(AgentKind::Random, 10), &tmp.path().join("r"), false)
        .unwrap()
        .eval
        .unwrap();
    assert!(random.mean < 1.0, "random mean {}", random.mean);
    assert!(learned.mean > 10.0, "Q-learning mean {}", learned.mean);
    assert!(learned.max >= 20, "Q-learning max {}", learned.max);
}

#[test]
fn an_existing_run_folder_is_refused_and_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    train_new(&small(AgentKind::Qlearning, 60), &dir, false).unwrap();
    let before = std::fs::read(dir.join("metrics.csv")).unwrap();
    let err = train_new(&small(AgentKind::Qlearning, 60), &dir, false).unwrap_err();
    assert!(err.to_string().contains("the folder exists"), "{err}");
    assert_eq!(std::fs::read(dir.join("metrics.csv")).unwrap(), before);
}

#[test]
fn resuming_a_folder_without_a_run_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let err = train_resume(&tmp.path().join("nothing"), Length::default(), false).unwrap_err();
    assert!(err.to_string().contains("no such run folder"), "{err}");
    let err = train_resume(tmp.path(), Length::default(), false).unwrap_err();
    assert!(err.to_string().contains("not a flapai run folder"), "{err}");
}

#[test]
fn a_damaged_or_foreign_checkpoint_is_named_and_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    train_new(&small(AgentKind::Qlearning, 100), &dir, false).unwrap();
    let ckpt = dir.join("checkpoints/episode-00000100.ckpt");
    let good = std::fs::read(&ckpt).unwrap();

    std::fs::write(&ckpt, &good[..good.len() / 2]).unwrap();
    let err = train_resume(&dir, Length::episodes(200), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("episode-00000100.ckpt") && err.contains("truncated"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        &good[..good.len() / 2],
        "left as it was"
    );

    // A SARSA checkpoint in a Q-learning run.
    let other = tmp.path().join("sarsa");
    train_new(&small(AgentKind::Sarsa, 100), &other, false).unwrap();
    std::fs::copy(other.join("checkpoints/episode-00000100.ckpt"), &ckpt).unwrap();
    let err = train_resume(&dir, Length::episodes(200), false)
        .unwrap_err()
        .to_string();
    assert!(err.contains("holds a sarsa agent"), "{err}");
}

#[test]
fn the_best_model_is_kept_beside_the_latest() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let mut config = small(AgentKind::Qlearning, 2000);
    config.evaluation.every = 500;
    train_new(&config, &dir, false).unwrap();
    let evals: Vec<flapai::metrics::EvalRow> = read_rows(&dir.join("eval.csv")).unwrap();
    // Four periodic evaluations (the last episode's included), then the final one.
    assert_eq!(
        evals.iter().map(|e| e.episode).collect::<Vec<_>>(),
        [500, 1000, 1500, 2000, 2000]
    );
    let best = dir.join("checkpoints/best.ckpt");
    let episode = flapai::run::load_policy(&best, None).unwrap().episode;
    let best_mean = evals[..4].iter().map(|e| e.mean).fold(f64::MIN, f64::max);
    let picked = evals.iter().find(|e| e.episode == episode).unwrap();
    assert_eq!(
        picked.mean, best_mean,
        "best.ckpt is the best periodic evaluation's model"
    );
    // The newest regular checkpoint is still what eval and resume use.
    assert_eq!(flapai::run::load_policy(&dir, None).unwrap().episode, 2000);
    // An end that is no multiple of the evaluations' interval (an episode count, or wherever
    // --total-steps fell) is validated too.
    for (name, episodes, steps) in [("odd", 1250, None), ("steps", 1_000_000, Some(70_000))] {
        let mut config = config.clone();
        (config.schedule.episodes, config.schedule.total_steps) = (episodes, steps);
        let out = train_new(&config, &tmp.path().join(name), false).unwrap();
        let evals: Vec<flapai::metrics::EvalRow> =
            read_rows(&tmp.path().join(name).join("eval.csv")).unwrap();
        let (n, k) = (out.episodes, evals.len());
        assert!(n % 500 != 0, "{name}: ends at {n}");
        assert_eq!(
            evals[k - 3..].iter().map(|e| e.episode).collect::<Vec<_>>(),
            [n / 500 * 500, n, n],
            "{name}"
        );
        assert_eq!(
            evals[k - 2].first_course,
            Some(flapai::eval::VALIDATION_SEED_BASE),
            "{name}"
        );
    }
}

/// Periodic evaluations play the validation block and choose `best.ckpt` there (the last
/// episode's model is one of them); the final one plays the protocol's courses; `eval` of the run
/// takes `best.ckpt` and says so.
#[test]
fn the_best_model_is_chosen_on_validation_courses_and_reported_on_the_protocols() {
    use flapai::eval::{EVAL_SEED_BASE, VALIDATION_SEED_BASE};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let mut config = small(AgentKind::Qlearning, 600);
    config.evaluation.every = 200;
    train_new(&config, &dir, false).unwrap();
    let evals: Vec<flapai::metrics::EvalRow> = read_rows(&dir.join("eval.csv")).unwrap();
    let courses: Vec<(u64, Option<u64>)> =
        evals.iter().map(|e| (e.episode, e.first_course)).collect();
    assert_eq!(
        courses,
        [
            (200, Some(VALIDATION_SEED_BASE)),
            (400, Some(VALIDATION_SEED_BASE)),
            (600, Some(VALIDATION_SEED_BASE)),
            (600, Some(EVAL_SEED_BASE))
        ]
    );
    // The first of the best (a later evaluation replaces it only when strictly better).
    let top = evals[..3].iter().map(|e| e.mean).fold(f64::MIN, f64::max);
    let best = evals[..3].iter().find(|e| e.mean == top).unwrap().episode;
    let chosen = flapai::run::load_chosen(&dir, None).unwrap();
    assert_eq!(chosen.episode, best);
    assert_eq!(
        chosen.choice,
        flapai::run::Choice::Best {
            first_course: VALIDATION_SEED_BASE
        }
    );
    assert!(chosen.choice.describe().contains("validation courses"));
    // Without periodic evaluations, the newest checkpoint.
    let plain = tmp.path().join("plain");
    train_new(&small(AgentKind::Qlearning, 100), &plain, false).unwrap();
    let chosen = flapai::run::load_chosen(&plain, None).unwrap();
    assert_eq!(
        (chosen.episode, chosen.choice),
        (100, flapai::run::Choice::Newest)
    );
}
