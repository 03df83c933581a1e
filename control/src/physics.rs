//! The cart-pole's physics between two instants, as the simulator and the
//! real-time rig both step it: the plant under a drive that changes when
//! the cart is told, a step split where a change falls inside it.
//!
//! Sans-io: the caller says how far to step and when each drive starts.

use std::collections::VecDeque;

use crate::plant::{MotorModel, Plant, State};

/// What pushes the cart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// A force, N (a cart that takes forces).
    Force(f64),
    /// Motors at a terminal voltage (braked: 0 V, shorted): the force is
    /// the motors' at that voltage and the cart's velocity, at every RK4
    /// stage.
    Motors {
        /// The motors, gearing and wheels, all driven motors together.
        model: MotorModel,
        /// The voltage across them, V, with no current drawn.
        volts: f64,
        /// What each has in series, Ω: the battery's internal resistance
        /// as a PWM shares it ([`crate::plant::Battery::source_ohm`]; 0 for
        /// an ideal source).
        source_ohm: f64,
    },
    /// Motors left floating: no force.
    Floating,
}

impl Drive {
    /// The force on the cart moving at `v_m_s`, N.
    pub fn force_n(&self, v_m_s: f64) -> f64 {
        match *self {
            Drive::Force(f) => f,
            Drive::Motors { model, volts, source_ohm } => model.force_through_n(volts, v_m_s, source_ohm),
            Drive::Floating => 0.0,
        }
    }
}

/// A change of drive this close to a step's start or end counts as at that
/// instant, s (a tick's time and a step's agree to rounding).
const AT_START_S: f64 = 1e-9;

/// The plant, its state and time, and the drives told but not yet acting.
#[derive(Debug, Clone)]
pub struct Physics {
    plant: Plant,
    state: State,
    t_s: f64,
    drive: Drive,
    /// Drives each acting from its time on, in time order.
    changes: VecDeque<(f64, Drive)>,
    /// The force the cart gets per force its drive gives.
    gain: f64,
}

impl Physics {
    /// `plant` at `initial` at `t0_s`, with no force until told, the cart
    /// getting `gain` times what its drive gives.
    pub fn new(plant: Plant, initial: State, t0_s: f64, gain: f64) -> Self {
        Self { plant, state: initial, t_s: t0_s, drive: Drive::Force(0.0), changes: VecDeque::new(), gain }
    }

    /// The state now.
    pub fn state(&self) -> State {
        self.state
    }

    /// The time of the state, s.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// `drive` acts from `at_s` on (not before the last change told).
    pub fn set_drive_at(&mut self, at_s: f64, drive: Drive) {
        self.changes.push_back((at_s, drive));
    }

    /// Steps from `from_s` (the caller's clock: the state's time, up to
    /// rounding) `dt_s` on, with `push_n` more force on the cart throughout
    /// (a disturbance), split where a drive starts inside the step. With
    /// `hold_rod` a hand keeps θ where it is and ω at 0; unless `moving`,
    /// nothing moves (the rod held before its release), though the time and
    /// the drives go on.
    pub fn step(&mut self, from_s: f64, dt_s: f64, push_n: f64, hold_rod: bool, moving: bool) {
        let end = from_s + dt_s;
        let mut from = from_s;
        loop {
            // the changes due by the end of this step start it or split it
            // (one at its end, to rounding, starts the next)
            let next = self.changes.front().copied().filter(|c| c.0 < end - AT_START_S);
            let until = next.map_or(end, |c| if c.0 <= from + AT_START_S { from } else { c.0 });
            if until > from && moving {
                let (drive, gain, held) = (self.drive, self.gain, self.state);
                // a whole step is dt_s long, exactly
                let len = if from == from_s && until == end { dt_s } else { until - from };
                // a motor's back-EMF at each stage's velocity
                self.state = self.plant.rk4_step_with(&self.state, |s| gain * drive.force_n(s.v_m_s) + push_n, len);
                if hold_rod {
                    self.state.theta_rad = held.theta_rad;
                    self.state.omega_rad_s = 0.0;
                }
            }
            from = until;
            match next {
                Some((_, d)) => {
                    self.drive = d;
                    self.changes.pop_front();
                }
                None => break,
            }
        }
        self.t_s = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Params;

    #[test]
    fn a_drive_acts_from_its_time_inside_a_step_and_at_once_at_its_start() {
        let plant = Plant::new(Params::paper()).unwrap();
        // 2 N from 0.4 ms into a 1 ms step: the first 0.4 ms unforced
        let mut split = Physics::new(plant, State::default(), 0.0, 1.0);
        split.set_drive_at(0.0004, Drive::Force(2.0));
        split.step(0.0, 0.001, 0.0, false, true);
        let want = plant.rk4_step(&plant.rk4_step(&State::default(), 0.0, 0.0004), 2.0, 0.001 - 0.0004);
        assert_eq!(split.state(), want);
        // a change at the step's start (to rounding) acts over the whole step
        let mut whole = Physics::new(plant, State::default(), 0.003, 0.5);
        whole.set_drive_at(0.003 + 1e-12, Drive::Force(2.0));
        whole.step(0.003, 0.001, 0.1, false, true);
        assert_eq!(whole.state(), plant.rk4_step(&State::default(), 0.5 * 2.0 + 0.1, 0.001));
        assert!((whole.t_s() - 0.004).abs() < 1e-15);
        // held: only the cart moves; not moving: nothing does
        let mut held = Physics::new(plant, State::at_angle(0.1), 0.0, 1.0);
        held.set_drive_at(0.0, Drive::Force(3.0));
        held.step(0.0, 0.01, 0.0, true, true);
        assert!(held.state().theta_rad == 0.1 && held.state().omega_rad_s == 0.0 && held.state().x_m > 0.0);
        let mut still = Physics::new(plant, State::at_angle(0.1), 0.0, 1.0);
        still.set_drive_at(0.0, Drive::Force(3.0));
        still.step(0.0, 0.01, 0.0, false, false);
        assert_eq!(still.state(), State::at_angle(0.1));
    }

    #[test]
    fn motors_brake_with_their_back_emf() {
        let plant = Plant::new(Params::paper()).unwrap();
        let mut p = Physics::new(plant, State { v_m_s: 0.5, ..State::default() }, 0.0, 1.0);
        p.set_drive_at(0.0, Drive::Motors { model: MotorModel::nxt_pair(), volts: 0.0, source_ohm: 0.0 });
        for k in 0..50 {
            p.step(k as f64 * 0.001, 0.001, 0.0, false, true);
        }
        // shorted motors stop a cart within tens of milliseconds; floating ones do not
        let mut f = Physics::new(plant, State { v_m_s: 0.5, ..State::default() }, 0.0, 1.0);
        f.set_drive_at(0.0, Drive::Floating);
        for k in 0..50 {
            f.step(k as f64 * 0.001, 0.001, 0.0, false, true);
        }
        assert!(p.state().v_m_s.abs() < 0.1 * f.state().v_m_s, "{} against {}", p.state().v_m_s, f.state().v_m_s);
    }
}
