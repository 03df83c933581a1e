//! Gains for a plant: the pole placement that tuned the `paper` preset,
//! run on any plant.
//!
//! The balancing loop is full-state feedback on the linearised plant,
//! `F = Kp·θ + Kd·ω + Kp·kx·x + Kp·kv·v` (the PD on θ with the position
//! loop's lean set-point, [`PositionLoop`]). Its four gains place the four
//! closed-loop poles; the paper preset's are {−8, −12, −0.3, −1.0} s⁻¹
//! ([`DESIGN_POLES`]). The PID keeps the PD's gains and adds Ki at the paper
//! PID's integral time. The fuzzy controllers keep their engines and are
//! rescaled to the new gains ([`Tuning::fuzzy_scale`]).

use nalgebra::{Matrix4, RowVector4};

use crate::controller::{PositionLoop, PAPER_PD, PAPER_PID};
use crate::error::{ControlError, Result};
use crate::linear::linearise;
use crate::pid::Gains;
use crate::plant::Params;

/// Closed-loop poles of the design, s⁻¹: two fast ones for the angle, two
/// slow ones for the cart's recentring.
pub const DESIGN_POLES: [f64; 4] = [-8.0, -12.0, -0.3, -1.0];

/// The paper PID's integral time Kp/Ki, s, kept by every designed PID.
pub const INTEGRAL_TIME_S: f64 = PAPER_PD.kp / PAPER_PID.ki;

/// The gains every controller runs with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tuning {
    /// The PD's angle-loop gains (ki = 0).
    pub pd: Gains,
    /// The PID's.
    pub pid: Gains,
    /// The outer position loop.
    pub position: PositionLoop,
}

/// How the fuzzy controllers are rescaled to a tuning: a linear
/// approximation `Kp0·θ + Kd0·ω` of an engine becomes `Kp·θ + Kd·ω`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzyScale {
    /// The `fuzzy` engine's force output (and the scheduler's `kp`), ×.
    pub kp: f64,
    /// The scheduler's `kd` output, ×.
    pub kd: f64,
    /// The `fuzzy` engine's angular-velocity input, ×: its universe
    /// divided by this.
    pub rate: f64,
}

impl Tuning {
    /// The gains tuned for the `paper` preset (the shipped constants).
    pub fn paper() -> Self {
        Self { pd: PAPER_PD, pid: PAPER_PID, position: PositionLoop::default() }
    }

    /// Places the closed-loop poles of the linearised plant at `poles`
    /// (real, distinct, in the left half-plane) by Ackermann's formula.
    pub fn design(params: &Params, poles: &[f64; 4]) -> Result<Self> {
        if !poles.iter().all(|p| p.is_finite() && *p < 0.0) {
            return Err(ControlError::BadConfig { what: "design poles", reason: format!("{poles:?}: every pole must be finite and < 0") });
        }
        let ss = linearise(params)?;
        let (a, b) = (ss.a, ss.b);
        let ctrb = Matrix4::from_columns(&[b, a * b, a * a * b, a * a * a * b]);
        let inv = ctrb
            .try_inverse()
            .ok_or_else(|| ControlError::Numerical("the linearised plant is not controllable from the cart force".into()))?;
        // φ(A) for the desired characteristic polynomial Π(s − pᵢ)
        let phi = poles.iter().fold(Matrix4::identity(), |acc, p| acc * (a - Matrix4::identity() * *p));
        // u = −K·x places the poles; the balancer's convention is F = +k·x
        let k: RowVector4<f64> = -(RowVector4::new(0.0, 0.0, 0.0, 1.0) * inv * phi);
        let (kp, kd) = (k[2], k[3]);
        if !(kp > 0.0 && kd > 0.0 && k.iter().all(|g| g.is_finite())) {
            return Err(ControlError::Numerical(format!("the design gave gains {k:?}: Kp and Kd must be positive")));
        }
        let position = PositionLoop { kx_rad_m: k[0] / kp, kv_rad_s_m: k[1] / kp, ..PositionLoop::default() };
        position.validate()?;
        Ok(Self {
            pd: Gains { kp, ki: 0.0, kd },
            pid: Gains { kp, ki: kp / INTEGRAL_TIME_S, kd },
            position,
        })
    }

