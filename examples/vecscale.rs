//! Vectorized env throughput by batch size and thread count.
use flapai::sim::EnvConfig;
use std::time::Duration;
fn main() {
    let c = EnvConfig::default();
    for (n, render) in [
        (256, false),
        (1024, false),
        (2048, false),
        (4096, false),
        (16384, false),
        (16, true),
        (32, true),
        (64, true),
        (256, true),
    ] {
        let one = flapai::bench::vec_steps_per_s(&c, n, render, 1, Duration::from_millis(600));
        let two = flapai::bench::vec_steps_per_s(&c, n, render, 2, Duration::from_millis(600));
        println!(
            "n {n:>6} render {render:>5}: 1 thread {:>7.2} M/s, 2 threads {:>7.2} M/s, x{:.2}",
            one / 1e6,
            two / 1e6,
            two / one
        );
    }
}
