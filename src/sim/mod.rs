//! The game: a headless Flappy Bird faithful to PyGame-Learning-Environment (`ple`, default) or
//! flappy-bird-gymnasium 0.4 (`classic`).
//!
//! - [`physics`]: one frame of the game for each preset, to the pixel of `physics.md`, written
//!   once over [`lanes`] (one game's `f64`, or several games in a SIMD register);
//! - [`course`]: where the pipe gaps come from (a seeded generator or an explicit list);
//! - [`env`]: the Gymnasium-style [`Env`] (`reset(seed)`, `step(action) -> Step`), rewards and
//!   time limits;
//! - [`observe`]: PLE's game state and the paper's three features;
//! - [`frame`]: 80 x 80 grayscale frames for the CNN; [`picture`]: the 288 x 512 RGB picture;
//!   [`record`]: GIF / PNG output.
//!
//! # Deliberate deviations from the original games
//!
//! - **PLE's velocity carried over between episodes** (a bug: after a ground death the next
//!   episode starts at +1 px/frame instead of -8) is not copied: every reset starts at
//!   velocity 0, then PLE's automatic first flap gives -8.
//! - **Random courses**: the gap tops are drawn from the preset's own distribution (PLE: uniform
//!   25..=192; classic: {100, 110, ..., 170}) but by flapai's own seeded PCG generator, not
//!   numpy's MT19937 / PCG64 streams; with an explicit gap list (`CourseSpec::List`) any
//!   recorded game can be replayed exactly.
//! - **No colours drawn at random** (PLE picks day/night, bird and pipe colours per reset): the
//!   picture always uses one palette, so no RNG draws are spent on cosmetics.
//! - **Rewards** are flapai's (the paper's shaping by default), not PLE's (+1 / -5) or
//!   flappy-bird-gymnasium's (+0.1 / +1 / -1 and its -0.5 ceiling penalty).
//! - **The 80 x 80 frame** is an area-averaged render of the play area with no background
//!   (physics.md's YEN preprocessing thresholds a bilinear resize of the full screen instead).
//! - The classic preset has no rotation (cosmetic only) and no LIDAR observation.

pub mod course;
pub mod env;
pub mod frame;
pub mod lanes;
pub mod observe;
pub mod physics;
pub mod picture;
pub mod record;
pub mod sprites;

pub use course::{Course, CourseSpec};
pub use env::{Action, Env, EnvConfig, MAX_FRAME_SKIP, Rewards, Step};
pub use frame::{FRAME_LEN, FRAME_SIDE, fill_stack, push_frame, render_frame};
pub use observe::{Features, GameState};
pub use physics::{Game, Physics};
pub use picture::{PictureOptions, render_picture};
