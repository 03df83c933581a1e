//! # pendulum-sim
//!
//! The simulated rig, on top of the renderer of `pendulum-datasets`:
//! - [`camera`]: the simulated camera, a sans-io core both below share;
//! - [`vision_loop`]: the camera in the simulated loop, a stepped
//!   [`pendulum_control::sensor::Sensor`] that renders what the camera sees
//!   of the simulated state, delivers it after the camera's latency and
//!   tracks it (`sim --sensor vision`, `compare`, `sweep`, `demo`);
//! - [`live_rig`]: the same rig in real time on its own threads, a camera
//!   ([`pendulum_vision::source::FrameSource`]) and a cart for
//!   `live --camera sim`;
//! - [`nxt_brick`]: a simulated LEGO NXT brick on a pseudo-terminal, with
//!   the firmware's timing, whose motors can drive that rig
//!   (`--cart nxt:sim`, and the NXT driver's tests);
//! - [`pty`]: the pseudo-terminal pairs such devices sit on.
//!
//! # Conventions
//! - Geometry and units of `shared/interfaces.md` §1 (θ from upright, positive
//!   toward +X; SI units).
#![deny(missing_docs)]

pub mod camera;
pub mod live_rig;
pub mod nxt_brick;
pub mod pty;
pub mod vision_loop;
#[cfg(test)]
mod blur_tests;
