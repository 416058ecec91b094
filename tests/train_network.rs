//! CPU smoke training of the feature Q-networks on ndarray, in each learning mode: runs end to
//! end, a stopped and resumed run equals one left alone, same seed same run, and a checkpoint of
//! another agent is refused.

use std::path::Path;

use flapai::config::{AgentKind, LearnMode, TrainConfig};
use flapai::metrics::{DeterministicRow, deterministic_rows};
use flapai::model::BackendKind;
use flapai::train::{train_new, train_resume};

fn small(agent: AgentKind, mode: LearnMode, episodes: u64) -> TrainConfig {
    TrainConfig {
        agent,
        mode,
        backend: BackendKind::Ndarray,
        episodes,
        gamma: 0.99,
        learning_starts: 100,
        target_every: 50,
        epsilon_steps: 2_000,
        checkpoint_every: 10,
        eval_episodes: 4,
        eval_max_score: 5,
        ..TrainConfig::default()
    }
}

fn rows(dir: &Path) -> Vec<DeterministicRow> {
    deterministic_rows(dir).unwrap()
}

#[test]
fn every_mode_trains_and_resumes_exactly() {
    for (agent, mode) in [
        (AgentKind::Ffnn, LearnMode::Ebu),
        (AgentKind::Ffnn, LearnMode::Dqn),
        (AgentKind::Linear, LearnMode::Paper),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
        // With a learning-rate schedule, which a resume must pick up where it was.
        let config = TrainConfig {
            net_lr_final: Some(1e-4),
            net_lr_steps: 2_000,
            ..small(agent, mode, 40)
        };
        let out = train_new(&config, &whole, false).unwrap();
        assert_eq!(out.episodes, 40);
        let r = rows(&whole);
        assert!(
            r.first().unwrap().5 != r.last().unwrap().5,
            "{agent:?} {mode:?}: the learning rate never moved"
        );
        assert!(
            r.iter().any(|row| row.8.is_some()),
            "{agent:?} {mode:?}: no update was made"
        );
        // Stop after 25 (last checkpoint at 20), drop the checkpoint at 25, resume to 40.
        train_new(
            &TrainConfig {
                episodes: 25,
                ..config.clone()
            },
            &split,
            false,
        )
        .unwrap();
        std::fs::remove_file(split.join("checkpoints/episode-00000025.ckpt")).unwrap();
        train_resume(&split, Some(40), false).unwrap();
        assert_eq!(r, rows(&split), "{agent:?} {mode:?}");
    }
}

/// Two runs that differ only in where the learning rate decays to: different losses (the
/// schedule reaches Adam, not only the metrics), from the first episode with updates on.
#[test]
fn the_learning_rate_schedule_reaches_the_optimizer() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |end: f64, name: &str| {
        let config = TrainConfig {
            net_lr_final: Some(end),
            net_lr_steps: 500,
            ..small(AgentKind::Ffnn, LearnMode::Dqn, 20)
        };
        train_new(&config, &tmp.path().join(name), false).unwrap();
        let losses: Vec<Option<u64>> = rows(&tmp.path().join(name)).iter().map(|r| r.8).collect();
        losses
    };
    let (slow, fast) = (run(1e-6, "slow"), run(1e-2, "fast"));
    let first = slow
        .iter()
        .position(Option::is_some)
        .expect("an update was made");
    assert_eq!(slow[..first], fast[..first]);
    assert_ne!(slow[first], fast[first]);
}

/// `--network target` plays the target network: `eval` of it, and an export of it, which holds it
/// as the only network; the online one differs (soft target updates lag behind it).
#[test]
fn the_target_network_can_be_the_policy_and_exported() {
    use flapai::agent::Agent;
    use flapai::config::PolicyNet;
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let config = TrainConfig {
        target_tau: 0.05,
        ..small(AgentKind::Ffnn, LearnMode::Dqn, 20)
    };
    train_new(&config, &run, false).unwrap();
    let q = |path: &Path, net| match flapai::train::load_agent(path, net).unwrap() {
        (Agent::Net(p), config, _) => (p.q_values(&[0.3, 0.5, 0.1, 0.7, 0.2, 0.4], 2), config),
        _ => panic!("not a network"),
    };
    let (online, c) = q(&run, None);
    assert_eq!(c.policy_net, PolicyNet::Online);
    let (target, c) = q(&run, Some(PolicyNet::Target));
    assert_eq!(c.policy_net, PolicyNet::Target);
    assert_ne!(online, target);
    let out = tmp.path().join("exported");
    flapai::train::export(&run, &out, Some(PolicyNet::Target)).unwrap();
    assert_eq!(q(&out, None).0, target);
    // An exported checkpoint holds one network: asking for its target again is refused, and
    // leaves no folder behind.
    let again = tmp.path().join("again");
    let err = flapai::train::export(&out, &again, Some(PolicyNet::Target)).unwrap_err();
    assert!(err.to_string().contains("no target network"), "{err}");
    assert!(!again.exists());
}

