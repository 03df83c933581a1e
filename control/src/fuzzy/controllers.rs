//! The paper's two fuzzy controllers.
//!
//! - [`FuzzyBalancer`] (`fuzzy`): a Mamdani engine maps (angle, angular
//!   velocity) in degrees to the cart force in newtons.
//! - [`FuzzyPid`] (`fuzzy-pid`): a Mamdani engine maps (error, error rate)
//!   to the PD gains Kp and Kd, which are handed to the balancing PID every
//!   tick with bumpless transfer (the integral term stores Ki·∫e).
//!
//! Both use the [`PositionLoop`] lean set-point, so "angle" is θ − θ_ref.
//! The default engines are `control/engines/fuzzy.fll` and
//! `control/engines/fuzzy-pid.fll`, compiled into the crate; any engine with
//! the same input and output names can replace them.

use super::engine::Engine;
use crate::controller::{Command, Controller, Measurement, PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
use crate::error::Result;
use crate::pid::{DerivativeFilter, Gains};
use crate::tune::FuzzyScale;

/// The shipped Mamdani balancing engine (FLL text).
pub const FUZZY_FLL: &str = include_str!("../../engines/fuzzy.fll");
/// The shipped gain-scheduling engine (FLL text).
pub const FUZZY_PID_FLL: &str = include_str!("../../engines/fuzzy-pid.fll");
/// The paper's one-input scheduler: the angle error alone sets Kp and Kd.
pub const FUZZY_PID_PAPER_FLL: &str = include_str!("../../engines/fuzzy-pid-paper.fll");

/// Input names the `fuzzy` controller requires, in order.
pub const FUZZY_INPUTS: [&str; 2] = ["angle", "angular_velocity"];
/// Output names the `fuzzy` controller requires.
pub const FUZZY_OUTPUTS: [&str; 1] = ["force"];
/// Input names the `fuzzy-pid` scheduler requires, in order.
pub const FUZZY_PID_INPUTS: [&str; 2] = ["error", "error_rate"];
/// Input names of the paper's one-input form of the scheduler.
pub const FUZZY_PID_PAPER_INPUTS: [&str; 1] = ["error"];
/// Output names the `fuzzy-pid` scheduler requires, in order.
pub const FUZZY_PID_OUTPUTS: [&str; 2] = ["kp", "kd"];

/// Filter on the finite-difference rate when the sensor gives no ω, s
/// (the PID's own derivative filter constant).
const RATE_FILTER_S: f64 = 0.01;

/// The angle error from the position loop's lean set-point, and its rate
/// (the measured ω when there is one, else a filtered difference).
#[derive(Debug, Clone)]
struct AngleError {
    position: Option<PositionLoop>,
    rate: DerivativeFilter,
}

impl AngleError {
    fn new(position: Option<PositionLoop>) -> Self {
        Self { position, rate: DerivativeFilter::new(RATE_FILTER_S) }
    }

    /// (θ − θ_ref, dθ/dt), rad and rad/s.
    fn update(&mut self, m: &Measurement, dt_s: f64) -> (f64, f64) {
        let theta_ref = self.position.map_or(0.0, |p| p.setpoint_rad(m.x_m, m.v_m_s));
        let rate = match m.omega_rad_s {
            Some(w) if w.is_finite() => self.rate.set(m.theta_rad, w),
            _ => self.rate.update(m.theta_rad, dt_s),
        };
        (m.theta_rad - theta_ref, rate)
    }
}

/// Mamdani balancing controller.
#[derive(Debug, Clone)]
pub struct FuzzyBalancer {
    engine: Engine,
    error: AngleError,
    force_limit_n: f64,
    scale: FuzzyScale,
    invalid: u64,
}

impl FuzzyBalancer {
    /// Wraps an engine with inputs `angle` (deg), `angular_velocity` (deg/s)
    /// and output `force` (N); any other signature is rejected here.
    pub fn new(engine: Engine, force_limit_n: f64, position: Option<PositionLoop>) -> Result<Self> {
        engine.expect_signals(&FUZZY_INPUTS, &FUZZY_OUTPUTS)?;
        Ok(Self { engine, error: AngleError::new(position), force_limit_n, scale: FuzzyScale::ONE, invalid: 0 })
    }

    /// The engine rescaled to other gains: its force output times
    /// `scale.kp`, its angular-velocity universe times `1/scale.rate`
    /// (a plant's [`crate::tune::Tuning::fuzzy_scale`]).
    pub fn scaled(self, scale: FuzzyScale) -> Self {
        Self { scale, ..self }
    }

    /// The shipped engine with the default position loop.
    pub fn paper() -> Result<Self> {
        Self::new(super::engine_from_fll(FUZZY_FLL)?, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default()))
    }

    /// Ticks at which the engine could not produce a force (NaN measurement
    /// or no rule fired): the command was 0 N.
    pub fn invalid_ticks(&self) -> u64 {
        self.invalid
    }
}

