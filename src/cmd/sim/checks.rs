//! `sim`'s flags checked, each named as typed, into one loop's spec.

use anyhow::{bail, Result};
use pendulum_control::cart::{EncoderLink, MAX_BATTERY_OHM};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::plant::{Battery, MotorDrive, MotorModel, Params, Plant, State};
use pendulum_control::sim::{Disturbance, SimConfig};
use pendulum_control::tune::Tuning;
use pendulum_sim::vision_loop::MAX_TRANSFER_S;

use super::args::{parse_disturbance, parse_slip, vision_sensor, CameraArgs, SensorChoice};
use super::run_loop::LoopSpec;
use crate::cli::{SensorKind, SimArgs};
use crate::io::csv_f64;

/// Longest simulated run, s: an hour of 100 Hz samples is 360,000 rows.
const MAX_DURATION_S: f64 = 3600.0;
/// Smallest physics step, s: below it a run of any length takes hours.
const MIN_DT_S: f64 = 1e-5;

/// The simulation's fields `sim` sets from a flag.
const SIM_FLAGS: &[(&str, &str, f64)] =
    &[("duration_s", "--duration", 1.0), ("physics_dt_s", "--dt", 1.0), ("control_rate_hz", "--rate", 1.0), ("actuator_gain", "--actuator-gain", 1.0), ("command_delay_s", "--command-delay-ms", 1e3)];
/// The observer's fields `sim` sets from a flag.
const OBSERVER_FLAGS: &[(&str, &str, f64)] = &[("force_noise_n2_s", "--force-noise", 1.0), ("gate_sigma", "--gate-sigma", 1.0), ("gain_walk_per_s", "--gain-walk", 1.0), ("encoder_walk_m2_s", "--encoder-walk", 1.0), ("actuator_delay_s", "--command-delay-ms", 1e3)];

