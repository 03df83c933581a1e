//! The excitation that identification recordings are made with (`live
//! --excite`, for `calibrate latency` and `calibrate plant`): a position
//! servo on the estimate that moves the cart through a sum of sines while
//! the rod hangs or is held.
//!
//! It is a [`Controller`], so the force the loop commands is the force the
//! cart is sent and the force the observer predicts with: one path, no
//! command replaced after the step has decided it.

use crate::controller::{Command, Controller, Measurement};
use crate::error::{ControlError, Result};

/// The servo's stiffness, N/m: a 0.1 m error asks for 4 N.
pub const EXCITE_KP_N_M: f64 = 40.0;
/// Its damping, N·s/m (about critical for the NXT cart's 0.85 kg).
pub const EXCITE_KD_N_S_M: f64 = 10.0;
/// Its force limit, N.
pub const EXCITE_MAX_N: f64 = 10.0;
/// The largest amplitude, m: the track is ±0.4 m.
pub const EXCITE_MAX_AMPLITUDE_M: f64 = 0.3;
/// The highest tone, Hz.
pub const EXCITE_MAX_HZ: f64 = 5.0;

/// The cart's x follows `x_ref(t) = Σ (A/n)·sin(2π·f_i·(t − t0))`, one tone
/// per frequency, each a share of the amplitude (two tones separate the
/// rod's reaction from the cart's mass).
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    amplitude_m: f64,
    tones_hz: Vec<f64>,
    t0_s: f64,
}

impl Excitation {
    /// An excitation of `amplitude_m` shared among `tones_hz`, every tone
    /// starting at 0 at `t0_s`. The amplitude must be in (0, 0.3] m and each
    /// tone in (0, 5] Hz.
    pub fn new(amplitude_m: f64, tones_hz: Vec<f64>, t0_s: f64) -> Result<Self> {
        let bad = |reason: String| Err(ControlError::BadConfig { what: "excitation", reason });
        if !(amplitude_m > 0.0 && amplitude_m <= EXCITE_MAX_AMPLITUDE_M) {
            return bad(format!("amplitude {amplitude_m} m is outside (0, {EXCITE_MAX_AMPLITUDE_M}]"));
        }
        if tones_hz.is_empty() {
            return bad("no tone".into());
        }
        if let Some(hz) = tones_hz.iter().find(|hz| !(**hz > 0.0 && **hz <= EXCITE_MAX_HZ)) {
            return bad(format!("tone {hz} Hz is outside (0, {EXCITE_MAX_HZ}]"));
        }
        if !t0_s.is_finite() {
            return bad(format!("start time {t0_s} s is not finite"));
        }
        Ok(Self { amplitude_m, tones_hz, t0_s })
    }

    /// The reference position and velocity at `t_s`, m and m/s.
    pub fn reference(&self, t_s: f64) -> (f64, f64) {
        let a = self.amplitude_m / self.tones_hz.len() as f64;
        let te = t_s - self.t0_s;
        let (mut x, mut v) = (0.0, 0.0);
        for hz in &self.tones_hz {
            let w = 2.0 * std::f64::consts::PI * hz;
            x += a * (w * te).sin();
            v += a * w * (w * te).cos();
        }
        (x, v)
    }
}

impl Controller for Excitation {
    fn name(&self) -> &str {
        "excite"
    }

    /// The servo's force toward the reference. Without an estimate of the
    /// cart's x and v there is nothing to servo: the force is 0.
    fn update(&mut self, m: &Measurement, _dt_s: f64) -> Command {
        let force_n = match (m.x_m, m.v_m_s) {
            (Some(x), Some(v)) => {
                let (x_ref, v_ref) = self.reference(m.t_s);
                (EXCITE_KP_N_M * (x_ref - x) + EXCITE_KD_N_S_M * (v_ref - v)).clamp(-EXCITE_MAX_N, EXCITE_MAX_N)
            }
            _ => 0.0,
        };
        Command { force_n, gains: None }
    }

    fn reset(&mut self) {}
}

