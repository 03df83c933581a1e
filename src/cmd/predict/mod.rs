//! What the camera-in-the-loop simulator predicts for a live run: `live`
//! prints it before any motor moves.
//!
//! The run predicted: this plant, this controller and the observer `live`
//! uses, the camera at the live loop's frame rate, exposure and latency
//! (with the encoder when `live` fuses it), released from 3° for 10 s; and
//! the largest impulse it recovers from, by bisection of 4 s runs pushed at
//! 1 s. The cart's link as its driver measured it once connected: the
//! encoder polled at its rate and delivered as late as it came, and a motor
//! driver's force turned into whole percents of the battery read, with the
//! back-EMF at the loop's velocity ([`MotorDrive`]); each command acting
//! as late as the observer is told (`--actuator-delay-ms`).

use std::path::PathBuf;

use anyhow::Result;
use pendulum_control::tune::Tuning;
use pendulum_control::metrics::{summarize, StepInfoConfig};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::cart::{EncoderLink, LinkModel};
use pendulum_control::plant::{MotorDrive, MotorModel, Params, State};
use pendulum_control::sim::{Disturbance, DisturbanceKind, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};

use super::sim::{largest_impulse, recovered, run_loop, CameraArgs, LoopSpec, SensorChoice};
use crate::cli::ControllerKind;

/// The release angle of the predicted run, rad (3°).
const THETA0_RAD: f64 = 0.0524;
/// Its length, s.
const DURATION_S: f64 = 10.0;
/// The impulse runs: the push's time and the run's length, s.
const IMPULSE_AT_S: f64 = 1.0;
const IMPULSE_RUN_S: f64 = 4.0;
/// The impulse search's bracket, N·s, and its bisection steps (4 N·s in 4
/// steps: to 0.25 N·s).
const BRACKET_N_S: f64 = 4.0;
const STEPS: u32 = 4;

/// The prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// The rod stayed up through the 10 s run.
    pub balanced: bool,
    /// True θ RMS over it, degrees.
    pub theta_rms_deg: f64,
    /// The largest impulse recovered, N·s (to 0.25 N·s; 4 means 4 or more).
    pub largest_impulse_n_s: f64,
}

/// What a live run is made of.
pub struct Setup {
    pub params: Params,
    pub tuning: Tuning,
    pub controller: ControllerKind,
    pub engine: Option<PathBuf>,
    pub camera: CameraArgs,
    pub observer: ObserverConfig,
    /// The dither the loop adds to its commands.
    pub dither: pendulum_control::step::Dither,
    /// The cart's link, and the motors its battery drives through.
    pub link: LinkModel,
    pub motor: MotorModel,
}

impl Setup {
    /// The camera with the link's encoder timing (an unmeasured one read at every tick).
    fn camera(&self) -> CameraArgs {
        let encoder_link = match self.link.encoder {
            EncoderLink::Unmeasured => EncoderLink::EachTick,
            e => e,
        };
        CameraArgs { encoder_link, ..self.camera.clone() }
    }
}

fn spec(s: &Setup, duration_s: f64, theta0: f64, impulse: Option<f64>) -> LoopSpec<'_> {
    let disturbances = impulse.map(|n_s| Disturbance { kind: DisturbanceKind::Impulse { n_s }, at_s: IMPULSE_AT_S }).into_iter().collect();
    LoopSpec {
        params: s.params,
        // the commands act as late as the observer is told they do
        cfg: SimConfig {
            duration_s,
            initial: State::at_angle(theta0),
            disturbances,
            drive: s.link.battery_v.map(|battery_v| MotorDrive::ideal(s.motor, battery_v)),
            command_delay_s: s.observer.actuator_delay_s,
            ..SimConfig::default()
        },
        controller: s.controller,
        engine: s.engine.as_deref(),
        tuning: s.tuning,
        position_loop: true,
        sensor: SensorChoice::Vision(s.camera()),
        observer: s.observer.clone(),
        dither: s.dither,
        mcap: None,
    }
}

/// Runs the simulator for `s`.
pub fn predict(s: &Setup) -> Result<Prediction> {
    let track = s.params.track_half_length_m.unwrap_or(DEFAULT_TRACK_HALF_LENGTH_M);
    let run = run_loop(&spec(s, DURATION_S, THETA0_RAD, None), None)?;
    let summary = summarize(&run.samples, THETA0_RAD, &[], track, &StepInfoConfig::default());
    // a loop that does not hold a release recovers no push: not searched
    let largest = if !summary.balanced {
        0.0
    } else {
        largest_impulse(BRACKET_N_S, STEPS, |n_s| {
            let run = run_loop(&spec(s, IMPULSE_RUN_S, 0.0, Some(n_s)), None)?;
            let summary = summarize(&run.samples, 0.0, &[IMPULSE_AT_S], track, &StepInfoConfig::default());
            Ok(recovered(&summary, &run.samples))
        })?
    };
    Ok(Prediction { balanced: summary.balanced, theta_rms_deg: summary.theta_rms_deg, largest_impulse_n_s: largest })
}

impl Prediction {
    /// The line `live` prints.
    pub fn line(&self, s: &Setup) -> String {
        let c = &s.camera;
        let latency_ms = 0.5 * c.exposure_ms + c.transfer_ms;
        let outcome = if !self.balanced {
            format!("the rod falls or the cart leaves the track within {DURATION_S} s of a 3° release")
        } else if self.largest_impulse_n_s >= BRACKET_N_S {
            format!("θ RMS {:.2}° over {DURATION_S} s from 3°, impulses of {BRACKET_N_S} N·s or more recovered from rest at the track's centre", self.theta_rms_deg)
        } else {
            format!("θ RMS {:.2}° over {DURATION_S} s from 3°, impulses up to {:.2} N·s recovered from rest at the track's centre", self.theta_rms_deg, self.largest_impulse_n_s)
        };
        let mut link = s.link.describe();
        if s.observer.actuator_delay_s > 0.0 {
            link.push_str(&format!("; commands acting {:.0} ms late", s.observer.actuator_delay_s * 1e3));
        }
        format!(
            "predicted for this plant, {}, the camera at {:.0} fps, {:.0} ms latency{} and the cart's link as measured ({link}), by the camera-in-the-loop simulator: {outcome}",
            s.controller.name(),
            c.fps,
            latency_ms,
            if c.drop_rate > 0.0 { format!(", {:.0} % of frames lost", 100.0 * c.drop_rate) } else { String::new() },
        )
    }
}

#[cfg(test)]
mod tests;
