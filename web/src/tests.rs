//! The page's Rust side against the command line's: the same agents, scores, games and training.

use std::path::{Path, PathBuf};

use flapai::config::Preset;
use flapai::sim::{Action, Physics};

use super::*;

/// The repository's folder.
fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// An exported agent's two files, as the page gets them.
fn exported(folder: &str) -> Agent {
    let dir = repo().join(folder);
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let checkpoints = dir.join("checkpoints");
    let ckpt = std::fs::read_dir(&checkpoints)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "ckpt"))
        .unwrap();
    Agent::from_files(&config, &std::fs::read(ckpt).unwrap(), folder).unwrap()
}

#[test]
fn each_shipped_agent_scores_on_a_course_what_flapai_eval_gives() {
    for (folder, cap) in [
        ("checkpoints/pretrained/solved", 60),
        ("checkpoints/pretrained/ffnn", 60),
        ("checkpoints/pretrained/cnn", 8),
    ] {
        let agent = exported(folder);
        let loaded = flapai::run::load_chosen(&repo().join(folder), None).unwrap();
        let report = evaluate(
            &loaded.policy,
            &loaded.config.train_env(),
            protocol_course(0),
            3,
            cap,
        );
        for k in 0..3 {
            let score = agent.score_on(k, cap);
            assert_eq!(score, report.scores[k as usize], "{folder}, course {k}");
            // Step by step, as the page shows it, to the same end (the cap is 10,000 there:
            // played only for the table, which is fast).
            if folder.contains("solved") {
                continue;
            }
            let mut watch = agent.watch(k);
            while !watch.step() && watch.score() < cap {}
            assert_eq!(
                watch.score(),
                score.min(cap),
                "{folder}, course {k}, step by step"
            );
        }
    }
}

#[test]
fn a_person_s_game_is_flapai_trace_s() {
    let actions: Vec<Action> = (0..90)
        .map(|t| {
            if t % 17 == 3 {
                Action::Flap
            } else {
                Action::Idle
            }
        })
        .collect();
    let mut out = Vec::new();
    flapai::trace::run(Physics::Ple, None, 11, &actions, &mut out).unwrap();
    let trace: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let mut game = Game::new(11);
    for (line, &a) in trace.iter().zip(&actions) {
        game.step(a == Action::Flap);
        assert_eq!(game.bird_y(), line["y"].as_f64().unwrap());
        assert_eq!(u64::from(game.score()), line["score"].as_u64().unwrap());
    }
    assert_eq!(game.picture().len(), (WIDTH * HEIGHT * 4) as usize);
}

#[test]
fn the_page_trains_the_paper_s_recipe_to_flapai_train_s_figure() {
    let mut trainer = Trainer::of(Preset::Paper, 0).unwrap();
    let mut scores = Vec::new();
    while trainer.episode() < trainer.episodes() {
        scores.extend(trainer.train(1000).unwrap());
    }
    assert_eq!(scores.len(), 8000);
    let page: serde_json::Value = serde_json::from_str(&trainer.evaluate()).unwrap();

    let dir = tempfile_dir("paper");
    let cli = flapai::train::train_new(&Preset::Paper.config(), &dir, false).unwrap();
    let cli = cli.eval.unwrap();
    assert_eq!(page["mean"].as_f64().unwrap(), cli.mean);
    assert_eq!(page["max"].as_u64().unwrap(), u64::from(cli.max));
    assert!(
        cli.mean > 209.298,
        "the paper's best row is 209.298; flapai's {}",
        cli.mean
    );

    // What the worker hands the page plays as the command line's own files do.
    let agent = Agent::from_files(
        &trainer.config_json(),
        &trainer.checkpoint().unwrap(),
        "page",
    )
    .unwrap();
    let from_disk = flapai::run::load_policy(&dir, None).unwrap();
    let disk = evaluate(
        &from_disk.policy,
        &from_disk.config.train_env(),
        protocol_course(0),
        4,
        300,
    );
    for k in 0..4 {
        assert_eq!(agent.score_on(k, 300), disk.scores[k as usize]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_page_trains_the_solved_recipe_episode_for_episode_as_flapai_train() {
    let mut trainer = Trainer::of(Preset::Solved, 3).unwrap();
    let page = trainer.train(400).unwrap();
    let mut config = Preset::Solved.config();
    config.seed = 3;
    config.schedule.episodes = 400;
    (config.evaluation.episodes, config.evaluation.max_score) = (2, 10);
    let dir = tempfile_dir("solved");
    flapai::train::train_new(&config, &dir, false).unwrap();
    let rows: Vec<flapai::metrics::EpisodeRow> =
        flapai::metrics::read_rows(&dir.join(flapai::run::METRICS_FILE)).unwrap();
    let cli: Vec<u32> = rows.iter().map(|r| r.score).collect();
    assert_eq!(page, cli);
    assert!(
        page.iter().any(|&s| s > 0),
        "it learned nothing in 400 episodes"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_files_are_refused_with_their_name() {
    let dir = repo().join("checkpoints/pretrained/ffnn");
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap();
    let Err(e) = Agent::from_files(&config, b"not a checkpoint at all, not at all", "mine") else {
        panic!("garbage loaded");
    };
    let e = e.to_string();
    assert!(
        e.contains("mine/checkpoints") && e.contains("not a flapai checkpoint"),
        "{e}"
    );
    let Err(e) = Agent::from_files("{", &[], "mine") else {
        panic!("a broken config.json loaded");
    };
    assert!(e.to_string().contains("mine/config.json"), "{e}");
    let Err(e) = Trainer::of(Preset::Ffnn, 0) else {
        panic!("a network recipe was taken for the page");
    };
    assert!(e.to_string().contains("only the tabular recipes"), "{e}");
}

/// A new, empty folder of this test process's own, for the test `name`.
fn tempfile_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("flapai-web-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}
