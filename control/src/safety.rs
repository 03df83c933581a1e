//! The safety supervisor: the limits a loop must respect, the reasons it
//! stops, and the latch that keeps it stopped.
//!
//! The [`Supervisor`] is fed the observer's estimate at every control tick
//! and the time of the newest angle reading. It never reads a clock: the
//! caller passes times, in seconds on the loop's own time base.

use crate::error::Result;

/// Why the motors were stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// |θ| beyond the limit.
    ThetaLimit {
        /// The angle, rad.
        theta_rad: f64,
        /// The limit, rad.
        limit_rad: f64,
    },
    /// The cart beyond its track.
    TrackLimit {
        /// Position, m.
        x_m: f64,
        /// Limit, m.
        limit_m: f64,
    },
    /// No angle reading arrived for too long.
    Watchdog {
        /// Time since the last angle reading arrived, s.
        silent_s: f64,
    },
    /// Ctrl-C or SIGTERM.
    Signal,
    /// An error anywhere in the loop.
    Error(String),
    /// The requested duration ended.
    Done,
    /// A finite source (a file, a pipeline) delivered its last frame.
    EndOfStream,
}

impl StopReason {
    /// True for the reasons that end a run normally (duration, signal, end
    /// of the source): the motors were stopped on purpose, not for safety.
    pub fn is_normal(&self) -> bool {
        matches!(self, StopReason::Done | StopReason::Signal | StopReason::EndOfStream)
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::ThetaLimit { theta_rad, limit_rad } => write!(f, "|θ| = {:.1}° exceeds the {:.1}° limit", theta_rad.abs().to_degrees(), limit_rad.to_degrees()),
            StopReason::TrackLimit { x_m, limit_m } => write!(f, "cart at x = {x_m:.3} m is past the ±{limit_m:.3} m track limit"),
            StopReason::Watchdog { silent_s } => write!(f, "no valid estimate for {:.0} ms (watchdog)", silent_s * 1e3),
            StopReason::Signal => write!(f, "interrupted (Ctrl-C or SIGTERM)"),
            StopReason::Error(e) => write!(f, "error: {e}"),
            StopReason::Done => write!(f, "duration reached"),
            StopReason::EndOfStream => write!(f, "end of stream"),
        }
    }
}

/// Default |θ| limit, rad: 30°. Past it no controller here recovers, and
/// the rod would swing the cart hard.
pub const DEFAULT_THETA_LIMIT_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;
/// Default |x| limit, m: 0.4, inside a typical 1 m LEGO rail.
pub const DEFAULT_TRACK_LIMIT_M: f64 = 0.4;
/// Default watchdog, s: 0.25, 15 frames at 60 fps, long against a dropped
/// frame or two and short against the rod's 0.26 s time constant.
pub const DEFAULT_WATCHDOG_S: f64 = 0.25;

/// Safety limits. Every limit is required: there is no "no limit".
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// |θ| of the estimate beyond which the motors stop, rad, in (0, π]
    /// (θ taken modulo a turn: π stops at no angle, for a hanging rod).
    /// Lower stops earlier (safer, but a hard push may trip it).
    /// Default [`DEFAULT_THETA_LIMIT_RAD`].
    pub theta_limit_rad: f64,
    /// |x| of the estimate beyond which the motors stop, m (> 0, finite).
    /// Must leave the cart room to brake before the rail's end.
    /// Default [`DEFAULT_TRACK_LIMIT_M`].
    pub track_limit_m: f64,
    /// Longest time without an angle reading arriving, s (> 0, finite).
    /// Longer rides out more dropped frames; the observer predicts blind
    /// meanwhile. Default [`DEFAULT_WATCHDOG_S`].
    pub watchdog_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self { theta_limit_rad: DEFAULT_THETA_LIMIT_RAD, track_limit_m: DEFAULT_TRACK_LIMIT_M, watchdog_s: DEFAULT_WATCHDOG_S }
    }
}

