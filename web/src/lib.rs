//! flapai in a web page: the library's simulator, observations, policies and tabular training,
//! compiled to WebAssembly and called from the page's JavaScript (`web/www/`), which only draws,
//! reads the keyboard and touch, and moves data.
//!
//! - [`Game`]: a game a person plays (a course, one step a frame, the picture);
//! - [`Agent`]: a trained agent, loaded from the files `flapai export` writes (`config.json` and
//!   one checkpoint), and [`Watch`]: that agent playing a course step by step, as `flapai eval`
//!   plays it;
//! - [`Trainer`]: a tabular recipe (`paper`, `solved`) trained episode by episode, as `flapai
//!   train` trains it; what the page's Web Worker runs;
//! - [`bench_feature_steps`]: the simulator's speed in the page.
//!
//! Everything here is plain Rust over the `flapai` library, so it is tested natively too
//! (`cargo test -p flapai-web`); the browser tests (`web/tests/`) check the page itself.

use std::path::Path;
use std::rc::Rc;

use flapai::Named as _;
use flapai::agents::tabular::TabularAgent;
use flapai::agents::{Agent as _, AnyPolicy, Counters, Input, Policy, View};
use flapai::config::{AgentConfig, EVAL_MAX_SCORE, EVAL_SEED_BASE, Preset, RunConfig};
use flapai::eval::{GreedyGame, evaluate};
use flapai::sim::{Action, Env, EnvConfig, Game as SimGame, PictureOptions, render_picture};
use wasm_bindgen::prelude::*;

/// The picture's size, PLE's screen: 288 x 512.
pub const WIDTH: u32 = 288;
/// See [`WIDTH`].
pub const HEIGHT: u32 = 512;

