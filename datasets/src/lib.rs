//! # pendulum-datasets
//!
//! Synthetic ground truth for the vision pipeline: rendered frames with
//! their truth, sensor models, presets, the simulated live rig; and
//! [`output::AtomicFile`], which guarantees that no output file appears
//! under its final name until it is complete. Recordings (MCAP files,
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
pub mod live_rig;
pub mod error;
pub mod output;
pub mod presets;
pub mod rng;
pub mod sensors;
pub mod trajectory;
pub mod vision_loop;

pub use error::{DatasetError, Result};
pub mod render;
#[cfg(test)]
mod render_tests;
#[cfg(test)]
mod exposure_tests;
