//! The calibration crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `pendulum-calib`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CalibError {
    /// OpenCV failed.
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    /// A calibration file that lacks a field or has a wrong shape.
    #[error("{}: {message}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Too few usable views.
    #[error("{found} usable views, {needed} needed ({} more)", needed - found)]
    TooFewViews {
        /// Views with a detected board.
        found: usize,
        /// Views required.
        needed: usize,
    },
    /// The views cannot determine the parameters.
    #[error("degenerate view set: {0}")]
    Degenerate(String),
    /// A vision-crate error.
    #[error(transparent)]
    Vision(#[from] pendulum_vision::VisionError),
    /// A value outside its allowed range (of a file or a config).
    #[error(transparent)]
    OutOfRange(#[from] pendulum_limits::OutOfRange),
    /// Anything else.
    #[error("{0}")]
    Other(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, CalibError>;
