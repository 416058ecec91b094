//! Can a bird that decides only every K frames still play forever? A planner that sees the
//! course ahead answers it for PLE's game: each step it idles if some sequence of the next
//! `depth` decisions survives after idling, and flaps otherwise (a depth-first search over both
//! actions, remembering the states that die).
//!
//! `cargo run --release --example skip_planner -- SKIP DEPTH COURSES CAP`, e.g. `3 25 100 1000`:
//! the scores on the protocol's first COURSES courses, each capped at CAP.

use std::collections::HashSet;

use flapai::sim::{Action, Env, EnvConfig};

/// A bird's state at a depth of the search: the pipes move the same whatever it does.
type State = (u32, u64, u64, bool, bool);

fn state(env: &Env, depth: u32) -> State {
    let g = env.game();
    (
        depth,
        g.y.to_bits(),
        g.vel.to_bits(),
        g.flapped,
        g.thrusting,
    )
}

/// Some sequence of `depth` decisions from `env` survives (or reaches the cap).
fn survives(env: &Env, depth: u32, dead: &mut HashSet<State>) -> bool {
    if depth == 0 {
        return true;
    }
    if dead.contains(&state(env, depth)) {
        return false;
    }
    for action in [Action::Idle, Action::Flap] {
        let mut e = env.clone();
        let s = e.step(action);
        if !s.terminated && (s.truncated || survives(&e, depth - 1, dead)) {
            return true;
        }
    }
    dead.insert(state(env, depth));
    false
}

fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("SKIP DEPTH COURSES CAP are whole numbers"))
        .collect();
    let [skip, depth, courses, cap] = args[..] else {
        panic!("usage: skip_planner SKIP DEPTH COURSES CAP");
    };
    let config = EnvConfig {
        frame_skip: skip,
        max_score: Some(cap),
        ..EnvConfig::default()
    };
    config.check().expect("a valid frame skip and cap");
    let mut scores = Vec::new();
    for course in 0..courses {
        let mut env = Env::new(
            config.clone(),
            flapai::config::EVAL_SEED_BASE + u64::from(course),
        );
        let score = loop {
            let mut idle = env.clone();
            let s = idle.step(Action::Idle);
            let safe =
                !s.terminated && (s.truncated || survives(&idle, depth - 1, &mut HashSet::new()));
            let s = env.step(if safe { Action::Idle } else { Action::Flap });
            if s.terminated || s.truncated {
                break s.score;
            }
        };
        scores.push(score);
    }
    let capped = scores.iter().filter(|&&s| s == cap).count();
    let mean = scores.iter().map(|&s| f64::from(s)).sum::<f64>() / scores.len() as f64;
    println!(
        "frame skip {skip}, depth {depth} decisions: mean {mean:.2}, {capped} of {courses} capped at {cap}"
    );
    println!("{scores:?}");
}