impl SafetyConfig {
    /// Checks every limit: a NaN, infinite, zero or negative limit is an
    /// error, never "no limit".
    pub fn validate(&self) -> Result<()> {
        let check = |field, value: f64, allowed, ok| pendulum_limits::check("safety limits", field, value, allowed, ok);
        check("theta_limit_rad", self.theta_limit_rad, "(0, π] rad", self.theta_limit_rad > 0.0 && self.theta_limit_rad <= std::f64::consts::PI)?;
        check("track_limit_m", self.track_limit_m, "(0, ∞) m", self.track_limit_m > 0.0 && self.track_limit_m.is_finite())?;
        check("watchdog_s", self.watchdog_s, "(0, ∞) s", self.watchdog_s > 0.0 && self.watchdog_s.is_finite())?;
        Ok(())
    }
}

/// What the supervisor checks at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyInputs {
    /// The loop's time now, s.
    pub now_s: f64,
    /// The estimated θ at `now_s`, rad, when there is an estimate.
    pub theta_rad: Option<f64>,
    /// The estimated x at `now_s`, m, when the cart position is known.
    pub x_m: Option<f64>,
    /// When the newest angle reading (camera or angle sensor) arrived, s.
    pub last_angle_arrival_s: Option<f64>,
}

/// Latches the first reason to stop; once stopped it stays stopped.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SafetyConfig,
    armed_s: f64,
    stopped: Option<StopReason>,
}

impl Supervisor {
    /// A supervisor armed at `t0_s` (the watchdog counts from there).
    pub fn new(cfg: SafetyConfig, t0_s: f64) -> Result<Self> {
        cfg.validate()?;
        Ok(Self { cfg, armed_s: t0_s, stopped: None })
    }

    /// The limits in force.
    pub fn config(&self) -> &SafetyConfig {
        &self.cfg
    }

