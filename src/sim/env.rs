//! The Gymnasium-style environment: `reset(seed)` and `step(action) -> Step`.

use serde::{Deserialize, Serialize};

use super::course::{Course, CourseSpec};
use super::observe::Features;
use super::physics::{Game, Physics};

/// What the agent does in a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    /// Flap (the paper's action 0).
    Flap,
    /// Do nothing (the paper's action 1).
    Idle,
}

impl Action {
    /// Both actions, indexed as the Q-networks' outputs: 0 = flap, 1 = idle (the paper's and
    /// gym-ple's encoding).
    pub const ALL: [Action; 2] = [Action::Flap, Action::Idle];

    /// The paper's index: 0 = flap, 1 = idle.
    pub fn index(self) -> usize {
        match self {
            Action::Flap => 0,
            Action::Idle => 1,
        }
    }

    /// The action of a paper index (0 = flap, anything else = idle).
    pub fn from_index(i: usize) -> Action {
        if i == 0 { Action::Flap } else { Action::Idle }
    }

    /// The action of Gymnasium's encoding (flappy-bird-gymnasium's): 0 = idle, 1 = flap.
    pub fn from_gym(a: i64) -> crate::Result<Action> {
        match a {
            0 => Ok(Action::Idle),
            1 => Ok(Action::Flap),
            _ => Err(crate::Error::invalid(format!(
                "an action must be 0 (idle) or 1 (flap), not {a}"
            ))),
        }
    }
}

/// Reward shaping. The defaults are the paper's (section 5.2): +0.5 for each frame survived,
/// +5 for a frame that passes a pipe, -1000 on death. As in the paper's code (`if not terminal:
/// reward += 0.5 ... if reward >= 1: reward = 5`), a scoring frame earns `pipe` instead of
/// `alive`, and the frame of the death earns only `death`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rewards {
    /// Reward for each frame the bird survives.
    pub alive: f32,
    /// Reward of a surviving frame that passes a pipe (instead of `alive`).
    pub pipe: f32,
    /// Reward of the frame in which the bird dies.
    pub death: f32,
}

impl Default for Rewards {
    fn default() -> Self {
        Rewards {
            alive: 0.5,
            pipe: 5.0,
            death: -1000.0,
        }
    }
}

/// Everything that defines an environment except its seed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// Which game's physics.
    pub physics: Physics,
    /// The rewards.
    pub rewards: Rewards,
    /// The gaps: random from the seed, or given.
    pub course: CourseSpec,
    /// Truncate an episode after this many steps (a time limit, not a death).
    pub max_steps: Option<u64>,
    /// Truncate an episode once the score reaches this.
    pub max_score: Option<u32>,
    /// Frames a step plays, each with the step's action (PLE's `frame_skip`): 1 plays every
    /// frame (PLE's default and the paper's game). A checkpoint's games leave it out (their
    /// layout predates it): a resumed game takes it from its run's config.
    #[serde(skip, default = "every_frame")]
    pub frame_skip: u32,
}

/// The frame skip of a config that does not give one: every frame.
pub(crate) fn every_frame() -> u32 {
    1
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            physics: Physics::Ple,
            rewards: Rewards::default(),
            course: CourseSpec::Random,
            max_steps: None,
            max_score: None,
            frame_skip: 1,
        }
    }
}

impl EnvConfig {
    /// Checks what a caller may give wrong: rewards that are numbers, limits that can be
    /// reached.
    pub fn check(&self) -> crate::Result<()> {
        let r = self.rewards;
        if ![r.alive, r.pipe, r.death].iter().all(|x| x.is_finite()) {
            return Err(crate::Error::invalid(format!(
                "rewards must be finite numbers, not (alive {}, pipe {}, death {})",
                r.alive, r.pipe, r.death
            )));
        }
        if self.max_score == Some(0) || self.max_steps == Some(0) {
            return Err(crate::Error::invalid(
                "max_score and max_steps must be positive (or none for no limit)",
            ));
        }
        if !(1..=MAX_FRAME_SKIP).contains(&self.frame_skip) {
            return Err(crate::Error::invalid(format!(
                "the frame skip must be 1 to {MAX_FRAME_SKIP} frames a step, not {}",
                self.frame_skip
            )));
        }
        Ok(())
    }
}

/// The most frames a step may play ([`EnvConfig::frame_skip`]): 8 are a quarter of a second of
/// the game's 30 frames a second, in which a falling bird drops most of a gap's height.
pub const MAX_FRAME_SKIP: u32 = 8;

/// The result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The paper's features after the step.
    pub observation: Features,
    /// The step's reward.
    pub reward: f32,
    /// The bird died: the episode is over and its last state has no future value.
    pub terminated: bool,
    /// A time or score limit (or the end of a list course) cut the episode short: still
    /// bootstrap from `observation`.
    pub truncated: bool,
    /// Pipes passed so far in this episode.
    pub score: u32,
}

