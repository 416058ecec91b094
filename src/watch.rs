//! `flapai watch`: one greedy episode of a trained agent, drawn for people.

use image::RgbImage;

use crate::agents::Policy;
use crate::eval::rollout;
use crate::sim::{Env, EnvConfig, PictureOptions, render_picture};

/// Plays one greedy episode on the course of `seed`, stopping at `max_score`, and returns its
/// score and every picture (the first before any step).
pub fn record(
    policy: &dyn Policy,
    env: &EnvConfig,
    seed: u64,
    max_score: u32,
) -> (u32, Vec<RgbImage>) {
    let env = EnvConfig {
        max_score: Some(max_score),
        ..env.clone()
    };
    let first = Env::new(env.clone(), seed);
    let mut pictures = vec![render_picture(first.game(), PictureOptions::default())];
    let outcome = rollout(policy, &env, seed..seed + 1, |_, _, _, game| {
        pictures.push(render_picture(game, PictureOptions::default()))
    });
    (outcome[0].score, pictures)
}
