//! Throughput of the simulator, as `flapai bench` prints it and `benches/sim.rs` measures it.
//!
//! Every case plays a random policy that flaps with probability 0.1 (the policy of
//! `../shared/reference/env_speed.py`), from a pre-generated action list, with resets inside the
//! timed loop, for at least the requested time.

use std::hint::black_box;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::named::Named;
use crate::sim::{Action, Env, EnvConfig, FRAME_LEN, render_frame};
use crate::vec_env::VecEnv;

/// Length of the pre-generated action list (a power of two).
pub const ACTIONS: usize = 1 << 16;

/// The policy's actions: flap with probability 0.1. A fixed-size list, so that indexing it
/// with `k % ACTIONS` needs no bounds check in a timed loop.
pub fn random_actions(seed: u64) -> Box<[Action; ACTIONS]> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let actions: Vec<Action> = (0..ACTIONS)
        .map(|_| {
            if rng.next_u32() < u32::MAX / 10 {
                Action::Flap
            } else {
                Action::Idle
            }
        })
        .collect();
    actions
        .into_boxed_slice()
        .try_into()
        .expect("ACTIONS actions")
}

/// Runs `f(batch)` repeatedly for at least `min` and returns units of work per second, where
/// one call does `batch` units.
fn rate(min: Duration, batch: u64, mut f: impl FnMut()) -> f64 {
    f(); // warm-up: first touches of buffers and tables
    let start = Instant::now();
    let mut calls = 0u64;
    while start.elapsed() < min {
        f();
        calls += 1;
    }
    (calls * batch) as f64 / start.elapsed().as_secs_f64()
}

/// Feature steps per second on the calling thread.
pub fn feature_steps_per_s(config: &EnvConfig, min: Duration) -> f64 {
    let actions = random_actions(1);
    let mut env = Env::new(config.clone(), 0);
    // A multiple of the action list's length: each batch replays the whole list.
    const BATCH: usize = 1 << 20;
    rate(min, BATCH as u64, || {
        let mut acc = 0.0f32;
        for k in 0..BATCH {
            let s = env.step(actions[k % ACTIONS]);
            acc += s.observation.x_diff;
            if s.terminated || s.truncated {
                env.reset(None);
            }
        }
        black_box(acc);
    })
}

/// 80 x 80 frames per second (step + render) on the calling thread.
pub fn frame_steps_per_s(config: &EnvConfig, min: Duration) -> f64 {
    let actions = random_actions(2);
    let mut env = Env::new(config.clone(), 0);
    let mut frame = vec![0u8; FRAME_LEN];
    let mut k = 0usize;
    const BATCH: u64 = 1 << 14;
    rate(min, BATCH, || {
        for _ in 0..BATCH {
            let s = env.step(actions[k % ACTIONS]);
            k += 1;
            if s.terminated || s.truncated {
                env.reset(None);
            }
            render_frame(env.game(), &mut frame);
            black_box(&frame);
        }
    })
}

/// Env steps per second of a [`VecEnv`] of `n` envs on `threads` threads, with or without
/// frames.
pub fn vec_steps_per_s(
    config: &EnvConfig,
    n: usize,
    render: bool,
    threads: usize,
    min: Duration,
) -> f64 {
    let actions = random_actions(3);
    let mut venv = VecEnv::with_threads(config, n, 0, render, threads);
    let mut k = 0usize;
    let mut batch = vec![Action::Idle; n];
    rate(min, n as u64, || {
        for a in batch.iter_mut() {
            *a = actions[k % ACTIONS];
            k += 1;
        }
        venv.step(&batch);
        black_box(venv.features());
    })
}

