//! Simulator throughput with criterion: one feature step, one step + 80 x 80 frame, and a batch
//! of envs. `flapai bench` prints the same figures as one JSON object.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use flapai::Named;
use flapai::bench::random_actions;
use flapai::sim::{Action, Env, EnvConfig, FRAME_LEN, Physics, render_frame};
use flapai::vec_env::VecEnv;

fn steps(c: &mut Criterion) {
    let actions = random_actions(1);
    for physics in [Physics::Ple, Physics::Classic] {
        let config = EnvConfig {
            physics,
            ..EnvConfig::default()
        };
        let mut g = c.benchmark_group(format!("sim/{}", physics.name()));
        g.throughput(Throughput::Elements(1));
        let mut env = Env::new(config.clone(), 0);
        let mut k = 0usize;
        g.bench_function("feature_step", |b| {
            b.iter(|| {
                let s = env.step(actions[k % actions.len()]);
                k += 1;
                if s.terminated || s.truncated {
                    env.reset(None);
                }
                black_box(s.observation)
            })
        });
        let mut frame = vec![0u8; FRAME_LEN];
        g.bench_function("frame_step", |b| {
            b.iter(|| {
                let s = env.step(actions[k % actions.len()]);
                k += 1;
                if s.terminated || s.truncated {
                    env.reset(None);
                }
                render_frame(env.game(), &mut frame);
                black_box(&frame);
            })
        });
        let n = 4096;
        let mut venv = VecEnv::new(&config, n, 0, false);
        let batch: Vec<Action> = actions[..n].to_vec();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function("vec_feature_step_4096", |b| {
            b.iter(|| {
                venv.step(&batch);
                black_box(venv.features());
            })
        });
        g.finish();
    }
}

criterion_group!(benches, steps);
criterion_main!(benches);
