//! A discrete PID controller in parallel form, written to match MATLAB's
//! `pid`/`pidstd` and python-control's continuous PID
//! `C(s) = Kp + Ki/s + Kd·s/(Tf·s + 1)` when it is discretised with backward
//! Euler (MATLAB's `IFormula = DFormula = 'BackwardEuler'`).
//!
//! - The integral state stores `∫ Ki·e dt`, not `∫ e dt`, so a change of Ki
//!   never makes the output jump (bumpless gain changes).
//! - The derivative acts on the measurement, never on the error, so set-point
//!   steps give no derivative kick. Its first-order filter state stores the
//!   filtered rate of the measurement, before Kd, so a change of Kd scales the
//!   term without disturbing the filter.
//! - When the caller has a better rate (an angular-velocity estimate), it is
//!   used in place of the finite difference.

use crate::error::{ControlError, Result};

/// Proportional, integral and derivative gains (parallel form).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gains {
    /// Proportional gain Kp (output units per measurement unit).
    pub kp: f64,
    /// Integral gain Ki (output units per measurement unit per second).
    pub ki: f64,
    /// Derivative gain Kd (output units per measurement unit per second⁻¹).
    pub kd: f64,
}

/// How the controller's output responds to the error sign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Action {
    /// Standard loop, `e = r − y`: the output falls as the measurement rises.
    #[default]
    Reverse,
    /// `e = y − r`: the output rises with the measurement. The balancing loop
    /// is direct-acting: when the rod leans toward +X the cart must push +X.
    Direct,
}

/// Integrator anti-windup strategy.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum AntiWindup {
    /// No protection: the integral grows while the output is saturated.
    None,
    /// Conditional integration (clamping): stop integrating while the output
    /// is saturated and the error would push it further into saturation.
    #[default]
    Conditional,
    /// Back-calculation with tracking time constant `Tt`, s: the integral is
    /// bled by `(u_sat − u)/Tt`. A common choice is `Tt = √(Ti·Td)`.
    BackCalculation {
        /// Tracking time constant, s (> 0).
        tracking_time_s: f64,
    },
}

/// Configuration of a [`Pid`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidConfig {
    /// Initial gains. Changed at run time with [`Pid::set_gains`].
    pub gains: Gains,
    /// Loop action (sign of the error). Default: [`Action::Reverse`].
    pub action: Action,
    /// Derivative filter time constant Tf, s. 0 (the default) means no
    /// filter. A larger Tf rejects more noise at the cost of phase lag; it
    /// only applies to the finite-difference rate, not to a supplied one.
    pub derivative_filter_s: f64,
    /// Lowest output (may differ in magnitude from `output_max`).
    /// Default −∞. Together with `anti_windup` it bounds the integral.
    pub output_min: f64,
    /// Highest output. Default +∞.
    pub output_max: f64,
    /// Anti-windup strategy; matters only when the output limits are finite.
    /// Default: conditional integration.
    pub anti_windup: AntiWindup,
}

impl Default for PidConfig {
    fn default() -> Self {
        Self {
            gains: Gains::default(),
            action: Action::Reverse,
            derivative_filter_s: 0.0,
            output_min: f64::NEG_INFINITY,
            output_max: f64::INFINITY,
            anti_windup: AntiWindup::Conditional,
        }
    }
}

impl PidConfig {
    /// Checks limits, filter constant and tracking time.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(ControlError::BadConfig { what: "PID", reason });
        let g = self.gains;
        if !(g.kp.is_finite() && g.ki.is_finite() && g.kd.is_finite()) {
            return bad(format!("gains must be finite, got {g:?}"));
        }
        if !(self.derivative_filter_s >= 0.0 && self.derivative_filter_s.is_finite()) {
            return bad(format!("derivative_filter_s must be ≥ 0, got {}", self.derivative_filter_s));
        }
        if self.output_min.is_nan() || self.output_max.is_nan() || self.output_min >= self.output_max {
            return bad(format!("need output_min < output_max, got {} and {}", self.output_min, self.output_max));
        }
        if let AntiWindup::BackCalculation { tracking_time_s } = self.anti_windup {
            if !(tracking_time_s > 0.0 && tracking_time_s.is_finite()) {
                return bad(format!("tracking_time_s must be > 0, got {tracking_time_s}"));
            }
        }
        Ok(())
    }
}

