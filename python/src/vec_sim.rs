//! [`VecSim`]: a vector env, its buffers copied into numpy arrays once per batch step.

use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use flapai::sim::{Action, FRAME_SIDE};
use flapai::vec_env::{Autoreset, VecEnv, VecOptions};

use crate::args::{Obs, STATE_LEN, env_config, picture, state_array, to_py_err};

/// N games stepped together. `flapai.FlappyBirdVectorEnv` wraps it.
#[pyclass(module = "flapai._flapai")]
pub(crate) struct VecSim {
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
        // The vectorized game plays every frame (`VecEnv` skips none).
        let config = env_config(physics, rewards, max_score, max_steps, 1)?;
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
