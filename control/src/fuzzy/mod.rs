//! A fuzzy inference engine with fuzzylite 6 semantics.
//!
//! - [`term::Term`]: the twenty-one membership functions, [`function`]'s
//!   formulas (`Function` terms) among them.
//! - [`ops`]: T-norms, S-norms, hedges, and fuzzylite's tolerant comparisons.
//! - [`rule`]: the rule language (`if … then … with w`).
//! - [`defuzz`]: the integral defuzzifiers (Centroid, Bisector,
//!   S/L/MeanOfMaximum) and the weighted ones (Takagi–Sugeno, Tsukamoto).
//! - [`engine::EngineSpec`] (data) → [`engine::Engine`] (compiled, evaluable).
//! - [`fll`] and [`fis`]: fuzzylite's FLL and the FIS format as MATLAB,
//!   Octave and fuzzylite write it, read as fuzzylite 6 reads them.
//! - [`surface::Surface`]: a precomputed lookup table for real-time loops.
//! - [`controllers`]: the paper's Mamdani controller and the fuzzy
//!   self-tuning PID, with engines shipped in `control/engines/`.
//!
//! NaN inputs are rejected by [`engine::Engine::process`] with an error
//! naming the input: fuzzylite would silently drop such propositions
//! (its min/max ignore NaN), which would make a dead sensor look like a zero.

pub mod controllers;
pub mod defuzz;
pub mod engine;
pub mod fis;
pub mod fll;
pub mod function;
pub mod ops;
pub mod rule;
pub mod surface;
pub mod term;
#[cfg(test)]
mod dialect_tests;
#[cfg(test)]
mod tests;

pub use engine::{Engine, EngineSpec};

use crate::error::Result;

/// Parses and compiles an FLL engine.
pub fn engine_from_fll(text: &str) -> Result<Engine> {
    Engine::new(fll::parse(text)?)
}

/// Parses and compiles a MATLAB FIS engine.
pub fn engine_from_fis(text: &str) -> Result<Engine> {
    Engine::new(fis::parse(text)?)
}

/// Parses an engine by format name (`fll` or `fis`).
pub fn engine_from_text(text: &str, format: &str) -> Result<Engine> {
    match format {
        "fll" => engine_from_fll(text),
        "fis" => engine_from_fis(text),
        _ => Err(crate::ControlError::Fuzzy(format!("unknown engine format `{format}` (expected fll or fis)"))),
    }
}
