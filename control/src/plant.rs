//! The nonlinear cart-pole plant and its fixed-step RK4 integrator.
//!
//! Equations of motion (conventions of `shared/interfaces.md` §1, θ = 0 upright,
//! positive when the rod's top moves toward +X):
//!
//! ```text
//! (M+m) ẍ + m l (θ̈ cos θ − θ̇² sin θ) = F − b ẋ
//! (I + m l²) θ̈ + m l ẍ cos θ          = m g l sin θ − c θ̇
//! ```
//!
//! `c` is the optional pivot friction (zero in the presets).

use crate::error::{ControlError, Result};

/// Physical parameters of the cart-pole. Lengths in metres, masses in kg.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Cart mass M, kg.
    pub cart_mass_kg: f64,
    /// Pendulum mass m, kg.
    pub pend_mass_kg: f64,
    /// Viscous cart friction b, N·s/m.
    pub cart_friction_n_s_m: f64,
    /// Pendulum moment of inertia about its centre of mass I, kg·m².
    pub inertia_kg_m2: f64,
    /// Pivot to the pendulum's centre of mass l, m.
    pub com_length_m: f64,
    /// Gravity g, m/s².
    pub gravity_m_s2: f64,
    /// Optional viscous pivot friction c, N·m·s/rad. Off (0) in the presets.
    pub pivot_friction_n_m_s: f64,
    /// Optional dry (Coulomb) friction of the cart and its drive train, N:
    /// a force of this size against the cart's motion, smoothed over
    /// ±[`COULOMB_SMOOTH_M_S`] so that the integrator stays smooth (at rest
    /// it holds the cart against smaller forces at a creep of a few mm/s).
    /// A LEGO NXT motor's no-load current (about 60 mA at 9 V) is about
    /// 0.7 N of it per motor at a 28 mm wheel. Off (0) in the presets, and
    /// left out of the linearised model.
    pub cart_coulomb_n: f64,
    /// Optional static friction of the cart and its drive train, N: the
    /// force it takes to start the cart from rest, at least
    /// [`Self::cart_coulomb_n`]. The dry friction falls from it to the
    /// sliding one over [`STRIBECK_M_S`] (a Stribeck curve). 0 (the
    /// presets): no more than the sliding friction. Left out of the
    /// linearised model; every loop compensates it along that curve, as it
    /// does the sliding friction (a cart stuck at rest is predicted to move
    /// under the controller's force, so the compensation leads the way).
    pub cart_stiction_n: f64,
    /// Optional half-length of the track, m: the cart must stay in |x| ≤ this.
    /// `None` (the presets) means an unbounded track.
    pub track_half_length_m: Option<f64>,
}

/// The speed over which the dry friction's force turns from one side to
/// the other, m/s: under the encoder's resolution per tick (0.49 mm in
/// 10 ms), and slow enough for RK4's 1 ms steps (the slope it makes, F/v,
/// over the cart's mass is a few hundred per second).
pub const COULOMB_SMOOTH_M_S: f64 = 0.005;

/// The speed over which a static friction above the sliding one falls to
/// it, m/s (the Stribeck velocity, exp(−(v/this)²)): a greased gear
/// train's is of the order of 10 mm/s. Four times the smoothing
/// ([`COULOMB_SMOOTH_M_S`]), so a stated stiction of 1.5 times the sliding
/// friction holds the cart against 90 % of itself (1.88 of 2.1 N over
/// 1.4 N).
pub const STRIBECK_M_S: f64 = 0.02;

/// The most dry friction per kg of M + m, N/kg: its smoothed slope over the
/// mass, F/(v·(M+m)), is then 1000 per second at most, one per physics step
/// of 1 ms (RK4 is unstable past 2.8). A LEGO NXT cart's is about 1.3.
pub const MAX_COULOMB_N_PER_KG: f64 = 5.0;

/// Names of the built-in presets, in the order the CLI lists them.
pub const PRESET_NAMES: [&str; 2] = ["paper", "ctms"];

