//! What flapai needs of the machine it runs on, at the bottom of the crate: the SIMD level the
//! kernels and the vectorized envs run at ([`simd`], `FLAPAI_SIMD` forces one), the spinning
//! thread pool of the vectorized envs ([`pool`]), the allocator's settings ([`malloc`]) and
//! signals ([`signal`]: the stop requests a run heeds, stopping another process, and whether
//! one is alive).

pub mod malloc;
pub mod pool;
pub mod signal;
pub mod simd;
