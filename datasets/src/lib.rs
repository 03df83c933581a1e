//! # pendulum-datasets
//!
//! Synthetic ground truth for the vision pipeline: rendered frames with
//! their truth, sensor models and presets, and the dataset files they make
//! ([`write`]). The camera-in-the-loop simulator and the real-time rig are
//! `pendulum-sim`'s. Recordings (MCAP files,
//! datasets on disk) are the `pendulum-recordings` crate's.
//!
//! # Conventions
//! - Geometry and units of `shared/interfaces.md` §1 (θ from upright, positive
//!   toward +X; SI units).
#![deny(missing_docs)]

pub mod board;
pub mod dataset;
pub mod effects;
pub mod eval;
pub mod exposure;
pub mod error;
pub mod presets;
pub mod rng;
pub mod sensors;
pub mod trajectory;
pub mod write;
#[cfg(test)]
mod write_tests;

pub use error::{DatasetError, Result};
pub mod render;
#[cfg(test)]
mod render_tests;
#[cfg(test)]
mod exposure_tests;
