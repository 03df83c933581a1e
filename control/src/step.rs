//! One control step for every loop: the simulator, the camera in the loop,
//! and the live cart all drive this same sans-io state machine.
//!
//! [`ControlStep`] owns the [`Observer`], the [`Controller`] and the safety
//! [`Supervisor`]. Its caller feeds it readings as they arrive
//! ([`ControlStep::on_measurement`]) and asks it for a command at each
//! control tick ([`ControlStep::on_tick`]), which returns a
//! [`Tick::Command`] or, once any safety limit trips, [`Tick::Stop`]
//! forever after. It reads no clock and touches no device: a replay gives
//! the same commands every time.
//!
//! The handoffs are named: [`SensorReading`] in, [`ObservedState`] to the
//! controller (as its [`Measurement`]), [`ControlOutput`] out to the cart.

use crate::controller::{Command, Controller, Measurement};
use crate::error::Result;
use crate::observer::{ObservedState, Observer, ObserverConfig, Reading, SensorReading, Sent};
use crate::plant::{MotorDrive, Params, Plant};
use crate::safety::{SafetyConfig, SafetyInputs, StopReason, Supervisor};

/// Settings of a [`ControlStep`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepConfig {
    /// The observer's knobs.
    pub observer: ObserverConfig,
    /// The limits that stop the motors.
    pub safety: SafetyConfig,
    /// A force added to every command, for the actuator gain to be learnt
    /// from (off by default).
    pub dither: Dither,
}

impl StepConfig {
    /// Checks every part.
    pub fn validate(&self) -> Result<()> {
        self.observer.validate()?;
        self.safety.validate()?;
        self.dither.validate()
    }
}

/// A pseudo-random ±`amplitude_n` force, held for `hold_s` at a time, that
/// the step adds to the controller's command once it has an estimate. The
/// loop does not shape it, so a gain learner informed by it alone (see
/// [`Sent::probe_n`]) is not biased by the closed loop: the
/// readings' errors the controller's force follows are independent of it.
/// A pure function of the time and the seed, so a replay gives the same
/// commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dither {
    /// Its size, N (0: off).
    pub amplitude_n: f64,
    /// How long each value is held, s.
    pub hold_s: f64,
    /// Which sequence.
    pub seed: u64,
}

impl Default for Dither {
    fn default() -> Self {
        Self { amplitude_n: 0.0, hold_s: DEFAULT_DITHER_HOLD_S, seed: 0 }
    }
}

/// Default hold of a dither value, s: two ticks of a 100 Hz loop. Held
/// 50 ms, a 0.3 N dither learnt the gain more slowly and 3 % high, and
/// cost the settled loop half as much θ again (docs/results.md).
pub const DEFAULT_DITHER_HOLD_S: f64 = 0.02;

/// The largest dither, N: it is a probe, and 1 N already doubles a
/// balancing run's θ RMS (0.35° against 0.17°, docs/results.md's run).
pub const MAX_DITHER_N: f64 = 2.0;
/// The gain learner's force noise under a dither, N²·s.
pub const DITHER_LEARNER_FORCE_NOISE_N2_S: f64 = 0.05;
/// Under a dither, a reading this many standard deviations off holds the
/// learnt gain for [`ObserverConfig::gain_quiet_s`].
pub const DITHER_QUIET_SIGMA: f64 = 3.0;

impl Dither {
    /// Amplitude in [0, [`MAX_DITHER_N`]], hold finite and > 0.
    pub fn validate(&self) -> Result<()> {
        pendulum_limits::check("dither", "amplitude_n", self.amplitude_n, "[0, 2] N", (0.0..=MAX_DITHER_N).contains(&self.amplitude_n))?;
        pendulum_limits::check("dither", "hold_s", self.hold_s, "(0, ∞)", self.hold_s.is_finite() && self.hold_s > 0.0)?;
        Ok(())
    }

