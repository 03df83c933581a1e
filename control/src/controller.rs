//! The `Controller` trait and the PD/PID balancing controller.
//!
//! A controller is a pure state machine: it receives a [`Measurement`] and the
//! time since its last call, and returns a [`Command`]. Sources (simulator,
//! camera) and sinks (cart) drive it; it never reads a clock.

use crate::error::{ControlError, Result};
use crate::pid::{Action, AntiWindup, Gains, Pid, PidConfig};

/// What the controller knows at one control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time of the measurement, s.
    pub t_s: f64,
    /// Rod angle θ, rad (upright 0, positive toward +X).
    pub theta_rad: f64,
    /// Angular velocity ω, rad/s, when the sensor or estimator provides it.
    pub omega_rad_s: Option<f64>,
    /// Cart position x, m (encoder or vision), when known.
    pub x_m: Option<f64>,
    /// Cart velocity v, m/s, when known.
    pub v_m_s: Option<f64>,
}

/// What the controller asks of the cart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Cart force along +X, N.
    pub force_n: f64,
    /// The angle-loop gains in force at this tick (scheduled ones for fuzzy-PID).
    pub gains: Option<Gains>,
}

/// A balancing controller. Implemented by PD/PID and by the fuzzy controllers.
pub trait Controller: Send {
    /// Short name, as on the command line (`pd`, `pid`, `fuzzy`, `fuzzy-pid`).
    fn name(&self) -> &str;
    /// One control tick; `dt_s` is the time since the previous tick.
    fn update(&mut self, m: &Measurement, dt_s: f64) -> Command;
    /// Forgets all internal state.
    fn reset(&mut self);
    /// Whether a motor drive's back-EMF is compensated at the velocity the
    /// loop predicts over each command's hold (yes). A breakaway ramp asks
    /// for its force at standstill: its cart is stuck, and a compensation
    /// at the velocity an observer that knows no friction predicts would
    /// push it before the ramp does. The observers are then told the force
    /// at standstill, more than the motors deliver once the cart moves
    /// (their back-EMF brakes it): a ramp ends within 20 mm of rest.
    fn compensates_back_emf(&self) -> bool {
        true
    }
}

/// Optional outer loop that keeps the cart near the track centre by tilting
/// the angle set-point: `θ_ref = −clamp(kx·x + kv·v, ±max_lean)`.
///
/// To move left the rod must first lean left, so a cart right of centre asks
/// for a negative lean. With the angle loop's Kp this is full-state feedback
/// `F = Kp·θ + Kd·ω + Kp·kx·x + Kp·kv·v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionLoop {
    /// Lean per metre of cart offset, rad/m. Larger recentres faster but
    /// disturbs the angle more. Default [`DEFAULT_POSITION_KX`].
    pub kx_rad_m: f64,
    /// Lean per m/s of cart velocity, rad·s/m: damps the recentring.
    /// Default [`DEFAULT_POSITION_KV`].
    pub kv_rad_s_m: f64,
    /// Largest lean the outer loop may ask for, rad. Bounds how hard it
    /// fights the angle loop. Default 3°.
    pub max_lean_rad: f64,
}

/// Position gain from pole placement on the `paper` preset at
/// {−8, −12, −0.3, −1.0} s⁻¹ (see README): slow recentring that leaves the
/// angle response dominated by the fast poles.
pub const DEFAULT_POSITION_KX: f64 = 0.0211;
/// Velocity gain from the same pole placement.
pub const DEFAULT_POSITION_KV: f64 = 0.1057;

impl Default for PositionLoop {
    fn default() -> Self {
        Self { kx_rad_m: DEFAULT_POSITION_KX, kv_rad_s_m: DEFAULT_POSITION_KV, max_lean_rad: 3f64.to_radians() }
    }
}

impl PositionLoop {
    /// The angle set-point for a cart state.
    pub fn setpoint_rad(&self, x_m: Option<f64>, v_m_s: Option<f64>) -> f64 {
        let demand = self.kx_rad_m * x_m.unwrap_or(0.0) + self.kv_rad_s_m * v_m_s.unwrap_or(0.0);
        -demand.clamp(-self.max_lean_rad, self.max_lean_rad)
    }

    /// Checks the gains are finite and the lean limit positive.
    pub fn validate(&self) -> Result<()> {
        if !(self.kx_rad_m.is_finite() && self.kv_rad_s_m.is_finite() && self.max_lean_rad > 0.0) {
            return Err(ControlError::BadConfig { what: "position loop", reason: format!("{self:?}") });
        }
        Ok(())
    }
}

