//! The tracker against ground truth: the metrics `pendulum eval` reports for
//! one dataset, as a [`TrackerReport`] computed from the tracker's
//! [`StateEstimate`]s and the dataset's [`FrameTruth`]s.
//!
//! Every error is *estimate − truth* at the frame's mid-exposure time, in
//! the unit its field names (degrees for angles, mm for x, ms for times).
//! A frame enters an error statistic only when the tracker marked it valid;
//! statistics skip non-finite errors.

use pendulum_vision::fit::{fit, FitConfig};
use pendulum_vision::rig::Rig;
use pendulum_vision::tracker::StateEstimate;

use crate::dataset::FrameTruth;

/// Error statistics of one signal, in its display unit.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorStats {
    /// Finite errors counted.
    pub n: usize,
    /// Root mean square of the errors (NaN when `n` is 0).
    pub rms: f64,
    /// 99th percentile of |error|: the |error| at rank round(0.99 (n − 1))
    /// of the sorted values (NaN when `n` is 0).
    pub p99: f64,
    /// Largest |error| (NaN when `n` is 0).
    pub max: f64,
    /// Errors with |error| above the threshold given to [`ErrorStats::of`]
    /// (1° for angles: the resolution of the NXT angle sensor).
    pub over_threshold: usize,
}

impl ErrorStats {
    /// The statistics of the finite values of `errors`; `over_threshold`
    /// counts those with |error| > `threshold`.
    pub fn of(errors: &[f64], threshold: f64) -> Self {
        let mut a: Vec<f64> = errors.iter().map(|e| e.abs()).filter(|e| e.is_finite()).collect();
        if a.is_empty() {
            return Self { n: 0, rms: f64::NAN, p99: f64::NAN, max: f64::NAN, over_threshold: 0 };
        }
        a.sort_by(f64::total_cmp);
        let n = a.len();
        let rms = (a.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
        Self { n, rms, p99: a[rank(n, 0.99)], max: a[n - 1], over_threshold: a.iter().filter(|e| **e > threshold).count() }
    }
}

/// Index of the `q` quantile among `n` sorted values (nearest rank).
fn rank(n: usize, q: f64) -> usize {
    ((q * (n - 1) as f64).round() as usize).min(n - 1)
}

/// Mean of the finite values (NaN when there are none).
pub fn mean(v: &[f64]) -> f64 {
    let a: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if a.is_empty() {
        f64::NAN
    } else {
        a.iter().sum::<f64>() / a.len() as f64
    }
}

/// The `q` quantile (0..1, nearest rank) of the finite values (NaN when there are none).
pub fn percentile(v: &[f64], q: f64) -> f64 {
    let mut a: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if a.is_empty() {
        return f64::NAN;
    }
    a.sort_by(f64::total_cmp);
    a[rank(a.len(), q)]
}

/// |ω| under which the rod counts as at rest for [`per_tag_theta`], °/s.
pub const AT_REST_DEG_S: f64 = 100.0;
/// |ω| from which it counts as swinging fast, °/s (on `fast`, 120 fps and
/// 3 ms exposures, the outer tag then blurs over 5 px).
pub const FAST_DEG_S: f64 = 300.0;

/// Mean and RMS of some errors, degrees, and how many.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinErrors {
    /// The mean error (a bias), ° (NaN when `n` is 0).
    pub mean_deg: f64,
    /// The RMS error, ° (NaN when `n` is 0).
    pub rms_deg: f64,
    /// Errors counted.
    pub n: usize,
}

impl BinErrors {
    fn of(errors: &[f64]) -> Self {
        Self { mean_deg: mean(errors), rms_deg: ErrorStats::of(errors, f64::INFINITY).rms, n: errors.len() }
    }
}

/// What one rod tag alone says of θ: each valid frame's fit of that tag's
/// corners with the pivot's x held at the truth, against the true θ, at
/// rest and while the rod swings fast. A bias that only the fast frames
/// show comes from the tag's blurred image, not the fit or the smoother.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagThetaErrors {
    /// The tag's id.
    pub id: u32,
    /// Its distance from the pivot, m.
    pub s_m: f64,
    /// Frames with |ω| < [`AT_REST_DEG_S`].
    pub at_rest: BinErrors,
    /// Frames with |ω| ≥ [`FAST_DEG_S`].
    pub fast: BinErrors,
}

