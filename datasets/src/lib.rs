//! # pendulum-datasets
//!
//! Synthetic ground truth for the vision pipeline, and the recording formats
//! shared by every verb: [`recording::Recorder`] writes MCAP files that open
//! in Foxglove (JSON scalar topics with a `jsonschema`, Foxglove protobuf
//! images, attachments), and [`output::AtomicFile`] guarantees that no output
//! file appears under its final name until it is complete.
//!
//! ```no_run
//! use pendulum_datasets::recording::{Recorder, TRUTH, seconds_to_ns};
//! let mut rec = Recorder::create(std::path::Path::new("run.mcap")).unwrap();
//! rec.write_json(&TRUTH, seconds_to_ns(0.01), &serde_json::json!({"t": 0.01, "theta": 0.0, "omega": 0.0, "x": 0.0, "v": 0.0})).unwrap();
//! rec.finish().unwrap();
//! ```
//!
//! # Conventions
//! - Geometry and units of `shared/interfaces.md` §1 (θ from upright, positive
//!   toward +X; SI units).
//! - MCAP log time is the sample's own timestamp in nanoseconds; `t` inside a
//!   message is the same time in seconds.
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
pub mod recording;
pub mod rng;
pub mod sensors;
pub mod trajectory;
pub mod vision_loop;

pub use error::{DatasetError, Result};
pub mod render;
#[cfg(test)]
mod render_tests;
#[cfg(test)]
mod dataset_tests;
#[cfg(test)]
mod exposure_tests;