impl Params {
    /// The University of Michigan CTMS "Inverted Pendulum" parameters.
    /// Poles of Θ(s)/F(s): 5.5651, −5.6041, −0.1428.
    pub fn ctms() -> Self {
        Self::new(0.5, 0.2, 0.1, 0.006, 0.3, 9.8)
    }

    /// A physically plausible LEGO NXT cart-pole that reproduces the paper's
    /// poles 3.8286, −3.8844, −0.8989 and its zero at 0.
    ///
    /// The paper does not print its parameters. Its poles fix only three
    /// combinations: b/(M+m) = 0.90194 s⁻¹, mgl/(I+ml²) = 14.0026 s⁻² and
    /// (ml)²/((M+m)(I+ml²)) = 0.055261. We pick an NXT-sized cart (M = 0.80 kg
    /// with brick and motors), a light 0.65 m rod (l is the pivot-to-centre
    /// distance including the sensor), and solve the rest: m = 0.05061 kg,
    /// b = 0.7672 N·s/m, I = 0.00164 kg·m², g = 9.8 m/s².
    pub fn paper() -> Self {
        Self::new(0.80, 0.05061, 0.7672, 0.00164, 0.65, 9.8)
    }

    /// Parameters with the optional extras off.
    pub fn new(cart_mass_kg: f64, pend_mass_kg: f64, b: f64, inertia: f64, l: f64, g: f64) -> Self {
        Self {
            cart_mass_kg,
            pend_mass_kg,
            cart_friction_n_s_m: b,
            inertia_kg_m2: inertia,
            com_length_m: l,
            gravity_m_s2: g,
            pivot_friction_n_m_s: 0.0,
            cart_coulomb_n: 0.0,
            cart_stiction_n: 0.0,
            track_half_length_m: None,
        }
    }

    /// Looks a preset up by name.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "ctms" => Ok(Self::ctms()),
            _ => Err(ControlError::UnknownPreset {
                given: name.to_string(),
                expected: PRESET_NAMES.join(", "),
            }),
        }
    }

    /// Checks that every parameter is finite and physically meaningful.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("M", self.cart_mass_kg),
            ("m", self.pend_mass_kg),
            ("l", self.com_length_m),
            ("g", self.gravity_m_s2),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ControlError::BadParameter { name, value, reason: "must be finite and > 0" });
            }
        }
        let non_negative = [
            ("b", self.cart_friction_n_s_m),
            ("I", self.inertia_kg_m2),
            ("pivot_friction", self.pivot_friction_n_m_s),
            ("coulomb", self.cart_coulomb_n),
            ("stiction", self.cart_stiction_n),
        ];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ControlError::BadParameter { name, value, reason: "must be finite and ≥ 0" });
            }
        }
        // the smoothed friction's slope over the cart's mass, which RK4 at
        // the physics' 1 ms steps must follow (unstable past ~2800/s)
        if self.cart_coulomb_n > MAX_COULOMB_N_PER_KG * self.total_mass() {
            return Err(ControlError::BadParameter { name: "coulomb", value: self.cart_coulomb_n, reason: "must be at most 5 N per kg of M + m (the physics' 1 ms steps cannot follow more)" });
        }
        if self.cart_stiction_n > MAX_COULOMB_N_PER_KG * self.total_mass() {
            return Err(ControlError::BadParameter { name: "stiction", value: self.cart_stiction_n, reason: "must be at most 5 N per kg of M + m (the physics' 1 ms steps cannot follow more)" });
        }
        if self.cart_stiction_n > 0.0 && self.cart_stiction_n < self.cart_coulomb_n {
            return Err(ControlError::BadParameter { name: "stiction", value: self.cart_stiction_n, reason: "must be 0 or at least `coulomb` (it is the force that starts the cart, the sliding friction's peak)" });
        }
        if let Some(h) = self.track_half_length_m {
            if !(h.is_finite() && h > 0.0) {
                return Err(ControlError::BadParameter { name: "track_half_length", value: h, reason: "must be finite and > 0" });
            }
        }
        Ok(())
    }

    /// The dry friction's force against a cart at `v_m_s`, N (0 when off):
    /// the sliding friction, and above it near rest the static friction's
    /// excess, fading over [`STRIBECK_M_S`].
    pub fn dry_friction_n(&self, v_m_s: f64) -> f64 {
        self.dry_friction_smoothed_n(v_m_s, COULOMB_SMOOTH_M_S)
    }

    /// The force that starts the cart from rest, N: the dry friction's
    /// peak, a few mm/s from rest, where the sliding friction and what is
    /// left of the static excess still hold a cart that creeps (1.88 N for
    /// a sliding 1.4 N and a static 2.1 N; the sliding friction without a
    /// static one; 0 when off).
    pub fn breakaway_n(&self) -> f64 {
        const SAMPLES: usize = 4000;
        let top = 5.0 * STRIBECK_M_S;
        (1..=SAMPLES).map(|i| self.dry_friction_n(top * i as f64 / SAMPLES as f64)).fold(0.0, f64::max)
    }

    /// [`Self::dry_friction_n`] turning from one side to the other over
    /// ±`smooth_m_s` (a loop's compensation turns more gently than the
    /// physics).
    pub fn dry_friction_smoothed_n(&self, v_m_s: f64, smooth_m_s: f64) -> f64 {
        let excess = (self.cart_stiction_n - self.cart_coulomb_n).max(0.0);
        if self.cart_coulomb_n == 0.0 && excess == 0.0 {
            return 0.0;
        }
        let peak = self.cart_coulomb_n + excess * (-(v_m_s / STRIBECK_M_S).powi(2)).exp();
        peak * (v_m_s / smooth_m_s).tanh()
    }

    /// Total mass M + m.
    pub fn total_mass(&self) -> f64 {
        self.cart_mass_kg + self.pend_mass_kg
    }

    /// Inertia about the pivot, I + m l².
    pub fn pivot_inertia(&self) -> f64 {
        self.inertia_kg_m2 + self.pend_mass_kg * self.com_length_m.powi(2)
    }

    /// Pendulum moment arm m l.
    pub fn ml(&self) -> f64 {
        self.pend_mass_kg * self.com_length_m
    }
}

