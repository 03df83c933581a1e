//! # pendulum-calib
//!
//! From nothing to a trustworthy `rig.toml`: camera intrinsics
//! ([`intrinsics::Intrinsics`], read and written as OpenCV FileStorage or
//! ROS camera_info YAML), the rig's extrinsics from a board on the front
//! plane ([`extrinsics::solve_rig_extrinsics`]), the pivot and zero angle
//! ([`pivot`]), the camera's latency ([`latency`]), the plant ([`plant`])
//! and its static friction ([`breakaway`]); which board views to calibrate
//! from ([`views`]).
//!
//! ```no_run
//! let cam = pendulum_calib::intrinsics::read_yaml(std::path::Path::new("cam.yaml")).unwrap();
//! println!("fx = {}", cam.k[0]);
//! ```
//!
//! # Conventions
//! - OpenCV's pinhole model with plumb_bob distortion (k1 k2 p1 p2 k3);
//!   pixel centres at integers; extrinsics `X_c = R(rvec)·X_w + tvec`.
//! - World frame of `shared/interfaces.md` §1.
#![deny(missing_docs)]

pub mod breakaway;
pub mod camera;
pub mod error;
pub mod extrinsics;
pub mod intrinsics;
pub mod latency;
pub mod pivot;
pub mod plant;
pub mod views;

pub use error::{CalibError, Result};
