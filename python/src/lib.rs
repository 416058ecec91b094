//! `flapai._flapai`: the Rust half of the Python package. Three classes over the library's own
//! types, each a thin layer that converts at the boundary and nothing else:
//!
//! - [`Sim`]: one [`Env`] and its observation (features, PLE's game state, or a stack of 80 x 80
//!   frames); `flapai.FlappyBirdEnv` (Python) is a Gymnasium `Env` over it whose `step` is this
//!   class's own, so a step costs one call across the boundary;
//! - [`VecSim`]: a [`VecEnv`], its buffers copied into numpy arrays once per batch step (no
//!   Python object per env); `flapai.FlappyBirdVectorEnv` is a Gymnasium `VectorEnv` over it;
//! - [`Policy`]: a run folder's or an export's greedy policy ([`run::load_chosen`]) acting on
//!   a batch of observations in the env's layout.
//!
//! Actions follow Gymnasium's Flappy Bird (flappy-bird-gymnasium, `flapai trace`): 0 = idle,
//! 1 = flap. Bad input raises `ValueError` / `TypeError` / `FileNotFoundError` with a message
//! that names it; nothing here panics on what a caller passes.

use std::collections::HashMap;
use std::path::PathBuf;

use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use flapai::Named;
use flapai::agents::{AnyPolicy, Input, Policy as _, View, epsilon_greedy};
use flapai::eval::tie_generator;
use flapai::replay::Element;
use flapai::run;
use flapai::sim::physics::{SCREEN_HEIGHT, SCREEN_WIDTH};
use flapai::sim::{
    Action, Course, CourseSpec, Env, EnvConfig, FRAME_LEN, FRAME_SIDE, Features, Game, GameState,
    Physics, PictureOptions, Rewards, fill_stack, push_frame, render_picture,
};
use flapai::vec_env::{Autoreset, VecEnv, VecOptions};

/// What an env returns as its observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Obs {
    /// The paper's three features, float32: x_diff, y_diff, y_vel (unscaled).
    Features,
    /// PLE's `getGameState()`, float64: eight values.
    State,
    /// The `k` newest 80 x 80 frames, uint8, oldest first.
    Frames(usize),
}

const STATE_LEN: usize = 8;

impl Obs {
    fn parse(observation: &str, frame_stack: usize) -> PyResult<Obs> {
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

    fn frames(self) -> usize {
        match self {
            Obs::Frames(k) => k,
            Obs::Features | Obs::State => 0,
        }
    }
}

fn state_array(s: GameState) -> [f64; STATE_LEN] {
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
fn env_config(
    physics: &str,
    rewards: (f32, f32, f32),
    max_score: Option<u32>,
    max_steps: Option<u64>,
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
    };
    config.check().map_err(to_py_err)?;
    Ok(config)
}

/// A Python action (an int, numpy integer or 0-d array): 0 = idle, 1 = flap.
fn action_of(action: &Bound<'_, PyAny>) -> PyResult<Action> {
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

fn gymnasium_action(a: Action) -> i64 {
    match a {
        Action::Idle => 0,
        Action::Flap => 1,
    }
}

fn to_py_err(e: flapai::Error) -> PyErr {
    match &e {
        flapai::Error::Io { error, .. } if error.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        flapai::Error::Io { .. } | flapai::Error::Image { .. } => PyOSError::new_err(e.to_string()),
        flapai::Error::Invalid(_) => PyValueError::new_err(e.to_string()),
    }
}

/// The game's 288 x 512 picture as a `(512, 288, 3)` uint8 array.
fn picture<'py>(py: Python<'py>, game: &Game) -> Bound<'py, PyArray3<u8>> {
    let picture = render_picture(game, PictureOptions::default());
    PyArray1::from_slice(py, picture.as_raw())
        .reshape([SCREEN_HEIGHT as usize, SCREEN_WIDTH as usize, 3])
        .expect("an RGB picture")
}