fn js_error(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// The game's picture as RGBA bytes, row by row (what a canvas `ImageData` holds).
fn rgba(game: &SimGame) -> Vec<u8> {
    let rgb = render_picture(game, PictureOptions::default());
    let mut out = Vec::with_capacity(rgb.len() / 3 * 4);
    for px in rgb.pixels() {
        out.extend_from_slice(&[px[0], px[1], px[2], 255]);
    }
    out
}

/// The protocol's course `k` (`flapai eval --first-course 1000000000+k`).
pub fn protocol_course(k: u32) -> u64 {
    EVAL_SEED_BASE + u64::from(k)
}

/// A game a person plays: the course of a seed, as `flapai trace --seed` plays it.
#[wasm_bindgen]
pub struct Game {
    env: Env,
}

#[wasm_bindgen]
impl Game {
    /// The random course of `seed`, with the paper's game and rewards.
    #[wasm_bindgen(constructor)]
    pub fn new(seed: u32) -> Game {
        Game {
            env: Env::new(EnvConfig::default(), u64::from(seed)),
        }
    }

    /// Plays one frame (flapping when `flap`); whether the game is over after it.
    pub fn step(&mut self, flap: bool) -> bool {
        if !self.env.is_over() {
            self.env
                .step(if flap { Action::Flap } else { Action::Idle });
        }
        self.env.is_over()
    }

    /// Whether the bird has died.
    pub fn over(&self) -> bool {
        self.env.is_over()
    }

    /// Pipes passed.
    pub fn score(&self) -> u32 {
        self.env.game().score
    }

    /// Frames played.
    pub fn steps(&self) -> f64 {
        self.env.steps() as f64
    }

    /// The bird's height (PLE's `player_y`, what `flapai trace` prints as `y`).
    pub fn bird_y(&self) -> f64 {
        self.env.game().state().player_y
    }

    /// The paper's three features: x_diff, y_diff, y_vel.
    pub fn features(&self) -> Vec<f32> {
        self.env.features().to_array().to_vec()
    }

    /// The 288 x 512 picture, RGBA.
    pub fn picture(&self) -> Vec<u8> {
        rgba(self.env.game())
    }
}

/// A trained agent: its greedy policy and its run's config.
#[wasm_bindgen]
pub struct Agent {
    policy: Rc<AnyPolicy>,
    config: RunConfig,
    episode: u64,
}

impl Agent {
    /// The agent of a run's `config.json` text and checkpoint bytes (`name` names the files in
    /// errors): what `flapai eval` loads from an exported folder.
    pub fn from_files(config_json: &str, checkpoint: &[u8], name: &str) -> flapai::Result<Agent> {
        let dir = Path::new(name);
        let config = flapai::run::parse_config(config_json, &dir.join("config.json"))?;
        let (policy, config, episode) =
            flapai::run::policy_from_bytes(config, checkpoint, &dir.join("checkpoints"), None)?;
        Ok(Agent {
            policy: Rc::new(policy),
            config,
            episode,
        })
    }

    /// The environment `flapai eval` plays: the run's game, each course capped at `max_score`.
    fn eval_env(&self, max_score: u32) -> EnvConfig {
        self.config.env.eval_env(max_score)
    }
}

#[wasm_bindgen]
impl Agent {
    /// Loads an agent from a run's `config.json` text and one of its checkpoints' bytes.
    pub fn load(config_json: &str, checkpoint: &[u8], name: &str) -> Result<Agent, JsError> {
        Agent::from_files(config_json, checkpoint, name).map_err(js_error)
    }

    /// The agent's kind (`qlearning`, `ffnn`, `cnn`, ...).
    pub fn kind(&self) -> String {
        self.config.agent.name().to_owned()
    }

    /// The run's config in a few words, and the checkpoint's training episodes.
    pub fn describe(&self) -> String {
        format!(
            "{} after {} training episodes",
            self.config.describe(),
            self.episode
        )
    }

    /// Whether it reads 80 x 80 frames (else the paper's features).
    pub fn sees_frames(&self) -> bool {
        matches!(self.policy.view(), View::Net(Input::Frames(_)))
    }

    /// Its score on the protocol's course `k` capped at `max_score`, played at once: what
    /// `flapai eval --first-course 1000000000+k --episodes 1 --max-score CAP` gives.
    pub fn score_on(&self, k: u32, max_score: u32) -> u32 {
        let env = self.eval_env(max_score);
        evaluate(self.policy.as_ref(), &env, protocol_course(k), 1, max_score).scores[0]
    }

    /// The agent on the protocol's course `k`, capped at the protocol's 10,000, to play step
    /// by step.
    pub fn watch(&self, k: u32) -> Watch {
        let env = self.eval_env(EVAL_MAX_SCORE);
        Watch {
            game: GreedyGame::new(self.policy.as_ref(), &env, protocol_course(k)),
            policy: Rc::clone(&self.policy),
            over: false,
            last: None,
        }
    }
}

/// An agent playing a course step by step, greedy, as `flapai eval` plays it.
#[wasm_bindgen]
pub struct Watch {
    game: GreedyGame,
    policy: Rc<AnyPolicy>,
    over: bool,
    last: Option<Action>,
}

#[wasm_bindgen]
impl Watch {
    /// Plays one step; whether the game is over after it (a death, or the cap reached).
    pub fn step(&mut self) -> bool {
        if !self.over {
            let (action, step) = self.game.step(self.policy.as_ref());
            self.last = Some(action);
            self.over = step.terminated || step.truncated;
        }
        self.over
    }

    /// Whether the game is over.
    pub fn over(&self) -> bool {
        self.over
    }

    /// Pipes passed.
    pub fn score(&self) -> u32 {
        self.game.env().game().score
    }

    /// Frames played.
    pub fn steps(&self) -> f64 {
        self.game.env().steps() as f64
    }

    /// The Q-values of the last decision: [flap, idle].
    pub fn q_values(&self) -> Vec<f64> {
        self.game.q_values().to_vec()
    }

    /// Whether the last step flapped.
    pub fn flapped(&self) -> bool {
        self.last == Some(Action::Flap)
    }

    /// What the agent reads now: its features (scaled as it reads them), or its stack of
    /// frames, each 80 x 80, values 0..1, oldest first.
    pub fn observation(&self) -> Vec<f32> {
        self.game.row().to_vec()
    }

    /// The paper's three features of the game now, in pixels: x_diff, y_diff, y_vel.
    pub fn features(&self) -> Vec<f32> {
        self.game.env().features().to_array().to_vec()
    }

    /// The 288 x 512 picture, RGBA.
    pub fn picture(&self) -> Vec<u8> {
        rgba(self.game.env().game())
    }
}

/// A tabular recipe trained episode by episode: the agent `flapai train --preset NAME` trains,
/// on the same courses, with the same learning and the same final evaluation.
#[wasm_bindgen]
pub struct Trainer {
    agent: TabularAgent,
    config: RunConfig,
    counters: Counters,
}

impl Trainer {
    /// The recipe `preset` (a tabular one) on `seed`.
    pub fn of(preset: Preset, seed: u64) -> flapai::Result<Trainer> {
        let mut config = preset.config();
        config.seed = seed;
        config.validate()?;
        let AgentConfig::Tabular(t) = &config.family else {
            return Err(flapai::Error::invalid(format!(
                "--preset {} trains a network: only the tabular recipes train in the page",
                preset.name()
            )));
        };
        let agent = TabularAgent::new(
            config.agent,
            t,
            &config.train_env(),
            config.seed,
            config.flap_prob,
        )?;
        Ok(Trainer {
            agent,
            config,
            counters: Counters::default(),
        })
    }
}

#[wasm_bindgen]
impl Trainer {
    /// The recipe named `preset` (`paper` or `solved`) on `seed`.
    #[wasm_bindgen(constructor)]
    pub fn new(preset: &str, seed: u32) -> Result<Trainer, JsError> {
        let preset = Preset::parse(preset).map_err(|e| js_error(format!("preset {e}")))?;
        Trainer::of(preset, u64::from(seed)).map_err(js_error)
    }

    /// The episodes the recipe trains.
    pub fn episodes(&self) -> f64 {
        self.config.schedule.episodes as f64
    }

    /// Episodes trained so far.
    pub fn episode(&self) -> f64 {
        self.counters.episode as f64
    }

    /// Trains up to `n` more episodes (fewer where the recipe ends); each one's score.
    pub fn train(&mut self, n: u32) -> Result<Vec<u32>, JsError> {
        let mut scores = Vec::new();
        let end = self.config.schedule.episodes;
        while scores.len() < n as usize && self.counters.episode < end {
            for ended in self.agent.play(&mut self.counters).map_err(js_error)? {
                self.counters.episode += 1;
                scores.push(ended.row.score);
            }
        }
        Ok(scores)
    }

    /// The mean score of the policy as it stands on `episodes` of the validation courses,
    /// capped at `max_score` (a point of the learning curve; the protocol's courses stay
    /// unseen).
    pub fn validate(&self, episodes: u32, max_score: u32) -> f64 {
        let first = self.config.evaluation.first_course;
        let policy = self.agent.policy();
        evaluate(
            &policy,
            &self.config.train_env(),
            first,
            episodes,
            max_score,
        )
        .mean
    }

    /// The run's final evaluation, as `flapai train` prints it at the end: the protocol's
    /// courses, as many and capped as the recipe says. JSON of `flapai eval --json`.
    pub fn evaluate(&self) -> String {
        let e = &self.config.evaluation;
        let report = evaluate(
            &self.agent.policy(),
            &self.config.train_env(),
            EVAL_SEED_BASE,
            e.episodes,
            e.max_score,
        );
        serde_json::to_string(&report).expect("a report always serializes")
    }

    /// The run's `config.json`, as `flapai train` writes it.
    pub fn config_json(&self) -> String {
        flapai::run::config_json(&self.config)
    }

    /// The checkpoint of this moment, as `flapai train` writes it: with
    /// [`Trainer::config_json`], what [`Agent::load`] reads.
    pub fn checkpoint(&self) -> Result<Vec<u8>, JsError> {
        self.agent.to_bytes(&self.counters).map_err(js_error)
    }
}

/// Plays `steps` frames of the game with a fixed flap pattern (restarting each dead game) and
/// gives the steps played: the page times it.
#[wasm_bindgen]
pub fn bench_feature_steps(steps: u32) -> f64 {
    let mut env = Env::new(EnvConfig::default(), 7);
    let mut checksum = 0.0f32;
    for t in 0..steps {
        let action = if t % 19 == 0 {
            Action::Flap
        } else {
            Action::Idle
        };
        let step = env.step(action);
        checksum += step.observation.x_diff;
        if step.terminated || step.truncated {
            env.reset(None);
        }
    }
    std::hint::black_box(checksum);
    f64::from(steps)
}

/// Panics reach the browser's console as errors (else they are an opaque "unreachable").
#[wasm_bindgen(start)]
pub fn start() {
    std::panic::set_hook(Box::new(|info| {
        console_error(&info.to_string());
    }));
}

#[wasm_bindgen]
extern "C" {
    #[wasm_bindgen(js_namespace = console, js_name = error)]
    fn console_error(message: &str);
}

#[cfg(test)]
mod tests;
