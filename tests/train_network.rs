//! CPU smoke training of the feature Q-networks on ndarray, in each learning mode: runs end to
//! end, a stopped and resumed run equals one left alone, same seed same run, and a checkpoint of
//! another agent is refused.

use std::path::Path;

use flapai::agents::net::{LearnMode, NetConfig};
use flapai::agents::{AgentKind, FeatureScale};
use flapai::config::RunConfig;
use flapai::metrics::{DeterministicRow, deterministic_rows};
use flapai::model::BackendKind;
use flapai::timing::{Part, Timings};
use flapai::train::{Length, train_new, train_resume};

fn small(agent: AgentKind, mode: LearnMode, episodes: u64) -> RunConfig {
    let mut c = RunConfig::new(agent);
    *c.net_mut().unwrap() = NetConfig {
        mode,
        backend: BackendKind::Ndarray,
        gamma: 0.99,
        learning_starts: 100,
        target_every: 50,
        epsilon_steps: 2_000,
        ..NetConfig::default()
    };
    c.schedule.episodes = episodes;
    c.checkpoints.every = 10;
    c.evaluation.episodes = 4;
    c.evaluation.max_score = 5;
    c
}

/// `config` with its network part changed by `f`.
fn net(mut config: RunConfig, f: impl FnOnce(&mut NetConfig)) -> RunConfig {
    f(config.net_mut().unwrap());
    config
}

/// `config` trained for `n` episodes.
fn episodes(mut config: RunConfig, n: u64) -> RunConfig {
    config.schedule.episodes = n;
    config
}

fn rows(dir: &Path) -> Vec<DeterministicRow> {
    deterministic_rows(dir).unwrap()
}

#[test]
fn every_mode_trains_and_resumes_exactly() {
    for (agent, mode, scale) in [
        (AgentKind::Ffnn, LearnMode::Ebu, FeatureScale::Screen),
        (AgentKind::Ffnn, LearnMode::Ebu, FeatureScale::Gap),
        (AgentKind::Ffnn, LearnMode::Ebu, FeatureScale::Clipped),
        (AgentKind::Ffnn, LearnMode::Dqn, FeatureScale::Screen),
        (AgentKind::Linear, LearnMode::Paper, FeatureScale::Screen),
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let (whole, split) = (tmp.path().join("whole"), tmp.path().join("split"));
        // With a learning-rate schedule, which a resume must pick up where it was.
        let config = net(small(agent, mode, 40), |n| {
            n.lr_final = Some(1e-4);
            n.lr_steps = 2_000;
            n.feature_scale = scale;
            // Advantage learning rides with the gap scale (both EBU on features).
            if scale == FeatureScale::Gap {
                n.advantage_alpha = 0.9;
            }
        });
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
        train_new(&episodes(config.clone(), 25), &split, false).unwrap();
        std::fs::remove_file(split.join("checkpoints/episode-00000025.ckpt")).unwrap();
        train_resume(&split, Length::episodes(40), false).unwrap();
        assert_eq!(r, rows(&split), "{agent:?} {mode:?}");
    }
}