    /// The gain learner's knobs: `observer`'s, and with a dither on, a
    /// smaller force noise (the learner steers nothing, and a force noise
    /// as large as the main observer's, which must follow pushes at once,
    /// buries a dither of a few tenths of a newton: 0.3 N held 20 ms
    /// against 5 N of noise) and the gain held after a loud reading (a push
    /// read as gain moved a learnt 0.71 to 0.86 for a true 0.7).
    fn learner(&self, observer: &ObserverConfig) -> ObserverConfig {
        match self.amplitude_n > 0.0 {
            true => ObserverConfig { force_noise_n2_s: observer.force_noise_n2_s.min(DITHER_LEARNER_FORCE_NOISE_N2_S), gain_quiet_sigma: DITHER_QUIET_SIGMA, ..observer.clone() },
            false => observer.clone(),
        }
    }

    /// The force at `t_s`, N.
    pub fn at(&self, t_s: f64) -> f64 {
        if self.amplitude_n == 0.0 {
            return 0.0;
        }
        // splitmix64 of the hold's index: one fair bit per hold
        let mut z = self.seed.wrapping_add(((t_s / self.hold_s).floor() as i64 as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        if z & 1 == 1 { self.amplitude_n } else { -self.amplitude_n }
    }
}

/// What one tick hands the cart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// The tick's time, s.
    pub t_s: f64,
    /// The state at the tick, which the controller acted on (predicted
    /// on to when the command acts, with an actuator delay); None before the
    /// first angle reading (the command is then 0 N).
    pub estimate: Option<ObservedState>,
    /// The command: the controller's force, plus the plant's dry friction
    /// ([`crate::plant::Params::cart_coulomb_n`], and above it near rest
    /// [`crate::plant::Params::cart_stiction_n`]) compensated at the
    /// estimated velocity the command meets (the observers are told the
    /// controller's force alone, and see a plant without that friction).
    pub command: Command,
    /// The cart's velocity halfway through the tick this command is held
    /// for (the last tick's length, from the actuator's delay after the
    /// tick), m/s: the observer's estimate predicted through the command
    /// itself. A motor driver adds its back-EMF at it
    /// ([`crate::cart::Cart::command_at_velocity`]). None before the first
    /// angle reading.
    pub hold_velocity_m_s: Option<f64>,
    /// The force the loop expects the cart to get, N: the command, or
    /// what a motor drive delivers where it cannot deliver the command
    /// ([`ControlStep::set_drive`]). The observers are told this less the
    /// friction compensation.
    pub delivered_n: f64,
}

impl ControlOutput {
    /// [`Self::delivered_n`] where it is not the command: the drive could
    /// not deliver it.
    pub fn delivered(&self) -> Option<f64> {
        Some(self.delivered_n).filter(|d| (d - self.command.force_n).abs() > 1e-9)
    }
}

/// The outcome of a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Tick {
    /// Send this to the cart.
    Command(ControlOutput),
    /// Stop the motors and brake; the step stays stopped.
    Stop(StopReason),
}

/// The loop's state machine. See the module documentation.
pub struct ControlStep {
    observer: Observer,
    /// With a gain walk: an observer of the camera and the rod's sensors
    /// alone that learns the actuator gain, the main observer then told
    /// each command times it (the encoder's count biases a gain learnt
    /// beside it in a closed loop).
    gain_learner: Option<Observer>,
    controller: Box<dyn Controller>,
    supervisor: Supervisor,
    dither: Dither,
    last_tick_s: Option<f64>,
    last_dt_s: f64,
    last_angle_arrival_s: Option<f64>,
    x_observed: bool,
    /// The plant, for its dry friction: each command carries its
    /// compensation.
    friction: Params,
    /// The cart's motor drive as its driver sees it, when it has one.
    drive: Option<MotorDrive>,
}

/// The speed over which a command's dry-friction compensation turns from
/// one side to the other, m/s: twice the physics' own smoothing
/// ([`crate::plant::COULOMB_SMOOTH_M_S`]), so that an estimate a few mm/s
/// off does not push the cart the wrong way at full strength.
pub const COULOMB_COMPENSATION_M_S: f64 = 0.01;

impl std::fmt::Debug for ControlStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlStep").field("controller", &self.controller.name()).field("stopped", &self.supervisor.stopped()).finish()
    }
}

/// Tick interval assumed for the controller's first tick, s (100 Hz).
const FIRST_TICK_DT_S: f64 = 0.01;