/// Each of `rig`'s rod tags' own θ errors over the valid `estimates`
/// (their detections refitted one tag at a time with `cfg`, x held at the
/// truth of `truths`, indexed by frame).
pub fn per_tag_theta(rig: &Rig, estimates: &[StateEstimate], truths: &[FrameTruth], cfg: &FitConfig) -> Vec<TagThetaErrors> {
    let cam = rig.camera_model();
    rig.tags
        .iter()
        .map(|tag| {
            let (mut rest, mut fast) = (Vec::new(), Vec::new());
            for e in estimates.iter().filter(|e| e.valid) {
                let (Some(t), Some(det)) = (truths.get(e.frame), e.detections.iter().find(|d| d.id == tag.id)) else { continue };
                let s = t.state;
                let held = FitConfig { fixed_x_m: Some(s.x_m), ..cfg.clone() };
                let Ok(m) = fit(rig, &cam, std::slice::from_ref(det), Some((s.theta_rad, s.x_m)), &held) else { continue };
                let (err, w) = ((m.theta_rad - s.theta_rad).to_degrees(), s.omega_rad_s.to_degrees().abs());
                if w < AT_REST_DEG_S {
                    rest.push(err);
                } else if w >= FAST_DEG_S {
                    fast.push(err);
                }
            }
            TagThetaErrors { id: tag.id, s_m: tag.s, at_rest: BinErrors::of(&rest), fast: BinErrors::of(&fast) }
        })
        .collect()
}

/// What one evaluation pass saw, frame by frame (all slices are indexed by
/// frame, except `estimates`, which the tracker emits in frame order).
#[derive(Debug, Clone, Copy)]
pub struct EvalFrames<'a> {
    /// The tracker's output, one per frame.
    pub estimates: &'a [StateEstimate],
    /// Ground truth, one per frame.
    pub truths: &'a [FrameTruth],
    /// The simulated NXT angle sensor's latest reading at each frame, (t s, θ rad).
    pub angle_sensor: &'a [Option<(f64, f64)>],
    /// The frame's stamp minus the truth's time, ms (what the source's time base gets wrong).
    pub stamp_error_ms: &'a [f64],
    /// Wall time the tracker spent on each frame, ms.
    pub latency_ms: &'a [f64],
}

/// The tracker's accuracy on one dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerReport {
    /// Frames in the dataset.
    pub frames: usize,
    /// Frames whose every rod tag is fully in view ([`FrameTruth::visible`]).
    pub visible_frames: usize,
    /// Valid estimates on visible frames over visible frames, 0..1 (None
    /// when no frame is visible).
    pub detection_rate: Option<f64>,
    /// Valid estimates on frames that are not visible (a tag partly hidden:
    /// the fit used what remained).
    pub valid_on_hidden_frames: usize,
    /// Largest |raw fit θ error| on those hidden frames, degrees.
    pub hidden_frames_theta_err_max_deg: f64,
    /// θ error of the smoothed output (what `track` writes), degrees.
    pub theta_smoothed_deg: ErrorStats,
    /// θ error of the causal filter (what `live` uses), degrees.
    pub theta_causal_deg: ErrorStats,
    /// θ error of the single-frame fit, before any filter, degrees.
    pub theta_raw_fit_deg: ErrorStats,
    /// RMS ω error of the smoothed output, °/s.
    pub omega_smoothed_rms_deg_s: f64,
    /// RMS ω error of the causal filter, °/s.
    pub omega_causal_rms_deg_s: f64,
    /// RMS ω error of the central finite difference of consecutive raw
    /// fits, (θ[k+1] − θ[k−1]) / (t[k+1] − t[k−1]), °/s: the baseline the
    /// filters should beat.
    pub omega_finite_difference_rms_deg_s: f64,
    /// RMS error of the pivot's x, mm.
    pub x_rms_mm: f64,
    /// Mean smoothed θ error, degrees (a zero-angle or rig bias).
    pub theta_bias_deg: f64,
    /// Frame stamp − truth time, ms, over every frame.
    pub stamp_error_ms: ErrorStats,
    /// Mean of the same, ms.
    pub stamp_error_mean_ms: f64,
    /// The causal filter's lag, ms: the shift τ that best explains
    /// causal θ − true θ ≈ −τ·ω in least squares over valid frames.
    pub causal_lag_ms: f64,
    /// Mean interval between frames, ms.
    pub frame_interval_ms: f64,
    /// Median of the tracker's per-frame wall time, ms.
    pub latency_p50_ms: f64,
    /// 99th percentile of the same, ms.
    pub latency_p99_ms: f64,
    /// θ error of the simulated 1° angle sensor's latest reading at each frame, degrees.
    pub angle_sensor_deg: ErrorStats,
    /// (t s, smoothed θ error in degrees) per frame, NaN where the estimate is invalid (for a plot).
    pub theta_err_series_deg: Vec<(f64, f64)>,
}

/// Threshold of [`ErrorStats::over_threshold`] for angles, degrees: the angle sensor's 1° steps.
pub const ANGLE_THRESHOLD_DEG: f64 = 1.0;

