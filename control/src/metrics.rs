//! Response metrics with python-control's `step_info` definitions, and the
//! summary of a balancing run.
//!
//! [`step_info`] follows `control.step_info` (python-control 0.10) line for
//! line: 10–90 % rise time, settling time as the first sample after the last
//! one outside a 2 % band of the final value, overshoot against the final
//! value, peak of |y|. A balancing run is a regulation problem (the final
//! value is 0), so [`regulation_info`] normalises the angle as a unit step
//! `y = (θ0 − θ)/θ0`: the 2 % band is then 2 % of the initial deviation and
//! the overshoot is the swing past upright, in % of the initial angle.

use crate::sim::{Sample, FALLEN_THETA_RAD};

/// Thresholds of the step metrics, python-control's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfoConfig {
    /// Settling band as a fraction of the final value (python-control
    /// `SettlingTimeThreshold`). Default 0.02. Wider settles sooner.
    pub settling_threshold: f64,
    /// Rise-time limits as fractions of the final value
    /// (`RiseTimeLimits`). Default (0.1, 0.9).
    pub rise_limits: (f64, f64),
}

impl Default for StepInfoConfig {
    fn default() -> Self {
        Self { settling_threshold: 0.02, rise_limits: (0.1, 0.9) }
    }
}

/// python-control's `step_info` result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// 10–90 % rise time, s (NaN if never reached).
    pub rise_time_s: f64,
    /// Time after which y stays within the band, s (NaN if it never settles
    /// before the data ends).
    pub settling_time_s: f64,
    /// Smallest y after the rise (python-control `SettlingMin`).
    pub settling_min: f64,
    /// Largest y after the rise (`SettlingMax`).
    pub settling_max: f64,
    /// Overshoot, % of the final value.
    pub overshoot_pct: f64,
    /// Undershoot, % of the final value.
    pub undershoot_pct: f64,
    /// max |y|.
    pub peak: f64,
    /// Time of the peak, s.
    pub peak_time_s: f64,
    /// The final value the metrics were taken against.
    pub steady_state_value: f64,
}

/// `control.step_info(y, T, yfinal)` for one signal.
pub fn step_info(t: &[f64], y: &[f64], y_final: f64, cfg: &StepInfoConfig) -> StepInfo {
    let nan = f64::NAN;
    let mut info = StepInfo {
        rise_time_s: nan,
        settling_time_s: nan,
        settling_min: nan,
        settling_max: nan,
        overshoot_pct: nan,
        undershoot_pct: nan,
        peak: nan,
        peak_time_s: nan,
        steady_state_value: y_final,
    };
    if t.is_empty() || t.len() != y.len() || !y_final.is_finite() || y_final == 0.0 {
        return info;
    }
    let sgn = y_final.signum();
    let first = |f: &dyn Fn(f64) -> bool| y.iter().position(|&v| f(v));
    let lo = first(&|v| sgn * (v - cfg.rise_limits.0 * y_final) >= 0.0);
    let hi = first(&|v| sgn * (v - cfg.rise_limits.1 * y_final) >= 0.0);
    if let (Some(lo), Some(hi)) = (lo, hi) {
        info.rise_time_s = t[hi] - t[lo];
        let after = &y[hi..];
        info.settling_min = after.iter().copied().fold(y_final, f64::min);
        info.settling_max = after.iter().copied().fold(y_final, f64::max);
    }
    let outside: Vec<usize> =
        (0..y.len()).filter(|&i| (y[i] / y_final - 1.0).abs() >= cfg.settling_threshold).collect();
    info.settling_time_s = match outside.last() {
        None => t[0],
        Some(&last) if last + 1 < t.len() => t[last + 1],
        Some(_) => nan,
    };
    let y_os = y.iter().map(|v| sgn * v).fold(f64::NEG_INFINITY, f64::max);
    let dy = y_os.abs() - y_final.abs();
    info.overshoot_pct = if dy > 0.0 { (100.0 * dy / y_final).abs() } else { 0.0 };
    let (us_i, _) = y.iter().enumerate().fold((0, f64::INFINITY), |(bi, bv), (i, v)| if sgn * v < bv { (i, sgn * v) } else { (bi, bv) });
    info.undershoot_pct = if sgn * y[us_i] < 0.0 { -100.0 * y[us_i] / y_final } else { 0.0 };
    let (pk_i, pk) = y.iter().enumerate().fold((0, f64::NEG_INFINITY), |(bi, bv), (i, v)| if v.abs() > bv { (i, v.abs()) } else { (bi, bv) });
    info.peak = pk;
    info.peak_time_s = t[pk_i];
    info
}

