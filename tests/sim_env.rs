//! The env contract: an env checker, same-seed rollouts, limits, and the vectorized env.

use flapai::bench::random_actions;
use flapai::platform::simd::Level;
use flapai::sim::{
    Action, CourseSpec, Env, EnvConfig, FRAME_LEN, Physics, Rewards, Step, render_frame,
};
use flapai::vec_env::{Autoreset, VecEnv, VecOptions};

fn configs() -> Vec<EnvConfig> {
    [Physics::Ple, Physics::Classic]
        .map(|physics| EnvConfig {
            physics,
            ..EnvConfig::default()
        })
        .to_vec()
}

/// Plays `n` steps of a flap-with-probability-0.1 policy, resetting after each episode.
fn rollout(env: &mut Env, n: usize) -> Vec<Step> {
    let actions = random_actions(9);
    (0..n)
        .map(|k| {
            let s = env.step(actions[k % actions.len()]);
            if s.terminated || s.truncated {
                env.reset(None);
            }
            s
        })
        .collect()
}

#[test]
fn env_checker() {
    for config in configs() {
        let rewards = config.rewards;
        let mut env = Env::new(config.clone(), 5);
        let obs = env.reset(Some(5));
        assert!(obs.to_array().iter().all(|v| v.is_finite()));
        let mut episodes = 0;
        for s in rollout(&mut env, 20_000) {
            assert!(s.observation.to_array().iter().all(|v| v.is_finite()));
            assert!(s.observation.x_diff > 0.0, "the next pipe is always ahead");
            assert!(!(s.terminated && s.truncated));
            let expected = [rewards.alive, rewards.pipe, rewards.death];
            assert!(expected.contains(&s.reward), "reward {}", s.reward);
            assert_eq!(s.terminated, s.reward == rewards.death);
            episodes += s.terminated as u32;
        }
        assert!(
            episodes > 50,
            "{:?}: only {episodes} episodes",
            config.physics
        );
        // The features are the game state's.
        let st = env.game().state();
        let f = env.features();
        assert_eq!(f.x_diff, st.next_pipe_dist_to_player as f32);
        assert_eq!(f.y_diff, (st.next_pipe_bottom_y - st.player_y) as f32);
        assert_eq!(f.y_vel, st.player_vel as f32);
    }
}

#[test]
#[should_panic(expected = "call reset first")]
fn stepping_a_finished_episode_panics() {
    let mut env = Env::new(EnvConfig::default(), 0);
    while !env.step(Action::Idle).terminated {}
    env.step(Action::Idle);
}

#[test]
fn same_seed_same_rollout_and_other_seeds_differ() {
    for config in configs() {
        let mut a = Env::new(config.clone(), 11);
        let mut b = Env::new(config.clone(), 11);
        let (ra, rb) = (rollout(&mut a, 30_000), rollout(&mut b, 30_000));
        assert_eq!(ra, rb);
        assert_eq!(a.game(), b.game());
        let mut c = Env::new(config.clone(), 12);
        assert_ne!(ra, rollout(&mut c, 30_000));
        // Reseeding restarts the stream.
        a.reset(Some(11));
        let mut fresh = Env::new(config, 11);
        assert_eq!(a.game(), fresh.game());
        assert_eq!(rollout(&mut a, 1000), rollout(&mut fresh, 1000));
    }
}

