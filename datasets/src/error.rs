//! The datasets crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `pendulum-datasets`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be created, written or read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error; part of the message, not a separate `source()`,
        /// so that an error chain names it once.
        error: std::io::Error,
    },
    /// The MCAP library failed.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// JSON encoding failed.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
    /// A topic was written before it was declared.
    #[error("unknown topic `{0}`")]
    UnknownTopic(String),
    /// Anything else about the dataset that is invalid.
    #[error("{0}")]
    Invalid(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, DatasetError>;