/// Settling and overshoot of a return to θ = 0 from an initial deviation `theta0`.
pub fn regulation_info(t: &[f64], theta: &[f64], theta0: f64, cfg: &StepInfoConfig) -> StepInfo {
    let y: Vec<f64> = theta.iter().map(|th| (theta0 - th) / theta0).collect();
    let t0 = t.first().copied().unwrap_or(0.0);
    let rel: Vec<f64> = t.iter().map(|v| v - t0).collect();
    step_info(&rel, &y, 1.0, cfg)
}

/// Recovery from a disturbance that starts at rest: the first peak of |θ|
/// plays the role of the initial deviation (a regulation from the peak).
pub fn recovery_info(t: &[f64], theta: &[f64], cfg: &StepInfoConfig) -> StepInfo {
    let Some((pk, _)) = theta.iter().enumerate().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs())) else {
        return step_info(&[], &[], 1.0, cfg);
    };
    let mut info = regulation_info(&t[pk..], &theta[pk..], theta[pk], cfg);
    if info.settling_time_s.is_finite() {
        info.settling_time_s += t[pk] - t[0];
    }
    info
}

/// Root mean square of a slice (NaN when empty).
pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The summary of one balancing run, as `sim --json` reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Simulated time, s.
    pub duration_s: f64,
    /// |θ| stayed ≤ 45° and the cart stayed on the track.
    pub balanced: bool,
    /// RMS of the true θ, degrees.
    pub theta_rms_deg: f64,
    /// max |true θ|, degrees.
    pub theta_max_deg: f64,
    /// max |x|, m.
    pub x_max_m: f64,
    /// max |commanded force|, N.
    pub force_max_n: f64,
    /// Settling and overshoot of the first response (initial angle, or the
    /// first disturbance).
    pub response: StepInfo,
    /// Mean of θ over the last second, degrees: the steady-state error.
    pub steady_state_error_deg: f64,
    /// RMS of (estimated − true) θ over ticks where the controller had an
    /// estimate, degrees: the error of what the controller acted on. NaN for
    /// an open-loop run.
    pub estimate_rms_deg: f64,
    /// RMS of (estimated − true) ω over the same ticks, °/s.
    pub estimate_omega_rms_deg_s: f64,
}