/// One Flappy Bird game (serializable: a trainer checkpoints games in progress).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Env {
    config: EnvConfig,
    game: Game,
    course: Course,
    steps: u64,
    over: bool,
    /// The config's limits, with "none" as the largest value (no test of an Option per step).
    max_steps: u64,
    max_score: u32,
}

impl Env {
    /// A new env; its course is seeded with `seed` (used by random courses only). The game is
    /// already reset, so [`Env::step`] may be called at once.
    pub fn new(config: EnvConfig, seed: u64) -> Env {
        let course = Course::new(config.physics, &config.course, seed);
        Env::from_course(config, course)
    }

    /// A new env that goes on with `course` where it stood (a checkpoint's course): the same
    /// game as `reset(None)` on the env that course came from.
    pub fn from_course(config: EnvConfig, mut course: Course) -> Env {
        let game = course.start_game();
        Env {
            max_steps: config.max_steps.unwrap_or(u64::MAX),
            max_score: config.max_score.unwrap_or(u32::MAX),
            config,
            game,
            course,
            steps: 0,
            over: false,
        }
    }

    /// Starts a new episode. With a seed, a random course is reseeded; without one it goes on
    /// with its stream (seed once, then never again). A list course restarts from its start.
    pub fn reset(&mut self, seed: Option<u64>) -> Features {
        self.course.restart(seed);
        self.game = self.course.start_game();
        self.steps = 0;
        self.over = false;
        self.game.features()
    }

    /// Plays one step: [`EnvConfig::frame_skip`] frames with `action` (fewer if the bird dies
    /// or a limit is reached first), their rewards summed.
    ///
    /// # Panics
    /// If the episode is over and [`Env::reset`] was not called.
    // Always inlined, with the physics under it: as calls, with the `Step` returned through
    // memory, one env stepped 1.32x slower (docs/speed.md).
    #[inline(always)]
    pub fn step(&mut self, action: Action) -> Step {
        assert!(
            !self.over,
            "Env::step after the episode ended: call reset first"
        );
        let flap = action == Action::Flap;
        if self.config.frame_skip == 1 {
            self.frame(flap, 1)
        } else {
            self.skipping_step(flap)
        }
    }

    /// Plays one frame, which counts `counted` steps (0 for a step's frames before its last:
    /// the step limit is then not reached, as the episode goes on).
    #[inline(always)]
    fn frame(&mut self, flap: bool, counted: u64) -> Step {
        let course = &mut self.course;
        let (out, observation) = self.game.advance_observed(flap, || course.next_gap());
        self.steps += counted;
        let rewards = &self.config.rewards;
        let reward = if out.died {
            rewards.death
        } else if out.passed > 0 {
            rewards.pipe
        } else {
            rewards.alive
        };
        let limit = self.steps >= self.max_steps
            || self.game.score >= self.max_score
            || self.course.exhausted();
        let truncated = !out.died && limit;
        self.over = out.died || truncated;
        Step {
            observation,
            reward,
            terminated: out.died,
            truncated,
            score: self.game.score,
        }
    }

    /// A step of several frames, apart from the inlined step of one frame (the paper's game,
    /// and what the fast paths play).
    #[inline(never)]
    fn skipping_step(&mut self, flap: bool) -> Step {
        let mut reward = 0.0;
        for _ in 1..self.config.frame_skip {
            let frame = self.frame(flap, 0);
            reward += frame.reward;
            if self.over {
                self.steps += 1;
                return Step { reward, ..frame };
            }
        }
        let last = self.frame(flap, 1);
        Step {
            reward: reward + last.reward,
            ..last
        }
    }

    /// Takes the frame skip of the run's config: a game restored from a checkpoint, which does
    /// not hold it ([`EnvConfig::frame_skip`]), plays on as its run does.
    pub(crate) fn set_frame_skip(&mut self, frames: u32) {
        self.config.frame_skip = frames;
    }

    /// The current features (the observation the last step or reset returned).
    pub fn features(&self) -> Features {
        self.game.features()
    }

    /// The full game state.
    pub fn game(&self) -> &Game {
        &self.game
    }

    /// The env's config.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// Steps played in this episode.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The episode has ended (terminated or truncated) and needs a reset.
    pub fn is_over(&self) -> bool {
        self.over
    }

    /// A list course ran out of gaps in this episode (the episode was truncated there).
    pub fn course_exhausted(&self) -> bool {
        self.course.exhausted()
    }

    /// The course being played (for checkpoints: it holds the generator state).
    pub fn course(&self) -> &Course {
        &self.course
    }
}