impl TrackerReport {
    /// Computes every metric from one pass.
    pub fn compute(f: &EvalFrames) -> Self {
        let (ests, truths) = (f.estimates, f.truths);
        let one = |v: &[f64]| ErrorStats::of(v, ANGLE_THRESHOLD_DEG);
        let visible = truths.iter().filter(|t| t.visible).count();
        let detected_visible = ests.iter().zip(truths).filter(|(e, t)| t.visible && e.valid).count();
        let (mut th_s, mut th_c, mut th_raw, mut w_s, mut w_c, mut x_e, mut sens) = (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
        let mut invisible_valid = 0;
        let mut invisible_err = Vec::new();
        let mut series = Vec::new();
        for (e, t) in ests.iter().zip(truths) {
            let s = t.state;
            if let Some(Some((_, th))) = f.angle_sensor.get(e.frame) {
                sens.push((th - s.theta_rad).to_degrees());
            }
            if !e.valid {
                // no measurement: a gap in the plotted line, not a straight line across
                series.push((e.t_s, f64::NAN));
                continue;
            }
            let m = e.measurement.as_ref().map_or(f64::NAN, |m| m.theta_rad);
            if !t.visible {
                invisible_valid += 1;
                invisible_err.push((m - s.theta_rad).to_degrees());
            }
            th_s.push((e.theta_rad - s.theta_rad).to_degrees());
            th_c.push((e.causal.0 - s.theta_rad).to_degrees());
            th_raw.push((m - s.theta_rad).to_degrees());
            w_s.push((e.omega_rad_s - s.omega_rad_s).to_degrees());
            w_c.push((e.causal.1 - s.omega_rad_s).to_degrees());
            x_e.push((e.x_m - s.x_m) * 1e3);
            series.push((e.t_s, (e.theta_rad - s.theta_rad).to_degrees()));
        }
        // finite-difference ω from consecutive raw measurements
        let mut w_fd = Vec::new();
        for k in 1..ests.len().saturating_sub(1).min(truths.len()) {
            let (p, q) = (&ests[k - 1], &ests[k + 1]);
            if let (Some(mp), Some(mq)) = (&p.measurement, &q.measurement) {
                let w = (mq.theta_rad - mp.theta_rad) / (q.t_s - p.t_s);
                w_fd.push((w - truths[k].state.omega_rad_s).to_degrees());
            }
        }
        // causal lag: the time shift τ that best explains causal − truth ≈ −τ·ω
        let (mut num, mut den) = (0.0, 0.0);
        for (e, t) in ests.iter().zip(truths) {
            if e.valid && e.causal.0.is_finite() {
                num += (e.causal.0 - t.state.theta_rad) * t.state.omega_rad_s;
                den += t.state.omega_rad_s * t.state.omega_rad_s;
            }
        }
        let n = truths.len();
        Self {
            frames: n,
            visible_frames: visible,
            detection_rate: (visible > 0).then(|| detected_visible as f64 / visible as f64),
            valid_on_hidden_frames: invisible_valid,
            hidden_frames_theta_err_max_deg: one(&invisible_err).max,
            theta_smoothed_deg: one(&th_s),
            theta_causal_deg: one(&th_c),
            theta_raw_fit_deg: one(&th_raw),
            omega_smoothed_rms_deg_s: one(&w_s).rms,
            omega_causal_rms_deg_s: one(&w_c).rms,
            omega_finite_difference_rms_deg_s: one(&w_fd).rms,
            x_rms_mm: one(&x_e).rms,
            theta_bias_deg: mean(&th_s),
            stamp_error_ms: one(f.stamp_error_ms),
            stamp_error_mean_ms: mean(f.stamp_error_ms),
            causal_lag_ms: if den > 0.0 { -num / den * 1e3 } else { f64::NAN },
            frame_interval_ms: if n > 1 { (truths[n - 1].t_s - truths[0].t_s) / (n - 1) as f64 * 1e3 } else { f64::NAN },
            latency_p50_ms: percentile(f.latency_ms, 0.5),
            latency_p99_ms: percentile(f.latency_ms, 0.99),
            angle_sensor_deg: one(&sens),
            theta_err_series_deg: series,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_stats_follow_their_definitions() {
        let s = ErrorStats::of(&[3.0, -4.0, f64::NAN, 0.5], 1.0);
        assert_eq!((s.n, s.max, s.over_threshold), (3, 4.0, 2));
        assert!((s.rms - ((9.0 + 16.0 + 0.25) / 3.0f64).sqrt()).abs() < 1e-12);
        // nearest rank: round(0.99 · 2) = 2, the largest
        assert_eq!(s.p99, 4.0);
        let e = ErrorStats::of(&[], 1.0);
        assert!(e.n == 0 && e.rms.is_nan());
        assert_eq!(percentile(&[5.0, 1.0, 3.0], 0.5), 3.0);
        assert!(mean(&[f64::NAN]).is_nan());
    }
}
