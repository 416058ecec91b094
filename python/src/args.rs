//! The conversions at the boundary: an observation's kind, an env's arguments, Gymnasium's
//! actions, errors, pictures.

use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use flapai::Named;
use flapai::sim::physics::{SCREEN_HEIGHT, SCREEN_WIDTH};
use flapai::sim::{
    Action, CourseSpec, EnvConfig, Game, GameState, Physics, PictureOptions, Rewards,
    render_picture,
};

/// What an env returns as its observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Obs {
    /// The paper's three features, float32: x_diff, y_diff, y_vel (unscaled).
    Features,
    /// PLE's `getGameState()`, float64: eight values.
    State,
    /// The `k` newest 80 x 80 frames, uint8, oldest first.
    Frames(usize),
}

pub(crate) const STATE_LEN: usize = 8;

impl Obs {
    pub(crate) fn parse(observation: &str, frame_stack: usize) -> PyResult<Obs> {
        let obs = match observation {
            "features" => Obs::Features,
            "state" => Obs::State,
            "frames" => Obs::Frames(frame_stack),
            other => {
                return Err(PyValueError::new_err(format!(
                    "observation must be \"features\", \"state\" or \"frames\", not {other:?}"
                )));
            }
        };
        match obs {
            Obs::Frames(0) => Err(PyValueError::new_err("frame_stack must be at least 1")),
            Obs::Frames(k) if k > 64 => Err(PyValueError::new_err(format!(
                "frame_stack must be at most 64, not {k}"
            ))),
            Obs::Features | Obs::State if frame_stack != 1 => Err(PyValueError::new_err(format!(
                "frame_stack is {frame_stack}: only observation=\"frames\" stacks (features and \
                 state are one observation each)"
            ))),
            _ => Ok(obs),
        }
    }

    pub(crate) fn frames(self) -> usize {
        match self {
            Obs::Frames(k) => k,
            Obs::Features | Obs::State => 0,
        }
    }
}

pub(crate) fn state_array(s: GameState) -> [f64; STATE_LEN] {
    [
        s.player_y,
        s.player_vel,
        s.next_pipe_dist_to_player,
        s.next_pipe_top_y,
        s.next_pipe_bottom_y,
        s.next_next_pipe_dist_to_player,
        s.next_next_pipe_top_y,
        s.next_next_pipe_bottom_y,
    ]
}

/// The env config of the Python constructors' arguments (validated).
pub(crate) fn env_config(
    physics: &str,
    rewards: (f32, f32, f32),
    max_score: Option<u32>,
    max_steps: Option<u64>,
    frame_skip: u32,
) -> PyResult<EnvConfig> {
    let physics = Physics::parse(physics).map_err(|e| {
        PyValueError::new_err(format!(
            "physics must be ple (PyGame-Learning-Environment) or classic \
             (flappy-bird-gymnasium): {e}"
        ))
    })?;
    let (alive, pipe, death) = rewards;
    let config = EnvConfig {
        physics,
        rewards: Rewards { alive, pipe, death },
        course: CourseSpec::Random,
        max_steps,
        max_score,
        frame_skip,
    };
    config.check().map_err(to_py_err)?;
    Ok(config)
}

/// A Python action (an int, numpy integer or 0-d array): 0 = idle, 1 = flap.
pub(crate) fn action_of(action: &Bound<'_, PyAny>) -> PyResult<Action> {
    let a: i64 = action.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "an action must be an integer, 0 (idle) or 1 (flap), not {}",
            action
                .get_type()
                .name()
                .map_or("?".into(), |n| n.to_string())
        ))
    })?;
    Action::from_gym(a).map_err(to_py_err)
}

pub(crate) fn gymnasium_action(a: Action) -> i64 {
    match a {
        Action::Idle => 0,
        Action::Flap => 1,
    }
}

pub(crate) fn to_py_err(e: flapai::Error) -> PyErr {
    match &e {
        flapai::Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        flapai::Error::Io { .. } | flapai::Error::Image { .. } => PyOSError::new_err(e.to_string()),
        flapai::Error::Invalid(_) => PyValueError::new_err(e.to_string()),
    }
}

/// The game's 288 x 512 picture as a `(512, 288, 3)` uint8 array.
pub(crate) fn picture<'py>(py: Python<'py>, game: &Game) -> Bound<'py, PyArray3<u8>> {
    let picture = render_picture(game, PictureOptions::default());
    PyArray1::from_slice(py, picture.as_raw())
        .reshape([SCREEN_HEIGHT as usize, SCREEN_WIDTH as usize, 3])
        .expect("an RGB picture")
}