impl ControlStep {
    /// A step for `plant` with `controller`, armed at `t0_s` (the watchdog
    /// counts from there).
    pub fn new(plant: Plant, controller: Box<dyn Controller>, cfg: &StepConfig, t0_s: f64) -> Result<Self> {
        cfg.validate()?;
        let learn = cfg.observer.gain_walk_per_s > 0.0;
        let main = if learn { ObserverConfig { gain_walk_per_s: 0.0, ..cfg.observer.clone() } } else { cfg.observer.clone() };
        // the commands compensate the dry friction, so the observers see
        // a plant without it, told each command without its compensation
        let friction = plant.params;
        let plant = Plant::new(Params { cart_coulomb_n: 0.0, cart_stiction_n: 0.0, ..plant.params })?;
        Ok(Self {
            observer: Observer::new(plant, main)?,
            gain_learner: learn.then(|| Observer::new(plant, cfg.dither.learner(&cfg.observer))).transpose()?,
            controller,
            supervisor: Supervisor::new(cfg.safety.clone(), t0_s)?,
            dither: cfg.dither,
            last_tick_s: None,
            last_dt_s: FIRST_TICK_DT_S,
            last_angle_arrival_s: None,
            x_observed: false,
            friction,
            drive: None,
        })
    }

    /// The cart's motor drive, as its driver turns forces into power
    /// (its motor model and the battery it last read; None for a cart that
    /// takes forces). A drive delivers what its battery can drive against
    /// the motors' back-EMF: where that is not the command, the observers
    /// are told the force it delivers at the command's hold velocity. In a
    /// push's recovery at 7.4 V, told 20 N where 0.2 m/s leaves an NXT pair
    /// 14 N, an observer predicts the cart faster than it is until the
    /// readings catch up; and a cart that outruns its motors is braked
    /// harder than any command asks (full power against 1.4 m/s brakes
    /// with 54 N where −20 N was asked).
    pub fn set_drive(&mut self, drive: Option<MotorDrive>) {
        self.drive = drive;
    }

    /// The observer (for its statistics and estimates).
    pub fn observer(&self) -> &Observer {
        &self.observer
    }

    /// The observer, to take its fault events and innovations
    /// ([`Observer::take_events`], [`Observer::take_innovations`]).
    pub fn observer_mut(&mut self) -> &mut Observer {
        &mut self.observer
    }

    /// A reading that arrived at `arrived_s` (the loop's time), describing
    /// the time in its stamp. An invalid reading (NaN, negative noise) is an
    /// error and is not applied.
    pub fn on_measurement(&mut self, r: SensorReading, arrived_s: f64) -> Result<()> {
        self.observer.on_reading(r)?;
        if let Some(l) = self.gain_learner.as_mut().filter(|_| !matches!(r.reading, Reading::Encoder { .. })) {
            l.on_reading(r)?;
        }
        if r.reading.measures_angle() {
            self.last_angle_arrival_s = Some(self.last_angle_arrival_s.map_or(arrived_s, |t| t.max(arrived_s)));
        }
        if matches!(r.reading, Reading::Camera { x_m: Some(_), .. } | Reading::Encoder { .. } | Reading::FullState(_)) {
            self.x_observed = true;
        }
        Ok(())
    }