/// Cart-pole state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Cart position x, m.
    pub x_m: f64,
    /// Cart velocity v, m/s.
    pub v_m_s: f64,
    /// Rod angle θ from upright, rad.
    pub theta_rad: f64,
    /// Angular velocity ω, rad/s.
    pub omega_rad_s: f64,
}

impl State {
    /// The state at rest with the rod at `theta_rad`.
    pub fn at_angle(theta_rad: f64) -> Self {
        Self { theta_rad, ..Self::default() }
    }

    fn axpy(&self, k: f64, d: &Derivative) -> Self {
        Self {
            x_m: self.x_m + k * d.x,
            v_m_s: self.v_m_s + k * d.v,
            theta_rad: self.theta_rad + k * d.theta,
            omega_rad_s: self.omega_rad_s + k * d.omega,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Derivative {
    x: f64,
    v: f64,
    theta: f64,
    omega: f64,
}

/// The nonlinear plant: parameters plus the equations of motion.
#[derive(Debug, Clone, Copy)]
pub struct Plant {
    /// Physical parameters.
    pub params: Params,
}

impl Plant {
    /// A plant with validated parameters.
    pub fn new(params: Params) -> Result<Self> {
        params.validate()?;
        Ok(Self { params })
    }

    /// Accelerations (ẍ, θ̈) for a state and a cart force, from the 2×2 mass matrix.
    pub fn accelerations(&self, s: &State, force_n: f64) -> (f64, f64) {
        let p = &self.params;
        let (sin, cos) = s.theta_rad.sin_cos();
        let ml = p.ml();
        let a11 = p.total_mass();
        let a12 = ml * cos;
        let a22 = p.pivot_inertia();
        let r1 = force_n - p.cart_friction_n_s_m * s.v_m_s - p.dry_friction_n(s.v_m_s) + ml * s.omega_rad_s.powi(2) * sin;
        let r2 = ml * p.gravity_m_s2 * sin - p.pivot_friction_n_m_s * s.omega_rad_s;
        let det = a11 * a22 - a12 * a12;
        let xdd = (a22 * r1 - a12 * r2) / det;
        let tdd = (a11 * r2 - a12 * r1) / det;
        (xdd, tdd)
    }

    fn derivative(&self, s: &State, force_n: f64) -> Derivative {
        let (xdd, tdd) = self.accelerations(s, force_n);
        Derivative { x: s.v_m_s, v: xdd, theta: s.omega_rad_s, omega: tdd }
    }

    /// One classical fourth-order Runge–Kutta step of `dt_s` with the force held.
    pub fn rk4_step(&self, s: &State, force_n: f64, dt_s: f64) -> State {
        self.rk4_step_with(s, |_| force_n, dt_s)
    }

    /// One RK4 step with a force that depends on the state (a motor's
    /// back-EMF on the cart's velocity), evaluated at each stage.
    pub fn rk4_step_with(&self, s: &State, force_n: impl Fn(&State) -> f64, dt_s: f64) -> State {
        let stage = |x: &State| self.derivative(x, force_n(x));
        let k1 = stage(s);
        let k2 = stage(&s.axpy(0.5 * dt_s, &k1));
        let k3 = stage(&s.axpy(0.5 * dt_s, &k2));
        let k4 = stage(&s.axpy(dt_s, &k3));
        let sum = Derivative {
            x: k1.x + 2.0 * k2.x + 2.0 * k3.x + k4.x,
            v: k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v,
            theta: k1.theta + 2.0 * k2.theta + 2.0 * k3.theta + k4.theta,
            omega: k1.omega + 2.0 * k2.omega + 2.0 * k3.omega + k4.omega,
        };
        s.axpy(dt_s / 6.0, &sum)
    }

    /// Total mechanical energy, J (kinetic of cart and rod, plus the rod's
    /// potential energy relative to the pivot height). Conserved when b = c = 0
    /// and F = 0.
    pub fn energy_j(&self, s: &State) -> f64 {
        let p = &self.params;
        let cos = s.theta_rad.cos();
        let ml = p.ml();
        0.5 * p.total_mass() * s.v_m_s.powi(2)
            + ml * s.v_m_s * s.omega_rad_s * cos
            + 0.5 * p.pivot_inertia() * s.omega_rad_s.powi(2)
            + ml * p.gravity_m_s2 * cos
    }
}

/// DC motor, gearbox and wheel: converts a terminal voltage into cart force.
/// Optional extra, off in the presets (they take force directly).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorModel {
    /// Torque constant Kt, N·m/A.
    pub torque_constant_n_m_a: f64,
    /// Back-EMF constant Ke, V·s/rad.
    pub back_emf_v_s_rad: f64,
    /// Armature resistance R, Ω.
    pub resistance_ohm: f64,
    /// Gear ratio G (motor turns per wheel turn).
    pub gear_ratio: f64,
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Number of driven motors acting together.
    pub motors: f64,
}

impl MotorModel {
    /// Two LEGO NXT motors (typical published identification values).
    pub fn nxt_pair() -> Self {
        Self {
            torque_constant_n_m_a: 0.317,
            back_emf_v_s_rad: 0.468,
            resistance_ohm: 6.69,
            gear_ratio: 1.0,
            wheel_radius_m: 0.028,
            motors: 2.0,
        }
    }

    /// Checks that every constant is finite and > 0, naming the first that is not.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("motor_kt", self.torque_constant_n_m_a),
            ("motor_ke", self.back_emf_v_s_rad),
            ("motor_r", self.resistance_ohm),
            ("gear_ratio", self.gear_ratio),
            ("wheel_radius", self.wheel_radius_m),
            ("motors", self.motors),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ControlError::BadParameter { name, value, reason: "must be finite and > 0" });
            }
        }
        Ok(())
    }

    /// The cart's travel per degree of the motor's shaft, m: what a tacho
    /// count is worth (2π·r / (360·G)).
    pub fn m_per_motor_degree(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.wheel_radius_m / (360.0 * self.gear_ratio)
    }

    /// Force on the cart, N, for a voltage and the cart's velocity (back-EMF).
    pub fn force_n(&self, voltage_v: f64, cart_v_m_s: f64) -> f64 {
        self.force_through_n(voltage_v, cart_v_m_s, 0.0)
    }

    /// Each motor's current, A, at `voltage_v` with `source_ohm` in series
    /// with its armature (a battery's internal resistance, as
    /// [`Battery::source_ohm`] shares it out), the cart at `cart_v_m_s`.
    pub fn current_a(&self, voltage_v: f64, cart_v_m_s: f64, source_ohm: f64) -> f64 {
        let motor_rad_s = cart_v_m_s * self.gear_ratio / self.wheel_radius_m;
        (voltage_v - self.back_emf_v_s_rad * motor_rad_s) / (self.resistance_ohm + source_ohm)
    }

    /// Force on the cart, N, as [`Self::force_n`] with `source_ohm` more in
    /// series with each motor.
    pub fn force_through_n(&self, voltage_v: f64, cart_v_m_s: f64, source_ohm: f64) -> f64 {
        self.motors * self.gear_ratio * self.torque_constant_n_m_a * self.current_a(voltage_v, cart_v_m_s, source_ohm) / self.wheel_radius_m
    }

    /// The cart's top speed at `voltage_v`, m/s: where the back-EMF meets
    /// the voltage and the motors push no more (0.44 m/s for an NXT pair at
    /// 7.4 V).
    pub fn top_speed_m_s(&self, voltage_v: f64) -> f64 {
        voltage_v / self.back_emf_v_s_rad * self.wheel_radius_m / self.gear_ratio
    }

    /// The voltage that produces `force_n` at velocity `cart_v_m_s` (inverse of [`Self::force_n`]).
    pub fn voltage_v(&self, force_n: f64, cart_v_m_s: f64) -> f64 {
        let motor_rad_s = cart_v_m_s * self.gear_ratio / self.wheel_radius_m;
        force_n * self.wheel_radius_m * self.resistance_ohm
            / (self.motors * self.gear_ratio * self.torque_constant_n_m_a)
            + self.back_emf_v_s_rad * motor_rad_s
    }
}