/// The breakaway ramp's default rate, N/s.
pub const RAMP_DEFAULT_N_PER_S: f64 = 1.0;
/// Its fastest rate, N/s: faster, a command's delay on the link (30 ms
/// over Bluetooth) hides more of the force the cart broke away at.
pub const RAMP_MAX_N_PER_S: f64 = 5.0;
/// The travel from the ramp's start that ends it, m: the cart has broken
/// away.
pub const RAMP_TRAVEL_M: f64 = 0.02;
/// The rest before each ramp, s: the cart stops and the rod settles.
pub const RAMP_REST_S: f64 = 2.0;

/// The breakaway test for `calibrate plant --breakaway` (`live --excite
/// ramp`): from rest, a force rising at a steady rate until the cart has
/// moved [`RAMP_TRAVEL_M`] (or the force reached [`EXCITE_MAX_N`]), then
/// nothing for [`RAMP_REST_S`], then the same the other way. The force
/// the cart starts at is its static friction, which no sine excitation
/// shows: a servo's cart never rests.
#[derive(Debug, Clone, PartialEq)]
pub struct Ramp {
    rate_n_per_s: f64,
    /// +1 or −1: the next ramp's sign.
    direction: f64,
    phase: RampPhase,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum RampPhase {
    /// No force until then, s.
    Rest { until_s: f64 },
    /// Rising since `from_s`, the cart at `x0_m` then.
    Rising { from_s: f64, x0_m: f64 },
}

impl Ramp {
    /// Ramps at `rate_n_per_s`, in (0, 5] N/s, the first toward +X after a
    /// rest from `t0_s`.
    pub fn new(rate_n_per_s: f64, t0_s: f64) -> Result<Self> {
        let bad = |reason: String| Err(ControlError::BadConfig { what: "breakaway ramp", reason });
        if !(rate_n_per_s > 0.0 && rate_n_per_s <= RAMP_MAX_N_PER_S) {
            return bad(format!("rate {rate_n_per_s} N/s is outside (0, {RAMP_MAX_N_PER_S}]"));
        }
        if !t0_s.is_finite() {
            return bad(format!("start time {t0_s} s is not finite"));
        }
        Ok(Self { rate_n_per_s, direction: 1.0, phase: RampPhase::Rest { until_s: t0_s + RAMP_REST_S } })
    }
}

impl Controller for Ramp {
    fn name(&self) -> &str {
        "ramp"
    }

    /// No: each force is the ramp's at standstill, where the cart rests.
    fn compensates_back_emf(&self) -> bool {
        false
    }