/// What `flapai bench` prints.
#[derive(Clone, Debug, Serialize)]
pub struct SimBench {
    /// The physics measured.
    pub physics: &'static str,
    /// Threads of the vectorized cases (the machine's cores).
    pub threads: usize,
    /// The SIMD level the batches' physics ran at ([`crate::platform::simd`]; one env is plain
    /// `f64` at every level).
    pub simd: &'static str,
    /// Seconds of work per case.
    pub seconds_per_case: f64,
    /// One env on one thread: feature steps per second (each step waits for the last).
    pub feature_steps_per_s: f64,
    /// One env on one thread: 80 x 80 frames per second (step + render).
    pub frame_steps_per_s: f64,
    /// A batch of `feature_envs` envs on one thread: feature steps per second.
    pub batch_feature_steps_per_s: f64,
    /// The same batch on all threads.
    pub vec_feature_steps_per_s: f64,
    /// Envs of the batched feature cases.
    pub feature_envs: usize,
    /// vec_feature_steps_per_s / batch_feature_steps_per_s.
    pub vec_feature_speedup: f64,
    /// A batch of `frame_envs` rendering envs on one thread: frames per second.
    pub batch_frame_steps_per_s: f64,
    /// The same batch on all threads.
    pub vec_frame_steps_per_s: f64,
    /// Envs of the batched frame cases.
    pub frame_envs: usize,
    /// vec_frame_steps_per_s / batch_frame_steps_per_s.
    pub vec_frame_speedup: f64,
}

/// Measures every case, each for at least `seconds`.
pub fn run(config: &EnvConfig, seconds: f64) -> SimBench {
    let min = Duration::from_secs_f64(seconds);
    let cores = std::thread::available_parallelism().map_or(1, |c| c.get());
    let (nf, nr) = (4096, 64);
    let batch_feature = vec_steps_per_s(config, nf, false, 1, min);
    let vec_feature = vec_steps_per_s(config, nf, false, cores, min);
    let batch_frame = vec_steps_per_s(config, nr, true, 1, min);
    let vec_frame = vec_steps_per_s(config, nr, true, cores, min);
    SimBench {
        physics: config.physics.name(),
        threads: cores,
        simd: crate::platform::simd::level().name(),
        seconds_per_case: seconds,
        feature_steps_per_s: feature_steps_per_s(config, min),
        frame_steps_per_s: frame_steps_per_s(config, min),
        batch_feature_steps_per_s: batch_feature,
        vec_feature_steps_per_s: vec_feature,
        feature_envs: nf,
        vec_feature_speedup: vec_feature / batch_feature,
        batch_frame_steps_per_s: batch_frame,
        vec_frame_steps_per_s: vec_frame,
        frame_envs: nr,
        vec_frame_speedup: vec_frame / batch_frame,
    }
}

/// What `flapai bench --tabular` prints: the real trainer (`flapai train` defaults: Q-learning,
/// r = 10, backward updates, epsilon 0) on one thread, frames per second of training (acting,
/// env steps, features, episode memory and the backward updates).
#[derive(Clone, Debug, Serialize)]
pub struct TabularBench {
    /// Training episodes played.
    pub episodes: u64,
    /// Env steps (frames) played in training.
    pub frames: u64,
    /// Seconds of training.
    pub train_seconds: f64,
    /// Training frames per second.
    pub frames_per_s: f64,
    /// The trained agent's mean score on the protocol's courses.
    pub eval_mean: f64,
}

