//! [`Policy`]: a run folder's or an export's greedy policy acting on a batch of observations.

use std::collections::HashMap;
use std::path::PathBuf;

use numpy::{
    PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use flapai::Named;
use flapai::agents::{AnyPolicy, Input, Policy as _, View, epsilon_greedy};
use flapai::eval::tie_generator;
use flapai::replay::Element;
use flapai::run;
use flapai::sim::{FRAME_SIDE, Features};

use crate::args::{STATE_LEN, gymnasium_action, to_py_err};

/// A trained agent's greedy policy, loaded from a run folder or an export.
#[pyclass(module = "flapai._flapai")]
pub(crate) struct Policy {
    policy: AnyPolicy,
    /// Breaks exact ties between the two actions (unvisited table states, a network's equal
    /// outputs), with the flap probability of the run.
    rng: Pcg64Mcg,
    /// Or, where `act` is told each row's course, that course's own generator, as `flapai eval`.
    course_rngs: HashMap<u64, Pcg64Mcg>,
    agent: &'static str,
    /// Frames each of its decisions played in training (its run's `--frame-skip`).
    frame_skip: u32,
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

    /// Frames each decision plays (its run's `--frame-skip`, the env's `frame_skip`): 1 for a
    /// run that decided every frame.
    #[getter]
    fn frame_skip(&self) -> u32 {
        self.frame_skip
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
pub(crate) fn load_policy(py: Python<'_>, path: PathBuf, seed: u64) -> PyResult<Policy> {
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
        frame_skip: loaded.config.env.frame_skip,
        episode: loaded.episode,
        checkpoint: loaded.checkpoint,
        choice: loaded.choice.describe(),
        policy: loaded.policy,
        rng: Pcg64Mcg::seed_from_u64(seed),
        course_rngs: HashMap::new(),
    })
}