    /// The full-state gain row over `[x, v, θ, ω]` of the PD with its
    /// position loop (inside the lean limit).
    pub fn state_gains(&self) -> RowVector4<f64> {
        let (g, p) = (&self.pd, &self.position);
        RowVector4::new(g.kp * p.kx_rad_m, g.kp * p.kv_rad_s_m, g.kp, g.kd)
    }

    /// The closed-loop eigenvalues of the linearised plant under the PD
    /// and the position loop.
    pub fn closed_loop_poles(&self, params: &Params) -> Result<Vec<nalgebra::Complex<f64>>> {
        let ss = linearise(params)?;
        let a: Matrix4<f64> = ss.a + ss.b * self.state_gains();
        Ok(a.complex_eigenvalues().iter().copied().collect())
    }

    /// The fuzzy engines' rescaling from the paper's PD to this one.
    pub fn fuzzy_scale(&self) -> FuzzyScale {
        let kp = self.pd.kp / PAPER_PD.kp;
        let kd = self.pd.kd / PAPER_PD.kd;
        FuzzyScale { kp, kd, rate: kd / kp }
    }
}

impl FuzzyScale {
    /// No rescaling.
    pub const ONE: FuzzyScale = FuzzyScale { kp: 1.0, kd: 1.0, rate: 1.0 };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_design_on_the_paper_preset_gives_the_shipped_gains() {
        let t = Tuning::design(&Params::paper(), &DESIGN_POLES).unwrap();
        // the constants are printed to 3 significant figures
        assert!((t.pd.kp - PAPER_PD.kp).abs() < 0.05, "{t:?}");
        assert!((t.pd.kd - PAPER_PD.kd).abs() < 0.05, "{t:?}");
        let p = PositionLoop::default();
        assert!((t.position.kx_rad_m - p.kx_rad_m).abs() < 5e-4, "{t:?}");
        assert!((t.position.kv_rad_s_m - p.kv_rad_s_m).abs() < 5e-4, "{t:?}");
        assert!((t.pid.ki - PAPER_PID.ki).abs() < 0.05, "{t:?}");
    }

    #[test]
    fn a_designed_tuning_puts_the_poles_where_asked_on_another_plant() {
        // a heavier cart with a shorter, heavier rod
        let mut p = Params::paper();
        p.cart_mass_kg *= 1.25;
        p.pend_mass_kg *= 2.4;
        p.com_length_m *= 0.62;
        p.inertia_kg_m2 *= 0.5;
        let t = Tuning::design(&p, &DESIGN_POLES).unwrap();
        let mut got: Vec<f64> = t.closed_loop_poles(&p).unwrap().iter().map(|z| {
            assert!(z.im.abs() < 1e-6, "{z}");
            z.re
        }).collect();
        got.sort_by(f64::total_cmp);
        let mut want = DESIGN_POLES.to_vec();
        want.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6 * (1.0 + w.abs()), "{got:?} vs {want:?}");
        }
        // a different plant needs different gains
        assert!((t.pd.kp - PAPER_PD.kp).abs() > 1.0, "{t:?}");
        let s = t.fuzzy_scale();
        assert!((s.kp * PAPER_PD.kp - t.pd.kp).abs() < 1e-9 && (s.rate - s.kd / s.kp).abs() < 1e-12);
    }

    #[test]
    fn unstable_or_bad_poles_are_refused() {
        assert!(Tuning::design(&Params::paper(), &[-8.0, -12.0, 0.3, -1.0]).is_err());
        assert!(Tuning::design(&Params::paper(), &[-8.0, f64::NAN, -0.3, -1.0]).is_err());
    }
}