/// One game and its observation. `flapai.FlappyBirdEnv` wraps it.
#[pyclass(module = "flapai._flapai")]
struct Sim {
    config: EnvConfig,
    env: Env,
    /// The random-course env, kept aside while a given course (`reset(gaps=...)`) plays.
    random: Option<Env>,
    obs: Obs,
    /// The frame stack, `k * 6400` bytes, oldest first.
    stack: Vec<u8>,
}

impl Sim {
    fn observation<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        match self.obs {
            Obs::Features => PyArray1::from_slice(py, &self.env.features().to_array()).into_any(),
            Obs::State => {
                PyArray1::from_slice(py, &state_array(self.env.game().state())).into_any()
            }
            Obs::Frames(k) => PyArray1::from_slice(py, &self.stack)
                .reshape([k, FRAME_SIDE, FRAME_SIDE])
                .expect("a stack of k frames")
                .into_any(),
        }
    }

    fn first_frames(&mut self) {
        if self.obs.frames() > 0 {
            fill_stack(self.env.game(), &mut self.stack);
        }
    }

    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let info = PyDict::new(py);
        info.set_item("score", self.env.game().score)?;
        Ok(info)
    }
}

#[pymethods]
impl Sim {
    #[new]
    #[pyo3(signature = (physics, observation, frame_stack, rewards, max_score, max_steps, seed))]
    fn new(
        physics: &str,
        observation: &str,
        frame_stack: usize,
        rewards: (f32, f32, f32),
        max_score: Option<u32>,
        max_steps: Option<u64>,
        seed: u64,
    ) -> PyResult<Sim> {
        let config = env_config(physics, rewards, max_score, max_steps)?;
        let obs = Obs::parse(observation, frame_stack)?;
        let mut sim = Sim {
            env: Env::new(config.clone(), seed),
            config,
            random: None,
            obs,
            stack: vec![0; obs.frames() * FRAME_LEN],
        };
        sim.first_frames();
        Ok(sim)
    }

    /// Starts an episode: the random course reseeded with `seed` (or going on with its
    /// stream), or the course of `gaps` (gap tops, the first three the initial pipes').
    #[pyo3(signature = (seed=None, gaps=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        gaps: Option<Vec<u32>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        match gaps {
            Some(gaps) => {
                flapai::trace::check_gaps(&gaps).map_err(to_py_err)?;
                if gaps.len() < 3 {
                    return Err(PyValueError::new_err(format!(
                        "options[\"gaps\"] has {} gap(s): a course needs at least the three of \
                         the initial pipes",
                        gaps.len()
                    )));
                }
                let spec = CourseSpec::List(gaps);
                let config = EnvConfig {
                    course: spec.clone(),
                    ..self.config.clone()
                };
                let course = Course::new(config.physics, &spec, 0);
                let given = Env::from_course(config, course);
                let random = std::mem::replace(&mut self.env, given);
                self.random.get_or_insert(random);
                if let Some(seed) = seed {
                    self.random.as_mut().expect("kept aside").reset(Some(seed));
                }
            }
            None => {
                if let Some(random) = self.random.take() {
                    self.env = random;
                }
                self.env.reset(seed);
            }
        }
        self.first_frames();
        Ok((self.observation(py), self.info(py)?))
    }

    /// Plays one frame: `(observation, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, f64, bool, bool, Bound<'py, PyDict>)> {
        let action = action_of(action)?;
        if self.env.is_over() {
            return Err(PyRuntimeError::new_err(
                "step() after the episode ended (terminated or truncated): call reset() first",
            ));
        }
        let s = self.env.step(action);
        if self.obs.frames() > 0 {
            push_frame(self.env.game(), &mut self.stack);
        }
        Ok((
            self.observation(py),
            f64::from(s.reward),
            s.terminated,
            s.truncated,
            self.info(py)?,
        ))
    }

    /// The 288 x 512 picture of the game, `(512, 288, 3)` uint8.
    fn render<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<u8>> {
        picture(py, self.env.game())
    }

    /// Pipes passed in this episode.
    #[getter]
    fn score(&self) -> u32 {
        self.env.game().score
    }

    /// Steps played in this episode.
    #[getter]
    fn steps(&self) -> u64 {
        self.env.steps()
    }

    /// Does nothing: what one call across the boundary costs, for the benchmark.
    fn noop(&self) {}
}