/// Two runs that differ only in where the learning rate decays to: different losses (the
/// schedule reaches Adam, not only the metrics), from the first episode with updates on.
#[test]
fn the_learning_rate_schedule_reaches_the_optimizer() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |end: f64, name: &str| {
        let config = net(small(AgentKind::Ffnn, LearnMode::Dqn, 20), |n| {
            n.lr_final = Some(end);
            n.lr_steps = 500;
        });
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
    use flapai::agents::AnyPolicy;
    use flapai::agents::net::PolicyNet;
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let config = net(small(AgentKind::Ffnn, LearnMode::Dqn, 20), |n| {
        n.target_tau = 0.05
    });
    train_new(&config, &run, false).unwrap();
    let q = |path: &Path, net| {
        let loaded = flapai::run::load_policy(path, net).unwrap();
        match loaded.policy {
            AnyPolicy::Net(p) => (
                p.q_values_f32(&[0.3, 0.5, 0.1, 0.7, 0.2, 0.4], 2),
                loaded.config.net().unwrap().clone(),
            ),
            _ => panic!("not a network"),
        }
    };
    let (online, c) = q(&run, None);
    assert_eq!(c.policy_net, PolicyNet::Online);
    let (target, c) = q(&run, Some(PolicyNet::Target));
    assert_eq!(c.policy_net, PolicyNet::Target);
    assert_ne!(online, target);
    let out = tmp.path().join("exported");
    flapai::run::export(&run, &out, Some(PolicyNet::Target)).unwrap();
    assert_eq!(q(&out, None).0, target);
    // An exported checkpoint holds one network: asking for its target again is refused, and
    // leaves no folder behind.
    let again = tmp.path().join("again");
    let err = flapai::run::export(&out, &again, Some(PolicyNet::Target)).unwrap_err();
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
    let err = train_resume(&ffnn, Length::episodes(20), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("episode-00000010.ckpt") && err.contains("linear"),
        "{err}"
    );
    // A tabular checkpoint is another kind altogether.
    let tab = tmp.path().join("tab");
    let mut tabular = RunConfig::default();
    tabular.schedule.episodes = 10;
    tabular.checkpoints.every = 10;
    tabular.evaluation.episodes = 2;
    train_new(&tabular, &tab, false).unwrap();
    std::fs::copy(tab.join(ck), ffnn.join(ck)).unwrap();
    let err = train_resume(&ffnn, Length::episodes(20), false)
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
        let mut config = net(small(AgentKind::Cnn, mode, 8), |n| {
            n.batch_size = 4;
            n.train_every = 8;
            n.frames = 2;
            n.learning_starts = 50;
        });
        config.checkpoints.every = 2;
        config.evaluation.episodes = 2;
        config.evaluation.max_score = 1;
        // The paper's mode learns after each episode from every transition: keep it short.
        let n = if mode == LearnMode::Paper { 4 } else { 6 };
        let config = episodes(config, n);
        train_new(&config, &whole, false).unwrap();
        let r = rows(&whole);
        assert!(
            r.iter().any(|row| row.8.is_some()),
            "{mode:?}: no update was made"
        );
        // Where its time went (this test process's other runs are in the totals too: one run
        // a process is what they measure).
        let t = Timings::read(&whole).unwrap().expect("timings.json");
        let mut parts = vec![Part::Act, Part::Game, Part::Memory, Part::Update];
        parts.extend([Part::Protocol, Part::Checkpoint, Part::Logging]);
        if mode == LearnMode::Ebu {
            parts.push(Part::Targets);
        }
        for part in parts {
            assert!(t.of(part) > 0.0, "{mode:?}: no time in {part:?}: {t:?}");
        }
        train_new(&episodes(config.clone(), n - 1), &split, false).unwrap();
        // Stopped after an odd episode: its final checkpoint goes, the one before it stays.
        let stopped = format!("checkpoints/episode-{:08}.ckpt", n - 1);
        std::fs::remove_file(split.join(stopped)).unwrap();
        let before = Timings::read(&split).unwrap().expect("timings.json");
        train_resume(&split, Length::episodes(n), false).unwrap();
        assert_eq!(r, rows(&split), "{mode:?}");
        let after = Timings::read(&split).unwrap().expect("timings.json");
        assert!(
            after.of(Part::Update) > before.of(Part::Update),
            "{mode:?}: {after:?}"
        );
    }
}

/// A small CNN run changed by `variant`, trained whole and stopped and resumed, beside the run
/// without the change, in `tmp`: asserts the resumed run equals the whole one and that the
/// change changed what it learns (`what` names it). Returns the changed and the plain run's
/// folders.
fn a_cnn_variant_resumes_exactly(
    tmp: &Path,
    variant: impl FnOnce(&mut NetConfig),
    what: &str,
) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut plain = net(small(AgentKind::Cnn, LearnMode::Ebu, 6), |n| {
        n.batch_size = 4;
        n.train_every = 8;
        n.learning_starts = 50;
    });
    plain.checkpoints.every = 2;
    plain.evaluation.episodes = 2;
    plain.evaluation.max_score = 1;
    let config = net(plain.clone(), variant);
    let (whole, split, unchanged) = (tmp.join("whole"), tmp.join("split"), tmp.join("plain"));
    train_new(&config, &whole, false).unwrap();
    let r = rows(&whole);
    assert!(
        r.iter().any(|row| row.8.is_some()),
        "{what}: no update was made"
    );
    train_new(&episodes(config.clone(), 5), &split, false).unwrap();
    std::fs::remove_file(split.join("checkpoints/episode-00000005.ckpt")).unwrap();
    train_resume(&split, Length::episodes(6), false).unwrap();
    assert_eq!(r, rows(&split), "{what}: the resumed run differs");
    train_new(&plain, &unchanged, false).unwrap();
    let losses = |rows: &[DeterministicRow]| rows.iter().map(|row| row.8).collect::<Vec<_>>();
    assert_ne!(
        losses(&r),
        losses(&rows(&unchanged)),
        "{what} changed nothing"
    );
    (whole, unchanged)
}

/// The CNN with random-shift augmentation: a run stopped and resumed equals one left alone
/// (the shifts are drawn from the run's counters, not from a generator), and the shifts change
/// what it learns.
#[test]
fn the_cnn_with_shifted_frames_resumes_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    a_cnn_variant_resumes_exactly(tmp.path(), |n| n.augment_shift = 4, "the shift");
}

