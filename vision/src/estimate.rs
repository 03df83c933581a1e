//! State estimation: a Kalman filter per axis, (θ, ω) and (x, v), with a
//! constant-velocity, constant-acceleration or constant-jerk model, and a
//! fixed-lag Rauch–Tung–Striebel smoother for recorded input.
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
    /// Position, velocity, acceleration and jerk, white snap noise: follows
    /// a fast swing (±45° at 2 Hz) without the lag of the lower orders.
    ConstantJerk,
}

impl MotionModel {
    /// How many of the filter's states the model uses (the rest stay 0).
    fn order(self) -> usize {
        match self {
            MotionModel::ConstantVelocity => 2,
            MotionModel::ConstantAcceleration => 3,
            MotionModel::ConstantJerk => 4,
        }
    }
}

/// States of every axis filter: position and its first three derivatives.
const N: usize = 4;
type Vector = SVector<f64, N>;
type Matrix = SMatrix<f64, N, N>;

/// A 4-state Kalman filter of one axis; the states above the model's order
/// are held at zero (so one type serves every model).
#[derive(Debug, Clone)]
pub struct AxisFilter {
    model: MotionModel,
    /// Spectral density of the driving noise (acceleration for CV, jerk for
    /// CA, snap for CJ).
    q: f64,
    x: Vector,
    p: Matrix,
    t_s: Option<f64>,
    updates: usize,
    /// How `q` is multiplied by `scale` (see [`AxisFilter::adaptive`] and
    /// [`AxisFilter::loose_start`]).
    adaptation: Adaptation,
    scale: f64,
    /// Running mean of the normalised innovation squared.
    nis: f64,
}

/// How a filter's process noise changes over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Adaptation {
    /// Fixed.
    Off,
    /// Starts loose and shrinks to its base; never grows again.
    LooseStart,
    /// Starts loose, shrinks, and grows when the innovations say the model lags.
    Full,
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
    pub x_f: Vector,
    /// Filtered covariance.
    pub p_f: Matrix,
    /// Predicted state before the update.
    pub x_p: Vector,
    /// Predicted covariance.
    pub p_p: Matrix,
    /// Transition used for this step.
    pub f: Matrix,
    /// Time, s.
    pub t_s: f64,
}

impl AxisFilter {
    /// A filter with noise density `q` (units²/s³ for CV, units²/s⁵ for CA,
    /// units²/s⁷ for CJ).
    pub fn new(model: MotionModel, q: f64) -> Self {
        Self { model, q, x: Vector::zeros(), p: Matrix::identity() * 1e6, t_s: None, updates: 0, adaptation: Adaptation::Off, scale: 1.0, nis: 1.0 }
    }

    /// The same filter with adaptive process noise: when the innovations
    /// stay larger than the model expects (a running mean of ν²/S above
    /// 4), the noise density doubles at each update, up to 10⁵× its base,
    /// so the filter follows a fast swing instead of lagging it; when they
    /// are back to normal (below 1.5) it shrinks to its base again, by 20 %
    /// an update. It starts at 10⁵×: before the first innovations nothing
    /// says the motion is slow.
    pub fn adaptive(mut self) -> Self {
        self.adaptation = Adaptation::Full;
        // nothing is known of the motion yet: start loose, tighten as the innovations allow
        self.scale = MAX_SCALE;
        self
    }

    /// The same filter starting at 10⁵× its noise density and shrinking to
    /// its base as [`AxisFilter::adaptive`] does, but never growing again.
    /// For the filter behind a smoother: the backward pass already removes
    /// the lag, and growing on large innovations made it follow what the
    /// model cannot tell from lag, one-tag and blurred frames whose errors
    /// exceed their covariance (`fast`: interior ω RMS 0.15 → 0.88°/s).
    /// The loose start keeps the first frames, which have only the future
    /// to be smoothed by, close to their measurements.
    pub fn loose_start(mut self) -> Self {
        self.adaptation = Adaptation::LooseStart;
        self.scale = MAX_SCALE;
        self
    }

