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

mod args;
mod policy;
mod sim;
mod vec_sim;

use pyo3::prelude::*;

use flapai::sim::{FRAME_SIDE, MAX_FRAME_SKIP};
use policy::{Policy, load_policy};
use sim::Sim;
use vec_sim::VecSim;

#[pymodule]
fn _flapai(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Sim>()?;
    m.add_class::<VecSim>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(load_policy, m)?)?;
    m.add("FRAME_SIDE", FRAME_SIDE)?;
    m.add("MAX_FRAME_SKIP", MAX_FRAME_SKIP)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