/// Angle-loop gains of the tuned PD on the `paper` preset, N/rad and N·s/rad
/// (pole placement at {−8, −12, −0.3, −1.0} s⁻¹ with the position loop).
pub const PAPER_PD: Gains = Gains { kp: 78.3, ki: 0.0, kd: 17.2 };
/// The PID adds an integral on θ. Ki was swept on the `paper` preset for the
/// shortest settling from 5°; every Ki > 0 is slower than the PD (README).
pub const PAPER_PID: Gains = Gains { kp: 78.3, ki: 60.0, kd: 17.2 };
/// Force limit of the presets' carts, N (two NXT motors stall near 25 N at 9 V
/// on 28 mm wheels; we leave margin).
pub const DEFAULT_FORCE_LIMIT_N: f64 = 20.0;

/// PD or PID on θ, with an optional outer position loop.
#[derive(Debug, Clone)]
pub struct PidBalancer {
    name: &'static str,
    pid: Pid,
    position: Option<PositionLoop>,
}

impl PidBalancer {
    /// A direct-acting PID on θ with symmetric force limits and
    /// conditional-integration anti-windup.
    pub fn new(gains: Gains, force_limit_n: f64, position: Option<PositionLoop>) -> Result<Self> {
        if let Some(p) = &position {
            p.validate()?;
        }
        let pid = Pid::new(PidConfig {
            gains,
            action: Action::Direct,
            derivative_filter_s: 0.01,
            output_min: -force_limit_n,
            output_max: force_limit_n,
            anti_windup: AntiWindup::Conditional,
        })?;
        let name = if gains.ki == 0.0 { "pd" } else { "pid" };
        Ok(Self { name, pid, position })
    }

    /// The inner PID, for gain scheduling.
    pub fn pid_mut(&mut self) -> &mut Pid {
        &mut self.pid
    }

    /// The position loop, if any.
    pub fn position_loop(&self) -> Option<&PositionLoop> {
        self.position.as_ref()
    }
}

impl Controller for PidBalancer {
    fn name(&self) -> &str {
        self.name
    }

    fn update(&mut self, m: &Measurement, dt_s: f64) -> Command {
        let setpoint = self.position.map_or(0.0, |p| p.setpoint_rad(m.x_m, m.v_m_s));
        let force_n = self.pid.update(setpoint, m.theta_rad, m.omega_rad_s, dt_s);
        Command { force_n, gains: Some(self.pid.gains()) }
    }

    fn reset(&mut self) {
        self.pid.reset();
    }
}

/// No control: force 0 at every tick. What `live --controller none` steps
/// while it only records (the motors stay off).
#[derive(Debug, Clone, Copy, Default)]
pub struct Idle;

impl Controller for Idle {
    fn name(&self) -> &str {
        "none"
    }

    fn update(&mut self, _m: &Measurement, _dt_s: f64) -> Command {
        Command { force_n: 0.0, gains: None }
    }

    fn reset(&mut self) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linear::linearise;
    use crate::plant::Params;
    use nalgebra::{Matrix4, RowVector4};

    /// Closed-loop eigenvalues of the linear plant under F = k·[x, v, θ, ω].
    fn closed_loop(k: RowVector4<f64>) -> Vec<nalgebra::Complex<f64>> {
        let ss = linearise(&Params::paper()).unwrap();
        let a: Matrix4<f64> = ss.a + ss.b * k;
        a.complex_eigenvalues().iter().copied().collect()
    }

    #[test]
    fn pd_alone_leaves_a_slow_unstable_cart_mode_that_the_position_loop_removes() {
        // PD on θ only: cart friction makes Θ(s)/F(s)'s constant term negative,
        // and a zero at s = 0 means PD cannot move it: one real pole stays at
        // s ≈ +0.105 (the cart drifts away ever faster, τ ≈ 9.6 s).
        let pd = closed_loop(RowVector4::new(0.0, 0.0, PAPER_PD.kp, PAPER_PD.kd));
        let unstable: Vec<_> = pd.iter().filter(|z| z.re > 1e-9).collect();
        assert_eq!(unstable.len(), 1, "{pd:?}");
        assert!((unstable[0].re - 0.1047).abs() < 1e-3 && unstable[0].im == 0.0, "{pd:?}");
        // with the position loop (F = Kp θ + Kd ω + Kp kx x + Kp kv v) every
        // pole is in the left half-plane: the design values −8, −12, −0.3, −1
        let p = PositionLoop::default();
        let full = closed_loop(RowVector4::new(PAPER_PD.kp * p.kx_rad_m, PAPER_PD.kp * p.kv_rad_s_m, PAPER_PD.kp, PAPER_PD.kd));
        assert!(full.iter().all(|z| z.re < -0.25), "{full:?}");
    }
}