/// Trains the default agent for `episodes` in a temporary run folder and reports its speed.
pub fn tabular(episodes: u64) -> crate::Result<TabularBench> {
    let dir = std::env::temp_dir().join(format!("flapai-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut config = crate::config::RunConfig::default();
    config.schedule.episodes = episodes;
    config.checkpoints.every = episodes;
    config.evaluation.episodes = 10;
    let out = crate::train::train_new(&config, &dir, false);
    let _ = std::fs::remove_dir_all(&dir);
    let out = out?;
    Ok(TabularBench {
        episodes: out.episodes,
        frames: out.env_steps,
        train_seconds: out.wall_s,
        frames_per_s: out.env_steps as f64 / out.wall_s,
        eval_mean: out.eval.map_or(0.0, |e| e.mean),
    })
}

/// One case of `flapai bench --nets`.
#[derive(Clone, Debug, Serialize)]
pub struct NetBench {
    /// The Burn backend measured.
    pub backend: &'static str,
    /// The SIMD level of the CNN's CPU kernels ([`crate::platform::simd`]).
    pub simd: &'static str,
    /// The case: network, what is done, batch size.
    pub case: &'static str,
    /// Cases (or rows) per second.
    pub per_s: f64,
}

/// The DQN train step (batch 32: target forward on s' without autodiff, online forward,
/// gather, Huber loss, backward, Adam; the loss read back, as the trainer does) and acting
/// (forward, Q-values read back) at batch 1 (and 32 for the CNN, in rows/s), of the FFNN and
/// the CNN (1 frame, as `cnn_step.py`, 2 frames, and 2 frames pooled by 2), through [`crate::agents::net::Learner`], on every compiled CPU backend. The batches are
/// built beforehand (16, cycled), as in `ffnn_step.py` and `cnn_step.py`.
pub fn nets(seconds: f64) -> crate::Result<Vec<NetBench>> {
    use crate::model::{BackendKind, Cnn, CnnConfig, Ffnn, QNetwork};
    let min = Duration::from_secs_f64(seconds);
    let mut out = Vec::new();
    for backend in BackendKind::compiled() {
        if backend == BackendKind::Wgpu {
            continue;
        }
        let mut push = |case, per_s| {
            out.push(NetBench {
                backend: backend.name(),
                simd: crate::platform::simd::level().name(),
                case,
                per_s,
            })
        };
        let ffnn = |d: &burn::prelude::Device| QNetwork::Ffnn(Ffnn::new(d));
        let (train, act1, _) = net_case(ffnn, 3, backend, min, false)?;
        push("ffnn_train_b32", train);
        push("ffnn_act_b1", act1);
        for (frames, pool, names) in [
            (1, 1, ["cnn_train_b32", "cnn_act_b1", "cnn_act_b32_rows"]),
            (2, 1, ["cnn2_train_b32", "cnn2_act_b1", "cnn2_act_b32_rows"]),
            (
                2,
                2,
                [
                    "cnn2_pool2_train_b32",
                    "cnn2_pool2_act_b1",
                    "cnn2_pool2_act_b32_rows",
                ],
            ),
        ] {
            let shape = CnnConfig {
                frames,
                side: crate::sim::FRAME_SIDE,
                pool,
            };
            let cnn = move |d: &burn::prelude::Device| QNetwork::Cnn(Cnn::new(shape, d));
            let len = frames * crate::sim::FRAME_LEN;
            let (train, act1, act32) = net_case(cnn, len, backend, min, true)?;
            push(names[0], train);
            push(names[1], act1);
            push(names[2], act32.unwrap_or(0.0));
        }
    }
    Ok(out)
}

/// Train steps/s at batch 32, acting forward passes/s at batch 1, and rows/s at batch 32.
fn net_case(
    init: impl Fn(&burn::prelude::Device) -> crate::model::QNetwork,
    input_len: usize,
    backend: crate::model::BackendKind,
    min: Duration,
    batched: bool,
) -> crate::Result<(f64, f64, Option<f64>)> {
    use crate::agents::net::{Batch, Learner, LearnerConfig};
    let mut rng = Pcg64Mcg::seed_from_u64(0);
    let mut uniform = move || (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
    let batches: Vec<Batch> = (0..16)
        .map(|_| Batch {
            obs: (0..32 * input_len).map(|_| uniform()).collect(),
            actions: (0..32).map(|_| (uniform() > 0.5) as i64).collect(),
            rewards: (0..32).map(|_| uniform()).collect(),
            next_obs: (0..32 * input_len).map(|_| uniform()).collect(),
            not_done: (0..32)
                .map(|_| if uniform() > 0.1 { 1.0 } else { 0.0 })
                .collect(),
        })
        .collect();
    let config = LearnerConfig::REFERENCE;
    let mut learner = Learner::new(init, input_len, backend, config, 0)?;
    let mut k = 0usize;
    let train = rate(min, 1, || {
        black_box(learner.train_dqn(&batches[k % batches.len()]));
        k += 1;
    });
    let act = rate(min, 1, || {
        let q = learner.q_values(&batches[k % batches.len()].obs[..input_len], 1);
        black_box(q[0] > q[1]);
        k += 1;
    });
    let act32 = batched.then(|| {
        32.0 * rate(min, 1, || {
            let q = learner.q_values(&batches[k % batches.len()].obs, 32);
            black_box(q[0] > q[1]);
            k += 1;
        })
    });
    Ok((train, act, act32))
}