/// N games stepped together. `flapai.FlappyBirdVectorEnv` wraps it.
#[pyclass(module = "flapai._flapai")]
struct VecSim {
    venv: VecEnv,
    obs: Obs,
    actions: Vec<Action>,
}

impl VecSim {
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.venv.len();
        Ok(match self.obs {
            Obs::Features => PyArray1::from_slice(py, self.venv.features())
                .reshape([n, 3])?
                .into_any(),
            Obs::State => {
                let states: Vec<f64> = (0..n)
                    .flat_map(|i| state_array(self.venv.game(i).state()))
                    .collect();
                PyArray1::from_vec(py, states)
                    .reshape([n, STATE_LEN])?
                    .into_any()
            }
            Obs::Frames(k) => PyArray1::from_slice(py, self.venv.frames())
                .reshape(vec![n, k, FRAME_SIDE, FRAME_SIDE])?
                .into_any(),
        })
    }
}

#[pymethods]
impl VecSim {
    #[new]
    #[pyo3(signature = (num_envs, physics, observation, frame_stack, rewards, max_score, max_steps, autoreset, seed, threads=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        physics: &str,
        observation: &str,
        frame_stack: usize,
        rewards: (f32, f32, f32),
        max_score: Option<u32>,
        max_steps: Option<u64>,
        autoreset: &str,
        seed: u64,
        threads: Option<usize>,
    ) -> PyResult<VecSim> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        if threads == Some(0) {
            return Err(PyValueError::new_err(
                "threads must be at least 1 (or None)",
            ));
        }
        let config = env_config(physics, rewards, max_score, max_steps)?;
        let obs = Obs::parse(observation, frame_stack)?;
        let autoreset = match autoreset {
            "next_step" => Autoreset::NextStep,
            "same_step" => Autoreset::SameStep,
            "disabled" => Autoreset::Disabled,
            other => {
                return Err(PyValueError::new_err(format!(
                    "autoreset must be \"next_step\", \"same_step\" or \"disabled\", not {other:?}"
                )));
            }
        };
        let options = VecOptions {
            frames: obs.frames(),
            autoreset,
            threads,
            simd: None,
        };
        Ok(VecSim {
            venv: VecEnv::with_options(&config, num_envs, seed, options),
            obs,
            actions: vec![Action::Idle; num_envs],
        })
    }

    /// Resets every env (env i reseeded with `seeds[i]` where given) or, with `mask`, only the
    /// envs it marks; returns the observations of all.
    #[pyo3(signature = (seeds=None, mask=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let n = self.venv.len();
        if let Some(s) = &seeds
            && s.len() != n
        {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {n} envs: give one per env (or one int)",
                s.len()
            )));
        }
        let mask = match &mask {
            Some(m) => {
                let m = m.as_slice()?;
                if m.len() != n {
                    return Err(PyValueError::new_err(format!(
                        "reset_mask has {} entries for {n} envs",
                        m.len()
                    )));
                }
                m.to_vec()
            }
            None => vec![true; n],
        };
        for (i, &reset) in mask.iter().enumerate() {
            if reset {
                let seed = seeds.as_ref().and_then(|s| s[i]);
                self.venv.reset(i, seed);
            }
        }
        self.observations(py)
    }

    /// Steps every env: `(observations, rewards, terminations, truncations)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyAny>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let n = self.venv.len();
        let given = actions.as_slice()?;
        if given.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} actions for {n} envs",
                given.len()
            )));
        }
        // Checked, then converted: two straight loops the compiler vectorizes (a match per
        // action cost a quarter of a 4096-env step).
        if given.iter().fold(false, |bad, &a| bad | (a as u64 > 1)) {
            let a = given.iter().find(|&&a| a as u64 > 1).unwrap_or(&-1);
            return Err(to_py_err(Action::from_gym(*a).unwrap_err()));
        }
        for (slot, &a) in self.actions.iter_mut().zip(given) {
            *slot = if a == 1 { Action::Flap } else { Action::Idle };
        }
        if let Some(i) = self.venv.first_over() {
            return Err(PyRuntimeError::new_err(format!(
                "env {i}'s episode is over and autoreset is \"disabled\": reset it first \
                 (reset(options={{\"reset_mask\": mask}}))"
            )));
        }
        let (venv, actions) = (&mut self.venv, &self.actions);
        py.detach(|| venv.step(actions));
        let rewards = PyArray1::<f64>::zeros(py, n, false);
        let terminated = PyArray1::<bool>::zeros(py, n, false);
        let truncated = PyArray1::<bool>::zeros(py, n, false);
        self.venv.outcomes_into(
            rewards.readwrite().as_slice_mut()?,
            terminated.readwrite().as_slice_mut()?,
            truncated.readwrite().as_slice_mut()?,
        );
        Ok((self.observations(py)?, rewards, terminated, truncated))
    }

    /// Each env's score (pipes passed in its current episode; its final one where the last
    /// step ended it under next-step or disabled autoreset).
    fn scores<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let scores: Vec<i64> = self.venv.scores().iter().map(|&s| i64::from(s)).collect();
        PyArray1::from_vec(py, scores)
    }

    /// The envs whose episode the last step ended, with each one's score, length and return:
    /// `[(env, score, steps, return)]`.
    fn ended(&self) -> Vec<(usize, u32, u64, f64)> {
        self.venv
            .ended()
            .iter()
            .map(|e| (e.env, e.score, e.steps, e.ret))
            .collect()
    }

    /// The observation that ended env `i`'s episode in the last step (same-step autoreset).
    fn final_observation<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyAny>> {
        if i >= self.venv.len() {
            return Err(PyValueError::new_err(format!(
                "env {i} does not exist ({} envs)",
                self.venv.len()
            )));
        }
        Ok(match self.obs {
            Obs::Features => {
                PyArray1::from_slice(py, &self.venv.final_features(i).to_array()).into_any()
            }
            Obs::State => {
                PyArray1::from_slice(py, &state_array(self.venv.final_state(i))).into_any()
            }
            Obs::Frames(k) => PyArray1::from_slice(py, self.venv.final_frame(i))
                .reshape([k, FRAME_SIDE, FRAME_SIDE])?
                .into_any(),
        })
    }

    /// Env `i`'s 288 x 512 picture, `(512, 288, 3)` uint8.
    fn render<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        if i >= self.venv.len() {
            return Err(PyValueError::new_err(format!(
                "env {i} does not exist ({} envs)",
                self.venv.len()
            )));
        }
        Ok(picture(py, &self.venv.game(i)))
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.venv.len()
    }
}