    /// The control tick at `now_s`: the command, or the reason to stop.
    pub fn on_tick(&mut self, now_s: f64) -> Tick {
        if let Some(r) = self.supervisor.stopped() {
            return Tick::Stop(r.clone());
        }
        let estimate = self.observer.estimate(now_s);
        // with a gain learner, the gain is its, not the main observer's held 1
        let estimate = match self.learnt_gain(now_s) {
            Some(k) => estimate.map(|e| ObservedState { actuator_gain: k, ..e }),
            None => estimate,
        };
        let inputs = SafetyInputs {
            now_s,
            theta_rad: estimate.map(|e| e.state.theta_rad),
            x_m: estimate.filter(|_| self.x_observed).map(|e| e.state.x_m),
            last_angle_arrival_s: self.last_angle_arrival_s,
        };
        if let Some(r) = self.supervisor.check(&inputs) {
            let r = r.clone();
            self.command(now_s, 0.0, 0.0);
            return Tick::Stop(r);
        }
        let dt = self.last_tick_s.map_or(FIRST_TICK_DT_S, |t| (now_s - t).max(1e-6));
        self.last_tick_s = Some(now_s);
        // the command acts `actuator_delay_s` from now: the controller acts
        // on the state then, predicted through the commands still on their
        // way (the same as now's without a delay)
        let delay = self.observer.config().actuator_delay_s;
        let acting = if delay > 0.0 { self.observer.estimate(now_s + delay) } else { estimate };
        let mut dither = 0.0;
        // the dry friction's compensation at the velocity the command meets
        let friction = acting.map_or(0.0, |e| self.friction.dry_friction_smoothed_n(e.state.v_m_s, COULOMB_COMPENSATION_M_S));
        let command = match acting {
            Some(e) => {
                let s = e.state;
                let known = self.x_observed;
                let m = Measurement {
                    t_s: now_s,
                    theta_rad: s.theta_rad,
                    omega_rad_s: Some(s.omega_rad_s),
                    x_m: known.then_some(s.x_m),
                    v_m_s: known.then_some(s.v_m_s),
                };
                dither = self.dither.at(now_s);
                let c = self.controller.update(&m, dt);
                Command { force_n: c.force_n + dither, ..c }
            }
            None => Command { force_n: 0.0, gains: None },
        };
        let command = if command.force_n.is_finite() { command } else { Command { force_n: 0.0, ..command } };
        self.last_dt_s = dt;
        let friction = if friction.is_finite() { friction } else { 0.0 };
        // a controller that asks for its force as at standstill holds it at 0 m/s
        let compensates = self.controller.compensates_back_emf();
        let at_rest = |v: Option<f64>| if compensates { v } else { v.map(|_| 0.0) };
        let mut hold_velocity_m_s = at_rest(self.command(now_s, command.force_n, dither));
        let mut told_n = command.force_n;
        if let (Some(d), Some(v)) = (self.drive, hold_velocity_m_s) {
            if let Some((f, v)) = self.drive_limit(now_s, &d, command.force_n, friction, dither, v) {
                (told_n, hold_velocity_m_s) = (f, at_rest(v));
            }
        }
        let command = Command { force_n: command.force_n + friction, ..command };
        Tick::Command(ControlOutput { t_s: now_s, estimate, command, hold_velocity_m_s, delivered_n: told_n + friction })
    }

    /// A command `force_n` (its friction compensation `friction_n` on top)
    /// that `drive` cannot deliver at `v1`, its hold velocity: the force it
    /// does deliver, told the observers in its place, and that force's own
    /// hold velocity. None if the drive delivers the command.
    ///
    /// The force held sets the velocity it is held at, and the back-EMF
    /// there the most the drive delivers: 20 N held 5 ms from 0.3 m/s at
    /// 7.4 V reaches 0.39 m/s, where an NXT pair delivers 1 N, while 1 N
    /// held leaves it 8 N. Over a tick the hold velocity is affine in the
    /// force, and the drive's most affine in the velocity (the motors'
    /// back-EMF damping): the force told is where the two meet, found from
    /// one more prediction.
    fn drive_limit(&mut self, t_s: f64, drive: &MotorDrive, force_n: f64, friction_n: f64, dither_n: f64, v1: f64) -> Option<(f64, Option<f64>)> {
        let most = |v: f64| drive.delivered_n(force_n + friction_n, v) - friction_n;
        let f1 = most(v1);
        if !f1.is_finite() || (f1 - force_n).abs() <= 1e-9 {
            return None;
        }
        let Some(v2) = self.command(t_s, f1, dither_n) else { return Some((f1, None)) };
        // the hold velocity's slope in the force, and the drive's in the velocity
        let slope_v = (v2 - v1) / (f1 - force_n);
        let slope_f = drive.motor.force_n(0.0, 1.0);
        let met = (f1 - slope_f * slope_v * force_n) / (1.0 - slope_f * slope_v);
        let (lo, hi) = if f1 < force_n { (f1, force_n) } else { (force_n, f1) };
        let told = if met.is_finite() && slope_v >= 0.0 { met.clamp(lo, hi) } else { f1 };
        Some((told, self.command(t_s, told, dither_n)))
    }

    /// The gain learner's actuator gain at `t_s` (None without one; 1
    /// before its first reading).
    fn learnt_gain(&self, t_s: f64) -> Option<f64> {
        self.gain_learner.as_ref().map(|l| l.estimate(t_s).map_or(1.0, |e| e.actuator_gain))
    }