/// The CNN on frames pooled by 2 (40 x 40): a run stopped and resumed equals one left alone,
/// the pool changes what it learns, and its checkpoint holds the pooled network (1568 inputs
/// to the dense layer, not 9248) and loads as one.
#[test]
fn the_cnn_on_pooled_frames_resumes_exactly() {
    let tmp = tempfile::tempdir().unwrap();
    let (pooled, plain) =
        a_cnn_variant_resumes_exactly(tmp.path(), |n| n.frame_pool = 2, "the pool");
    let weights = |dir: &Path| {
        use burn::module::Module;
        let loaded = flapai::run::load_policy(dir, None).unwrap();
        let pool = loaded.config.net().unwrap().frame_pool;
        match loaded.policy {
            flapai::agents::AnyPolicy::Net(p) => (pool, p.model.num_params()),
            _ => panic!("not a network"),
        }
    };
    // conv1 2 x 16 x 5 x 5 + 16, conv2 16 x 32 x 5 x 5 + 32, the dense layer 1568 x 2 + 2.
    let trunk = 2 * 16 * 25 + 16 + 16 * 32 * 25 + 32;
    assert_eq!(weights(&pooled), (2, trunk + 1568 * 2 + 2));
    assert_eq!(weights(&plain), (1, trunk + 9248 * 2 + 2));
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
        let config = net(small(agent, mode, 40), |n| n.envs = 4);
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
            let stop = episodes(config.clone(), 25);
            train_new(&stop, &split, false).unwrap();
            if drop_last {
                let run = flapai::run::RunDir::open(&split).unwrap().0;
                let (_, last) = run.latest_checkpoint().unwrap().unwrap();
                std::fs::remove_file(last).unwrap();
            }
            train_resume(&split, Length::episodes(40), false).unwrap();
            assert_eq!(r, rows(&split), "{agent:?} {mode:?} drop_last={drop_last}");
        }
    }
}

/// A run that skips frames keeps skipping them across a resume in the middle of its games (a
/// checkpoint's games do not hold the frame skip: the run's config gives it back), and its
/// config says so; a run of every frame leaves the key out.
#[test]
fn a_frame_skipping_run_resumes_exactly_mid_game() {
    let tmp = tempfile::tempdir().unwrap();
    let every = net(small(AgentKind::Ffnn, LearnMode::Ebu, 40), |n| n.envs = 4);
    let mut config = every.clone();
    config.env.frame_skip = 3;
    let whole = tmp.path().join("whole");
    train_new(&config, &whole, false).unwrap();
    let r = rows(&whole);
    let split = tmp.path().join("split");
    train_new(&episodes(config.clone(), 25), &split, false).unwrap();
    train_resume(&split, Length::episodes(40), false).unwrap();
    assert_eq!(r, rows(&split));
    let every_dir = tmp.path().join("every");
    train_new(&every, &every_dir, false).unwrap();
    assert_ne!(r, rows(&every_dir), "the frame skip changed nothing");
    let config_json = |dir: &Path| std::fs::read_to_string(dir.join("config.json")).unwrap();
    assert!(config_json(&whole).contains("\"frame_skip\": 3"));
    assert!(!config_json(&every_dir).contains("frame_skip"));
}

/// A run of `--total-steps` ends at the first episode end where its finished episodes have
/// played that many env steps (with several envs too: episodes that ended in the same step wait
/// in the checkpoint), and one extended to a longer length equals one asked for it at once.
#[test]
fn a_run_of_total_steps_ends_there_and_extends_exactly() {
    for envs in [1, 4] {
        let tmp = tempfile::tempdir().unwrap();
        let mut config = net(small(AgentKind::Ffnn, LearnMode::Ebu, 1_000_000), |n| {
            n.envs = envs
        });
        config.schedule.total_steps = Some(3_000);
        let whole = tmp.path().join("whole");
        let out = train_new(&config, &whole, false).unwrap();
        let r = rows(&whole);
        let played: Vec<u64> = r
            .iter()
            .scan(0, |sum, row| {
                *sum += row.1;
                Some(*sum)
            })
            .collect();
        let n = r.len();
        assert!(n > 2, "envs {envs}: {n} episodes");
        assert!(
            played[n - 1] >= 3_000 && played[n - 2] < 3_000,
            "envs {envs}: {played:?}"
        );
        assert_eq!(out.episodes, n as u64);
        let split = tmp.path().join("split");
        let mut short = config.clone();
        short.schedule.total_steps = Some(1_200);
        train_new(&short, &split, false).unwrap();
        let first = rows(&split).len();
        assert!(first < n, "envs {envs}: the short run is shorter");
        let length = Length {
            total_steps: Some(3_000),
            ..Length::default()
        };
        let resumed = train_resume(&split, length, false).unwrap();
        assert_eq!(r, rows(&split), "envs {envs}");
        assert_eq!(resumed.episodes, n as u64);
        // The run's config now says how long it is: a plain resume plays nothing more.
        train_resume(&split, Length::default(), false).unwrap();
        assert_eq!(
            r,
            rows(&split),
            "envs {envs}: a finished run stays finished"
        );
    }
}

#[test]
fn envs_play_their_own_courses() {
    let tmp = tempfile::tempdir().unwrap();
    let one = tmp.path().join("one");
    let four = tmp.path().join("four");
    let base = small(AgentKind::Ffnn, LearnMode::Ebu, 12);
    train_new(&base, &one, false).unwrap();
    train_new(&net(base, |n| n.envs = 4), &four, false).unwrap();
    assert_ne!(
        rows(&one),
        rows(&four),
        "four envs are not one env four times"
    );
}
