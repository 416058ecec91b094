//! A DQN train step (batch 32) in a loop, for a profiler:
//! `perf record -g target/release/examples/trainstep ndarray 5 [ffnn|cnn]`
//! (the CNN on one 80 x 80 frame, as `cnn_step.py`); `... cnn infer` runs batch-32 inference
//! (`Learner::q_values`) instead; `FLAPAI_BATCH=16` sets another batch size, `FLAPAI_FRAMES=2`
//! the CNN's frames, `FLAPAI_POOL=2` its frame pool (`--frame-pool`).
use flapai::agents::net::{Batch, Learner, LearnerConfig};
use flapai::model::{BackendKind, Cnn, CnnConfig, Ffnn, QNetwork};
use flapai::sim::FRAME_LEN;

fn main() {
    flapai::platform::malloc::keep_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    let backend = match args.get(1).map(String::as_str) {
        Some("flex") => BackendKind::Flex,
        _ => BackendKind::Ndarray,
    };
    let seconds: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let config = LearnerConfig::REFERENCE;
    let cnn = args.get(3).is_some_and(|a| a == "cnn");
    let number = |name: &str, default: usize| {
        std::env::var(name)
            .ok()
            .map_or(default, |v| v.parse().expect("a whole number"))
    };
    let (batch, frames, pool) = (
        number("FLAPAI_BATCH", 32),
        number("FLAPAI_FRAMES", 1),
        number("FLAPAI_POOL", 1),
    );
    let input_len = if cnn { frames * FRAME_LEN } else { 3 };
    let b = Batch {
        obs: (0..batch * input_len)
            .map(|i| (i % 7) as f32 / 7.0)
            .collect(),
        actions: (0..batch as i64).map(|i| i % 2).collect(),
        rewards: (0..batch).map(|i| (i % 3) as f32).collect(),
        next_obs: (0..batch * input_len)
            .map(|i| (i % 5) as f32 / 5.0)
            .collect(),
        not_done: vec![1.0; batch],
    };
    let t = std::time::Instant::now();
    let mut n = 0u64;
    if cnn {
        let shape = CnnConfig {
            frames,
            side: 80,
            pool,
        };
        let mut l = Learner::new(
            |d: &_| QNetwork::Cnn(Cnn::new(shape, d)),
            input_len,
            backend,
            config,
            0,
        )
        .unwrap();
        let infer = args.get(4).is_some_and(|a| a == "infer");
        while t.elapsed().as_secs_f64() < seconds {
            if infer {
                std::hint::black_box(l.q_values(&b.obs, batch));
            } else {
                std::hint::black_box(l.train_dqn(&b));
            }
            n += 1;
        }
    } else {
        let mut l = Learner::new(
            |d: &_| QNetwork::Ffnn(Ffnn::new(d)),
            input_len,
            backend,
            config,
            0,
        )
        .unwrap();
        while t.elapsed().as_secs_f64() < seconds {
            std::hint::black_box(l.train_dqn(&b));
            n += 1;
        }
    }
    let rate = n as f64 / t.elapsed().as_secs_f64();
    println!("{rate:.0} steps/s, {:.0} samples/s", rate * batch as f64);
}
