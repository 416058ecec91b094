//! Where a trained agent dies: `cargo run --release --example deaths RUN [episodes]`. Each
//! course is played by the evaluation's rollout; the last six decisions before a death are
//! printed with the state they were taken in.
use std::collections::VecDeque;

use flapai::sim::{Action, Env, GameState};

fn main() {
    let dir = std::env::args().nth(1).expect("run folder");
    let n: u64 = std::env::args().nth(2).map_or(20, |s| s.parse().unwrap());
    let loaded = flapai::run::load_policy(dir.as_ref(), None).unwrap();
    let env = loaded.config.env.eval_env(10_000);
    for k in 0..n {
        let seed = flapai::eval::EVAL_SEED_BASE + k;
        let mut state: GameState = Env::new(env.clone(), seed).game().state();
        let (mut prev_gap, mut cur_gap) = (state.next_pipe_top_y, state.next_pipe_top_y);
        let mut hist = VecDeque::new();
        flapai::eval::rollout(&loaded.policy, &env, seed..seed + 1, |_, a, s, g| {
            if state.next_pipe_top_y != cur_gap {
                prev_gap = cur_gap;
                cur_gap = state.next_pipe_top_y;
            }
            hist.push_back((
                state.next_pipe_dist_to_player,
                state.next_pipe_bottom_y - state.player_y,
                state.player_vel,
                a == Action::Flap,
            ));
            if hist.len() > 6 {
                hist.pop_front();
            }
            state = g.state();
            if s.terminated || s.truncated {
                println!(
                    "ep {k} score {} {} y {} vel {} gap {} prev gap {} delta {:+} last: {:?}",
                    s.score,
                    if s.terminated { "DIED" } else { "capped" },
                    g.y,
                    g.vel,
                    cur_gap,
                    prev_gap,
                    cur_gap - prev_gap,
                    hist
                );
            }
        });
    }
}
