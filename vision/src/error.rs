//! The vision crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `pendulum-vision`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VisionError {
    /// A rig file that does not parse or names an unknown key.
    #[error("{}: {message}", path.display())]
    RigSyntax {
        /// The rig file.
        path: PathBuf,
        /// Parser message, with the line.
        message: String,
    },
    /// A rig whose values are inconsistent.
    #[error("invalid rig: {0}")]
    BadRig(String),
    /// A file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error; part of the message, not a separate `source()`,
        /// so that an error chain names it once.
        error: std::io::Error,
    },
    /// OpenCV failed.
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    /// A tag id the family does not have.
    #[error("tag id {id} is not in {family} (it has {count} codes)")]
    BadTagId {
        /// Requested id.
        id: u32,
        /// Family name.
        family: &'static str,
        /// Number of codes in the family.
        count: u32,
    },
    /// A frame source could not be opened or decoded.
    #[error("{path}: {reason}")]
    Source {
        /// What was being opened.
        path: String,
        /// Why it failed.
        reason: String,
    },
    /// A frame source of another crate failed (a recording, say); its
    /// error is kept whole as the source.
    #[error(transparent)]
    External(Box<dyn std::error::Error + Send + Sync>),
    /// A configuration value outside its allowed range (which config:
    /// `TrackerConfig`, `DetectorConfig`, `FitConfig`…).
    #[error(transparent)]
    OutOfRange(#[from] pendulum_limits::OutOfRange),
    /// Anything else.
    #[error("{0}")]
    Other(String),
}

/// Checks one config value: `Ok` when `ok(value)`, else
/// [`VisionError::OutOfRange`] naming the field, the value and `allowed`.
pub(crate) fn check(what: &'static str, field: &'static str, value: f64, allowed: &'static str, ok: bool) -> Result<()> {
    Ok(pendulum_limits::check(what, field, value, allowed, ok)?)
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, VisionError>;