/// The run `a` asks for on `params` and `tuning`, with its disturbances;
/// every flag checked first (its recording not yet staged).
pub(super) fn loop_spec<'a>(a: &'a SimArgs, params: Params, tuning: Tuning, motor: MotorModel) -> Result<(LoopSpec<'a>, Vec<Disturbance>)> {
    Plant::new(params)?;
    if !(a.duration > 0.0 && a.duration <= MAX_DURATION_S) {
        bail!("--duration must be in (0, {MAX_DURATION_S}] s, got {}", crate::io::csv_f64(a.duration));
    }
    if !(a.theta0.abs() <= std::f64::consts::PI) {
        bail!("--theta0 must be an angle in [−π, π] rad, got {}", crate::io::csv_f64(a.theta0));
    }
    if !(a.dt >= MIN_DT_S && a.dt <= 0.01) {
        bail!("--dt must be in [{MIN_DT_S}, 0.01] s, got {}", crate::io::csv_f64(a.dt));
    }
    if !(a.rate > 0.0 && a.rate <= 10_000.0) {
        bail!("--rate must be in (0, 10000] Hz, got {}", crate::io::csv_f64(a.rate));
    }
    if a.sensor == SensorKind::Vision && !(a.camera_fps > 0.0 && a.camera_fps <= 1000.0) {
        bail!("--camera-fps must be in (0, 1000] Hz, got {}", crate::io::csv_f64(a.camera_fps));
    }
    if a.sensor == SensorKind::Vision && !(a.exposure_ms >= 0.0 && a.exposure_ms <= 1000.0 / a.camera_fps) {
        bail!("--exposure-ms must be in [0, the frame interval {} ms], got {}", 1000.0 / a.camera_fps, a.exposure_ms);
    }
    if a.sensor == SensorKind::Vision && !(0.0..1.0).contains(&a.drop_rate) {
        bail!("--drop-rate must be in [0, 1), got {}", crate::io::csv_f64(a.drop_rate));
    }
    if a.sensor == SensorKind::Vision && !(a.transfer_ms >= 0.0 && a.transfer_ms <= MAX_TRANSFER_S * 1e3) {
        bail!("--transfer-ms must be in [0, {}] ms (the observer keeps 500 ms of readings), got {}", MAX_TRANSFER_S * 1e3, crate::io::csv_f64(a.transfer_ms));
    }
    if a.sensor == SensorKind::Vision && !(a.readout_ms >= 0.0 && a.readout_ms <= 100.0) {
        bail!("--readout-ms must be in [0, 100] ms, got {}", crate::io::csv_f64(a.readout_ms));
    }
    let disturbances = a.disturbance.iter().map(|d| parse_disturbance(d, "--disturbance")).collect::<Result<Vec<_>>>()?;
    let cfg = SimConfig {
        physics_dt_s: a.dt,
        control_rate_hz: a.rate,
        duration_s: a.duration,
        initial: State::at_angle(a.theta0),
        disturbances: disturbances.clone(),
        actuator_gain: a.actuator_gain,
        drive: a.battery.map(|open_v| MotorDrive { motor, battery: Battery { open_v, internal_ohm: a.battery_ohm.unwrap_or(0.0) } }),
        command_delay_s: a.command_delay_ms * 1e-3,
    };
    if !(a.command_delay_ms >= 0.0 && a.command_delay_ms < 500.0) {
        bail!("--command-delay-ms must be in [0, 500) ms (the observer keeps 500 ms of commands), got {}", csv_f64(a.command_delay_ms));
    }
    if a.battery.is_some_and(|v| !(v > 0.0 && v <= 12.0)) {
        bail!("--battery must be a voltage in (0, 12] V, got {}", csv_f64(a.battery.unwrap_or(f64::NAN)));
    }
    if a.battery_ohm.is_some_and(|r| !(0.0..=MAX_BATTERY_OHM).contains(&r)) {
        bail!("--battery-ohm must be an internal resistance in [0, {MAX_BATTERY_OHM}] Ω, got {}", csv_f64(a.battery_ohm.unwrap_or(f64::NAN)));
    }
    cfg.validate().map_err(|e| crate::io::as_flag_error(e, SIM_FLAGS))?;
    if let Some(p) = &a.plot {
        crate::io::require_extension(p, &["svg", "png"], "--plot")?;
    }
    let encoder_slip = a.encoder_slip.as_deref().map(parse_slip).transpose()?;
    if encoder_slip.is_some() && (a.sensor != SensorKind::Vision || a.no_encoder) {
        bail!("--encoder-slip needs --sensor vision with the encoder (not --no-encoder)");
    }
    if !(a.encoder_step_mm > 0.0 && a.encoder_step_mm <= 100.0) {
        bail!("--encoder-step-mm must be in (0, 100] mm, got {}", crate::io::csv_f64(a.encoder_step_mm));
    }
    let camera = CameraArgs {
        fps: a.camera_fps,
        exposure_ms: a.exposure_ms,
        transfer_ms: a.transfer_ms,
        readout_ms: a.readout_ms,
        drop_rate: a.drop_rate,
        seed: a.seed,
        record: a.mcap.is_some(),
        encoder: !a.no_encoder,
        encoder_step_m: a.encoder_step_mm * 1e-3,
        encoder_slip,
        encoder_link: EncoderLink::EachTick,
    };
    let sensor = match a.sensor {
        SensorKind::Ideal => SensorChoice::Ideal,
        SensorKind::AngleSensor => SensorChoice::AngleSensor { offset_deg: a.sensor_offset_deg },
        SensorKind::Vision => {
            vision_sensor(&camera)?; // checks the camera settings before the run
            SensorChoice::Vision(camera)
        }
    };
    let spec = LoopSpec {
        params,
        cfg,
        controller: a.controller,
        engine: a.engine.as_deref(),
        tuning,
        position_loop: !a.no_position_loop,
        sensor,
        observer: ObserverConfig {
            force_noise_n2_s: a.force_noise,
            gate_sigma: a.gate_sigma,
            gain_walk_per_s: a.gain_walk,
            encoder_walk_m2_s: a.encoder_walk,
            actuator_delay_s: a.command_delay_ms * 1e-3,
            ..ObserverConfig::default()
        },
        dither: super::args::dither(a.dither, a.dither_hold_ms, a.seed, a.gain_walk)?,
        safety: None,
        mcap: None,
    };
    spec.observer.validate().map_err(|e| crate::io::as_flag_error(e, OBSERVER_FLAGS))?;
    Ok((spec, disturbances))
}