    /// The ramp's force. Without an estimate of the cart's x nothing tells
    /// when it has moved: the force is 0 and no ramp starts.
    fn update(&mut self, m: &Measurement, _dt_s: f64) -> Command {
        let Some(x) = m.x_m else {
            if let RampPhase::Rising { .. } = self.phase {
                self.phase = RampPhase::Rest { until_s: m.t_s + RAMP_REST_S };
            }
            return Command { force_n: 0.0, gains: None };
        };
        if let RampPhase::Rest { until_s } = self.phase {
            if m.t_s >= until_s {
                self.phase = RampPhase::Rising { from_s: m.t_s, x0_m: x };
            }
        }
        let force_n = match self.phase {
            RampPhase::Rest { .. } => 0.0,
            RampPhase::Rising { from_s, x0_m } => {
                let f = self.rate_n_per_s * (m.t_s - from_s);
                if (x - x0_m).abs() >= RAMP_TRAVEL_M || f > EXCITE_MAX_N {
                    self.phase = RampPhase::Rest { until_s: m.t_s + RAMP_REST_S };
                    self.direction = -self.direction;
                    0.0
                } else {
                    self.direction * f
                }
            }
        };
        Command { force_n, gains: None }
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Params, Plant, State};
    use crate::sensor::IdealSensor;
    use crate::session::LoopSession;
    use crate::sim::{sim_safety, simulate, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
    use crate::step::StepConfig;

    #[test]
    fn bad_amplitudes_and_tones_are_refused() {
        for (a, tones) in [(0.0, vec![1.0]), (0.31, vec![1.0]), (f64::NAN, vec![1.0]), (0.05, vec![]), (0.05, vec![1.0, 0.0]), (0.05, vec![5.5]), (0.05, vec![f64::NAN])] {
            assert!(Excitation::new(a, tones.clone(), 0.0).is_err(), "{a} {tones:?}");
        }
        assert!(Excitation::new(0.05, vec![1.0], f64::INFINITY).is_err());
    }

    #[test]
    fn two_tones_share_the_amplitude_and_start_at_zero_at_t0() {
        let e = Excitation::new(0.06, vec![0.5, 1.2], 1.0).unwrap();
        assert_eq!(e.reference(1.0).0, 0.0);
        // at t0 each tone's velocity is its share times ω
        let v = e.reference(1.0).1;
        let want = 0.03 * 2.0 * std::f64::consts::PI * (0.5 + 1.2);
        assert!((v - want).abs() < 1e-12, "{v} against {want}");
        // a quarter period of the 0.5 Hz tone later it is at its share
        let (x, _) = e.reference(1.5);
        let want = 0.03 + 0.03 * (2.0 * std::f64::consts::PI * 1.2 * 0.5).sin();
        assert!((x - want).abs() < 1e-12, "{x} against {want}");
    }

    #[test]
    fn without_the_cart_s_x_the_servo_pushes_nothing() {
        let mut e = Excitation::new(0.05, vec![1.0], 0.0).unwrap();
        let m = Measurement { t_s: 0.2, theta_rad: 3.1, omega_rad_s: Some(0.0), x_m: None, v_m_s: None };
        assert_eq!(e.update(&m, 0.01).force_n, 0.0);
    }

    #[test]
    fn bad_ramp_rates_are_refused() {
        for r in [0.0, -1.0, 5.5, f64::NAN, f64::INFINITY] {
            assert!(Ramp::new(r, 0.0).is_err(), "{r}");
        }
        assert!(Ramp::new(1.0, f64::NAN).is_err());
    }

    /// On a cart with the static friction of a LEGO drive train, the ramps
    /// alternate, each starting from rest after the rest and ending once
    /// the cart has moved 20 mm, at a force past the static friction.
    #[test]
    fn the_ramps_rise_until_the_cart_breaks_away_and_alternate() {
        let params = Params {
            cart_mass_kg: 1.0,
            pend_mass_kg: 0.1215,
            com_length_m: 0.403,
            inertia_kg_m2: 0.00151,
            cart_friction_n_s_m: 0.7672,
            cart_coulomb_n: 1.4,
            cart_stiction_n: 2.1,
            ..Params::paper()
        };
        let plant = Plant::new(params).unwrap();
        let mut safety = sim_safety(DEFAULT_TRACK_HALF_LENGTH_M);
        safety.theta_limit_rad = std::f64::consts::PI;
        let ramp = Ramp::new(1.0, 0.0).unwrap();
        // the step is told no dry friction: a ramp measures it, and a
        // compensation would push the cart before the ramp does
        let told = Plant::new(Params { cart_coulomb_n: 0.0, cart_stiction_n: 0.0, ..params }).unwrap();
        let mut step = LoopSession::new(told, Box::new(ramp), &StepConfig { safety, ..StepConfig::default() }, 0.0).unwrap();
        let cfg = SimConfig { duration_s: 14.0, initial: State::at_angle(std::f64::consts::PI), ..SimConfig::default() };
        let mut trajectory = Vec::new();
        simulate(&plant, &cfg, Some((&mut IdealSensor, &mut step)), &mut trajectory).unwrap();
        // each ramp: its sign, its largest force and the cart's travel
        let mut ramps: Vec<(f64, f64, f64)> = Vec::new();
        let mut start_x = None;
        for s in &trajectory {
            let f = s.command.force_n;
            match (f != 0.0, start_x) {
                (true, None) => {
                    assert!(s.t_s >= RAMP_REST_S, "no ramp in the first rest: {}", s.t_s);
                    assert!(s.state.v_m_s.abs() < 0.01, "each ramp starts from rest: {} m/s", s.state.v_m_s);
                    start_x = Some(s.state.x_m);
                    ramps.push((f.signum(), f.abs(), 0.0));
                }
                (true, Some(x0)) => {
                    let r = ramps.last_mut().unwrap();
                    assert_eq!(f.signum(), r.0, "a ramp keeps its sign");
                    r.1 = r.1.max(f.abs());
                    r.2 = s.state.x_m - x0;
                }
                (false, _) => start_x = None,
            }
        }
        assert!(ramps.len() >= 3, "{ramps:?}");
        for (i, (sign, peak, travel)) in ramps.iter().enumerate().take(ramps.len() - 1) {
            assert_eq!(*sign, if i % 2 == 0 { 1.0 } else { -1.0 }, "{ramps:?}");
            // it broke away past the smoothed curve's peak (1.88 N) and stopped
            assert!((1.8..2.4).contains(peak) && travel * sign > 0.015, "{ramps:?}");
        }
    }

    /// A ramp's force is sent as at standstill (its hold velocity 0), where
    /// a servo's is compensated at the velocity the observer predicts.
    #[test]
    fn a_ramp_is_held_as_at_standstill() {
        use crate::observer::{Reading, SensorReading};
        use crate::step::{ControlStep, Tick};
        let plant = Plant::new(Params::paper()).unwrap();
        let mut safety = sim_safety(DEFAULT_TRACK_HALF_LENGTH_M);
        safety.theta_limit_rad = std::f64::consts::PI;
        let cfg = StepConfig { safety, ..StepConfig::default() };
        let hold = |c: Box<dyn Controller>| {
            let mut s = ControlStep::new(plant, c, &cfg, 0.0).unwrap();
            let mut last = (0.0, None);
            for k in 0..300 {
                let t = k as f64 * 0.01;
                let moving = State { v_m_s: 0.2, ..State::at_angle(std::f64::consts::PI) };
                s.on_measurement(SensorReading::at(t, Reading::FullState(moving)), t).unwrap();
                if let Tick::Command(out) = s.on_tick(t) {
                    last = (out.command.force_n, out.hold_velocity_m_s);
                }
            }
            last
        };
        let (force, v) = hold(Box::new(Ramp::new(5.0, 0.0).unwrap()));
        assert!(force != 0.0 && v == Some(0.0), "{force} {v:?}");
        let (force, v) = hold(Box::new(Excitation::new(0.05, vec![1.0], 0.0).unwrap()));
        assert!(force != 0.0 && v.is_some_and(|v| v.abs() > 0.05), "{force} {v:?}");
    }

    /// Through the control step, on the hanging rod: the cart follows the
    /// reference, the step's command is the excitation's, and the force the
    /// plant got is the one the observer predicted with.
    #[test]
    fn the_session_drives_the_cart_along_the_reference() {
        let plant = Plant::new(Params::paper()).unwrap();
        let excite = Excitation::new(0.05, vec![1.0], 0.0).unwrap();
        let mut safety = sim_safety(DEFAULT_TRACK_HALF_LENGTH_M);
        safety.theta_limit_rad = std::f64::consts::PI;
        let mut step = LoopSession::new(plant, Box::new(excite.clone()), &StepConfig { safety, ..StepConfig::default() }, 0.0).unwrap();
        let cfg = SimConfig { duration_s: 4.0, initial: State::at_angle(std::f64::consts::PI), ..SimConfig::default() };
        let mut trajectory = Vec::new();
        simulate(&plant, &cfg, Some((&mut IdealSensor, &mut step)), &mut trajectory).unwrap();
        // after the first second the cart swings with the reference: in
        // phase within 45° (a correlation above cos 45°), at 60-150 % of its
        // amplitude
        let settled: Vec<_> = trajectory.iter().filter(|s| s.t_s >= 1.0).map(|s| (s.state.x_m, excite.reference(s.t_s).0)).collect();
        let dot = |f: &dyn Fn(&(f64, f64)) -> f64| settled.iter().map(f).sum::<f64>();
        let corr = dot(&|p| p.0 * p.1) / (dot(&|p| p.0 * p.0) * dot(&|p| p.1 * p.1)).sqrt();
        let ratio = (dot(&|p| p.0 * p.0) / dot(&|p| p.1 * p.1)).sqrt();
        assert!(corr > std::f64::consts::FRAC_1_SQRT_2 && (0.6..1.5).contains(&ratio), "correlation {corr}, amplitude ratio {ratio}");
        assert!(trajectory.iter().any(|s| s.command.force_n.abs() > 1.0));
    }
}
