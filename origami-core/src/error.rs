//! The one error type of origami-core: every failure names what was wrong.

use std::path::PathBuf;

/// Errors of origami-core; `is_bad_input` separates the user's mistakes from the rest.
#[derive(Debug, thiserror::Error)]
pub enum OrigamiError {
    /// The input data (arrays, shapes, values) cannot be used as given.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// A file could not be read or parsed; names the file, the key when known, and the problem.
    #[error("{}{}: {msg}", path.display(), key.as_ref().map(|k| format!(" [{k}]")).unwrap_or_default())]
    BadFile {
        /// The file that was being read.
        path: PathBuf,
        /// The key or field inside the file, when the problem is with one.
        key: Option<String>,
        /// What is wrong, in words.
        msg: String,
    },
    /// An operating-system error while writing or reading, with the path involved.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A numerical step failed where the input looked valid (e.g. an SVD that did not converge).
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// An environment was used against its contract (e.g. step before reset).
    #[error("environment: {0}")]
    Env(String),
}

impl OrigamiError {
    /// True when the error is the user's input (exit status 2 in the command lines).
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Self::InvalidInput(_) | Self::BadFile { .. })
    }

    /// Shorthand for [`OrigamiError::InvalidInput`].
    pub fn invalid(msg: impl Into<String>) -> Self {
        Self::InvalidInput(msg.into())
    }

    /// Shorthand for [`OrigamiError::BadFile`].
    pub fn bad_file(path: impl Into<PathBuf>, key: Option<&str>, msg: impl Into<String>) -> Self {
        Self::BadFile {
            path: path.into(),
            key: key.map(str::to_owned),
            msg: msg.into(),
        }
    }

    /// Shorthand for [`OrigamiError::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result alias used across origami-core.
pub type Result<T, E = OrigamiError> = std::result::Result<T, E>;