/// Rate of a measured signal by backward difference through a first-order
/// filter `1/(Tf·s + 1)` (backward Euler). The first update has no history
/// and reports 0, so a controller never kicks on its first tick.
#[derive(Debug, Clone, Default)]
pub struct DerivativeFilter {
    /// Filter time constant Tf, s (0 = plain difference).
    pub time_constant_s: f64,
    prev: Option<f64>,
    rate: f64,
}

impl DerivativeFilter {
    /// A filter with time constant `time_constant_s` (≥ 0).
    pub fn new(time_constant_s: f64) -> Self {
        Self { time_constant_s, prev: None, rate: 0.0 }
    }

    /// Feeds a sample taken `dt_s` after the previous one; returns the rate.
    pub fn update(&mut self, value: f64, dt_s: f64) -> f64 {
        if let Some(prev) = self.prev {
            let tf = self.time_constant_s;
            self.rate = (tf * self.rate + (value - prev)) / (tf + dt_s);
        }
        self.prev = Some(value);
        self.rate
    }

    /// Uses a known rate for this sample (keeps the history consistent).
    pub fn set(&mut self, value: f64, rate: f64) -> f64 {
        self.prev = Some(value);
        self.rate = rate;
        rate
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.prev = None;
        self.rate = 0.0;
    }
}

/// The terms of the last update, for logging and plots.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PidTerms {
    /// Proportional term.
    pub p: f64,
    /// Integral term (the integrator state after this update).
    pub i: f64,
    /// Derivative term.
    pub d: f64,
    /// Output before limits.
    pub unsaturated: f64,
    /// Output after limits.
    pub output: f64,
}

/// A PID state machine: `update(setpoint, measurement, rate, dt) -> output`.
#[derive(Debug, Clone)]
pub struct Pid {
    cfg: PidConfig,
    integral: f64,
    rate: DerivativeFilter,
    last: PidTerms,
}

