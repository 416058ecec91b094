//! The library's error type: every failure names what it was working on.

use std::path::{Path, PathBuf};

/// Errors of the flapai library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    // The cause is part of the message, not a `source()`: a report that prints the chain
    // (anyhow's `{:#}`) would print it twice.
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {error}", path.display())]
    Image {
        path: PathBuf,
        error: image::ImageError,
    },
    /// Input that could not be understood (a list, a number, a file's contents).
    #[error("{0}")]
    Invalid(String),
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: &Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.to_owned(),
            error: source,
        }
    }

    pub fn image(path: &Path, source: image::ImageError) -> Error {
        Error::Image {
            path: path.to_owned(),
            error: source,
        }
    }

    pub fn invalid(msg: impl Into<String>) -> Error {
        Error::Invalid(msg.into())
    }
}
