//! A hand-written controller that shows the simulator at work (`flapai demo`).

use crate::sim::{Action, Env, EnvConfig, Features, PictureOptions, render_picture};
use image::RgbImage;

/// Flap when the bird would sink to within `margin` px of the lower pipe's top in the next
/// frame (a PLE death is tested on the previous frame's position, so look one frame ahead).
/// From rest a PLE flap rises 44 px, so with a 100 px gap a margin near 30 keeps clear of both
/// pipes most of the time.
pub fn heuristic(f: Features, margin: f32) -> Action {
    let next_y_diff = f.y_diff - (f.y_vel + 1.0);
    if next_y_diff < margin {
        Action::Flap
    } else {
        Action::Idle
    }
}

/// One episode of the heuristic: its score, steps, and (if `record`) every picture.
pub struct DemoRun {
    pub score: u32,
    pub steps: u64,
    pub terminated: bool,
    pub pictures: Vec<RgbImage>,
}

/// Plays one episode of [`heuristic`] on a random course from `seed`.
pub fn play(config: EnvConfig, seed: u64, record: bool) -> DemoRun {
    let mut env = Env::new(config, seed);
    let mut pictures = Vec::new();
    let mut obs = env.reset(Some(seed));
    loop {
        if record {
            pictures.push(render_picture(env.game(), PictureOptions::default()));
        }
        let s = env.step(heuristic(obs, 30.0));
        obs = s.observation;
        if s.terminated || s.truncated {
            if record {
                pictures.push(render_picture(env.game(), PictureOptions::default()));
            }
            return DemoRun {
                score: s.score,
                steps: env.steps(),
                terminated: s.terminated,
                pictures,
            };
        }
    }
}
