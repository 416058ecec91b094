use flapai::sim::*;
use rayon::prelude::*;
use std::time::Instant;
fn main() {
    let cfg = EnvConfig::default();
    for &n in &[256usize, 1024, 4096, 16384] {
        let mut envs: Vec<Env> = (0..n).map(|i| Env::new(cfg.clone(), i as u64)).collect();
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let steps = 50_000_000 / n;
            let t = Instant::now();
            pool.install(|| {
                for k in 0..steps {
                    envs.par_chunks_mut(n / threads).for_each(|c| {
                        for (j, e) in c.iter_mut().enumerate() {
                            let a = if (j + k) % 10 == 0 {
                                Action::Flap
                            } else {
                                Action::Idle
                            };
                            let s = e.step(a);
                            if s.terminated || s.truncated {
                                e.reset(None);
                            }
                        }
                    });
                }
            });
            let r = (steps * n) as f64 / t.elapsed().as_secs_f64();
            println!(
                "n {n} threads {threads}: {:.1} M/s  size_of Env {}",
                r / 1e6,
                std::mem::size_of::<Env>()
            );
        }
    }
}