    /// The current multiple of the base noise density.
    pub fn noise_scale(&self) -> f64 {
        self.scale
    }

    /// Transition and process noise over `dt` for white noise on the
    /// model's highest derivative (density q): F is the Taylor series of the
    /// used states, Q_ij = q·dt^(a+b+1) / (a!·b!·(a+b+1)) with a, b the
    /// orders below the top one (the CV and CA forms of the literature).
    fn fq(&self, dt: f64) -> (Matrix, Matrix) {
        const FACT: [f64; N] = [1.0, 1.0, 2.0, 6.0];
        let q = self.q * self.scale;
        let m = self.model.order();
        // dt⁰ … dt^(2N−1)
        let mut pow = [1.0; 2 * N];
        for k in 1..2 * N {
            pow[k] = pow[k - 1] * dt;
        }
        let mut f = Matrix::zeros();
        let mut qm = Matrix::zeros();
        for i in 0..m {
            for j in i..m {
                f[(i, j)] = pow[j - i] / FACT[j - i];
            }
            for j in 0..m {
                let (a, b) = (m - 1 - i, m - 1 - j);
                qm[(i, j)] = q * pow[a + b + 1] / (FACT[a] * FACT[b] * (a + b + 1) as f64);
            }
        }
        (f, qm)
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
        self.update_offset(z, r, t_s, 0.0);
    }

    /// Fuses a measurement of the position `tau_s` after the current time
    /// (before it, for a negative `tau_s`): H is the model's Taylor row
    /// [1, τ, τ²/2, τ³/6], so the gain knows that the measurement moves
    /// with the velocity too. A rolling shutter's rows are seen at such
    /// offsets ([`crate::rolling::time_offsets`]); a gain that took the
    /// measurement as the position now fed each velocity error back into
    /// the next frame's measurement, and at a 25 ms readout the loop
    /// oscillated. `tau_s = 0` is [`AxisFilter::update`].
    pub fn update_offset(&mut self, z: f64, r: f64, t_s: f64, tau_s: f64) {
        self.updates += 1;
        if self.t_s.is_none() {
            // velocity, acceleration and jerk unknown (diffuse priors); unused states 0
            let prior = [r, 1e2, 1e4, 1e7];
            self.x = Vector::from([z, 0.0, 0.0, 0.0]);
            self.p = Matrix::from_diagonal(&Vector::from_fn(|i, _| if i < self.model.order() { prior[i] } else { 0.0 }));
            self.t_s = Some(t_s);
            return;
        }
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[0] = 1.0;
        if tau_s != 0.0 {
            const FACT: [f64; N] = [1.0, 1.0, 2.0, 6.0];
            for i in 1..self.model.order() {
                h[i] = tau_s.powi(i as i32) / FACT[i];
            }
        }
        let (s, k, innov) = if tau_s == 0.0 {
            let s = self.p[(0, 0)] + r;
            (s, self.p.column(0) / s, z - self.x[0])
        } else {
            let ph = self.p * h.transpose();
            let s = (h * ph)[(0, 0)] + r;
            (s, ph / s, z - (h * self.x)[(0, 0)])
        };
        if self.adaptation != Adaptation::Off && s > 0.0 {
            self.nis += NIS_WEIGHT * (innov * innov / s - self.nis);
            if self.nis > NIS_HIGH && self.adaptation == Adaptation::Full {
                self.scale = (self.scale * 2.0).min(MAX_SCALE);
            } else if self.nis < NIS_LOW {
                self.scale = (self.scale * 0.8).max(1.0);
            }
        }
        self.x += k * innov;
        let i_kh = Matrix::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * r;
    }

    /// The step of the initialising measurement (no prediction before it).
    pub fn initial_step(&self) -> Option<Step> {
        let t_s = self.t_s?;
        Some(Step { x_f: self.x, p_f: self.p, x_p: self.x, p_p: self.p, f: Matrix::identity(), t_s })
    }

    /// Snapshot for the smoother after an update at the current time.
    pub fn snapshot(&self, predicted: &Step) -> Step {
        Step { x_f: self.x, p_f: self.p, ..*predicted }
    }
}

