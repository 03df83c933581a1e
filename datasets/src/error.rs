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
    /// A vision-crate error (a rig, the tracker, a tag), its source kept.
    #[error(transparent)]
    Vision(#[from] pendulum_vision::VisionError),
    /// A control-crate error (the plant, a controller), its source kept.
    #[error(transparent)]
    Control(#[from] pendulum_control::ControlError),
    /// OpenCV failed (image encoding).
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    /// A configuration value outside its allowed range.
    #[error("{what}: `{field}` = {value} is outside {allowed}")]
    OutOfRange {
        /// Which config.
        what: &'static str,
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, as text (`(0, 1000] Hz`).
        allowed: &'static str,
    },
    /// Anything else about the dataset that is invalid.
    #[error("{0}")]
    Invalid(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, DatasetError>;