/// A battery as the motors see it through a brick's PWM: its voltage with
/// no current drawn, and its internal resistance. A fresh pack's is a few
/// tenths of an ohm; six tired alkaline cells' 2 Ω or more, which is what
/// makes a tired battery sag when the motors pull.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Battery {
    /// The open-circuit voltage, V.
    pub open_v: f64,
    /// The internal resistance, Ω (0: an ideal source).
    pub internal_ohm: f64,
}

impl Battery {
    /// The resistance each of `model`'s motors sees in series at PWM duty
    /// `duty` (the power over 100, ±1), Ω. A brick's supply capacitors
    /// smooth the battery's current to its mean over a PWM period,
    /// `|duty|`·n·I for n motors of current I, so the supply sags by
    /// R·|duty|·n·I and each motor gets `duty` of that:
    /// I·(R_motor + duty²·n·R) = duty·V − back-EMF.
    pub fn source_ohm(&self, model: &MotorModel, duty: f64) -> f64 {
        duty * duty * model.motors * self.internal_ohm
    }

    /// The battery's terminal voltage, V, with `model`'s motors at PWM
    /// `duty` and the cart at `cart_v_m_s`: what a brick measures under
    /// that load (above the open-circuit voltage while the motors brake
    /// the cart, as a generator charges).
    pub fn terminal_v(&self, model: &MotorModel, duty: f64, cart_v_m_s: f64) -> f64 {
        let current = model.current_a(duty * self.open_v, cart_v_m_s, self.source_ohm(model, duty));
        self.open_v - self.internal_ohm * duty * model.motors * current
    }
}

