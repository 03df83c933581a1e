//! The checked flags of a run, before anything opens.

use anyhow::{bail, Result};
use pendulum_control::excitation::{EXCITE_MAX_AMPLITUDE_M, EXCITE_MAX_HZ, RAMP_DEFAULT_N_PER_S, RAMP_MAX_N_PER_S};
use pendulum_control::observer::ObserverConfig;
use pendulum_control::safety::SafetyConfig;
use pendulum_control::step::Dither;
use pendulum_sim::live_rig::LiveCameraConfig;

use super::TIME_LEAD_S;
use crate::cli::LiveArgs;

/// How long `--check` looks unless --duration says, s.
const CHECK_S: f64 = 5.0;

/// The built-in simulated camera's latency, ms: a USB webcam's.
pub(super) const SIM_LATENCY_MS: f64 = 40.0;

/// The checked settings of a run, before anything opens.
pub(super) struct Settings {
    pub safety: SafetyConfig,
    pub observer: ObserverConfig,
    pub dither: Dither,
    pub latency_s: f64,
    pub duration_s: Option<f64>,
}

pub(super) fn settings(a: &LiveArgs, rig_latency_ms: f64) -> Result<Settings> {
    let finite_non_negative = |flag: &str, v: f64| -> Result<f64> {
        if !(v >= 0.0 && v.is_finite()) {
            bail!("{flag} must be a finite number ≥ 0, got {v}");
        }
        Ok(v)
    };
    // the limits are the configs' own, told as the flags
    let safety = SafetyConfig { theta_limit_rad: a.theta_limit_deg.to_radians(), track_limit_m: a.track_limit_m, watchdog_s: a.watchdog_ms * 1e-3 };
    safety.validate().map_err(|e| crate::io::as_flag_error(e, &[("theta_limit_rad", "--theta-limit-deg", 180.0 / std::f64::consts::PI), ("track_limit_m", "--track-limit-m", 1.0), ("watchdog_s", "--watchdog-ms", 1e3)]))?;
    let latency_ms = finite_non_negative("--latency-ms", a.latency_ms.unwrap_or(rig_latency_ms))?;
    let observer = ObserverConfig { actuator_delay_s: a.actuator_delay_ms * 1e-3, gain_walk_per_s: a.gain_walk, ..ObserverConfig::default() };
    // the observer keeps the commands of its history: a later one is lost
    if observer.actuator_delay_s >= observer.history_s {
        bail!("--actuator-delay-ms must be shorter than the observer's {} ms history, got {}", observer.history_s * 1e3, a.actuator_delay_ms);
    }
    observer.validate().map_err(|e| crate::io::as_flag_error(e, &[("gain_walk_per_s", "--gain-walk", 1.0), ("actuator_delay_s", "--actuator-delay-ms", 1e3)]))?;
    let source = if a.latency_ms.is_some() { "--latency-ms" } else { "the rig's latency_ms" };
    if latency_ms * 1e-3 >= observer.history_s.min(TIME_LEAD_S) {
        bail!("the camera latency ({source}) {latency_ms} ms is beyond the observer's {} ms history", observer.history_s.min(TIME_LEAD_S) * 1e3);
    }
    let duration_s = match a.duration {
        Some(d) if !(d > 0.0 && d.is_finite()) => bail!("--duration must be a positive number of seconds, got {d}"),
        // a check looks for 5 s
        None if a.check => Some(CHECK_S),
        d => d,
    };
    let dither = super::super::sim::dither(a.dither, a.dither_hold_ms, a.seed, a.gain_walk)?;
    Ok(Settings { safety, observer, dither, latency_s: latency_ms * 1e-3, duration_s })
}

/// The simulated camera's settings from the `--sim-*` flags; its latency is
/// the one the loop assumes unless `--sim-latency-ms` says otherwise (and
/// never less than half the exposure).
pub(super) fn sim_camera(a: &LiveArgs, latency_s: f64) -> Result<LiveCameraConfig> {
    let latency_s = a.sim_latency_ms.map_or(latency_s.max(0.5e-3 * a.sim_exposure_ms), |l| l * 1e-3);
    let cfg = LiveCameraConfig { fps: a.sim_fps, exposure_s: a.sim_exposure_ms * 1e-3, latency_s, drop_rate: a.sim_drop_rate, freeze_after_s: a.sim_freeze_s, seed: a.seed };
    let flags = [("fps", "--sim-fps", 1.0), ("exposure_s", "--sim-exposure-ms", 1e3), ("latency_s", "--sim-latency-ms", 1e3), ("drop_rate", "--sim-drop-rate", 1.0), ("freeze_after_s", "--sim-freeze-s", 1.0)];
    cfg.validate().map_err(|e| crate::io::as_flag_error(e, &flags))?;
    Ok(cfg)
}

/// What `--excite` moves the cart with.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Excite {
    /// `AMP_M@HZ[+HZ…]`: the cart's x follows AMP_M·sin(2π·HZ·t), or the
    /// sum of one sine per HZ, each AMP_M/n (two tones separate the rod's
    /// reaction from the cart's mass, for `calibrate plant`).
    Sines { amplitude_m: f64, tones_hz: Vec<f64> },
    /// `ramp[@N_PER_S]`: a force rising from rest until the cart breaks
    /// away, each way in turn (for `calibrate plant --breakaway`).
    Ramp { rate_n_per_s: f64 },
}

pub(super) fn parse_excite(spec: &str) -> Result<Excite> {
    let err = || {
        anyhow::anyhow!(
            "bad --excite `{spec}`: expected AMP_M@HZ[+HZ…] with 0 < AMP_M ≤ {EXCITE_MAX_AMPLITUDE_M} and each 0 < HZ ≤ {EXCITE_MAX_HZ}, e.g. 0.05@1 or 0.06@0.5+1.2, or ramp[@N_PER_S] with 0 < N_PER_S ≤ {RAMP_MAX_N_PER_S} (default {RAMP_DEFAULT_N_PER_S})"
        )
    };
    let (a, f) = spec.split_once('@').unwrap_or((spec, ""));
    if a.trim() == "ramp" {
        let rate_n_per_s = if f.is_empty() && !spec.contains('@') { RAMP_DEFAULT_N_PER_S } else { f.trim().parse().map_err(|_| err())? };
        if !(rate_n_per_s > 0.0 && rate_n_per_s <= RAMP_MAX_N_PER_S) {
            return Err(err());
        }
        return Ok(Excite::Ramp { rate_n_per_s });
    }
    if !spec.contains('@') {
        return Err(err());
    }
    let amp: f64 = a.trim().parse().map_err(|_| err())?;
    let tones: Vec<f64> = f.split('+').map(|h| h.trim().parse::<f64>()).collect::<std::result::Result<_, _>>().map_err(|_| err())?;
    if !(amp > 0.0 && amp <= EXCITE_MAX_AMPLITUDE_M && tones.iter().all(|hz| *hz > 0.0 && *hz <= EXCITE_MAX_HZ)) {
        return Err(err());
    }
    Ok(Excite::Sines { amplitude_m: amp, tones_hz: tones })
}
