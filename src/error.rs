//! The one error type of metagrain: every failure a user can act on names the
//! input, the value it had and what is accepted.

use std::fmt;

/// A metagrain error. `InvalidParameter` is raised before any work starts.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A user-supplied parameter is outside what metagrain accepts.
    #[error("invalid {name} = {value}: {accepted}")]
    InvalidParameter {
        /// The parameter's name as the user wrote it (CLI flag or spec field).
        name: String,
        /// The offending value, formatted.
        value: String,
        /// What is accepted, in words.
        accepted: String,
    },
    /// The mesher could not produce a mesh of the required quality.
    #[error("meshing failed: {0}")]
    Mesh(String),
    /// A numerical failure (singular matrix, non-convergence...).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The campaign store (SQLite) refused an operation.
    #[error("campaign store: {0}")]
    Store(String),
    /// Slurm refused or could not be reached (`metagrain submit`, `status`).
    #[error("Slurm: {0}")]
    Slurm(String),
    /// A job was stopped on request (Ctrl-C) before it finished.
    #[error("stopped on request")]
    Cancelled,
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// metagrain's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Builds an [`Error::InvalidParameter`].
    pub fn invalid(name: impl Into<String>, value: impl fmt::Display, accepted: impl Into<String>) -> Self {
        Error::InvalidParameter {
            name: name.into(),
            value: value.to_string(),
            accepted: accepted.into(),
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}

impl From<rusqlite::Error> for Error {
    fn from(e: rusqlite::Error) -> Self {
        Error::Store(e.to_string())
    }
}
