//! The control crate's error type.

/// Everything that can go wrong in `pendulum-control`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ControlError {
    /// A physical parameter is outside its valid range.
    #[error("parameter `{name}` = {value} is invalid: {reason}")]
    BadParameter {
        /// Parameter name, as in the params file.
        name: &'static str,
        /// The value that was given.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A preset name that does not exist.
    #[error("unknown preset `{given}` (expected one of: {expected})")]
    UnknownPreset {
        /// The name that was asked for.
        given: String,
        /// The names that exist.
        expected: String,
    },
    /// A configuration struct failed its `validate()`.
    #[error("invalid {what}: {reason}")]
    BadConfig {
        /// Which config.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A numeric computation could not be completed.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// A fuzzy engine could not be parsed; carries the line number (1-based).
    #[error("line {line}: {message}")]
    Parse {
        /// 1-based line in the engine file.
        line: usize,
        /// What is wrong there.
        message: String,
    },
    /// A cart did not answer as its protocol says.
    #[error("cart: {0}")]
    Cart(String),
    /// A fuzzy engine is structurally invalid or was fed wrong inputs.
    #[error("fuzzy engine: {0}")]
    Fuzzy(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ControlError>;
