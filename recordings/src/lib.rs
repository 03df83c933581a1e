//! # pendulum-recordings
//!
//! Every recording the project reads or writes, in one place:
//! - [`messages`]: the JSON topics of interfaces.md §5 as typed serde
//!   structs ([`messages::Truth`], [`messages::Estimate`],
//!   [`messages::Command`] and the sensors), defined once;
//! - [`recorder::Recorder`]: MCAP files that open in Foxglove, written to a
//!   temporary and renamed into place;
//! - [`mcap_stream`], [`rosbag`], [`db3`]: reading MCAP files, rosbag2
//!   folders and their sqlite3 storage in constant memory, with record
//!   sizes capped by what the file can hold;
//! - [`image_msg`]: Foxglove and ROS 2 image messages;
//! - [`bag_source::McapSource`]: vision's `FrameSource` over a recording's
//!   images, and [`bag_source::open`] for any input `track` takes;
//! - [`dataset`]: reading dataset files (rendered frames with their truth,
//!   written by `pendulum-datasets`);
//! - [`view::LiveView`]: the live Foxglove WebSocket view.
//!
//! ```no_run
//! use pendulum_recordings::messages::{seconds_to_ns, Truth};
//! use pendulum_recordings::recorder::Recorder;
//! let mut rec = Recorder::create(std::path::Path::new("run.mcap")).unwrap();
//! let truth = Truth { t: 0.01, theta: 0.0, omega: 0.0, x: 0.0, v: 0.0, frame: None, visible: None };
//! rec.write(seconds_to_ns(truth.t), &truth).unwrap();
//! rec.finish().unwrap();
//! ```
//!
//! # Conventions
//! - Geometry and units of `shared/interfaces.md` §1 (θ from upright,
//!   positive toward +X; SI units).
//! - MCAP log time is the sample's own timestamp in nanoseconds; `t` inside
//!   a message is the same time in seconds, and an image's header stamp is
//!   its log time.
#![deny(missing_docs)]

pub mod bag_source;
pub mod dataset;
pub mod db3;
pub mod error;
pub mod image_msg;
pub mod mcap_stream;
pub mod messages;
pub mod nodelay;
pub mod recorder;
pub mod rosbag;
pub mod view;


pub use bag_source::{open, McapSource};
pub use error::{RecordingError, Result};
