//! State estimation: a Kalman filter per axis, (θ, ω) and (x, v), with a
//! constant-velocity (or constant-acceleration) model, and a fixed-lag
//! Rauch–Tung–Striebel smoother for recorded input.
//!
//! The filter is a pure state machine: `predict_to(t)` then `update(z, R)`.
//! Irregular timestamps are handled by computing F and Q from each dt;
//! frames without a measurement only predict (they are reported with
//! valid = 0); a measurement older than the filter's time is rejected.

use nalgebra::{SMatrix, SVector};

/// Motion model of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotionModel {
    /// Position and velocity, white acceleration noise.
    #[default]
    ConstantVelocity,
    /// Position, velocity and acceleration, white jerk noise.
    ConstantAcceleration,
}

/// A 3-state Kalman filter of one axis; in constant-velocity mode the third
/// state is held at zero (so one type serves both models).
#[derive(Debug, Clone)]
pub struct AxisFilter {
    model: MotionModel,
    /// Spectral density of the driving noise (acceleration for CV, jerk for CA).
    q: f64,
    x: SVector<f64, 3>,
    p: SMatrix<f64, 3, 3>,
    t_s: Option<f64>,
    updates: usize,
    /// Adaptive process noise: `q` is multiplied by `scale`, which follows
    /// the innovations (see [`AxisFilter::adaptive`]).
    adaptive: bool,
    scale: f64,
    /// Running mean of the normalised innovation squared.
    nis: f64,
}

/// The running mean of the normalised innovation squared (ν²/S, 1 when the
/// model fits) above which the process noise doubles at each update.
const NIS_HIGH: f64 = 4.0;
/// ... below which it shrinks back by 20 % an update, to its base.
const NIS_LOW: f64 = 1.5;
/// Weight of the newest innovation in the running mean.
const NIS_WEIGHT: f64 = 0.25;
/// Largest multiple of the base process noise.
const MAX_SCALE: f64 = 1e5;

/// Snapshot of one filter step, for the smoother.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    /// Filtered state after the step.
    pub x_f: SVector<f64, 3>,
    /// Filtered covariance.
    pub p_f: SMatrix<f64, 3, 3>,
    /// Predicted state before the update.
    pub x_p: SVector<f64, 3>,
    /// Predicted covariance.
    pub p_p: SMatrix<f64, 3, 3>,
    /// Transition used for this step.
    pub f: SMatrix<f64, 3, 3>,
    /// Time, s.
    pub t_s: f64,
}

impl AxisFilter {
    /// A filter with noise density `q` (units²/s³ for CV, units²/s⁵ for CA).
    pub fn new(model: MotionModel, q: f64) -> Self {
        Self { model, q, x: SVector::zeros(), p: SMatrix::identity() * 1e6, t_s: None, updates: 0, adaptive: false, scale: 1.0, nis: 1.0 }
    }

    /// The same filter with adaptive process noise: when the innovations
    /// stay larger than the model expects (a running mean of ν²/S above
    /// 4), the noise density doubles at each update, up to 10⁵× its base,
    /// so the filter follows a fast swing instead of lagging it; when they
    /// are back to normal (below 1.5) it shrinks to its base again, by 20 %
    /// an update. It starts at 10⁵×: before the first innovations nothing
    /// says the motion is slow.
    pub fn adaptive(mut self) -> Self {
        self.adaptive = true;
        // nothing is known of the motion yet: start loose, tighten as the innovations allow
        self.scale = MAX_SCALE;
        self
    }

    /// The current multiple of the base noise density.
    pub fn noise_scale(&self) -> f64 {
        self.scale
    }

