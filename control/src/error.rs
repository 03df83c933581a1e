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
    /// A configuration value outside its allowed range.
    #[error(transparent)]
    OutOfRange(#[from] pendulum_limits::OutOfRange),
    /// A configuration struct failed its `validate()` otherwise (values
    /// that do not fit together).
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
    /// A cart failed: its link, a sensor, its battery, or it was stopped.
    /// (Its message is the cart error's own, which names the cart: with a
    /// prefix of its own, `{:#}` said it twice, "cart: nxt …: nxt …".)
    #[error(transparent)]
    Cart(#[from] crate::cart::CartError),
    /// A fuzzy engine is structurally invalid or was fed wrong inputs.
    #[error("fuzzy engine: {0}")]
    Fuzzy(String),
}

/// Result alias for this crate.
pub type Result<T> = std::result::Result<T, ControlError>;

/// Longest piece of an input file an error message quotes, in characters:
/// enough to recognise a rule or a CSV cell, short enough that a 10 MB line
/// does not flood the terminal.
pub const MAX_QUOTED_CHARS: usize = 80;

/// `text` as an error message quotes it: whole when short, else its first
/// [`MAX_QUOTED_CHARS`] characters and how long it was.
pub fn excerpt(text: &str) -> String {
    match text.char_indices().nth(MAX_QUOTED_CHARS) {
        None => text.to_string(),
        Some((end, _)) => format!("{}… ({} characters)", &text[..end], text.chars().count()),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn long_text_is_quoted_in_part() {
        assert_eq!(super::excerpt("angle is Z"), "angle is Z");
        let long = "é".repeat(100_000);
        let e = super::excerpt(&long);
        assert!(e.starts_with(&"é".repeat(80)) && e.ends_with("… (100000 characters)") && e.chars().count() < 110, "{e}");
    }
}