impl Controller for FuzzyBalancer {
    fn name(&self) -> &str {
        "fuzzy"
    }

    fn update(&mut self, m: &Measurement, dt_s: f64) -> Command {
        let (e, rate) = self.error.update(m, dt_s);
        let force = match self.engine.process(&[e.to_degrees(), (self.scale.rate * rate).to_degrees()]) {
            Ok(out) if out[0].is_finite() => (self.scale.kp * out[0]).clamp(-self.force_limit_n, self.force_limit_n),
            _ => {
                self.invalid += 1;
                0.0
            }
        };
        Command { force_n: force, gains: None }
    }

    fn reset(&mut self) {
        self.error.rate.reset();
        self.invalid = 0;
    }
}

/// Fuzzy self-tuning PD: the scheduler sets Kp and Kd of a [`PidBalancer`].
#[derive(Debug, Clone)]
pub struct FuzzyPid {
    engine: Engine,
    inner: PidBalancer,
    error: AngleError,
    ki: f64,
    /// The scheduler reads the error rate too (two inputs), or not (the paper's form).
    with_rate: bool,
    scale: FuzzyScale,
}

impl FuzzyPid {
    /// Wraps a scheduler with inputs `error` (deg) and `error_rate` (deg/s),
    /// or `error` alone (the paper's form), and outputs `kp` (N/rad) and
    /// `kd` (N·s/rad). `ki` stays fixed (0 for the PD).
    pub fn new(engine: Engine, ki: f64, force_limit_n: f64, position: Option<PositionLoop>) -> Result<Self> {
        let with_rate = engine.input_names().len() != 1;
        if with_rate {
            engine.expect_signals(&FUZZY_PID_INPUTS, &FUZZY_PID_OUTPUTS)?;
        } else {
            engine.expect_signals(&FUZZY_PID_PAPER_INPUTS, &FUZZY_PID_OUTPUTS)?;
        }
        let inner = PidBalancer::new(Gains { ki, ..PAPER_PD }, force_limit_n, position)?;
        Ok(Self { engine, inner, error: AngleError::new(position), ki, with_rate, scale: FuzzyScale::ONE })
    }

    /// The scheduler rescaled to other gains: its `kp` output times
    /// `scale.kp`, its `kd` times `scale.kd` (its inputs are angles, kept).
    pub fn scaled(mut self, scale: FuzzyScale) -> Self {
        let g = self.inner.pid_mut().gains();
        self.inner.pid_mut().set_gains(Gains { kp: g.kp * scale.kp, ki: g.ki, kd: g.kd * scale.kd });
        Self { scale, ..self }
    }

    /// The shipped scheduler on the tuned PD, with the default position loop.
    pub fn paper() -> Result<Self> {
        Self::new(super::engine_from_fll(FUZZY_PID_FLL)?, 0.0, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default()))
    }
}

impl Controller for FuzzyPid {
    fn name(&self) -> &str {
        if self.with_rate {
            "fuzzy-pid"
        } else {
            "fuzzy-pid-paper"
        }
    }

    fn update(&mut self, m: &Measurement, dt_s: f64) -> Command {
        let (e, rate) = self.error.update(m, dt_s);
        // keep the last good gains when the scheduler cannot answer
        let inputs = [e.to_degrees(), rate.to_degrees()];
        if let Ok(out) = self.engine.process(&inputs[..if self.with_rate { 2 } else { 1 }]) {
            if out[0].is_finite() && out[1].is_finite() {
                self.inner.pid_mut().set_gains(Gains { kp: self.scale.kp * out[0], ki: self.ki, kd: self.scale.kd * out[1] });
            }
        }
        let mut c = self.inner.update(m, dt_s);
        c.gains = Some(self.inner.pid_mut().gains());
        c
    }

    fn reset(&mut self) {
        self.inner.reset();
        self.error.rate.reset();
    }
}