    /// Checks one tick; returns the stop reason once there is one.
    pub fn check(&mut self, i: &SafetyInputs) -> Option<&StopReason> {
        if self.stopped.is_none() {
            if let Some(theta) = i.theta_rad {
                // the rod's angle from upright, however many turns it made: a
                // limit of π never trips (a hanging rod swinging through 180°)
                let from_upright = (theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                if !(from_upright.abs() <= self.cfg.theta_limit_rad) {
                    self.stopped = Some(StopReason::ThetaLimit { theta_rad: theta, limit_rad: self.cfg.theta_limit_rad });
                }
            }
            if let (None, Some(x)) = (&self.stopped, i.x_m) {
                if !(x.abs() <= self.cfg.track_limit_m) {
                    self.stopped = Some(StopReason::TrackLimit { x_m: x, limit_m: self.cfg.track_limit_m });
                }
            }
            if self.stopped.is_none() {
                let since = i.last_angle_arrival_s.map_or(self.armed_s, |t| t.max(self.armed_s));
                let silent = i.now_s - since;
                if silent > self.cfg.watchdog_s {
                    self.stopped = Some(StopReason::Watchdog { silent_s: silent });
                }
            }
        }
        self.stopped.as_ref()
    }

    /// Stops for an outside reason (signal, error, end), unless already stopped.
    pub fn trip(&mut self, reason: StopReason) -> &StopReason {
        self.stopped.get_or_insert(reason)
    }

    /// The reason, if stopped.
    pub fn stopped(&self) -> Option<&StopReason> {
        self.stopped.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(now_s: f64, theta: f64, x: f64, last: f64) -> SafetyInputs {
        SafetyInputs { now_s, theta_rad: Some(theta), x_m: Some(x), last_angle_arrival_s: Some(last) }
    }

    #[test]
    fn supervisor_latches_each_reason() {
        let cfg = SafetyConfig::default();
        let mut s = Supervisor::new(cfg.clone(), 0.0).unwrap();
        assert!(s.check(&at(0.01, 0.1, 0.0, 0.01)).is_none());
        assert!(matches!(s.check(&at(0.02, 0.6, 0.0, 0.02)), Some(StopReason::ThetaLimit { .. })));
        assert!(matches!(s.check(&at(0.03, 0.0, 0.0, 0.03)), Some(StopReason::ThetaLimit { .. })), "latched");
        let mut s = Supervisor::new(cfg.clone(), 0.0).unwrap();
        assert!(matches!(s.check(&at(0.01, 0.0, 0.5, 0.01)), Some(StopReason::TrackLimit { .. })));
        let mut s = Supervisor::new(cfg.clone(), 0.0).unwrap();
        let blind = |now_s| SafetyInputs { now_s, theta_rad: None, x_m: None, last_angle_arrival_s: None };
        assert!(s.check(&blind(0.2)).is_none());
        assert!(matches!(s.check(&blind(0.3)), Some(StopReason::Watchdog { .. })));
        let mut s = Supervisor::new(cfg.clone(), 0.0).unwrap();
        assert!(s.check(&at(1.0, 0.0, 0.0, 0.8)).is_none());
        assert!(matches!(s.check(&at(1.1, 0.0, 0.0, 0.8)), Some(StopReason::Watchdog { .. })), "readings stopped arriving");
        let mut s = Supervisor::new(cfg, 0.0).unwrap();
        assert_eq!(s.trip(StopReason::Signal), &StopReason::Signal);
        assert_eq!(s.trip(StopReason::Done), &StopReason::Signal, "the first reason wins");
    }

    #[test]
    fn a_nan_estimate_trips_rather_than_passes() {
        let mut s = Supervisor::new(SafetyConfig::default(), 0.0).unwrap();
        assert!(matches!(s.check(&at(0.01, f64::NAN, 0.0, 0.01)), Some(StopReason::ThetaLimit { .. })));
        let mut s = Supervisor::new(SafetyConfig::default(), 0.0).unwrap();
        assert!(matches!(s.check(&at(0.01, 0.0, f64::NAN, 0.01)), Some(StopReason::TrackLimit { .. })));
    }

    #[test]
    fn the_angle_limit_counts_from_upright_modulo_a_turn() {
        let cfg = SafetyConfig { theta_limit_rad: 0.5, ..SafetyConfig::default() };
        let mut s = Supervisor::new(cfg.clone(), 0.0).unwrap();
        // a turn and a bit is a bit
        assert!(s.check(&at(0.01, std::f64::consts::TAU + 0.4, 0.0, 0.01)).is_none());
        assert!(matches!(s.check(&at(0.02, -std::f64::consts::TAU - 0.6, 0.0, 0.02)), Some(StopReason::ThetaLimit { .. })));
        // a limit of π: a hanging rod swings through 180° and back
        let mut s = Supervisor::new(SafetyConfig { theta_limit_rad: std::f64::consts::PI, ..cfg }, 0.0).unwrap();
        for (i, theta) in [3.0, 3.2, 3.4, -3.3, 2.9].into_iter().enumerate() {
            let t = 0.01 * (i + 1) as f64;
            assert!(s.check(&at(t, theta, 0.0, t)).is_none(), "{theta}");
        }
    }

    #[test]
    fn every_non_positive_or_non_finite_limit_is_an_error() {
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let mut c = SafetyConfig { theta_limit_rad: bad, ..SafetyConfig::default() };
            assert!(c.validate().is_err(), "theta {bad}");
            c = SafetyConfig { track_limit_m: bad, ..SafetyConfig::default() };
            assert!(c.validate().is_err(), "track {bad}");
            c = SafetyConfig { watchdog_s: bad, ..SafetyConfig::default() };
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("watchdog"), "{e}");
            assert!(Supervisor::new(c, 0.0).is_err());
        }
        assert!(SafetyConfig::default().validate().is_ok());
    }
}