/// A motor driver's output stage, as the NXT and EV3 drivers have it:
/// the force commanded, with the motor's back-EMF at the loop's velocity added,
/// becomes a whole percent of the battery's voltage (PWM), and the motors
/// deliver the force that voltage gives at the cart's true velocity, the
/// battery sagging through its internal resistance as they pull.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorDrive {
    /// The motors, gearing and wheels.
    pub motor: MotorModel,
    /// The supply: open-circuit voltage > 0 V, internal resistance ≥ 0 Ω.
    pub battery: Battery,
}

impl MotorDrive {
    /// An ideal supply of `battery_v` (no internal resistance).
    pub fn ideal(motor: MotorModel, battery_v: f64) -> Self {
        Self { motor, battery: Battery { open_v: battery_v, internal_ohm: 0.0 } }
    }

    /// Checks the motor, that the battery is finite and > 0 V, and that its
    /// internal resistance is finite and ≥ 0 Ω.
    pub fn validate(&self) -> Result<()> {
        self.motor.validate()?;
        let b = &self.battery;
        if !(b.open_v > 0.0 && b.open_v.is_finite()) {
            return Err(ControlError::BadConfig { what: "motor drive", reason: format!("the battery must be > 0 V, got {}", b.open_v) });
        }
        if !(b.internal_ohm >= 0.0 && b.internal_ohm.is_finite()) {
            return Err(ControlError::BadConfig { what: "motor drive", reason: format!("the battery's internal resistance must be ≥ 0 Ω, got {}", b.internal_ohm) });
        }
        Ok(())
    }

