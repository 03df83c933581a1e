//! What `calibrate plant` prints: the fits, the plant, its poles and zero,
//! the gains designed, and what to do next.

use std::path::Path;

use anyhow::Result;
use pendulum_calib::plant::{CartFit, RodFit};
use pendulum_control::plant::{MotorModel, Params};
use pendulum_control::tune::Tuning;

/// Everything the report reads.
pub(super) struct Report<'a> {
    pub rod: &'a RodFit,
    pub cart: &'a CartFit,
    /// `--cart-mass`, `--rod-mass × --rod-com`, `--force-delay-ms` as given.
    pub cart_mass: Option<f64>,
    pub ml_given: Option<f64>,
    pub force_delay_ms: Option<f64>,
    /// The actuator gain was fitted (the cart's mass and the rod's centre given).
    pub gain_fitted: bool,
    /// The dry friction was fitted (`--dry-friction`), not the rig's taken.
    pub dry_friction: bool,
    pub params: &'a Params,
    pub tuning: &'a Tuning,
    pub poles: &'a [f64; 4],
    /// The cart is a motor drive (its commands carry a velocity).
    pub motor_drive: bool,
    /// The drive as the rig gave it, and as written.
    pub given_motor: &'a MotorModel,
    pub motor: &'a MotorModel,
    pub output: &'a Path,
}

impl Report<'_> {
    /// Prints it; `drive` names where the drive's keys came from (the rig's
    /// file), None for the NXT pair's defaults.
    pub fn print(&self, drive: Option<&str>) -> Result<()> {
        let Self { rod, cart, cart_mass, ml_given, force_delay_ms, gain_fitted, dry_friction, params, tuning, poles, motor_drive, given_motor, motor, output } = *self;
        println!(
            "rod     ml/J = {:.4} ± {:.4} 1/m (equivalent length {:.4} m), pivot damping c/J = {:.4} ± {:.4} 1/s; {} spans of {:.1} s, swing {:.1}° RMS, residual {:.4} rad/s",
            rod.ml_over_j,
            rod.ml_over_j_std,
            1.0 / rod.ml_over_j,
            rod.c_over_j,
            rod.c_over_j_std,
            rod.samples,
            pendulum_calib::plant::SPAN_S,
            rod.swing_rms_rad.to_degrees(),
            rod.residual_rad_s
        );
        println!(
            "cart    M + m = {}, b = {:.4} ± {:.4} N·s/m, dry friction {}, ml = {} kg·m; {}; force delay {}; {} spans of {:.1} s, {:.2} m/s² RMS, residual {:.4} N·s",
            match cart_mass {
                Some(_) => format!("{:.4} kg (given: --cart-mass + --rod-mass)", cart.total_mass),
                None => format!("{:.4} ± {:.4} kg", cart.total_mass, cart.total_mass_std),
            },
            cart.friction,
            cart.friction_std,
            if dry_friction {
                format!("{:.3} ± {:.3} N", cart.coulomb, cart.coulomb_std)
            } else {
                format!("{} N (the rig's; --dry-friction fits it)", cart.coulomb)
            },
            match ml_given {
                Some(ml) => format!("{ml:.5} (given: --rod-mass × --rod-com)"),
                None => format!("{:.5} ± {:.5}", cart.ml, cart.ml_std),
            },
            if gain_fitted {
                format!("actuator gain {:.3} ± {:.3} (the force delivered per force modelled)", cart.gain, cart.gain_std)
            } else {
                "actuator gain 1 (taken: --cart-mass with --rod-com would measure it)".to_string()
            },
            match (cart.delay_searched, force_delay_ms, gain_fitted) {
                (true, _, true) => format!("{:.1} ± {:.1} ms (fitted with the gain: the cart's mass given)", cart.delay_s * 1e3, cart.delay_std_s * 1e3),
                (true, _, false) => format!("{:.1} ± {:.1} ms (fitted: the cart's mass given)", cart.delay_s * 1e3, cart.delay_std_s * 1e3),
                (false, Some(_), _) => format!("{:.1} ms (--force-delay-ms)", cart.delay_s * 1e3),
                (false, None, _) => "0 ms (taken: --cart-mass would fit it)".to_string(),
            },
            cart.samples,
            pendulum_calib::plant::SPAN_S,
            cart.accel_rms,
            cart.residual_n_s
        );
        let p = &params;
        println!(
            "params  M = {:.4} kg, m = {} kg (given), b = {:.4} N·s/m, I = {:.6} kg·m², l = {:.4} m, g = {} m/s², pivot friction {:.5} N·m·s/rad, dry friction {:.3} N{}",
            p.cart_mass_kg,
            p.pend_mass_kg,
            p.cart_friction_n_s_m,
            p.inertia_kg_m2,
            p.com_length_m,
            p.gravity_m_s2,
            p.pivot_friction_n_m_s,
            p.cart_coulomb_n,
            if p.cart_stiction_n > 0.0 { format!(", static {:.3} N", p.cart_stiction_n) } else { String::new() }
        );
        super::super::model::print_poles_zeros(p)?;
        super::super::tune::print_design(p, tuning, poles)?;
        let drive = drive.unwrap_or("the NXT pair");
        match (motor_drive, gain_fitted) {
            (true, true) => println!(
                "wrote {} ([plant] and [gains]; the drive's keys are {drive}'s, motor_kt {:.4} → {:.4} N·m/A by the gain)",
                output.display(),
                given_motor.torque_constant_n_m_a,
                motor.torque_constant_n_m_a
            ),
            _ => println!("wrote {} ([plant] and [gains]; the drive's keys are {drive}'s)", output.display()),
        }
        if cart.delay_searched && cart.delay_s >= 1e-3 {
            println!("give `live --actuator-delay-ms {:.0}` so that the observer predicts each command from when it acts", cart.delay_s * 1e3);
        }
        if gain_fitted && motor_drive && !(0.5..=2.0).contains(&cart.gain) {
            tracing::warn!("the motors delivered {:.3} of the force their model gives: check --cart-mass (the cart without the rod) and the [plant]'s motor keys", cart.gain);
        }
        if gain_fitted && !motor_drive && (cart.gain - 1.0).abs() > (0.05f64).max(3.0 * cart.gain_std) {
            tracing::warn!(
                "the cart delivered {:.3} of the forces commanded; it takes forces, so the rig has no motor constant to hold that: scale the cart's own force, or check --cart-mass",
                cart.gain
            );
        }
        Ok(())
    }
}
