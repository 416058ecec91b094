//! Steps one VecEnv of 4096 feature envs on one thread (`FLAPAI_SIMD` picks the lanes): for `perf record`.
use flapai::sim::{Action, EnvConfig};
use flapai::vec_env::VecEnv;
fn main() {
    let n = 4096;
    let steps: usize = std::env::args()
        .nth(1)
        .map_or(20000, |s| s.parse().expect("steps"));
    let mut v = VecEnv::with_threads(&EnvConfig::default(), n, 0, false, 1);
    let acts = flapai::bench::random_actions(3);
    let mut batch = vec![Action::Idle; n];
    let mut k = 0;
    let t = std::time::Instant::now();
    for _ in 0..steps {
        for a in batch.iter_mut() {
            *a = acts[k & (acts.len() - 1)];
            k += 1;
        }
        v.step(&batch);
    }
    println!(
        "{:.1} M/s",
        (steps * n) as f64 / t.elapsed().as_secs_f64() / 1e6
    );
}
