//! Steps one env N times: `valgrind --tool=callgrind target/release/examples/steploop 1000000`
//! counts the instructions of a feature step.
use flapai::sim::*;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map_or(1_000_000, |s| s.parse().unwrap());
    let actions = flapai::bench::random_actions(1);
    let mut env = Env::new(EnvConfig::default(), 0);
    let mut acc = 0.0f32;
    for k in 0..n {
        let s = env.step(actions[k & (actions.len() - 1)]);
        acc += s.observation.x_diff;
        if s.terminated || s.truncated {
            env.reset(None);
        }
    }
    println!("{acc}");
}
