//! A hand-written controller that shows the simulator at work (`flapai demo`): a [`Policy`] on
//! the raw features, played by the same rollout as a trained agent.

use image::RgbImage;

use crate::agents::{Policy, View};
use crate::eval::rollout;
use crate::sim::{Action, Env, EnvConfig, Features, PictureOptions, render_picture};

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

/// [`heuristic`] as a policy: its action valued 1, the other 0 (never a tie).
pub struct Heuristic {
    /// Flap when the bird would sink to within this many px of the lower pipe's top.
    pub margin: f32,
}

impl Policy for Heuristic {
    fn view(&self) -> View {
        View::Features
    }

    fn q_values(&self, rows: &[f32], n: usize) -> Vec<[f64; 2]> {
        rows.chunks_exact(3)
            .take(n)
            .map(|f| {
                let f = Features {
                    x_diff: f[0],
                    y_diff: f[1],
                    y_vel: f[2],
                };
                match heuristic(f, self.margin) {
                    Action::Flap => [1.0, 0.0],
                    Action::Idle => [0.0, 1.0],
                }
            })
            .collect()
    }

    fn flap_prob(&self) -> f64 {
        0.0
    }

    fn parallel(&self) -> bool {
        true
    }
}

/// One episode of the heuristic: its score, steps, and (if `record`) every picture.
pub struct DemoRun {
    /// Pipes passed.
    pub score: u32,
    /// Frames played.
    pub steps: u64,
    /// Whether the bird died (else the score limit ended the game).
    pub terminated: bool,
    /// Every frame's picture, when asked for.
    pub pictures: Vec<RgbImage>,
}

/// Plays one episode of [`heuristic`] on a random course from `seed`.
pub fn play(config: EnvConfig, seed: u64, record: bool) -> DemoRun {
    let mut pictures = Vec::new();
    if record {
        let first = Env::new(config.clone(), seed);
        pictures.push(render_picture(first.game(), PictureOptions::default()));
    }
    let policy = Heuristic { margin: 30.0 };
    let outcome = rollout(&policy, &config, seed..seed + 1, |_, _, _, game| {
        if record {
            pictures.push(render_picture(game, PictureOptions::default()));
        }
    })[0];
    DemoRun {
        score: outcome.score,
        steps: outcome.steps,
        terminated: outcome.terminated,
        pictures,
    }
}