    /// The power, % of the battery (±100, unrounded), that gives `force_n`
    /// at velocity `v_m_s` from the battery's voltage. A driver knows only
    /// the voltage it reads, not the internal resistance: through that the
    /// motors then deliver less (more while braking the cart), the more the
    /// harder they pull.
    pub fn percent(&self, force_n: f64, v_m_s: f64) -> f64 {
        (self.motor.voltage_v(force_n, v_m_s) / self.battery.open_v * 100.0).clamp(-100.0, 100.0)
    }

    /// The whole percent a driver sends for `force_n` at `v_m_s`.
    pub fn power(&self, force_n: f64, v_m_s: f64) -> f64 {
        self.percent(force_n, v_m_s).round()
    }

    /// The voltage across the motors when a driver sends `force_n` at
    /// `v_m_s`, with no current drawn (its whole percent of the battery's
    /// open-circuit voltage, [`Self::power`]), and the resistance the
    /// battery puts in series with each motor at that duty.
    pub fn volts(&self, force_n: f64, v_m_s: f64) -> (f64, f64) {
        let power = self.power(force_n, v_m_s);
        (power / 100.0 * self.battery.open_v, self.battery.source_ohm(&self.motor, power / 100.0))
    }

    /// The force the motors deliver, N, when a driver asks for `force_n`
    /// at `v_m_s` and the cart moves at that velocity: the force itself
    /// where the battery can drive it against the back-EMF, and what full
    /// power gives where it cannot (at 7.4 V pulling at 0.2 m/s, 14 N of
    /// an NXT pair's 25 N at rest; braking a cart that outruns the motors,
    /// more than asked). The driver's rounding to a whole percent
    /// (±0.15 N at 9 V) is left out.
    pub fn delivered_n(&self, force_n: f64, v_m_s: f64) -> f64 {
        let duty = self.percent(force_n, v_m_s) / 100.0;
        self.motor.force_through_n(duty * self.battery.open_v, v_m_s, self.battery.source_ohm(&self.motor, duty))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_motors_push_nothing_at_their_top_speed() {
        let m = MotorModel::nxt_pair();
        let top = m.top_speed_m_s(7.4);
        assert!((top - 0.4427).abs() < 1e-3 && m.force_n(7.4, top).abs() < 1e-9 && m.force_n(7.4, 0.9 * top) > 0.0, "{top}");
    }

    #[test]
    fn paper_preset_matches_the_three_pole_constraints() {
        let p = Params::paper();
        assert!((p.cart_friction_n_s_m / p.total_mass() - 0.90194).abs() < 5e-5);
        assert!((p.ml() * p.gravity_m_s2 / p.pivot_inertia() - 14.0026).abs() < 5e-3);
        let k = p.ml().powi(2) / (p.total_mass() * p.pivot_inertia());
        assert!((k - 0.055261).abs() < 5e-5, "{k}");
    }

    #[test]
    fn dry_friction_opposes_the_motion_whatever_its_speed_and_holds_a_cart_at_rest() {
        let mut p = Params::paper();
        let plain = Plant::new(p).unwrap();
        p.cart_coulomb_n = 1.4;
        let dry = Plant::new(p).unwrap();
        // hanging still (no reaction from the rod), the cart moving either way
        let moving = |v: f64| State { theta_rad: std::f64::consts::PI, v_m_s: v, ..State::default() };
        for v in [0.05, 0.5, -0.3] {
            let (got, want) = (dry.accelerations(&moving(v), 0.0), plain.accelerations(&moving(v), -1.4 * v.signum()));
            assert!((got.0 - want.0).abs() < 1e-6 && (got.1 - want.1).abs() < 1e-6, "{v}: {got:?} against {want:?}");
        }
        // pushed with 1 N from rest, it creeps at a few mm/s and no faster
        let mut s = moving(0.0);
        for _ in 0..2000 {
            s = dry.rk4_step(&s, 1.0, 1e-3);
        }
        assert!(s.v_m_s > 0.0 && s.v_m_s < COULOMB_SMOOTH_M_S, "{}", s.v_m_s);
        // a static friction of 2.1 N: 1.8 N from rest creeps, as 1 N did
        // before, where 2 N runs the cart away
        let sticky = Plant::new(Params { cart_stiction_n: 2.1, ..p }).unwrap();
        let pushed = |f: f64| {
            let mut s = moving(0.0);
            for _ in 0..2000 {
                s = sticky.rk4_step(&s, f, 1e-3);
            }
            s.v_m_s
        };
        // it starts at the curve's peak, short of the stated 2.1 N
        let start = sticky.params.breakaway_n();
        assert!((1.85..1.9).contains(&start) && (dry.params.breakaway_n() - 1.4).abs() < 1e-6, "{start}");
        assert!(pushed(1.8) > 0.0 && pushed(1.8) < 2.0 * COULOMB_SMOOTH_M_S && dry.params.dry_friction_n(0.5) == sticky.params.dry_friction_n(0.5), "{}", pushed(1.8));
        assert!(pushed(2.0) > 0.5, "{}", pushed(2.0));
        for bad in [1.0, -1.0, f64::NAN] {
            assert!(Params { cart_stiction_n: bad, ..p }.validate().unwrap_err().to_string().contains("stiction"), "{bad}");
        }
        p.cart_coulomb_n = -0.1;
        assert!(p.validate().unwrap_err().to_string().contains("coulomb"));
        // more than the physics' steps can follow: refused, not blown up
        p.cart_coulomb_n = MAX_COULOMB_N_PER_KG * p.total_mass() * 1.01;
        assert!(p.validate().unwrap_err().to_string().contains("5 N per kg"));
        p.cart_coulomb_n = MAX_COULOMB_N_PER_KG * p.total_mass();
        let edge = Plant::new(p).unwrap();
        let mut s = moving(0.3);
        for _ in 0..2000 {
            s = edge.rk4_step(&s, 0.0, 1e-3);
        }
        assert!(s.v_m_s.abs() < 1e-3 && s.x_m.is_finite(), "{s:?}");
    }

    #[test]
    fn energy_is_conserved_without_friction() {
        let mut p = Params::ctms();
        p.cart_friction_n_s_m = 0.0;
        let plant = Plant::new(p).unwrap();
        let mut s = State::at_angle(0.5);
        let e0 = plant.energy_j(&s);
        for _ in 0..10_000 {
            s = plant.rk4_step(&s, 0.0, 1e-3);
        }
        let e1 = plant.energy_j(&s);
        // RK4 at 1 ms has a local error of O(dt^5); over 10 s of a large swing the
        // drift stays far below a micro-joule.
        assert!((e1 - e0).abs() < 1e-6 * e0.abs().max(1.0), "{e0} -> {e1}");
        assert!(s.theta_rad.abs() > 1.0, "the rod fell as it should");
    }

    #[test]
    fn friction_dissipates_energy() {
        let plant = Plant::new(Params::ctms()).unwrap();
        let mut s = State { v_m_s: 1.0, theta_rad: std::f64::consts::PI, ..State::default() };
        let e0 = plant.energy_j(&s);
        for _ in 0..2000 {
            s = plant.rk4_step(&s, 0.0, 1e-3);
        }
        assert!(plant.energy_j(&s) < e0);
    }

    #[test]
    fn invalid_params_are_rejected() {
        let mut p = Params::paper();
        p.cart_mass_kg = -1.0;
        assert!(matches!(Plant::new(p), Err(ControlError::BadParameter { name: "M", .. })));
        p = Params::paper();
        p.gravity_m_s2 = f64::NAN;
        assert!(Plant::new(p).is_err());
        assert!(matches!(Params::preset("moon"), Err(ControlError::UnknownPreset { .. })));
    }

    #[test]
    fn a_batterys_internal_resistance_sags_it_under_load_and_costs_force() {
        let m = MotorModel::nxt_pair();
        let ideal = Battery { open_v: 7.4, internal_ohm: 0.0 };
        let tired = Battery { open_v: 7.4, internal_ohm: 2.0 };
        // an ideal source: the plain model, and no sag
        assert_eq!(m.force_through_n(0.5 * 7.4, 0.1, ideal.source_ohm(&m, 0.5)), m.force_n(0.5 * 7.4, 0.1));
        assert_eq!(ideal.terminal_v(&m, 0.5, 0.1), 7.4);
        // the motors' share of the sag, solved by hand: at full power and
        // stalled, each motor draws I = 7.4 / (6.69 + 2·2) A
        let i = 7.4 / (6.69 + 4.0);
        assert!((m.current_a(7.4, 0.0, tired.source_ohm(&m, 1.0)) - i).abs() < 1e-12);
        assert!((tired.terminal_v(&m, 1.0, 0.0) - (7.4 - 2.0 * 2.0 * i)).abs() < 1e-12);
        // the same sag from the terminal voltage: each motor sees it, less its back-EMF
        let vt = tired.terminal_v(&m, -0.4, -0.05);
        let own = m.current_a(-0.4 * vt, -0.05, 0.0);
        assert!((own - m.current_a(-0.4 * 7.4, -0.05, tired.source_ohm(&m, -0.4))).abs() < 1e-12, "{own}");
        assert!(vt < 7.4, "motoring either way draws current: {vt}");
        // idle or braked, nothing is drawn
        assert_eq!(tired.terminal_v(&m, 0.0, 0.3), 7.4);
        // braking a moving cart at a low duty: the motors charge the battery
        assert!(tired.terminal_v(&m, 0.1, 0.5) > 7.4);
    }

    #[test]
    fn a_drive_through_a_sagging_battery_delivers_less_the_harder_it_pulls() {
        let m = MotorModel::nxt_pair();
        let tired = MotorDrive { motor: m, battery: Battery { open_v: 7.4, internal_ohm: 2.5 } };
        let ideal = MotorDrive::ideal(m, 7.4);
        let delivered = |d: &MotorDrive, force: f64| {
            let (volts, source_ohm) = d.volts(force, 0.0);
            m.force_through_n(volts, 0.0, source_ohm)
        };
        // the same duty for the same force: the driver reads 7.4 V either way
        assert_eq!(tired.power(3.0, 0.0), ideal.power(3.0, 0.0));
        assert_eq!(ideal.volts(3.0, 0.0).1, 0.0);
        let share = |f: f64| delivered(&tired, f) / delivered(&ideal, f);
        // a little short at a small force, 43 % short at full power stalled
        assert!(share(1.0) > 0.99 && share(1.0) < 1.0, "{}", share(1.0));
        assert!((share(30.0) - 6.69 / (6.69 + 5.0)).abs() < 1e-12, "{}", share(30.0));
        assert!(share(-10.0) < share(-5.0) && share(-5.0) < share(-1.0));
    }

    #[test]
    fn motor_model_round_trips() {
        let m = MotorModel::nxt_pair();
        let v = m.voltage_v(3.0, 0.2);
        assert!((m.force_n(v, 0.2) - 3.0).abs() < 1e-12);
    }
}
