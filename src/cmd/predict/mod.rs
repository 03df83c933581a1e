//! What the camera-in-the-loop simulator predicts for a live run: `live`
//! prints it before any motor moves.
//!
//! The run predicted: this plant, this controller and the observer `live`
//! uses, the camera at the live loop's frame rate, exposure and latency
//! (with the encoder when `live` fuses it), released from 3° for 10 s, and
//! stopped where `live` stops (its θ, track and watchdog limits). Then the
//! largest impulse it recovers from either way, by bisection of runs
//! released the same way and pushed 6 s in: the loop balancing and the cart
//! still on its way back from the release, as a hand finds it. The cart's
//! link as its driver measured it once connected: the encoder polled at its
//! rate and delivered as late as it came, and a motor driver's force turned
//! into whole percents of the battery read, with the back-EMF at the loop's
//! velocity ([`MotorDrive`]); each command acting as late as the observer is
//! told (`--actuator-delay-ms`).

use std::path::PathBuf;

use anyhow::Result;
use pendulum_control::tune::Tuning;
use pendulum_control::metrics::{summarize, StepInfoConfig};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::cart::{EncoderLink, LinkModel};
use pendulum_control::plant::{MotorDrive, MotorModel, Params, State};
use pendulum_control::safety::SafetyConfig;
use pendulum_control::sim::{Disturbance, DisturbanceKind, SimConfig};

use super::sim::{largest_impulse, recovered, run_loop, CameraArgs, LoopSpec, SensorChoice};
use crate::cli::ControllerKind;

/// The release angle of the predicted run, rad (3°).
const THETA0_RAD: f64 = 0.0524;
/// Its length, s.
const DURATION_S: f64 = 10.0;
/// The impulse runs: the push's time and the run's length, s. 6 s after a
/// 3° release the cart is still 0.03–0.04 m off centre, where `live`'s
/// hardware-in-the-loop runs push it; pushed 1 s in from rest at the
/// centre, with the most room, the prediction promised pushes those runs
/// lost (docs/results.md).
const IMPULSE_AT_S: f64 = 6.0;
const IMPULSE_RUN_S: f64 = 10.0;
/// The impulse search's bracket, N·s, and its bisection steps (8 N·s in 5
/// steps: to 0.25 N·s; at 4 N·s the NXT cart at 7.4 V read "4 or more"
/// and lost 5 N·s live, its motors' top speed the limit).
const BRACKET_N_S: f64 = 8.0;
const STEPS: u32 = 5;

/// The prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// The rod stayed up through the 10 s run, inside `live`'s limits.
    pub balanced: bool,
    /// True θ RMS over it, degrees.
    pub theta_rms_deg: f64,
    /// The largest impulse recovered either way, N·s (to 0.25 N·s; 8 means
    /// 8 or more).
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
    /// Where `live` stops the motors.
    pub safety: SafetyConfig,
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

fn spec(s: &Setup, duration_s: f64, impulse: Option<f64>) -> LoopSpec<'_> {
    let disturbances = impulse.map(|n_s| Disturbance { kind: DisturbanceKind::Impulse { n_s }, at_s: IMPULSE_AT_S }).into_iter().collect();
    LoopSpec {
        params: s.params,
        // the commands act as late as the observer is told they do
        cfg: SimConfig {
            duration_s,
            initial: State::at_angle(THETA0_RAD),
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
        safety: Some(s.safety.clone()),
        mcap: None,
    }
}

/// Runs the simulator for `s`.
pub fn predict(s: &Setup) -> Result<Prediction> {
    let bar = crate::progress::bar(2 + u64::from(STEPS), "predicting this rig before any motor moves"); // the release, the bracket, its steps
    let run = run_loop(&spec(s, DURATION_S, None), None)?;
    bar.inc(1);
    let summary = summarize(&run.samples, THETA0_RAD, &[], s.safety.track_limit_m, &StepInfoConfig::default());
    let balanced = summary.balanced && run.stop_reason.is_none();
    // a loop that does not hold a release recovers no push: not searched;
    // else each push both ways, the two runs on a thread each
    let largest = if !balanced {
        0.0
    } else {
        largest_impulse(BRACKET_N_S, STEPS, |n_s| {
            let (ahead, back) = std::thread::scope(|scope| {
                let ahead = scope.spawn(|| recovers(s, n_s));
                let back = recovers(s, -n_s);
                (ahead.join().unwrap_or_else(|e| std::panic::resume_unwind(e)), back)
            });
            bar.inc(1);
            Ok(ahead? && back?)
        })?
    };
    bar.finish_and_clear();
    Ok(Prediction { balanced, theta_rms_deg: summary.theta_rms_deg, largest_impulse_n_s: largest })
}

/// Whether the loop recovers from `n_s` N·s, pushed [`IMPULSE_AT_S`] after
/// the release, without reaching `live`'s limits.
fn recovers(s: &Setup, n_s: f64) -> Result<bool> {
    let run = run_loop(&spec(s, IMPULSE_RUN_S, Some(n_s)), None)?;
    let summary = summarize(&run.samples, THETA0_RAD, &[IMPULSE_AT_S], s.safety.track_limit_m, &StepInfoConfig::default());
    Ok(run.stop_reason.is_none() && recovered(&summary, &run.samples))
}

mod line;

#[cfg(test)]
mod tests;
