//! `flapai watch`: one greedy episode of a trained agent, drawn for people.

use image::RgbImage;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::agent::Agent;
use crate::config::TrainConfig;
use crate::netagent::Stacks;
use crate::sim::{Env, PictureOptions, render_picture};

/// Plays one greedy episode on the course of `seed`, stopping at `max_score`, and returns its
/// score and every picture (the first before any step).
pub fn record(
    agent: &Agent,
    config: &TrainConfig,
    seed: u64,
    max_score: u32,
) -> (u32, Vec<RgbImage>) {
    let mut env = Env::new(config.eval_env(max_score), seed);
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5eed_7135);
    let mut pictures = vec![render_picture(env.game(), PictureOptions::default())];
    // A network keeps the stack of its most recent observations.
    let mut stack = match agent {
        Agent::Net(p) => Some((p, Stacks::new(p.input, 1))),
        _ => None,
    };
    if let Some((_, s)) = &mut stack {
        s.reset(0, env.game());
    }
    loop {
        let a = match &stack {
            Some((p, s)) => p.act_on(s.row(0), 0.0, config.flap_prob, &mut rng),
            None => agent.act(env.game(), 0.0, config.flap_prob, &mut rng).1,
        };
        let s = env.step(a);
        if let Some((_, st)) = &mut stack {
            st.push(0, env.game());
        }
        pictures.push(render_picture(env.game(), PictureOptions::default()));
        if s.terminated || s.truncated {
            return (s.score, pictures);
        }
    }
}