    /// Tells the observers a command and returns its hold velocity: the
    /// gain learner the command as sent (with a dither, informed by the
    /// dither alone), the main observer the command times the gain learnt so
    /// far.
    fn command(&mut self, t_s: f64, force_n: f64, dither_n: f64) -> Option<f64> {
        if let Some(l) = self.gain_learner.as_mut() {
            let probe_n = (self.dither.amplitude_n > 0.0).then_some(dither_n);
            l.on_sent(t_s, Sent { force_n, probe_n });
        }
        let k = self.learnt_gain(t_s).unwrap_or(1.0);
        self.observer.on_command(t_s, k * force_n);
        self.hold_velocity(t_s)
    }

    /// The velocity halfway through the hold of a command sent at `t_s`,
    /// which acts from `t_s` plus the actuator's delay.
    fn hold_velocity(&self, t_s: f64) -> Option<f64> {
        let mid = t_s + self.observer.config().actuator_delay_s + 0.5 * self.last_dt_s;
        self.observer.estimate(mid).map(|e| e.state.v_m_s).filter(|v| v.is_finite())
    }

    /// Stops for an outside reason (signal, error, end of stream, duration),
    /// unless already stopped; returns the reason in force.
    pub fn trip(&mut self, reason: StopReason) -> &StopReason {
        self.supervisor.trip(reason)
    }

