//! The SIMD level of the CNN's CPU kernels: the best this CPU has, or the one the environment
//! variable `FLAPAI_SIMD` forces (`avx512`, `avx2`, `neon` or `scalar`), so that each level can
//! be tested and measured on one machine. `flapai bench --nets` prints the level it ran.
//!
//! What each level runs: `avx512`, `avx2` and `neon`, flapai's own kernels ([`super::direct`]:
//! x86_64 with AVX-512F, x86_64 with AVX2 + FMA, aarch64); `scalar`, im2col + `gemm`
//! ([`super::im2col`]), whose multiply picks its own instructions (whatever the CPU has).

use std::sync::OnceLock;

use clap::ValueEnum;

use crate::error::{Error, Result};
use crate::named::Named;

/// A SIMD level, best first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Level {
    /// x86_64 with AVX-512F.
    Avx512,
    /// x86_64 with AVX2 and FMA.
    Avx2,
    /// aarch64's NEON.
    Neon,
    /// No SIMD kernels of flapai's own: im2col + `gemm`.
    Scalar,
}

impl Named for Level {}

/// The environment variable that forces a level.
pub const ENV: &str = "FLAPAI_SIMD";

impl Level {
    /// Every level, best first.
    pub fn all() -> impl Iterator<Item = Level> {
        Level::value_variants().iter().copied()
    }

    /// Whether this CPU has the level.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "aarch64")]
            Level::Neon => std::arch::is_aarch64_feature_detected!("neon"),
            Level::Scalar => true,
            #[allow(unreachable_patterns)] // the levels of other CPUs
            _ => false,
        }
    }

    /// The best level this CPU has.
    pub fn detected() -> Level {
        Level::all()
            .find(|l| l.available())
            .unwrap_or(Level::Scalar)
    }

    /// The level `value` (of `FLAPAI_SIMD`) names, if this CPU has it.
    pub fn forced(value: &str) -> Result<Level> {
        let wanted = value.trim().to_ascii_lowercase();
        let level = <Level as Named>::parse(&wanted).map_err(|_| {
            Error::invalid(format!(
                "{ENV}={value:?}: the levels are {}",
                Level::names()
            ))
        })?;
        if !level.available() {
            return Err(Error::invalid(format!(
                "{ENV}={value}: this CPU does not have it (its best level is {})",
                Level::detected().name()
            )));
        }
        Ok(level)
    }
}

/// The level of this process: `FLAPAI_SIMD`'s if it is set (checked by [`check`]), else the
/// best this CPU has. Read once.
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| match check() {
        Ok(level) => level,
        Err(e) => {
            let best = Level::detected();
            eprintln!("warning: {e}; running at {}", best.name());
            best
        }
    })
}

/// The level `FLAPAI_SIMD` asks for (the best this CPU has when it is unset), or why it cannot
/// be had: what the command line checks before it starts.
pub fn check() -> Result<Level> {
    match std::env::var(ENV) {
        Ok(v) => Level::forced(&v),
        Err(std::env::VarError::NotPresent) => Ok(Level::detected()),
        Err(std::env::VarError::NotUnicode(v)) => Err(Error::invalid(format!(
            "{ENV}={v:?}: the levels are {}",
            Level::names()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_a_level_above_the_cpus_is_refused() {
        assert_eq!(Level::forced("scalar").unwrap(), Level::Scalar);
        assert_eq!(Level::forced(" AVX2 ").is_ok(), Level::Avx2.available());
        let err = Level::forced("sse9").unwrap_err().to_string();
        assert!(err.contains("avx512, avx2, neon and scalar"), "{err}");
        for missing in Level::all().filter(|l| !l.available()) {
            let err = Level::forced(missing.name()).unwrap_err().to_string();
            assert!(err.contains("this CPU does not have it"), "{err}");
        }
    }
}
