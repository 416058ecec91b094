//! The library's error type: every failure names what it was working on.

use std::path::{Path, PathBuf};

/// Errors of the flapai library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    // The cause is part of the message, not a `source()`: a report that prints the chain
    // (anyhow's `{:#}`) would print it twice.
    /// A file or folder could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// A picture could not be encoded or written.
    #[error("{}: {error}", path.display())]
    Image {
        /// The path.
        path: PathBuf,
        /// Why.
        error: image::ImageError,
    },
    /// Input that could not be understood (a list, a number, a file's contents).
    #[error("{0}")]
    Invalid(String),
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// The error of `source` on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Error {
        Error::Io {
            path: path.to_owned(),
            error: source,
        }
    }

    /// The error of `source` on `path`.
    pub fn image(path: &Path, source: image::ImageError) -> Error {
        Error::Image {
            path: path.to_owned(),
            error: source,
        }
    }

    /// Bad input, with the message that names it.
    pub fn invalid(msg: impl Into<String>) -> Error {
        Error::Invalid(msg.into())
    }
}
