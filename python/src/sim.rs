//! [`Sim`]: one env and its observation.

use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use flapai::sim::{
    Course, CourseSpec, Env, EnvConfig, FRAME_LEN, FRAME_SIDE, fill_stack, push_frame,
};

use crate::args::{Obs, action_of, env_config, picture, state_array, to_py_err};

/// One game and its observation. `flapai.FlappyBirdEnv` wraps it.
#[pyclass(module = "flapai._flapai")]
pub(crate) struct Sim {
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
    #[pyo3(signature = (physics, observation, frame_stack, rewards, max_score, max_steps, seed, frame_skip=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        physics: &str,
        observation: &str,
        frame_stack: usize,
        rewards: (f32, f32, f32),
        max_score: Option<u32>,
        max_steps: Option<u64>,
        seed: u64,
        frame_skip: u32,
    ) -> PyResult<Sim> {
        let config = env_config(physics, rewards, max_score, max_steps, frame_skip)?;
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

    /// Plays one step, its frame skip's frames with `action` (fewer if the episode ends first),
    /// their rewards summed: `(observation, reward, terminated, truncated, info)`.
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

    /// Steps played in this episode (a step plays `frame_skip` frames).
    #[getter]
    fn steps(&self) -> u64 {
        self.env.steps()
    }

    /// Does nothing: what one call across the boundary costs, for the benchmark.
    fn noop(&self) {}
}