/// The backward pass of [`rts_front`] on the leading K×K block of each step.
macro_rules! rts_front_block {
    ($mat:ty, $vec:ty, $k:literal, $last:expr, $older:expr) => {{
        let block = |m: &Matrix| -> $mat { m.fixed_view::<$k, $k>(0, 0).into_owned() };
        let head = |v: &Vector| -> $vec { v.fixed_rows::<$k>(0).into_owned() };
        let mut next: &Step = $last;
        let mut xs = head(&next.x_f);
        for cur in $older {
            let fp = block(&next.f) * block(&cur.p_f);
            let pp = block(&next.p_p);
            let ct = match pp.cholesky() {
                Some(ch) => Some(ch.solve(&fp)),
                None => pp.pseudo_inverse(1e-15).ok().map(|pinv| pinv * fp),
            };
            xs = match ct {
                Some(ct) => head(&cur.x_f) + ct.transpose() * (xs - head(&next.x_p)),
                // no gain: the chain restarts from this step's filtered state
                None => head(&cur.x_f),
            };
            next = cur;
        }
        (xs[0], xs[1])
    }};
}

/// The RTS-smoothed (position, velocity) of the oldest of `steps` (oldest
/// first), the only one a fixed-lag smoother outputs; None for no steps.
/// The textbook RTS backward pass (the tests' `rts`), on the model's own states: a
/// constant-velocity chain's 2×2 block and a constant-acceleration one's
/// 3×3 (their other rows and columns are zero), so the x chain and the
/// second θ model do not pay for four states. No step is copied. (The
/// steps come from one filter: only a filter's first step has an identity
/// F, and it is the oldest, whose F the pass never reads.)
pub fn rts_front<'a>(steps: impl DoubleEndedIterator<Item = &'a Step>) -> Option<(f64, f64)> {
    let mut newest_first = steps.rev();
    let last = newest_first.next()?;
    // the model's order: the transition's unit diagonal (the unused states' rows are zero)
    let order = (0..N).take_while(|&i| last.f[(i, i)] == 1.0).count();
    Some(match order {
        2 => rts_front_block!(nalgebra::Matrix2<f64>, nalgebra::Vector2<f64>, 2, last, newest_first),
        3 => rts_front_block!(nalgebra::Matrix3<f64>, nalgebra::Vector3<f64>, 3, last, newest_first),
        // constant jerk uses all four (so does a lone initial step, whose
        // identity F is never used as a transition)
        _ => rts_front_block!(Matrix, Vector, 4, last, newest_first),
    })
}