/// Summarises a run. `theta0` is the initial angle; `first_disturbance_s` the
/// start of the first disturbance, used when `theta0` is 0. The response
/// window ends at the next disturbance (or the end of the run).
pub fn summarize(
    samples: &[Sample],
    theta0: f64,
    disturbance_times_s: &[f64],
    track_half_length_m: f64,
    cfg: &StepInfoConfig,
) -> RunSummary {
    let t: Vec<f64> = samples.iter().map(|s| s.t_s).collect();
    let th: Vec<f64> = samples.iter().map(|s| s.state.theta_rad).collect();
    let raw = samples.last().map_or(0.0, |s| s.t_s) + samples.get(1).map_or(0.0, |s| s.t_s - samples[0].t_s);
    // ticks are k·dt: round away the float residue (20.000000000000004 → 20)
    let duration_s = (raw * 1e9).round() / 1e9;
    let balanced = samples
        .iter()
        .all(|s| s.state.theta_rad.abs() <= FALLEN_THETA_RAD && s.state.x_m.abs() <= track_half_length_m);
    let mut times: Vec<f64> = disturbance_times_s.to_vec();
    times.sort_by(f64::total_cmp);
    let window = |from: f64, to: f64| {
        let a = t.partition_point(|&v| v < from);
        let b = t.partition_point(|&v| v < to);
        (a, b)
    };
    let response = if theta0 != 0.0 {
        let (a, b) = window(0.0, times.first().copied().unwrap_or(f64::INFINITY));
        regulation_info(&t[a..b], &th[a..b], theta0, cfg)
    } else if let Some(&t1) = times.first() {
        let (a, b) = window(t1, times.get(1).copied().unwrap_or(f64::INFINITY));
        recovery_info(&t[a..b], &th[a..b], cfg)
    } else {
        step_info(&[], &[], 1.0, cfg)
    };
    let last_second = window(duration_s - 1.0, f64::INFINITY);
    let tail = &th[last_second.0..last_second.1];
    let errs: Vec<f64> = samples.iter().filter_map(|s| s.estimate.map(|e| e.state.theta_rad - s.state.theta_rad)).collect();
    let omega_errs: Vec<f64> = samples.iter().filter_map(|s| s.estimate.map(|e| e.state.omega_rad_s - s.state.omega_rad_s)).collect();
    RunSummary {
        duration_s,
        balanced,
        theta_rms_deg: rms(&th).to_degrees(),
        theta_max_deg: th.iter().fold(0.0_f64, |m, v| m.max(v.abs())).to_degrees(),
        x_max_m: samples.iter().fold(0.0_f64, |m, s| m.max(s.state.x_m.abs())),
        force_max_n: samples.iter().fold(0.0_f64, |m, s| m.max(s.command.force_n.abs())),
        response,
        steady_state_error_deg: (tail.iter().sum::<f64>() / tail.len() as f64).to_degrees(),
        estimate_rms_deg: if errs.is_empty() { f64::NAN } else { rms(&errs).to_degrees() },
        estimate_omega_rms_deg_s: if omega_errs.is_empty() { f64::NAN } else { rms(&omega_errs).to_degrees() },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference values printed by python-control 0.10.2 for
    /// `control.step_info(y, T, yfinal=1.0)` on the step response of
    /// 1/(s² + 0.6 s + 1) sampled at `T = np.linspace(0, 30, 3001)`:
    /// RiseTime 1.32, SettlingTime 11.24, SettlingMin 0.8613740875005651,
    /// SettlingMax 1.3723240959756922, Overshoot 37.232409597569216, PeakTime
    /// 3.29. The same analytic y is computed here, so the only tolerance is
    /// float rounding (1e-9); times are grid points and compare exactly.
    #[test]
    fn matches_python_control_on_a_second_order_step() {
        let (zeta, wn) = (0.3_f64, 1.0_f64);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let phi = (1.0 - zeta * zeta).sqrt().atan2(zeta);
        let t: Vec<f64> = (0..3001).map(|k| k as f64 * 0.01).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| 1.0 - (-zeta * wn * t).exp() * (wd * t + phi).sin() / (1.0 - zeta * zeta).sqrt())
            .collect();
        let info = step_info(&t, &y, 1.0, &StepInfoConfig::default());
        assert!((info.rise_time_s - 1.32).abs() < 1e-9, "{info:?}");
        assert!((info.settling_time_s - 11.24).abs() < 1e-9, "{info:?}");
        assert!((info.settling_min - 0.8613740875005651).abs() < 1e-9, "{info:?}");
        assert!((info.settling_max - 1.3723240959756922).abs() < 1e-9, "{info:?}");
        assert!((info.overshoot_pct - 37.232409597569216).abs() < 1e-7, "{info:?}");
        assert!((info.peak - 1.3723240959756922).abs() < 1e-9);
        assert!((info.peak_time_s - 3.29).abs() < 1e-9);
    }

    #[test]
    fn regulation_normalises_to_a_unit_step() {
        let t: Vec<f64> = (0..1000).map(|k| k as f64 * 0.01).collect();
        let th: Vec<f64> = t.iter().map(|t| 0.1 * (-3.0 * t).exp()).collect();
        let info = regulation_info(&t, &th, 0.1, &StepInfoConfig::default());
        // python-control on the same samples: SettlingTime 1.31, RiseTime 0.73
        assert!((info.settling_time_s - 1.31).abs() < 1e-9, "{info:?}");
        assert!((info.rise_time_s - 0.73).abs() < 1e-9, "{info:?}");
        assert_eq!(info.overshoot_pct, 0.0);
    }

    #[test]
    fn never_settling_gives_nan() {
        let t: Vec<f64> = (0..100).map(|k| k as f64).collect();
        let y: Vec<f64> = t.iter().map(|t| (t * 0.5).sin()).collect();
        assert!(step_info(&t, &y, 1.0, &StepInfoConfig::default()).settling_time_s.is_nan());
    }
}