    /// The reason, once stopped.
    pub fn stopped(&self) -> Option<&StopReason> {
        self.supervisor.stopped()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
    use crate::plant::{Params, State};

    fn step(safety: SafetyConfig) -> ControlStep {
        let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        ControlStep::new(Plant::new(Params::paper()).unwrap(), Box::new(pd), &StepConfig { safety, ..StepConfig::default() }, 0.0).unwrap()
    }

    fn full(t: f64, s: State) -> SensorReading {
        SensorReading::at(t, Reading::FullState(s))
    }

    #[test]
    fn no_force_before_the_first_angle_reading_then_the_controller_acts() {
        let mut s = step(SafetyConfig::default());
        let Tick::Command(out) = s.on_tick(0.0) else { panic!("stopped") };
        assert_eq!(out.command.force_n, 0.0);
        assert!(out.estimate.is_none());
        s.on_measurement(full(0.01, State::at_angle(0.05)), 0.01).unwrap();
        let Tick::Command(out) = s.on_tick(0.01) else { panic!("stopped") };
        // F = Kp·(θ − θ_ref) at rest: direct-acting, toward the lean
        assert!((out.command.force_n - PAPER_PD.kp * 0.05).abs() < 0.5, "{}", out.command.force_n);
    }

    #[test]
    fn each_safety_limit_stops_and_stays_stopped() {
        let mut s = step(SafetyConfig::default());
        s.on_measurement(full(0.0, State::at_angle(0.7)), 0.0).unwrap();
        assert!(matches!(s.on_tick(0.0), Tick::Stop(StopReason::ThetaLimit { .. })));
        s.on_measurement(full(0.01, State::at_angle(0.0)), 0.01).unwrap();
        assert!(matches!(s.on_tick(0.01), Tick::Stop(StopReason::ThetaLimit { .. })), "latched");

        let mut s = step(SafetyConfig::default());
        s.on_measurement(full(0.0, State { x_m: 0.5, ..State::default() }), 0.0).unwrap();
        assert!(matches!(s.on_tick(0.0), Tick::Stop(StopReason::TrackLimit { .. })));

        let mut s = step(SafetyConfig::default());
        s.on_measurement(full(0.0, State::default()), 0.0).unwrap();
        assert!(matches!(s.on_tick(0.2), Tick::Command(_)));
        assert!(matches!(s.on_tick(0.3), Tick::Stop(StopReason::Watchdog { .. })), "no angle reading for 300 ms");

        let mut s = step(SafetyConfig::default());
        s.trip(StopReason::Signal);
        assert_eq!(s.on_tick(0.0), Tick::Stop(StopReason::Signal));
    }

    #[test]
    fn an_encoder_reading_does_not_feed_the_watchdog() {
        let mut s = step(SafetyConfig::default());
        s.on_measurement(full(0.0, State::default()), 0.0).unwrap();
        for k in 1..40 {
            let t = k as f64 * 0.01;
            s.on_measurement(SensorReading::at(t, Reading::Encoder { x_m: 0.0, step_m: 1e-3 }), t).unwrap();
            if let Tick::Stop(r) = s.on_tick(t) {
                assert!(matches!(r, StopReason::Watchdog { .. }));
                assert!(t > 0.25);
                return;
            }
        }
        panic!("the watchdog never fired");
    }

    /// The velocity a motor driver compensates its back-EMF at is the
    /// observer's halfway through the tick, through the tick's own force.
    #[test]
    fn the_hold_velocity_is_predicted_through_the_command_sent() {
        let plant = Plant::new(Params::paper()).unwrap();
        let mut s = step(SafetyConfig::default());
        let at_rest = State::at_angle(0.05);
        s.on_measurement(full(0.0, at_rest), 0.0).unwrap();
        let Tick::Command(out) = s.on_tick(0.0) else { panic!("stopped") };
        let force = out.command.force_n;
        assert!(force.abs() > 1.0, "{force}");
        // from rest, half the first tick (10 ms) under the force
        let want = plant.accelerations(&at_rest, force).0 * 0.005;
        let got = out.hold_velocity_m_s.unwrap();
        assert!((got - want).abs() < 0.02 * want.abs(), "{got} against {want} m/s");
    }

    /// A plant with dry friction: each command carries its compensation at
    /// the velocity the command meets, and the observer, told the
    /// controller's force alone, predicts a plant without the friction.
    #[test]
    fn a_plant_with_dry_friction_has_it_compensated_in_each_command() {
        let mut params = Params::paper();
        params.cart_coulomb_n = 1.4;
        let pd = || PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let cfg = StepConfig::default();
        let mut dry = ControlStep::new(Plant::new(params).unwrap(), Box::new(pd()), &cfg, 0.0).unwrap();
        let mut plain = ControlStep::new(Plant::new(Params::paper()).unwrap(), Box::new(pd()), &cfg, 0.0).unwrap();
        // the rod leaning, the cart moving at 0.1 m/s
        let moving = State { v_m_s: 0.1, ..State::at_angle(0.05) };
        for s in [&mut dry, &mut plain] {
            s.on_measurement(full(0.0, moving), 0.0).unwrap();
        }
        let (Tick::Command(a), Tick::Command(b)) = (dry.on_tick(0.0), plain.on_tick(0.0)) else { panic!("stopped") };
        let v = a.estimate.unwrap().state.v_m_s;
        let want = 1.4 * (v / COULOMB_COMPENSATION_M_S).tanh();
        assert!(want > 1.3 && (a.command.force_n - b.command.force_n - want).abs() < 1e-9, "{} against {} + {want}", a.command.force_n, b.command.force_n);
        // the same prediction: the observers saw the same plant and force
        assert_eq!(a.hold_velocity_m_s, b.hold_velocity_m_s);
        // before any reading there is no velocity, and nothing to compensate
        let mut fresh = ControlStep::new(Plant::new(params).unwrap(), Box::new(pd()), &cfg, 0.0).unwrap();
        let Tick::Command(first) = fresh.on_tick(0.0) else { panic!("stopped") };
        assert_eq!(first.command.force_n, 0.0);
        // a static friction of 2.8 N: near rest the compensation follows its
        // Stribeck curve, at speed the sliding friction alone
        let sticky = Params { cart_stiction_n: 2.8, ..params };
        for (v0, more) in [(0.004, true), (0.5, false)] {
            let mut s = ControlStep::new(Plant::new(sticky).unwrap(), Box::new(pd()), &cfg, 0.0).unwrap();
            let mut d = ControlStep::new(Plant::new(params).unwrap(), Box::new(pd()), &cfg, 0.0).unwrap();
            let slow = State { v_m_s: v0, ..State::at_angle(0.05) };
            for s in [&mut s, &mut d] {
                s.on_measurement(full(0.0, slow), 0.0).unwrap();
            }
            let (Tick::Command(a), Tick::Command(b)) = (s.on_tick(0.0), d.on_tick(0.0)) else { panic!("stopped") };
            let v = a.estimate.unwrap().state.v_m_s;
            let want = sticky.dry_friction_smoothed_n(v, COULOMB_COMPENSATION_M_S) - params.dry_friction_smoothed_n(v, COULOMB_COMPENSATION_M_S);
            assert!((a.command.force_n - b.command.force_n - want).abs() < 1e-9 && (want > 0.2) == more, "{v} m/s: {} against {} + {want}", a.command.force_n, b.command.force_n);
            assert_eq!(a.hold_velocity_m_s, b.hold_velocity_m_s, "the observers see neither");
        }
    }

    /// With a motor drive, the observers are told what the drive delivers:
    /// the command while the battery can drive it, and what the battery
    /// drives against the back-EMF once it cannot.
    #[test]
    fn with_a_motor_drive_the_observer_is_told_the_force_the_battery_can_deliver() {
        let drive = MotorDrive::ideal(crate::plant::MotorModel::nxt_pair(), 7.4);
        let mut plain = step(SafetyConfig::default());
        let mut driven = step(SafetyConfig::default());
        driven.set_drive(Some(drive));
        // leaning 1°, the cart at rest: a few newtons, well inside the drive
        for s in [&mut plain, &mut driven] {
            s.on_measurement(full(0.0, State::at_angle(0.0175)), 0.0).unwrap();
        }
        let (Tick::Command(a), Tick::Command(b)) = (plain.on_tick(0.0), driven.on_tick(0.0)) else { panic!("stopped") };
        assert_eq!(a.command, b.command, "the command is the controller's");
        assert_eq!(a.delivered_n, a.command.force_n, "without a drive, the command is told");
        assert!((b.delivered_n - b.command.force_n).abs() < 1e-9 && b.hold_velocity_m_s == a.hold_velocity_m_s, "{} against {}", b.delivered_n, b.command.force_n);

        // leaning 20° while the cart already runs under it at 0.3 m/s: the
        // controller asks its 20 N limit, which 7.4 V cannot drive there
        let (mut plain, mut driven) = (step(SafetyConfig::default()), step(SafetyConfig::default()));
        driven.set_drive(Some(drive));
        let running = State { v_m_s: 0.3, ..State::at_angle(0.35) };
        for s in [&mut plain, &mut driven] {
            s.on_measurement(full(0.0, running), 0.0).unwrap();
        }
        let (Tick::Command(a), Tick::Command(b)) = (plain.on_tick(0.0), driven.on_tick(0.0)) else { panic!("stopped") };
        assert_eq!(b.command.force_n, DEFAULT_FORCE_LIMIT_N);
        let v = b.hold_velocity_m_s.unwrap();
        // the force told is what the battery drives at the velocity that
        // force itself gives
        let most = drive.motor.force_n(7.4, v);
        assert!((b.delivered_n - most).abs() < 0.01 && most < 0.6 * DEFAULT_FORCE_LIMIT_N, "told {} N, the battery drives {most} N at {v} m/s", b.delivered_n);
        // and the observer predicts the cart through that force: slower
        let (va, vb) = (a.hold_velocity_m_s.unwrap(), v);
        let dv = |f: f64| Plant::new(Params::paper()).unwrap().accelerations(&running, f).0 * 0.005;
        assert!(vb < va && ((va - vb) - (dv(a.delivered_n) - dv(b.delivered_n))).abs() < 0.1 * (va - vb), "{va} against {vb} m/s");
    }

    /// With a command delay, the controller acts on the state the command
    /// will meet, and the hold velocity is the one while it is in force.
    /// Told the delay, a loop over a 40 ms link had fallen in 3 s (`live`
    /// over `nxt:sim?delay_ms=40`): its back-EMF was compensated at the
    /// velocity before the command acted.
    #[test]
    fn with_a_command_delay_the_step_acts_on_the_state_the_command_meets() {
        let plant = Plant::new(Params::paper()).unwrap();
        let pd = || PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let observer = ObserverConfig { actuator_delay_s: 0.04, ..ObserverConfig::default() };
        let mut s = ControlStep::new(plant, Box::new(pd()), &StepConfig { observer: observer.clone(), ..StepConfig::default() }, 0.0).unwrap();
        // the rod leaning, and 10 N sent 30 ms ago, still on its way
        let at_rest = State::at_angle(0.05);
        s.on_measurement(full(0.0, at_rest), 0.0).unwrap();
        s.command(0.0, 10.0, 0.0);
        let Tick::Command(out) = s.on_tick(0.03) else { panic!("stopped") };
        // the state at the tick, then as the tick's command will meet it:
        // the 10 N acting from 40 ms for 30 ms
        let now = out.estimate.unwrap();
        let mut unforced = ControlStep::new(plant, Box::new(pd()), &StepConfig { observer: observer.clone(), ..StepConfig::default() }, 0.0).unwrap();
        unforced.on_measurement(full(0.0, at_rest), 0.0).unwrap();
        assert_eq!(now.state, unforced.observer().estimate(0.03).unwrap().state, "nothing acts before 40 ms");
        let met = s.observer().estimate(0.07).unwrap().state;
        let mut fresh = ControlStep::new(plant, Box::new(pd()), &StepConfig::default(), 0.0).unwrap();
        fresh.on_measurement(full(0.03, met), 0.03).unwrap();
        let Tick::Command(want) = fresh.on_tick(0.03) else { panic!("stopped") };
        assert!((out.command.force_n - want.command.force_n).abs() < 1e-6 * want.command.force_n.abs().max(1.0), "{} against {}", out.command.force_n, want.command.force_n);
        // held from 70 ms: its middle, 75 ms, under 30 ms of 10 N and 5 ms of the tick's own
        let hold = out.hold_velocity_m_s.unwrap();
        let want = s.observer().estimate(0.075).unwrap().state.v_m_s;
        assert!(hold == want && hold > 0.1, "{hold} against {want} m/s");
    }

    #[test]
    fn invalid_limits_refuse_to_build_a_step() {
        let pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, None).unwrap();
        let cfg = StepConfig { safety: SafetyConfig { theta_limit_rad: f64::INFINITY, ..SafetyConfig::default() }, ..StepConfig::default() };
        assert!(ControlStep::new(Plant::new(Params::paper()).unwrap(), Box::new(pd), &cfg, 0.0).is_err());
    }