#[test]
fn time_and_score_limits_truncate_not_terminate() {
    let config = EnvConfig {
        max_steps: Some(10),
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    for t in 1..=10 {
        let s = env.step(Action::Flap);
        assert_eq!((s.truncated, s.terminated), (t == 10, false), "step {t}");
    }
    // Hold the bird in the gap by flapping when low: score limit 1.
    let config = EnvConfig {
        max_score: Some(1),
        course: CourseSpec::List(vec![150; 10]),
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    let mut obs = env.features();
    loop {
        let s = env.step(flapai::demo::heuristic(obs, 30.0));
        obs = s.observation;
        assert!(
            !s.terminated,
            "the heuristic survives the first pipe of gap 150"
        );
        if s.truncated {
            assert_eq!(s.score, 1);
            assert_eq!(env.steps(), 66);
            break;
        }
    }
}

#[test]
fn a_list_course_that_runs_out_truncates() {
    let config = EnvConfig {
        course: CourseSpec::List(vec![150, 150, 150, 150]),
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    let mut obs = env.features();
    loop {
        let s = env.step(flapai::demo::heuristic(obs, 30.0));
        obs = s.observation;
        if s.truncated {
            // Recycles at 100 (gap 4) and 136 (gap 5: one too many).
            assert!(env.course_exhausted());
            assert_eq!(env.steps(), 136);
            break;
        }
        assert!(!s.terminated);
    }
}

#[test]
fn custom_rewards_are_paid() {
    let config = EnvConfig {
        rewards: Rewards {
            alive: 1.0,
            pipe: 10.0,
            death: -3.0,
        },
        ..EnvConfig::default()
    };
    let mut env = Env::new(config, 0);
    let mut total = 0.0;
    loop {
        let s = env.step(Action::Idle);
        total += s.reward;
        if s.terminated {
            break;
        }
    }
    assert_eq!(total, 32.0 - 3.0);
}

/// A step of a frame-skipping env is that many frames of an env that plays every frame, with
/// the same action, their rewards summed; a death or a limit ends it early.
#[test]
fn a_frame_skip_plays_its_frames_with_one_action() {
    let actions = random_actions(11);
    for physics in [Physics::Ple, Physics::Classic] {
        for skip in [2, 3] {
            let every = EnvConfig {
                physics,
                max_score: Some(3),
                ..EnvConfig::default()
            };
            let skipping = EnvConfig {
                frame_skip: skip,
                ..every.clone()
            };
            let (mut one, mut k) = (Env::new(every, 5), Env::new(skipping, 5));
            let (mut steps, mut ends) = (0, 0);
            for &action in actions.iter().take(3000) {
                let s = k.step(action);
                let (mut reward, mut frames) = (0.0, 0);
                let last = loop {
                    let f = one.step(action);
                    reward += f.reward;
                    frames += 1;
                    if frames == skip || f.terminated || f.truncated {
                        break f;
                    }
                };
                assert_eq!(
                    (s.observation, s.terminated, s.truncated, s.score),
                    (
                        last.observation,
                        last.terminated,
                        last.truncated,
                        last.score
                    ),
                    "{physics:?}, skip {skip}, step {steps}"
                );
                assert!((s.reward - reward).abs() < 1e-5, "{} vs {reward}", s.reward);
                assert_eq!(one.game(), k.game());
                steps += 1;
                if s.terminated || s.truncated {
                    ends += 1;
                    one.reset(None);
                    k.reset(None);
                    steps = 0;
                } else {
                    assert_eq!(k.steps(), steps);
                }
            }
            assert!(ends > 10, "{physics:?}, skip {skip}: {ends} episodes");
        }
    }
    let bad = EnvConfig {
        frame_skip: 0,
        ..EnvConfig::default()
    };
    let err = bad.check().unwrap_err().to_string();
    assert!(err.contains("frame skip"), "{err}");
}

/// The vectorized env must equal N envs stepped one by one, auto-reset included, on both its
/// sequential (little work per step) and its parallel path.
#[test]
fn vec_env_matches_independent_envs() {
    for (n, render) in [(7, true), (300, false), (2500, false), (260, true)] {
        let config = EnvConfig::default();
        let mut venv = VecEnv::new(&config, n, 40, render);
        let mut envs: Vec<Env> = (0..n)
            .map(|i| Env::new(config.clone(), 40 + i as u64))
            .collect();
        let actions = random_actions(4);
        let mut frame = vec![0u8; FRAME_LEN];
        let mut ended = 0;
        for t in 0..150 {
            let batch: Vec<Action> = (0..n)
                .map(|i| actions[(t * n + i) % actions.len()])
                .collect();
            venv.step(&batch);
            for (i, env) in envs.iter_mut().enumerate() {
                let s = env.step(batch[i]);
                assert_eq!(venv.rewards()[i], s.reward);
                assert_eq!(venv.terminated(i), s.terminated);
                if s.terminated || s.truncated {
                    assert_eq!(venv.final_features(i), s.observation);
                    if render {
                        render_frame(env.game(), &mut frame);
                        assert_eq!(venv.final_frame(i), &frame[..]);
                    }
                    env.reset(None);
                    ended += 1;
                }
                assert_eq!(
                    &venv.features()[i * 3..i * 3 + 3],
                    &env.features().to_array()
                );
                if render {
                    render_frame(env.game(), &mut frame);
                    assert_eq!(
                        &venv.frames()[i * FRAME_LEN..(i + 1) * FRAME_LEN],
                        &frame[..]
                    );
                }
            }
            for e in venv.ended() {
                assert!(venv.terminated(e.env) || venv.truncated(e.env));
            }
        }
        assert!(
            ended > n / 2,
            "auto-reset exercised: {ended} episodes ended"
        );
    }
}

#[test]
fn vec_env_reports_finished_episodes() {
    let mut venv = VecEnv::new(&EnvConfig::default(), 3, 0, false);
    let mut ends = vec![];
    for _ in 0..40 {
        venv.step(&[Action::Idle; 3]);
        ends.extend_from_slice(venv.ended());
    }
    // Doing nothing, each env dies at step 33 with score 0 and return 32 * 0.5 - 1000.
    assert_eq!(ends.len(), 3);
    for (i, e) in ends.iter().enumerate() {
        assert_eq!((e.env, e.score, e.steps, e.terminated), (i, 0, 33, true));
        assert_eq!(e.ret, 16.0 - 1000.0);
    }
}

/// Under each autoreset mode, with a stack of 3 frames, the vectorized env equals single envs
/// driven by Gymnasium's rules for that mode.
#[test]
fn vec_env_autoreset_modes_and_frame_stacks() {
    let (n, k) = (5, 3);
    let config = EnvConfig::default();
    let actions = random_actions(11);
    for mode in [
        Autoreset::NextStep,
        Autoreset::SameStep,
        Autoreset::Disabled,
    ] {
        let options = VecOptions {
            frames: k,
            autoreset: mode,
            threads: Some(2),
            ..VecOptions::default()
        };
        let mut venv = VecEnv::with_options(&config, n, 7, options);
        let mut envs: Vec<Env> = (0..n)
            .map(|i| Env::new(config.clone(), 7 + i as u64))
            .collect();
        // Each env's own stack, oldest first.
        let mut stacks: Vec<Vec<u8>> = envs.iter().map(|e| stack_of(e, k, None)).collect();
        let mut pending = vec![false; n];
        let mut ended = 0;
        for t in 0..200 {
            if mode == Autoreset::Disabled {
                for i in 0..n {
                    if envs[i].is_over() {
                        assert_eq!(venv.first_over(), Some(i));
                        envs[i].reset(None);
                        venv.reset(i, None);
                        stacks[i] = stack_of(&envs[i], k, None);
                    }
                }
                assert_eq!(venv.first_over(), None);
            }
            let batch: Vec<Action> = (0..n)
                .map(|i| actions[(t * n + i) % actions.len()])
                .collect();
            venv.step(&batch);
            for i in 0..n {
                let (reward, end) = if pending[i] {
                    pending[i] = false;
                    envs[i].reset(None);
                    stacks[i] = stack_of(&envs[i], k, None);
                    (0.0, (false, false))
                } else {
                    let s = envs[i].step(batch[i]);
                    stacks[i] = stack_of(&envs[i], k, Some(&stacks[i]));
                    if s.terminated || s.truncated {
                        ended += 1;
                        assert_eq!(venv.final_features(i), s.observation);
                        assert_eq!(venv.final_state(i), envs[i].game().state());
                        match mode {
                            Autoreset::SameStep => {
                                assert_eq!(venv.final_frame(i), &stacks[i][..]);
                                envs[i].reset(None);
                                stacks[i] = stack_of(&envs[i], k, None);
                            }
                            Autoreset::NextStep => pending[i] = true,
                            Autoreset::Disabled => {}
                        }
                    }
                    (s.reward, (s.terminated, s.truncated))
                };
                assert_eq!(venv.rewards()[i], reward, "{mode:?} t {t} env {i}");
                assert_eq!((venv.terminated(i), venv.truncated(i)), end);
                assert_eq!(venv.scores()[i], envs[i].game().score);
                assert_eq!(
                    &venv.features()[i * 3..i * 3 + 3],
                    &envs[i].features().to_array()
                );
                let len = k * FRAME_LEN;
                assert_eq!(&venv.frames()[i * len..(i + 1) * len], &stacks[i][..]);
            }
        }
        assert!(ended >= n, "{mode:?}: {ended} episodes ended");
    }
}

/// The k-frame stack of `env`'s game: the last one's frames shifted by one and the newest
/// drawn, or (without a last one) the first frame k times.
fn stack_of(env: &Env, k: usize, last: Option<&[u8]>) -> Vec<u8> {
    let mut frame = vec![0u8; FRAME_LEN];
    render_frame(env.game(), &mut frame);
    match last {
        Some(last) => [&last[FRAME_LEN..], &frame[..]].concat(),
        None => frame.repeat(k),
    }
}

/// Resetting every env with a seed gives env i the course of seed + i.
#[test]
fn vec_env_reset_all_reseeds_each_env() {
    let config = EnvConfig::default();
    let mut venv = VecEnv::new(&config, 4, 0, false);
    venv.step(&[Action::Flap; 4]);
    venv.reset_all(Some(100));
    for i in 0..4 {
        let env = Env::new(config.clone(), 100 + i as u64);
        assert_eq!(venv.game(i).state(), env.game().state());
        assert_eq!(
            &venv.features()[i * 3..i * 3 + 3],
            &env.features().to_array()
        );
    }
}

/// At every SIMD level this CPU has, the batch's lanes are the single envs to the bit: both
/// physics, a steering policy that passes many pipes (so pipes are recycled again and again),
/// score and step limits, a list course that runs out, the three autoreset modes, one and two
/// threads, a batch that is not a multiple of the vector width.
#[test]
fn vec_env_lanes_equal_single_envs_at_every_simd_level() {
    let configs = [
        EnvConfig::default(),
        EnvConfig {
            physics: Physics::Classic,
            ..EnvConfig::default()
        },
        EnvConfig {
            max_score: Some(7),
            rewards: Rewards {
                alive: 0.1,
                pipe: 1.0,
                death: -1.0,
            },
            ..EnvConfig::default()
        },
        EnvConfig {
            physics: Physics::Classic,
            max_steps: Some(300),
            ..EnvConfig::default()
        },
        EnvConfig {
            course: CourseSpec::List(vec![40, 120, 90, 60, 150, 30, 100, 80, 110, 70]),
            ..EnvConfig::default()
        },
    ];
    let levels: Vec<Level> = Level::all().filter(|l| l.available()).collect();
    let noise = random_actions(21);
    let n = 37;
    for &level in &levels {
        for (c, config) in configs.iter().enumerate() {
            for (m, mode) in [
                Autoreset::SameStep,
                Autoreset::NextStep,
                Autoreset::Disabled,
            ]
            .into_iter()
            .enumerate()
            {
                let options = VecOptions {
                    autoreset: mode,
                    threads: Some(1 + (c + m) % 2),
                    simd: Some(level),
                    ..VecOptions::default()
                };
                let mut venv = VecEnv::with_options(config, n, 5, options);
                let mut envs: Vec<Env> = (0..n)
                    .map(|i| Env::new(config.clone(), 5 + i as u64))
                    .collect();
                let mut pending = vec![false; n];
                let (mut ended, mut best) = (0, 0);
                for t in 0..2000 {
                    // Flap below a per-env height in the gap, with a little noise.
                    let batch: Vec<Action> = (0..n)
                        .map(|i| {
                            let y_diff = venv.features()[i * 3 + 1];
                            let steer = y_diff < 12.0 + (i % 5) as f32 * 6.0;
                            let flip = noise[(t * n + i) % noise.len()] == Action::Flap
                                && (t + i) % 3 == 0;
                            if steer != flip {
                                Action::Flap
                            } else {
                                Action::Idle
                            }
                        })
                        .collect();
                    venv.step(&batch);
                    let what = format!("{level:?} config {c} {mode:?} t {t}");
                    for (i, env) in envs.iter_mut().enumerate() {
                        let (reward, end) = if pending[i] {
                            env.reset(None);
                            pending[i] = false;
                            (0.0, (false, false))
                        } else {
                            let s = env.step(batch[i]);
                            (s.reward, (s.terminated, s.truncated))
                        };
                        assert_eq!(venv.rewards()[i], reward, "{what} env {i}");
                        assert_eq!(
                            (venv.terminated(i), venv.truncated(i)),
                            end,
                            "{what} env {i}"
                        );
                        if end.0 || end.1 {
                            ended += 1;
                            best = best.max(env.game().score);
                            assert_eq!(venv.final_features(i), env.features(), "{what} env {i}");
                            assert_eq!(venv.final_state(i), env.game().state(), "{what} env {i}");
                            match mode {
                                Autoreset::SameStep => {
                                    env.reset(None);
                                }
                                Autoreset::NextStep => pending[i] = true,
                                Autoreset::Disabled => {
                                    env.reset(None);
                                    venv.reset(i, None);
                                }
                            }
                        }
                        assert_eq!(
                            &venv.features()[i * 3..i * 3 + 3],
                            &env.features().to_array(),
                            "{what} env {i}"
                        );
                        assert_eq!(venv.scores()[i], env.game().score, "{what} env {i}");
                        let (g, h) = (venv.game(i), env.game());
                        assert_eq!(
                            (g.y, g.vel, g.flapped, g.thrusting, g.score, g.ticks),
                            (h.y, h.vel, h.flapped, h.thrusting, h.score, h.ticks),
                            "{what} env {i}"
                        );
                        assert_eq!(g.pipes_from_next(), h.pipes_from_next(), "{what} env {i}");
                    }
                }
                assert!(
                    ended > n,
                    "{level:?} config {c} {mode:?}: {ended} episodes ended"
                );
                assert!(
                    best >= 5,
                    "{level:?} config {c} {mode:?}: best score {best}"
                );
            }
        }
    }
}