/// A trained agent's greedy policy, loaded from a run folder or an export.
#[pyclass(module = "flapai._flapai")]
struct Policy {
    policy: AnyPolicy,
    /// Breaks exact ties between the two actions (unvisited table states, a network's equal
    /// outputs), with the flap probability of the run.
    rng: Pcg64Mcg,
    /// Or, where `act` is told each row's course, that course's own generator, as `flapai eval`.
    course_rngs: HashMap<u64, Pcg64Mcg>,
    agent: &'static str,
    episode: u64,
    checkpoint: PathBuf,
    choice: String,
}

impl Policy {
    /// The policy's input rows of a batch of observations (see `act`).
    fn rows(&self, observations: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, usize)> {
        let view = self.policy.view();
        let array = observations.cast::<PyUntypedArray>().map_err(|_| {
            PyTypeError::new_err("observations must be a numpy array (one row per game)")
        })?;
        let shape = array.shape().to_vec();
        match view {
            View::Net(Input::Frames(k)) => {
                let frames = observations.cast::<PyArrayDyn<u8>>().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "this {} policy sees frames: observations must be uint8 (the env's \
                         observation=\"frames\"), not {}",
                        self.agent,
                        array.dtype()
                    ))
                })?;
                let want = [k, FRAME_SIDE, FRAME_SIDE];
                let n = match shape.as_slice() {
                    [n, rest @ ..] if rest == want => *n,
                    rest if rest == want => 1,
                    _ => {
                        return Err(PyValueError::new_err(format!(
                            "this {} policy sees stacks of {k} frames: observations must be \
                             (batch, {k}, 80, 80) or ({k}, 80, 80), not {shape:?}",
                            self.agent
                        )));
                    }
                };
                let frames = frames.readonly();
                let px = frames.as_slice()?;
                Ok((px.iter().map(|&p| p.to_input()).collect(), n))
            }
            View::Net(Input::Features(_)) | View::Cells(_) | View::Features => {
                let needs_gaps = matches!(view, View::Cells(c) if c.needs_gaps());
                let (n, width) = match shape.as_slice() {
                    [n, w] => (*n, *w),
                    [w] => (1, *w),
                    _ => (0, 0),
                };
                let values: Vec<f64> = match width {
                    3 if needs_gaps => {
                        return Err(PyValueError::new_err(
                            "this tabular policy (the lookahead state) needs the next two \
                             pipes' gaps: give it the env's observation=\"state\", not \
                             \"features\"",
                        ));
                    }
                    3 | STATE_LEN => observations
                        .call_method1("astype", ("float64",))?
                        .call_method1("ravel", ())?
                        .extract()?,
                    _ => {
                        return Err(PyValueError::new_err(format!(
                            "this {} policy reads features (batch, 3) or game states (batch, 8), \
                             not an array of shape {shape:?}",
                            self.agent
                        )));
                    }
                };
                let mut rows = Vec::with_capacity(n * view.row_len());
                for o in values.chunks_exact(width) {
                    let (features, gap_jump) = if width == 3 {
                        let f = Features {
                            x_diff: o[0] as f32,
                            y_diff: o[1] as f32,
                            y_vel: o[2] as f32,
                        };
                        (f, 0.0)
                    } else {
                        // As Game::features computes them from the same values.
                        let f = Features {
                            x_diff: o[2] as f32,
                            y_diff: (o[4] - o[0]) as f32,
                            y_vel: o[1] as f32,
                        };
                        (f, o[6] - o[3])
                    };
                    match view {
                        View::Net(input) => {
                            rows.extend(input.scaled_features(features).expect("features"))
                        }
                        View::Cells(coder) => {
                            rows.extend(coder.cells_of(features, || gap_jump).map(|c| c as f32))
                        }
                        View::Features => rows.extend(features.to_array()),
                    }
                }
                Ok((rows, n))
            }
        }
    }
}