#[test]
fn same_seed_same_network_run() {
    let tmp = tempfile::tempdir().unwrap();
    let config = small(AgentKind::Ffnn, LearnMode::Ebu, 20);
    let a = train_new(&config, &tmp.path().join("a"), false).unwrap();
    let b = train_new(&config, &tmp.path().join("b"), false).unwrap();
    assert_eq!(rows(&tmp.path().join("a")), rows(&tmp.path().join("b")));
    assert_eq!(a.eval.unwrap().scores, b.eval.unwrap().scores);
}

#[test]
fn a_checkpoint_of_another_agent_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (ffnn, linear) = (tmp.path().join("ffnn"), tmp.path().join("linear"));
    train_new(&small(AgentKind::Ffnn, LearnMode::Ebu, 10), &ffnn, false).unwrap();
    train_new(
        &small(AgentKind::Linear, LearnMode::Ebu, 10),
        &linear,
        false,
    )
    .unwrap();
    let ck = "checkpoints/episode-00000010.ckpt";
    std::fs::copy(linear.join(ck), ffnn.join(ck)).unwrap();
    let err = train_resume(&ffnn, Some(20), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("episode-00000010.ckpt") && err.contains("linear"),
        "{err}"
    );
    // A tabular checkpoint is another kind altogether.
    let tab = tmp.path().join("tab");
    train_new(
        &TrainConfig {
            episodes: 10,
            checkpoint_every: 10,
            eval_episodes: 2,
            ..Default::default()
        },
        &tab,
        false,
    )
    .unwrap();
    std::fs::copy(tab.join(ck), ffnn.join(ck)).unwrap();
    let err = train_resume(&ffnn, Some(20), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("a tabular checkpoint, but this run needs a network one"),
        "{err}"
    );
}

/// The CNN from frames, in each mode, small: it trains, and a run stopped, resumed from its
/// checkpoint (frame replay memory and EBU cursor included) equals one left alone.
#[test]
fn the_cnn_trains_from_frames_and_resumes_exactly() {
    for mode in [LearnMode::Ebu, LearnMode::Dqn, LearnMode::Paper] {
        let tmp = tempfile::tempdir().unwrap();
        let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
        let config = TrainConfig {
            batch_size: 4,
            train_every: 8,
            checkpoint_every: 2,
            eval_episodes: 2,
            eval_max_score: 1,
            frames: 2,
            learning_starts: 50,
            ..small(AgentKind::Cnn, mode, 8)
        };
        // The paper's mode learns after each episode from every transition: keep it short.
        let episodes = if mode == LearnMode::Paper { 4 } else { 6 };
        let config = TrainConfig { episodes, ..config };
        train_new(&config, &whole, false).unwrap();
        let r = rows(&whole);
        assert!(
            r.iter().any(|row| row.8.is_some()),
            "{mode:?}: no update was made"
        );
        train_new(
            &TrainConfig {
                episodes: episodes - 1,
                ..config.clone()
            },
            &split,
            false,
        )
        .unwrap();
        // Stopped after an odd episode: its final checkpoint goes, the one before it stays.
        let stopped = format!("checkpoints/episode-{:08}.ckpt", episodes - 1);
        std::fs::remove_file(split.join(stopped)).unwrap();
        train_resume(&split, Some(episodes), false).unwrap();
        assert_eq!(r, rows(&split), "{mode:?}");
    }
}

/// Several envs side by side: a run stopped mid-game (episodes that ended past the target wait
/// in the checkpoint) and resumed, from its last checkpoint or the one before, equals one left
/// alone.
#[test]
fn vectorized_runs_resume_exactly_mid_game() {
    for (agent, mode) in [
        (AgentKind::Ffnn, LearnMode::Ebu),
        (AgentKind::Ffnn, LearnMode::Dqn),
        (AgentKind::Linear, LearnMode::Paper),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let config = TrainConfig {
            envs: 4,
            ..small(agent, mode, 40)
        };
        let whole = tmp.path().join("whole");
        train_new(&config, &whole, false).unwrap();
        let r = rows(&whole);
        assert_eq!(r.len(), 40);
        assert!(
            r.iter().any(|row| row.8.is_some()),
            "{agent:?} {mode:?}: no update"
        );
        for drop_last in [false, true] {
            let split = tmp.path().join(format!("split-{drop_last}"));
            let stop = TrainConfig {
                episodes: 25,
                ..config.clone()
            };
            train_new(&stop, &split, false).unwrap();
            if drop_last {
                let run = flapai::run::RunDir::open(&split).unwrap().0;
                let (_, last) = run.latest_checkpoint().unwrap().unwrap();
                std::fs::remove_file(last).unwrap();
            }
            train_resume(&split, Some(40), false).unwrap();
            assert_eq!(r, rows(&split), "{agent:?} {mode:?} drop_last={drop_last}");
        }
    }
}

#[test]
fn envs_play_their_own_courses() {
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    let four = tmp.path().join("four");
    let base = small(AgentKind::Ffnn, LearnMode::Ebu, 12);
    train_new(&base, &one, false).unwrap();
    train_new(&TrainConfig { envs: 4, ..base }, &four, false).unwrap();
    assert_ne!(
        rows(&one),
        rows(&four),
        "four envs are not one env four times"
    );
}