impl Pid {
    /// A PID with a validated configuration and zeroed state.
    pub fn new(cfg: PidConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { rate: DerivativeFilter::new(cfg.derivative_filter_s), cfg, integral: 0.0, last: PidTerms::default() })
    }

    /// Current gains.
    pub fn gains(&self) -> Gains {
        self.cfg.gains
    }

    /// The configuration.
    pub fn config(&self) -> &PidConfig {
        &self.cfg
    }

    /// Changes the gains between two updates. Bumpless in Ki and in the
    /// derivative filter by construction (see the module doc). Kp and Kd act on
    /// the current error and rate at once, as in MATLAB's gain-scheduled PID.
    pub fn set_gains(&mut self, gains: Gains) {
        self.cfg.gains = gains;
    }

    /// Changes the gains and moves the integrator so that the output the
    /// last update produced is unchanged (classical bumpless retune). Useful
    /// for manual retunes of a PID with an integral term; a fuzzy scheduler
    /// uses [`Self::set_gains`], since its gains vary smoothly every tick.
    pub fn set_gains_bumpless(&mut self, gains: Gains) {
        let old = self.cfg.gains;
        let e = if old.kp != 0.0 { self.last.p / old.kp } else { 0.0 };
        let rate = if old.kd != 0.0 { -self.last.d / old.kd } else { 0.0 };
        self.integral += (old.kp - gains.kp) * e - (old.kd - gains.kd) * rate;
        self.cfg.gains = gains;
    }

    /// Zeroes the integrator and the derivative history.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.rate.reset();
        self.last = PidTerms::default();
    }

    /// The terms of the last update.
    pub fn terms(&self) -> PidTerms {
        self.last
    }

    /// One control step.
    ///
    /// - `setpoint`, `measurement`: r and y.
    /// - `measurement_rate`: dy/dt when known (then no finite difference and no
    ///   filter); `None` to difference the measurement.
    /// - `dt_s`: time since the previous update (> 0; a non-positive or
    ///   non-finite step holds the previous output).
    pub fn update(&mut self, setpoint: f64, measurement: f64, measurement_rate: Option<f64>, dt_s: f64) -> f64 {
        if !(dt_s > 0.0 && dt_s.is_finite()) || !measurement.is_finite() {
            return self.last.output;
        }
        let sign = match self.cfg.action {
            Action::Reverse => 1.0,
            Action::Direct => -1.0,
        };
        let g = self.cfg.gains;
        let error = sign * (setpoint - measurement);
        let rate = match measurement_rate {
            Some(r) if r.is_finite() => self.rate.set(measurement, r),
            _ => self.rate.update(measurement, dt_s),
        };
        // derivative on measurement: d(e)/dt = -sign * dy/dt when r is constant
        let p = g.kp * error;
        let d = -sign * g.kd * rate;
        let (lo, hi) = (self.cfg.output_min, self.cfg.output_max);
        let candidate = self.integral + g.ki * error * dt_s;
        let unsat_with = p + candidate + d;
        match self.cfg.anti_windup {
            AntiWindup::None => self.integral = candidate,
            AntiWindup::Conditional => {
                let pushes_out = (unsat_with > hi && error * g.ki > 0.0) || (unsat_with < lo && error * g.ki < 0.0);
                if !pushes_out {
                    self.integral = candidate;
                }
            }
            AntiWindup::BackCalculation { tracking_time_s } => {
                let sat = unsat_with.clamp(lo, hi);
                self.integral = candidate + (sat - unsat_with) * dt_s / tracking_time_s;
            }
        }
        let unsaturated = p + self.integral + d;
        let output = unsaturated.clamp(lo, hi);
        self.last = PidTerms { p, i: self.integral, d, unsaturated, output };
        output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pid(kp: f64, ki: f64, kd: f64) -> Pid {
        Pid::new(PidConfig { gains: Gains { kp, ki, kd }, ..PidConfig::default() }).unwrap()
    }

    #[test]
    fn backward_euler_integral_matches_matlab() {
        // MATLAB pid(0,1,'Ts',0.1,'IFormula','BackwardEuler'): u[k] = u[k-1] + Ki*Ts*e[k].
        let mut c = pid(0.0, 1.0, 0.0);
        let out: Vec<f64> = (0..3).map(|_| c.update(1.0, 0.0, None, 0.1)).collect();
        for (g, w) in out.iter().zip([0.1, 0.2, 0.3]) {
            assert!((g - w).abs() < 1e-12);
        }
    }

    #[test]
    fn filtered_derivative_matches_backward_euler_discretisation() {
        // Kd s/(Tf s + 1), backward Euler, for a ramp y = t: the rate converges
        // to 1 as 1 - (Tf/(Tf+dt))^k.
        let mut c = Pid::new(PidConfig {
            gains: Gains { kp: 0.0, ki: 0.0, kd: 1.0 },
            derivative_filter_s: 0.05,
            ..PidConfig::default()
        })
        .unwrap();
        let dt = 0.01;
        c.update(0.0, 0.0, None, dt);
        let mut last = 0.0;
        for k in 1..=10 {
            last = c.update(0.0, k as f64 * dt, None, dt);
            let want = -(1.0 - (0.05_f64 / 0.06).powi(k));
            assert!((last - want).abs() < 1e-12, "step {k}: {last} vs {want}");
        }
        assert!(last < -0.8);
    }

    #[test]
    fn derivative_on_measurement_gives_no_setpoint_kick() {
        let mut c = pid(1.0, 0.0, 10.0);
        c.update(0.0, 0.0, None, 0.01);
        let u = c.update(1.0, 0.0, None, 0.01);
        assert_eq!(u, 1.0, "only the proportional term reacts to a set-point step");
    }

    #[test]
    fn supplied_rate_replaces_the_difference() {
        let mut c = pid(0.0, 0.0, 2.0);
        assert_eq!(c.update(0.0, 5.0, Some(3.0), 0.01), -6.0);
        let mut d = Pid::new(PidConfig { gains: Gains { kp: 0.0, ki: 0.0, kd: 2.0 }, action: Action::Direct, ..PidConfig::default() }).unwrap();
        assert_eq!(d.update(0.0, 5.0, Some(3.0), 0.01), 6.0);
    }

    #[test]
    fn conditional_integration_stops_windup() {
        let cfg = PidConfig { gains: Gains { kp: 0.0, ki: 10.0, kd: 0.0 }, output_min: -1.0, output_max: 2.0, ..PidConfig::default() };
        let mut c = Pid::new(cfg).unwrap();
        for _ in 0..1000 {
            assert!(c.update(1.0, 0.0, None, 0.01) <= 2.0);
        }
        assert!(c.terms().i <= 2.0 + 0.1 + 1e-12, "integral held near the limit: {}", c.terms().i);
        // error reverses: the output leaves saturation at once
        let u = c.update(-1.0, 0.0, None, 0.01);
        assert!(u < 2.0);
        let mut free = Pid::new(PidConfig { anti_windup: AntiWindup::None, ..cfg }).unwrap();
        for _ in 0..1000 {
            free.update(1.0, 0.0, None, 0.01);
        }
        assert!(free.terms().i > 90.0, "without anti-windup the integral winds up");
    }

    #[test]
    fn back_calculation_bleeds_the_integral() {
        let cfg = PidConfig {
            gains: Gains { kp: 0.0, ki: 10.0, kd: 0.0 },
            output_min: -1.0,
            output_max: 1.0,
            anti_windup: AntiWindup::BackCalculation { tracking_time_s: 0.05 },
            ..PidConfig::default()
        };
        let mut c = Pid::new(cfg).unwrap();
        for _ in 0..1000 {
            c.update(1.0, 0.0, None, 0.01);
        }
        // discrete equilibrium of I' = I + Ki·e·dt + (1 − I − Ki·e·dt)·dt/Tt:
        // I = 1 + Ki·e·(Tt − dt) = 1 + 10·(0.05 − 0.01) = 1.4
        assert!((c.terms().i - 1.4).abs() < 1e-9, "{}", c.terms().i);
    }

    #[test]
    fn asymmetric_limits_hold() {
        let cfg = PidConfig { gains: Gains { kp: 100.0, ki: 0.0, kd: 0.0 }, output_min: -3.0, output_max: 1.0, ..PidConfig::default() };
        let mut c = Pid::new(cfg).unwrap();
        assert_eq!(c.update(1.0, 0.0, None, 0.01), 1.0);
        assert_eq!(c.update(-1.0, 0.0, None, 0.01), -3.0);
    }

    #[test]
    fn ki_change_is_bumpless() {
        let mut c = pid(0.0, 2.0, 0.0);
        for _ in 0..50 {
            c.update(1.0, 0.0, None, 0.01);
        }
        let before = c.update(0.0, 0.0, None, 0.01);
        c.set_gains(Gains { kp: 0.0, ki: 7.0, kd: 0.0 });
        let after = c.update(0.0, 0.0, None, 0.01);
        assert!((before - after).abs() < 1e-12, "zero error after the change: output unchanged");
    }

    #[test]
    fn bumpless_retune_keeps_the_output() {
        let mut c = pid(2.0, 1.0, 0.5);
        for k in 0..20 {
            c.update(1.0, 0.01 * k as f64, None, 0.01);
        }
        let before = c.terms().output;
        c.set_gains_bumpless(Gains { kp: 5.0, ki: 1.0, kd: 0.1 });
        // same error and rate as the last update would give the same output
        let e = c.terms().p / 2.0;
        let rate = -c.terms().d / 0.5;
        let g = c.gains();
        let now = g.kp * e + c.integral - g.kd * rate;
        assert!((now - before).abs() < 1e-9, "{before} vs {now}");
    }

    #[test]
    fn bad_config_is_rejected() {
        assert!(Pid::new(PidConfig { output_min: 1.0, output_max: -1.0, ..PidConfig::default() }).is_err());
        assert!(Pid::new(PidConfig { derivative_filter_s: -1.0, ..PidConfig::default() }).is_err());
    }
}
