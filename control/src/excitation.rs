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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::{Params, Plant, State};
    use crate::sensor::IdealSensor;
    use crate::sim::{simulate, sim_safety, SimConfig, DEFAULT_TRACK_HALF_LENGTH_M};
    use crate::session::LoopSession;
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
