//! What a simulated run reports: its JSON, its one-line summary, its CSV,
//! and whether it recovered (for the impulse searches of `compare`).

use anyhow::Result;
use pendulum_control::metrics::RunSummary;
use pendulum_control::sim::Sample;

use crate::cli::{ControllerKind, SensorKind, SimArgs};
use crate::report::{GainsRow, SimReport};

/// |θ| the rod must be back within over a run's last second, rad (1°: the
/// angle sensor's resolution, so a quantised loop can pass too).
const RECOVERED_BAND_RAD: f64 = std::f64::consts::PI / 180.0;

/// Recovered: stayed balanced (|θ| ≤ 45°, cart on the track) and ended
/// within [`RECOVERED_BAND_RAD`] of upright over the last second.
pub fn recovered(s: &RunSummary, samples: &[Sample]) -> bool {
    let end = samples.last().map_or(0.0, |x| x.t_s);
    s.balanced && samples.iter().filter(|x| x.t_s >= end - 1.0).all(|x| x.state.theta_rad.abs() <= RECOVERED_BAND_RAD)
}

/// The largest impulse in [0, `bracket`] N·s that `recovers`, by `steps`
/// bisection steps (the bracket itself first).
pub fn largest_impulse(bracket: f64, steps: u32, mut recovers: impl FnMut(f64) -> Result<bool>) -> Result<f64> {
    if recovers(bracket)? {
        return Ok(bracket);
    }
    let (mut lo, mut hi) = (0.0, bracket);
    for _ in 0..steps {
        let mid = 0.5 * (lo + hi);
        if recovers(mid)? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

pub(super) fn sim_report(preset: &str, a: &SimArgs, sensor: &str, s: &RunSummary, samples: &[Sample]) -> SimReport {
    // the angle loop's gains over the whole run, the same definition for
    // every sensor: first (at the first tick that had an estimate), and the
    // range a scheduling controller (fuzzy-PID) swept
    let all: Vec<_> = samples.iter().filter_map(|s| s.command.gains).collect();
    let range = |f: &dyn Fn(&pendulum_control::pid::Gains) -> f64| {
        let (lo, hi) = all.iter().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        [lo, hi]
    };
    let gains = all.first().map(|g| GainsRow { kd: g.kd, kd_range: range(&|g| g.kd), ki: g.ki, kp: g.kp, kp_range: range(&|g| g.kp) });
    let estimated = a.sensor != SensorKind::Ideal && a.controller != ControllerKind::None;
    SimReport {
        // the observer's actuator gain at the end (1 unless --gain-walk lets it learn)
        actuator_gain: samples.iter().rev().find_map(|s| s.estimate).map(|e| e.actuator_gain),
        balanced: s.balanced,
        blur_subframes_mean: None,
        camera_fps: None,
        camera_latency_ms: None,
        control_rate_hz: a.rate,
        controller: a.controller.name().to_string(),
        disturbances: a.disturbance.clone(),
        drop_rate: None,
        duration_s: s.duration_s,
        estimate_omega_rms_deg_s: estimated.then_some(s.estimate_omega_rms_deg_s),
        estimate_rms_deg: estimated.then_some(s.estimate_rms_deg),
        faults: Vec::new(),
        force_max_n: s.force_max_n,
        frames: None,
        frames_delivered: None,
        frames_valid: None,
        gains,
        observer: None,
        overshoot_pct: s.response.overshoot_pct,
        preset: preset.to_string(),
        rise_time_s: s.response.rise_time_s,
        sensor: sensor.to_string(),
        settling_time_s: s.response.settling_time_s,
        steady_state_error_deg: s.steady_state_error_deg,
        stop_reason: None,
        stopped: samples.iter().any(|s| s.stopped),
        theta0_rad: a.theta0,
        theta_max_deg: s.theta_max_deg,
        theta_rms_deg: s.theta_rms_deg,
        x_max_m: s.x_max_m,
    }
}

pub(super) fn print_summary(r: &SimReport) {
    let f = |v: f64| if v.is_finite() { format!("{v:.4}") } else { "n/a".into() };
    println!(
        "{} / {} on {}: balanced={} θ_rms={}° θ_max={}° x_max={} m settling={} s overshoot={}% F_max={} N",
        r.controller,
        r.sensor,
        r.preset,
        r.balanced,
        f(r.theta_rms_deg),
        f(r.theta_max_deg),
        f(r.x_max_m),
        f(r.settling_time_s),
        f(r.overshoot_pct),
        f(r.force_max_n),
    );
}

/// `t,theta,omega,x,v,force`, one row per control step.
pub fn trajectory_csv(samples: &[Sample]) -> anyhow::Result<Vec<u8>> {
    crate::rows::to_bytes(samples.iter().map(|s| {
        let st = s.state;
        crate::rows::TrajectoryRow { t: s.t_s, theta: st.theta_rad, omega: st.omega_rad_s, x: st.x_m, v: st.v_m_s, force: s.command.force_n }
    }))
}
