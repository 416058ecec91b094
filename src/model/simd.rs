//! The SIMD level of the CNN's CPU kernels: the best this CPU has, or the one the environment
//! variable `FLAPAI_SIMD` forces (`avx512`, `avx2` or `scalar`), so that each level can be tested
//! and measured on one machine. `flapai bench --nets` prints the level it ran.
//!
//! What each level runs today: `avx512`, flapai's own kernels ([`super::direct`], x86_64 with
//! AVX-512F); `avx2` and `scalar`, im2col + `gemm` ([`super::im2col`]), whose multiply picks its
//! own instructions (AVX-512 too, where the CPU has it). Kernels of flapai's own for AVX2 and
//! NEON are the open part of the issue "Fast on every CPU".

use std::sync::OnceLock;

use crate::error::{Error, Result};

/// A SIMD level, lowest last.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Scalar,
    Avx2,
    Avx512,
}

/// The environment variable that forces a level.
pub const ENV: &str = "FLAPAI_SIMD";

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Avx512 => "avx512",
            Level::Avx2 => "avx2",
            Level::Scalar => "scalar",
        }
    }

    /// The best level this CPU has.
    pub fn detected() -> Level {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Level::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Level::Avx2;
            }
        }
        Level::Scalar
    }

    /// The level `value` (of `FLAPAI_SIMD`) names, if this CPU has it.
    pub fn parse(value: &str) -> Result<Level> {
        let level = match value.trim().to_ascii_lowercase().as_str() {
            "avx512" => Level::Avx512,
            "avx2" => Level::Avx2,
            "scalar" => Level::Scalar,
            _ => {
                return Err(Error::invalid(format!(
                    "{ENV}={value:?}: the levels are avx512, avx2 and scalar"
                )));
            }
        };
        let best = Level::detected();
        if level > best {
            return Err(Error::invalid(format!(
                "{ENV}={value}: this CPU's best level is {}",
                best.name()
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
        Ok(v) => Level::parse(&v),
        Err(std::env::VarError::NotPresent) => Ok(Level::detected()),
        Err(std::env::VarError::NotUnicode(v)) => Err(Error::invalid(format!(
            "{ENV}={v:?}: the levels are avx512, avx2 and scalar"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_a_level_above_the_cpus_is_refused() {
        assert_eq!(Level::parse("scalar").unwrap(), Level::Scalar);
        assert_eq!(
            Level::parse(" AVX2 ").ok().is_some(),
            Level::detected() >= Level::Avx2
        );
        let err = Level::parse("sse9").unwrap_err().to_string();
        assert!(err.contains("avx512, avx2 and scalar"), "{err}");
        if Level::detected() < Level::Avx512 {
            let err = Level::parse("avx512").unwrap_err().to_string();
            assert!(err.contains("this CPU's best level"), "{err}");
        }
    }
}