/// RTS backward pass over a window of steps (oldest first); returns the
/// smoothed (position, velocity) of every step, on all four states (the
/// unused ones padded with a unit diagonal). Only the states are smoothed:
/// nothing reads the smoothed covariances. The tracker runs [`rts_front`];
/// this is the textbook form the tests hold it to.
#[cfg(test)]
fn rts(steps: &[Step]) -> Vec<(f64, f64)> {
    let n = steps.len();
    let mut out = vec![(0.0, 0.0); n];
    if n == 0 {
        return out;
    }
    let mut xs = steps[n - 1].x_f;
    out[n - 1] = (xs[0], xs[1]);
    for k in (0..n - 1).rev() {
        let next = &steps[k + 1];
        // states the model does not use have zero rows and columns: a unit
        // diagonal there keeps P invertible without touching the used block
        let unused = Matrix::from_diagonal(&Vector::from_fn(|i, _| if next.p_p[(i, i)] == 0.0 { 1.0 } else { 0.0 }));
        // the gain C = P_f Fᵀ P_p⁻¹, as Cᵀ = P_p⁻¹ (F P_f) by Cholesky (P_p
        // is symmetric positive definite: a solve, no explicit inverse)
        let fp = next.f * steps[k].p_f;
        let ct = match (next.p_p + unused).cholesky() {
            Some(ch) => ch.solve(&fp),
            None => match next.p_p.pseudo_inverse(1e-15) {
                Ok(pinv) => pinv * fp,
                Err(_) => {
                    // no gain: the chain restarts from this step's filtered state
                    xs = steps[k].x_f;
                    out[k] = (xs[0], xs[1]);
                    continue;
                }
            },
        };
        let c = ct.transpose();
        xs = steps[k].x_f + c * (xs - next.x_p);
        out[k] = (xs[0], xs[1]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(model: MotionModel, q: f64, smooth: bool) -> f64 {
        // θ = 0.3 sin(2π·0.5 t), measured at 60 Hz with σ = 2e-4 rad
        swing(AxisFilter::new(model, q), 0.3, 0.5, 60.0, 2e-4, smooth)
    }

    /// ω RMS error, rad/s, of `f` (smoothed over the whole run or not) on
    /// θ = a·sin(2π·f_hz·t) sampled at `fps` with noise σ rad, after the first second.
    fn swing(mut f: AxisFilter, a: f64, f_hz: f64, fps: f64, sigma: f64, smooth: bool) -> f64 {
        let mut steps = Vec::new();
        let mut state = 99u64;
        let mut noise = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * sigma
        };
        let w = std::f64::consts::TAU * f_hz;
        for k in 0..(10.0 * fps) as usize {
            let t = k as f64 / fps;
            let z = a * (w * t).sin() + noise();
            let pred = f.predict_to(t);
            f.update(z, sigma * sigma, t);
            if let Some(p) = pred {
                steps.push(f.snapshot(&p));
            }
        }
        let est: Vec<(f64, f64)> = if smooth { rts(&steps) } else { steps.iter().map(|s| (s.x_f[0], s.x_f[1])).collect() };
        let err: Vec<f64> = est.iter().zip(&steps).skip(fps as usize).map(|(e, s)| e.1 - a * w * (w * s.t_s).cos()).collect();
        (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt()
    }

    #[test]
    fn the_front_of_the_pass_on_the_models_own_states_is_the_full_pass_s() {
        for (model, q) in [(MotionModel::ConstantVelocity, 5.0), (MotionModel::ConstantAcceleration, 50.0), (MotionModel::ConstantJerk, 1e4)] {
            let mut f = AxisFilter::new(model, q).loose_start();
            let mut steps = Vec::new();
            for k in 0..40 {
                // irregular times, a gap, a swing
                let t = k as f64 / 60.0 + if k > 20 { 0.05 } else { 0.0 } + 1e-3 * (k % 3) as f64;
                let pred = f.predict_to(t);
                f.update(0.3 * (3.0 * t).sin(), 1e-6, t);
                steps.push(match pred {
                    Some(p) => f.snapshot(&p),
                    None => f.initial_step().unwrap(),
                });
            }
            for start in [0, 1, 10, 38, 39] {
                let window = &steps[start..];
                let (full, front) = (rts(window)[0], rts_front(window.iter()).unwrap());
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs());
                assert!(close(full.0, front.0) && close(full.1, front.1), "{model:?} from {start}: {full:?} against {front:?}");
            }
        }
        assert_eq!(rts_front(std::iter::empty()), None);
    }

    /// A rolling shutter in miniature: each measurement is of the position
    /// τ after the frame's time, deskewed by the filter's own predicted
    /// velocity (z − τ·v̂), as the tracker does. Taken as the position now,
    /// the velocity error fed back into the next measurement; with H = [1,
    /// τ] (the shift put back, as the tracker's `RollingFit` does) the
    /// filter settles on the truth.
    #[test]
    fn a_measurement_tau_later_converges_when_the_gain_knows_its_offset() {
        let (fps, tau, v, r) = (60.0, 0.012, 0.08, 1e-8);
        for model in [MotionModel::ConstantVelocity, MotionModel::ConstantAcceleration] {
            let run = |offset_aware: bool| {
                let mut f = AxisFilter::new(model, 20.0).adaptive();
                let mut worst: f64 = 0.0;
                for k in 0..300 {
                    let t = k as f64 / fps;
                    f.predict_to(t);
                    let v_hat = if f.initialised() { f.state().1 } else { 0.0 };
                    let deskewed = v * (t + tau) - tau * v_hat;
                    if offset_aware {
                        f.update_offset(deskewed + tau * v_hat, r, t, tau);
                    } else {
                        f.update(deskewed, r, t);
                    }
                    if k >= 120 {
                        worst = worst.max((f.state().0 - v * t).abs());
                    }
                }
                worst
            };
            let (aware, unaware) = (run(true), run(false));
            assert!(aware < 2e-5, "{model:?}: {aware} m off with the offset in the gain");
            assert!(unaware > 20.0 * aware, "{model:?}: the unaware gain ({unaware} m) should be far worse than {aware} m");
        }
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
    fn the_general_transition_is_the_textbook_cv_and_ca_one() {
        let dt = 0.01;
        let (f, q) = AxisFilter::new(MotionModel::ConstantAcceleration, 2.0).fq(dt);
        #[rustfmt::skip]
        let ca = SMatrix::<f64, 3, 3>::new(
            dt.powi(5) / 20.0, dt.powi(4) / 8.0, dt.powi(3) / 6.0,
            dt.powi(4) / 8.0, dt.powi(3) / 3.0, dt * dt / 2.0,
            dt.powi(3) / 6.0, dt * dt / 2.0, dt) * 2.0;
        assert!((q.fixed_view::<3, 3>(0, 0) - ca).norm() < 1e-18 && q.row(3).norm() == 0.0);
        assert_eq!((f[(0, 2)], f[(1, 2)], f[(2, 2)], f[(3, 3)]), (dt * dt / 2.0, dt, 1.0, 0.0));
        let (f, q) = AxisFilter::new(MotionModel::ConstantVelocity, 3.0).fq(dt);
        let cv = nalgebra::Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * 3.0;
        assert!((q.fixed_view::<2, 2>(0, 0) - cv).norm() < 1e-18 && q.row(2).norm() == 0.0);
        assert_eq!((f[(0, 1)], f[(1, 1)], f[(1, 2)]), (dt, 1.0, 0.0));
        let (f, _) = AxisFilter::new(MotionModel::ConstantJerk, 1.0).fq(dt);
        assert_eq!((f[(0, 3)], f[(3, 3)]), (dt.powi(3) / 6.0, 1.0));
    }

    #[test]
    fn constant_jerk_follows_a_fast_swing_that_constant_acceleration_lags() {
        // ±45° at 2 Hz (up to 565°/s) at 120 fps, the `fast` preset's motion,
        // each model at its default density; little noise (0.001°), so what
        // is left is the model's lag (an independent numpy RTS of the same
        // models gives 0.13 and 0.05°/s)
        let (a, sigma) = (std::f64::consts::FRAC_PI_4, 2e-5);
        let ca = swing(AxisFilter::new(MotionModel::ConstantAcceleration, 100.0), a, 2.0, 120.0, sigma, true);
        let cj = swing(AxisFilter::new(MotionModel::ConstantJerk, 1e4), a, 2.0, 120.0, sigma, true);
        assert!(cj < 0.5 * ca, "CJ ω RMS {cj} rad/s against CA's {ca}");
        assert!(cj < 0.1f64.to_radians(), "CJ ω RMS {}°/s", cj.to_degrees());
    }

    #[test]
    fn a_loose_start_shrinks_to_the_base_and_never_grows() {
        let (mut loose, mut full) = (AxisFilter::new(MotionModel::ConstantJerk, 1e4).loose_start(), AxisFilter::new(MotionModel::ConstantJerk, 1e4).adaptive());
        for f in [&mut loose, &mut full] {
            for k in 0..200 {
                let t = k as f64 / 100.0;
                f.predict_to(t);
                f.update(0.0, 1e-8, t);
            }
            assert_eq!(f.noise_scale(), 1.0);
            // a step the model cannot follow: innovations far above their covariance
            for k in 200..220 {
                let t = k as f64 / 100.0;
                f.predict_to(t);
                f.update(0.5, 1e-8, t);
            }
        }
        assert_eq!(loose.noise_scale(), 1.0);
        assert!(full.noise_scale() > 100.0, "{}", full.noise_scale());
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