#[pymethods]
impl Policy {
    /// The greedy actions (0 = idle, 1 = flap) of a batch of observations, as the env gives
    /// them: features `(batch, 3)`, states `(batch, 8)` or frame stacks `(batch, k, 80, 80)`.
    ///
    /// Exact ties are broken at random with the run's flap probability: by the policy's own
    /// generator, or, given `courses` (each row's course seed, uint64), by each course's own
    /// generator as `flapai eval` breaks them, so that a rollout on the same courses plays
    /// `flapai eval`'s games exactly. `forget_courses()` starts those generators again.
    #[pyo3(signature = (observations, courses=None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
        courses: Option<PyReadonlyArray1<'py, u64>>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let (rows, n) = self.rows(observations)?;
        let courses = courses.as_ref().map(|c| c.as_slice()).transpose()?;
        if let Some(c) = courses
            && c.len() != n
        {
            return Err(PyValueError::new_err(format!(
                "{} courses for {n} observations: give one per row",
                c.len()
            )));
        }
        let policy = &self.policy;
        let q = py.detach(|| policy.q_values(&rows, n));
        let flap_prob = self.policy.flap_prob();
        let actions: Vec<i64> = q
            .iter()
            .enumerate()
            .map(|(i, &q)| {
                let rng = match courses {
                    Some(c) => self
                        .course_rngs
                        .entry(c[i])
                        .or_insert_with(|| tie_generator(c[i])),
                    None => &mut self.rng,
                };
                gymnasium_action(epsilon_greedy(q, 0.0, flap_prob, rng))
            })
            .collect();
        Ok(PyArray1::from_vec(py, actions))
    }

    /// Starts each course's tie-breaking generator again (see `act`).
    fn forget_courses(&mut self) {
        self.course_rngs.clear();
    }

    /// The action values of a batch of observations, `(batch, 2)`: column 0 idle, column 1 flap
    /// (the env's action numbers).
    fn q_values<'py>(
        &self,
        py: Python<'py>,
        observations: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (rows, n) = self.rows(observations)?;
        let policy = &self.policy;
        let q = py.detach(|| policy.q_values(&rows, n));
        let flat: Vec<f64> = q.iter().flat_map(|q| [q[1], q[0]]).collect();
        PyArray1::from_vec(py, flat).reshape([n, 2])
    }

    /// The agent: "random", "sarsa", "qlearning", "linear", "ffnn" or "cnn".
    #[getter]
    fn agent(&self) -> &'static str {
        self.agent
    }

    /// The env observation it reads: "features", "state" (the lookahead table) or "frames".
    #[getter]
    fn observation(&self) -> &'static str {
        match self.policy.view() {
            View::Net(Input::Frames(_)) => "frames",
            View::Cells(c) if c.needs_gaps() => "state",
            _ => "features",
        }
    }

    /// Frames per observation (the env's `frame_stack`), 1 for the others.
    #[getter]
    fn frame_stack(&self) -> usize {
        match self.policy.view() {
            View::Net(Input::Frames(k)) => k,
            _ => 1,
        }
    }

    /// Training episodes of the checkpoint.
    #[getter]
    fn episode(&self) -> u64 {
        self.episode
    }

    /// The checkpoint file it came from.
    #[getter]
    fn checkpoint(&self) -> PathBuf {
        self.checkpoint.clone()
    }

    /// Why that checkpoint (the run's best on validation, its newest, or the file given).
    #[getter]
    fn choice(&self) -> &str {
        &self.choice
    }

    fn __repr__(&self) -> String {
        format!(
            "<flapai.Policy {} from {} ({})>",
            self.agent,
            self.checkpoint.display(),
            self.choice
        )
    }
}

/// The greedy policy of a run folder (its best checkpoint on validation, else its newest), an
/// export, or one checkpoint file in a run folder. `seed` seeds the tie-breaking generator.
#[pyfunction]
#[pyo3(signature = (path, seed=0))]
fn load_policy(py: Python<'_>, path: PathBuf, seed: u64) -> PyResult<Policy> {
    if !path.exists() {
        return Err(PyFileNotFoundError::new_err(format!(
            "{}: no such run folder or checkpoint",
            path.display()
        )));
    }
    let loaded = py
        .detach(|| run::load_chosen(&path, None))
        .map_err(to_py_err)?;
    Ok(Policy {
        agent: loaded.config.agent.name(),
        episode: loaded.episode,
        checkpoint: loaded.checkpoint,
        choice: loaded.choice.describe(),
        policy: loaded.policy,
        rng: Pcg64Mcg::seed_from_u64(seed),
        course_rngs: HashMap::new(),
    })
}

#[pymodule]
fn _flapai(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Sim>()?;
    m.add_class::<VecSim>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(load_policy, m)?)?;
    m.add("FRAME_SIDE", FRAME_SIDE)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