    #[test]
    fn a_dither_is_a_fair_held_square_wave_added_to_the_command_once_there_is_an_estimate() {
        let d = Dither { amplitude_n: 0.3, hold_s: 0.02, seed: 7 };
        let holds: Vec<f64> = (0..1000).map(|i| d.at(i as f64 * 0.02 + 0.01)).collect();
        assert!(holds.iter().all(|&f| f == 0.3 || f == -0.3));
        let positive = holds.iter().filter(|&&f| f > 0.0).count();
        assert!((450..=550).contains(&positive), "{positive} of 1000 positive");
        // held through each 20 ms, and the same for the same seed
        assert!((0..1000).all(|i| d.at(i as f64 * 0.02 + 0.001) == d.at(i as f64 * 0.02 + 0.019)));
        assert_ne!(holds, (0..1000).map(|i| Dither { seed: 8, ..d }.at(i as f64 * 0.02 + 0.01)).collect::<Vec<_>>(), "another seed, another sequence");
        assert_eq!(Dither::default().at(1.0), 0.0, "off by default");

        // through a step: the controller's command plus the dither
        let pd = || PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let plant = Plant::new(Params::paper()).unwrap();
        let mut plain = ControlStep::new(plant, Box::new(pd()), &StepConfig::default(), 0.0).unwrap();
        let mut dithered = ControlStep::new(plant, Box::new(pd()), &StepConfig { dither: d, ..StepConfig::default() }, 0.0).unwrap();
        let Tick::Command(before) = dithered.on_tick(0.0) else { panic!("stopped") };
        assert_eq!(before.command.force_n, 0.0, "nothing before an estimate");
        for s in [&mut plain, &mut dithered] {
            s.on_measurement(full(0.01, State::at_angle(0.05)), 0.01).unwrap();
        }
        let (Tick::Command(a), Tick::Command(b)) = (plain.on_tick(0.01), dithered.on_tick(0.01)) else { panic!("stopped") };
        assert!((b.command.force_n - a.command.force_n - d.at(0.01)).abs() < 1e-12, "{} against {}", b.command.force_n, a.command.force_n);
        let bad = StepConfig { dither: Dither { hold_s: 0.0, ..d }, ..StepConfig::default() };
        assert!(ControlStep::new(plant, Box::new(pd()), &bad, 0.0).is_err());
    }
}
