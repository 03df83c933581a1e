//! # pendulum-vision
//!
//! A camera becomes an angle sensor. The principal types follow the data:
//! a [`rig::Rig`] describes the camera and the tags on the rod and cart;
//! [`camera::CameraModel`] is OpenCV's pinhole model with plumb_bob
//! distortion in nalgebra; [`tags`] gives the exact tag36h11 bitmaps of the
//! AprilTag library.
//!
//! ```
//! use pendulum_vision::rig::{Rig, EXAMPLE_RIG};
//! let rig = Rig::from_toml(EXAMPLE_RIG, std::path::Path::new("rig.toml")).unwrap();
//! let cam = rig.camera_model();
//! let corners = rig.rod_tag_corners(&rig.tags[0], 0.0, 0.0);
//! let px = cam.project(&corners[0]).unwrap();
//! assert!(cam.in_image(&px));
//! ```
//!
//! # Conventions
//! - World frame of `shared/interfaces.md` §1: origin on the pivot axis at
//!   x = 0, +X along the rail, +Z up, +Y away from the camera. θ from +Z,
//!   positive toward +X; u(θ) = (sin θ, 0, cos θ), r(θ) = (cos θ, 0, −sin θ).
//! - Camera frame and extrinsics are OpenCV's: `X_c = R(rvec)·X_w + tvec`.
//! - Pixels: integer coordinates are pixel centres (OpenCV). The AprilTag
//!   library reports corners +0.5 px off this convention; detections are
//!   corrected before any camera-model call.
//! - Tag corners are ordered BL, BR, TR, TL of the upright tag.
//! - Units: metres, radians, seconds.
#![deny(missing_docs)]

pub mod camera;
pub mod cart_offset;
pub mod deblur;
pub mod detect;
pub mod error;
pub mod estimate;
pub mod front_end;
pub mod prefetch;
pub mod refine;
pub mod fit;
pub mod gray;
mod gst_file;
pub mod rig;
pub mod rolling;
pub mod source;
pub mod tags;
pub mod timebase;
pub mod tracker;

pub use error::{Result, VisionError};