    fn fq(&self, dt: f64) -> (SMatrix<f64, 3, 3>, SMatrix<f64, 3, 3>) {
        let q = self.q * self.scale;
        match self.model {
            MotionModel::ConstantVelocity => {
                #[rustfmt::skip]
                let f = SMatrix::<f64, 3, 3>::new(1.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0);
                let (d2, d3) = (dt * dt, dt * dt * dt);
                #[rustfmt::skip]
                let qm = SMatrix::<f64, 3, 3>::new(q * d3 / 3.0, q * d2 / 2.0, 0.0, q * d2 / 2.0, q * dt, 0.0, 0.0, 0.0, 0.0);
                (f, qm)
            }
            MotionModel::ConstantAcceleration => {
                let (d2, d3, d4, d5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
                #[rustfmt::skip]
                let f = SMatrix::<f64, 3, 3>::new(1.0, dt, d2 / 2.0, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
                #[rustfmt::skip]
                let qm = SMatrix::<f64, 3, 3>::new(
                    q * d5 / 20.0, q * d4 / 8.0, q * d3 / 6.0,
                    q * d4 / 8.0, q * d3 / 3.0, q * d2 / 2.0,
                    q * d3 / 6.0, q * d2 / 2.0, q * dt);
                (f, qm)
            }
        }
    }

    /// Whether the filter has been initialised by a measurement.
    pub fn initialised(&self) -> bool {
        self.t_s.is_some()
    }

    /// The filter's time, s.
    pub fn time(&self) -> Option<f64> {
        self.t_s
    }

    /// Position and velocity now.
    pub fn state(&self) -> (f64, f64) {
        (self.x[0], self.x[1])
    }

    /// Position variance.
    pub fn position_variance(&self) -> f64 {
        self.p[(0, 0)]
    }

    /// State extrapolated to `t_s` without changing the filter (latency
    /// compensation for a controller).
    pub fn predicted(&self, t_s: f64) -> (f64, f64) {
        match self.t_s {
            Some(t0) if t_s > t0 => {
                let (f, _) = self.fq(t_s - t0);
                let x = f * self.x;
                (x[0], x[1])
            }
            _ => self.state(),
        }
    }

    /// Advances to `t_s`; returns the step for the smoother. A time before
    /// the filter's own is refused (None).
    pub fn predict_to(&mut self, t_s: f64) -> Option<Step> {
        let t0 = self.t_s?;
        if t_s < t0 {
            return None;
        }
        let (f, q) = self.fq(t_s - t0);
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + q;
        self.t_s = Some(t_s);
        Some(Step { x_f: self.x, p_f: self.p, x_p: self.x, p_p: self.p, f, t_s })
    }

    /// Measurements fused so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Fuses a position measurement of variance `r` at the current time.
    /// The first measurement initialises the filter (velocity unknown).
    pub fn update(&mut self, z: f64, r: f64, t_s: f64) {
        self.updates += 1;
        if self.t_s.is_none() {
            self.x = SVector::from([z, 0.0, 0.0]);
            self.p = SMatrix::from_diagonal(&SVector::from([r, 1e2, if self.model == MotionModel::ConstantAcceleration { 1e4 } else { 0.0 }]));
            self.t_s = Some(t_s);
            return;
        }
        let s = self.p[(0, 0)] + r;
        let k = self.p.column(0) / s;
        let innov = z - self.x[0];
        if self.adaptive && s > 0.0 {
            self.nis += NIS_WEIGHT * (innov * innov / s - self.nis);
            if self.nis > NIS_HIGH {
                self.scale = (self.scale * 2.0).min(MAX_SCALE);
            } else if self.nis < NIS_LOW {
                self.scale = (self.scale * 0.8).max(1.0);
            }
        }
        self.x += k * innov;
        let i_kh = SMatrix::<f64, 3, 3>::identity() - k * SMatrix::<f64, 1, 3>::new(1.0, 0.0, 0.0);
        self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * r;
    }

    /// The step of the initialising measurement (no prediction before it).
    pub fn initial_step(&self) -> Option<Step> {
        let t_s = self.t_s?;
        Some(Step { x_f: self.x, p_f: self.p, x_p: self.x, p_p: self.p, f: SMatrix::identity(), t_s })
    }

    /// Snapshot for the smoother after an update at the current time.
    pub fn snapshot(&self, predicted: &Step) -> Step {
        Step { x_f: self.x, p_f: self.p, ..*predicted }
    }
}

/// RTS backward pass over a window of steps (oldest first); returns the
/// smoothed (position, velocity) of every step.
pub fn rts(steps: &[Step]) -> Vec<(f64, f64)> {
    let n = steps.len();
    let mut out = vec![(0.0, 0.0); n];
    if n == 0 {
        return out;
    }
    let mut xs = steps[n - 1].x_f;
    let mut ps = steps[n - 1].p_f;
    out[n - 1] = (xs[0], xs[1]);
    for k in (0..n - 1).rev() {
        let next = &steps[k + 1];
        let Some(pinv) = next.p_p.try_inverse().or_else(|| next.p_p.pseudo_inverse(1e-15).ok()) else {
            out[k] = (steps[k].x_f[0], steps[k].x_f[1]);
            continue;
        };
        let c = steps[k].p_f * next.f.transpose() * pinv;
        xs = steps[k].x_f + c * (xs - next.x_p);
        ps = steps[k].p_f + c * (ps - next.p_p) * c.transpose();
        out[k] = (xs[0], xs[1]);
    }
    let _ = ps;
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(model: MotionModel, q: f64, smooth: bool) -> f64 {
        // θ = 0.3 sin(2π·0.5 t), measured at 60 Hz with σ = 2e-4 rad
        let mut f = AxisFilter::new(model, q);
        let mut steps = Vec::new();
        let mut state = 99u64;
        let mut noise = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * 2e-4
        };
        let w = std::f64::consts::PI;
        for k in 0..600 {
            let t = k as f64 / 60.0;
            let z = 0.3 * (w * t).sin() + noise();
            let pred = f.predict_to(t);
            f.update(z, 4e-8, t);
            if let Some(p) = pred {
                steps.push(f.snapshot(&p));
            }
        }
        let est: Vec<(f64, f64)> = if smooth { rts(&steps) } else { steps.iter().map(|s| (s.x_f[0], s.x_f[1])).collect() };
        let err: Vec<f64> = est.iter().zip(&steps).skip(60).map(|(e, s)| e.1 - 0.3 * w * (w * s.t_s).cos()).collect();
        (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt()
    }

    #[test]
    fn smoothing_beats_filtering_and_both_track_velocity() {
        let filt = run(MotionModel::ConstantVelocity, 5.0, false);
        let smooth = run(MotionModel::ConstantVelocity, 5.0, true);
        assert!(smooth < filt, "{smooth} vs {filt}");
        assert!(filt < 0.05, "ω RMS {filt} rad/s");
        let ca = run(MotionModel::ConstantAcceleration, 50.0, true);
        assert!(ca < 0.05, "CA ω RMS {ca}");
    }

    #[test]
    fn irregular_and_out_of_order_times() {
        let mut f = AxisFilter::new(MotionModel::ConstantVelocity, 1.0);
        f.update(0.0, 1e-6, 0.0);
        assert!(f.predict_to(0.05).is_some());
        f.update(0.1, 1e-6, 0.05);
        assert!(f.predict_to(0.02).is_none(), "older than the filter: refused");
        let (_, v) = f.state();
        assert!(v > 0.5, "velocity learned: {v}");
        let (p, _) = f.predicted(0.15);
        assert!(p > 0.1, "latency compensation extrapolates");
    }
}
