//! # pendulum-control
//!
//! The control core of `pendulum`: a cart-pole [`plant::Plant`] integrated by
//! RK4, its linearisation ([`linear::linearise`] → [`linear::StateSpace`] →
//! [`linear::TransferFunction`] → poles and zeros), a [`pid::Pid`], the
//! [`controller::Controller`] trait with the PD/PID balancer
//! ([`controller::PidBalancer`]), the fuzzy engine and controllers ([`fuzzy`]), the identification
//! excitation ([`excitation::Excitation`]),
//! sensor models producing timestamped readings ([`sensor`]), the
//! delay-aware state observer ([`observer::Observer`]), the safety
//! supervisor ([`safety`]), the one loop session every verb drives
//! ([`session::LoopSession`]: readings and ticks in, commands and events
//! out, over the control step [`step::ControlStep`]), the
//! simulation loop ([`sim::simulate`]) over the physics it shares with the
//! real-time rig ([`physics::Physics`]) and python-control-style metrics
//! ([`metrics::step_info`]).
//!
//! The crate knows only nalgebra: no OpenCV, no files, no clock. Every
//! controller and sensor is a state machine driven by its caller.
//!
//! ```
//! use pendulum_control::{controller::*, plant::*, sensor::IdealSensor, session::LoopSession, sim::*, step::*};
//!
//! let plant = Plant::new(Params::paper()).unwrap();
//! let cfg = SimConfig { duration_s: 5.0, initial: State::at_angle(0.05), ..SimConfig::default() };
//! let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
//! let step_cfg = StepConfig { safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() };
//! let mut session = LoopSession::new(plant, Box::new(pd), &step_cfg, 0.0).unwrap();
//! let mut trajectory = Vec::new();
//! let end = simulate(&plant, &cfg, Some((&mut IdealSensor, &mut session)), &mut trajectory).unwrap();
//! assert!(end.theta_rad.abs() < 0.01);
//! ```
//!
//! # Conventions
//! - World frame of `shared/interfaces.md` §1: +X along the rail to the right,
//!   +Z up. θ is the rod's angle from +Z, 0 upright, positive when the top
//!   moves toward +X; ω = dθ/dt. x is the pivot position along +X, the force
//!   F acts along +X.
//! - Units: SI throughout (m, s, kg, N, rad); field names carry the unit.
//! - Time is the simulation's own, in seconds from the run's start.
//! - With this sign convention Θ(s)/F(s) has a negative gain (pushing the
//!   cart to +X tips the top toward −X), so the balancing loop is
//!   direct-acting: F = Kp·θ + Kd·ω + ….
#![deny(missing_docs)]

pub mod cart;
pub mod controller;
pub mod error;
pub mod excitation;
pub mod faults;
pub mod fuzzy;
pub mod linear;
pub mod metrics;
pub mod observer;
pub mod physics;
pub mod pid;
pub mod plant;
pub mod safety;
pub mod sensor;
pub mod session;
pub mod sim;
pub mod step;
pub mod tune;

pub use error::{ControlError, Result};
