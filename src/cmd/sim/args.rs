//! What a simulated run is made of, from the command line's words: the
//! disturbances, the controller, the camera and the encoder's slip.

use anyhow::{bail, Context, Result};
use pendulum_control::cart::EncoderLink;
use pendulum_control::controller::{Controller, PidBalancer, DEFAULT_FORCE_LIMIT_N};
use pendulum_control::fuzzy::{self, controllers::{FuzzyBalancer, FuzzyPid, FUZZY_FLL, FUZZY_PID_FLL, FUZZY_PID_PAPER_FLL}, Engine};
use pendulum_control::sensor::Slip;
use pendulum_control::sim::{Disturbance, DisturbanceKind};
use pendulum_control::step::Dither;
use pendulum_control::tune::Tuning;
use pendulum_datasets::effects::ImageEffects;
use pendulum_datasets::presets::loop_rig;
use pendulum_sim::vision_loop::{CameraTiming, VisionSensor};

use crate::cli::ControllerKind;

/// Parses `impulse:0.5@5` or `step:-1@2.5`, given with `flag`: a finite
/// value at a finite time ≥ 0.
pub fn parse_disturbance(spec: &str, flag: &str) -> Result<Disturbance> {
    let err = || anyhow::anyhow!("bad {flag} `{spec}`: expected impulse:N_S@T or step:N@T, a finite value at a finite time ≥ 0 s");
    let (kind, rest) = spec.split_once(':').ok_or_else(err)?;
    let (value, at) = rest.split_once('@').ok_or_else(err)?;
    let value: f64 = value.trim().parse().map_err(|_| err())?;
    let at_s: f64 = at.trim().parse().map_err(|_| err())?;
    if !(value.is_finite() && at_s.is_finite() && at_s >= 0.0) {
        return Err(err());
    }
    let kind = match kind.trim() {
        "impulse" => DisturbanceKind::Impulse { n_s: value },
        "step" => DisturbanceKind::Step { force_n: value },
        _ => return Err(err()),
    };
    Ok(Disturbance { kind, at_s })
}

/// The controller a run asks for, on `tuning`'s gains (with its position
/// loop or without); `engine` replaces a fuzzy controller's shipped engine.
pub fn build_controller(kind: ControllerKind, tuning: &Tuning, position_loop: bool, engine: Option<&std::path::Path>) -> Result<Option<Box<dyn Controller>>> {
    if engine.is_some() && !matches!(kind, ControllerKind::Fuzzy | ControllerKind::FuzzyPid | ControllerKind::FuzzyPidPaper) {
        bail!("--engine applies only to --controller fuzzy or fuzzy-pid");
    }
    let load = |shipped: &str| -> Result<Engine> {
        match engine {
            Some(path) => crate::io::read_engine(path),
            None => Ok(fuzzy::engine_from_fll(shipped)?),
        }
    };
    let limit = DEFAULT_FORCE_LIMIT_N;
    let position = position_loop.then_some(tuning.position);
    let scale = tuning.fuzzy_scale();
    Ok(match kind {
        ControllerKind::None => None,
        ControllerKind::Pd => Some(Box::new(PidBalancer::new(tuning.pd, limit, position)?)),
        ControllerKind::Pid => Some(Box::new(PidBalancer::new(tuning.pid, limit, position)?)),
        ControllerKind::Fuzzy => Some(Box::new(FuzzyBalancer::new(load(FUZZY_FLL)?, limit, position).context("--engine")?.scaled(scale))),
        ControllerKind::FuzzyPid => Some(Box::new(FuzzyPid::new(load(FUZZY_PID_FLL)?, 0.0, limit, position).context("--engine")?.scaled(scale))),
        ControllerKind::FuzzyPidPaper => Some(Box::new(FuzzyPid::new(load(FUZZY_PID_PAPER_FLL)?, 0.0, limit, position).context("--engine")?.scaled(scale))),
    })
}

/// Camera settings of a vision run.
#[derive(Debug, Clone)]
pub struct CameraArgs {
    pub fps: f64,
    pub exposure_ms: f64,
    pub transfer_ms: f64,
    /// A rolling shutter's readout, ms (0: global).
    pub readout_ms: f64,
    pub drop_rate: f64,
    pub seed: u64,
    pub record: bool,
    /// The cart's motor encoder (NXT counts) is read every tick beside the camera.
    pub encoder: bool,
    /// One count of the encoder, m.
    pub encoder_step_m: f64,
    /// The encoder's wheel slips for a while.
    pub encoder_slip: Option<Slip>,
    /// How its readings come: at every tick, or polled over a cart's link.
    pub encoder_link: EncoderLink,
}

/// Parses `--encoder-slip START:DURATION:FACTOR`.
/// `--dither` and `--dither-hold-ms` (sim's and live's), seeded: checked,
/// and refused without a `--gain-walk` to learn from them.
pub fn dither(amplitude_n: f64, hold_ms: f64, seed: u64, gain_walk: f64) -> Result<Dither> {
    let d = Dither { amplitude_n, hold_s: hold_ms * 1e-3, seed };
    d.validate().map_err(|e| crate::io::as_flag_error(e, &[("amplitude_n", "--dither", 1.0), ("hold_s", "--dither-hold-ms", 1e3)]))?;
    if d.amplitude_n > 0.0 && gain_walk == 0.0 {
        bail!("--dither is the force the actuator gain is learnt from: it needs --gain-walk");
    }
    Ok(d)
}

pub fn parse_slip(spec: &str) -> Result<Slip> {
    let err = || anyhow::anyhow!("bad --encoder-slip `{spec}`: expected START:DURATION:FACTOR in s, s and a share of the travel, e.g. 1:2:0.5");
    let parts: Vec<f64> = spec.split(':').map(|p| p.trim().parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|_| err())?;
    let [start_s, duration_s, factor] = parts[..] else { return Err(err()) };
    let slip = Slip { start_s, duration_s, factor };
    slip.validate().map_err(|e| anyhow::anyhow!("bad --encoder-slip `{spec}`: {e}"))?;
    Ok(slip)
}

pub fn vision_sensor(c: &CameraArgs) -> Result<VisionSensor> {
    let effects = ImageEffects { exposure_s: c.exposure_ms * 1e-3, ..ImageEffects::default() };
    let timing = CameraTiming { fps: c.fps, transfer_s: c.transfer_ms * 1e-3, drop_rate: c.drop_rate, readout_s: c.readout_ms * 1e-3, ..CameraTiming::default() };
    Ok(VisionSensor::new(&loop_rig(), effects, timing, c.seed, c.record)?)
}

/// What closes a simulated loop.
#[derive(Debug, Clone)]
pub enum SensorChoice {
    Ideal,
    AngleSensor { offset_deg: f64 },
    Vision(CameraArgs),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disturbance_specs_parse() {
        let d = parse_disturbance("impulse:0.5@5", "--disturbance").unwrap();
        assert_eq!(d.kind, DisturbanceKind::Impulse { n_s: 0.5 });
        assert_eq!(d.at_s, 5.0);
        assert!(parse_disturbance("kick:1@2", "--disturbance").is_err());
        assert!(parse_disturbance("impulse:x@2", "--disturbance").is_err());
        assert!(parse_disturbance("step:1", "--disturbance").is_err());
        for bad in ["impulse:nan@1", "impulse:1@inf", "step:1@-2", "step:inf@1"] {
            assert!(parse_disturbance(bad, "--sim-disturbance").unwrap_err().to_string().contains("bad --sim-disturbance"), "{bad}");
        }
    }
}
