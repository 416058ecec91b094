//! Where a trained agent dies: `cargo run --release --example deaths RUN [episodes]`. A network
//! sees its frame stack as in evaluation.
use flapai::sim::*;
use rand::SeedableRng;
fn main() {
    let dir = std::env::args().nth(1).expect("run folder");
    let n: u64 = std::env::args().nth(2).map_or(20, |s| s.parse().unwrap());
    let (agent, config, _) = flapai::train::load_agent(dir.as_ref(), None).unwrap();
    for k in 0..n {
        let seed = flapai::eval::EVAL_SEED_BASE + k;
        let mut env = Env::new(config.eval_env(10_000), seed);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let mut prev_gap = env.game().state().next_pipe_top_y;
        let mut cur_gap = prev_gap;
        let mut hist = std::collections::VecDeque::new();
        let mut stack = match &agent {
            flapai::agent::Agent::Net(p) => {
                let mut st = flapai::netagent::Stacks::new(p.input, 1);
                st.reset(0, env.game());
                Some((p, st))
            }
            _ => None,
        };
        loop {
            let st = env.game().state();
            if st.next_pipe_top_y != cur_gap {
                prev_gap = cur_gap;
                cur_gap = st.next_pipe_top_y;
            }
            let a = match &stack {
                Some((p, st)) => p.act_on(st.row(0), 0.0, config.flap_prob, &mut rng),
                None => agent.act(env.game(), 0.0, config.flap_prob, &mut rng).1,
            };
            hist.push_back((
                st.next_pipe_dist_to_player,
                st.next_pipe_bottom_y - st.player_y,
                st.player_vel,
                a == Action::Flap,
            ));
            if hist.len() > 6 {
                hist.pop_front();
            }
            let s = env.step(a);
            if let Some((_, st)) = &mut stack {
                st.push(0, env.game());
            }
            if s.terminated || s.truncated {
                let g = env.game();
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
                break;
            }
        }
    }
}
