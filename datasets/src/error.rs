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
    /// A rig or tag problem, from the vision crate.
    #[error(transparent)]
    Vision(#[from] pendulum_vision::VisionError),
    /// The plant or controller of a trajectory, from the control crate.
    #[error(transparent)]
    Control(#[from] pendulum_control::ControlError),
    /// A dataset file could not be written, from the recordings crate.
    #[error(transparent)]
    Recording(#[from] pendulum_recordings::RecordingError),
    /// OpenCV failed (encoding an image).
    #[error("opencv")]
    OpenCv(#[from] opencv::Error),
    /// A configuration value outside its allowed range.
    #[error(transparent)]
    OutOfRange(#[from] pendulum_limits::OutOfRange),
    /// Anything else about the dataset that is invalid.
    #[error("{0}")]
    Invalid(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, DatasetError>;
