//! Closed- and open-loop simulation: RK4 physics at a fine step, the
//! controller at its own rate, and a zero-order hold on the force between
//! controller ticks.

use crate::controller::Command;
use crate::error::{ControlError, Result};
use crate::faults::{FaultEvent, Innovation};
use crate::observer::{ObservedState, Reading, SensorReading};
use crate::physics::{Drive, Physics};
use crate::plant::{Plant, State};
use crate::sensor::Sensor;
use crate::session::{LoopEvent, LoopSession};
use crate::step::Tick;

/// A force disturbance applied to the cart.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DisturbanceKind {
    /// An impulse of this many N·s, spread over one physics step.
    Impulse {
        /// Impulse, N·s (signed along +X).
        n_s: f64,
    },
    /// A constant force from the start time on.
    Step {
        /// Force, N (signed along +X).
        force_n: f64,
    },
}

/// A disturbance and the time it starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// What is applied.
    pub kind: DisturbanceKind,
    /// When it starts, s.
    pub at_s: f64,
}

impl Disturbance {
    /// The disturbance force during the physics step `[t, t + dt)`.
    pub fn force_n(&self, t_s: f64, dt_s: f64) -> f64 {
        // Half a step of tolerance keeps the impulse on exactly one step.
        let starts = t_s + 0.5 * dt_s >= self.at_s;
        match self.kind {
            DisturbanceKind::Impulse { n_s } if starts && t_s + 0.5 * dt_s < self.at_s + dt_s => n_s / dt_s,
            DisturbanceKind::Step { force_n } if starts => force_n,
            _ => 0.0,
        }
    }
}

/// Default physics step, s: 1 ms keeps RK4's error far below any sensor's
/// resolution at a cost of 4 plant evaluations per ms.
pub const DEFAULT_PHYSICS_DT_S: f64 = 1e-3;
/// Default controller rate, Hz: the NXT's practical 10 ms loop.
pub const DEFAULT_CONTROL_RATE_HZ: f64 = 100.0;
/// Half-length of the track used by the balance criterion when the plant
/// has none, m (a 2 m rail).
pub const DEFAULT_TRACK_HALF_LENGTH_M: f64 = 1.0;
/// |θ| beyond which a run counts as fallen, rad (45°, interfaces.md §4).
pub const FALLEN_THETA_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Configuration of a simulation run.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Physics step, s. Smaller is more exact and slower; must divide the
    /// control period well (it is rounded to a whole number of steps).
    /// Default [`DEFAULT_PHYSICS_DT_S`].
    pub physics_dt_s: f64,
    /// Controller rate, Hz. Default [`DEFAULT_CONTROL_RATE_HZ`].
    pub control_rate_hz: f64,
    /// Simulated duration, s (> 0).
    pub duration_s: f64,
    /// Initial state. Default: at rest, upright.
    pub initial: State,
    /// Disturbances, in any order.
    pub disturbances: Vec<Disturbance>,
    /// The force the cart gets per force commanded (a sagging battery, a
    /// weaker motor). Default 1.
    pub actuator_gain: f64,
    /// A motor driver between the command and the cart: the force becomes a
    /// whole percent of its battery, with the back-EMF at the loop's hold
    /// velocity, and the motors deliver what that gives at the true
    /// velocity (times `actuator_gain`). None: the force itself (times
    /// `actuator_gain`).
    pub drive: Option<crate::plant::MotorDrive>,
    /// From a command to its force acting on the cart, s (a link's one-way
    /// delay): each tick's command, and its driver's power, act from this
    /// long after the tick; nothing acts before the first one does.
    /// Default 0.
    pub command_delay_s: f64,
}

/// The longest command delay simulated, s.
pub const MAX_COMMAND_DELAY_S: f64 = 0.5;
/// [`MAX_COMMAND_DELAY_S`] as a range, for errors.
const MAX_COMMAND_DELAY_RANGE: &str = "[0, 0.5] s";

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_dt_s: DEFAULT_PHYSICS_DT_S,
            control_rate_hz: DEFAULT_CONTROL_RATE_HZ,
            duration_s: 10.0,
            initial: State::default(),
            disturbances: Vec::new(),
            actuator_gain: 1.0,
            drive: None,
            command_delay_s: 0.0,
        }
    }
}

impl SimConfig {
    /// Checks the duration, steps and initial state.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(ControlError::BadConfig { what: "simulation", reason });
        let positive = |v: f64| v > 0.0 && v.is_finite();
        let check = |field, value: f64, allowed, ok| pendulum_limits::check("simulation", field, value, allowed, ok);
        check("duration_s", self.duration_s, "(0, ∞) s", positive(self.duration_s))?;
        check("physics_dt_s", self.physics_dt_s, "(0, ∞) s", positive(self.physics_dt_s))?;
        check("control_rate_hz", self.control_rate_hz, "(0, ∞) Hz", positive(self.control_rate_hz))?;
        check("actuator_gain", self.actuator_gain, "(0, ∞)", positive(self.actuator_gain))?;
        check("command_delay_s", self.command_delay_s, MAX_COMMAND_DELAY_RANGE, self.command_delay_s >= 0.0 && self.command_delay_s <= MAX_COMMAND_DELAY_S)?;
        if 1.0 / self.control_rate_hz < self.physics_dt_s {
            return bad("control period is shorter than the physics step".into());
        }
        if (self.duration_s / (self.physics_dt_s * self.substeps() as f64)).round() < 1.0 {
            return bad(format!("duration {} s is shorter than one control period ({} s)", self.duration_s, 1.0 / self.control_rate_hz));
        }
        if let Some(d) = &self.drive {
            d.validate()?;
        }
        let s = self.initial;
        if ![s.x_m, s.v_m_s, s.theta_rad, s.omega_rad_s].iter().all(|v| v.is_finite()) {
            return bad(format!("initial state must be finite, got {s:?}"));
        }
        for d in &self.disturbances {
            let value = match d.kind {
                DisturbanceKind::Impulse { n_s } => n_s,
                DisturbanceKind::Step { force_n } => force_n,
            };
            if !(d.at_s.is_finite() && d.at_s >= 0.0 && value.is_finite()) {
                return bad(format!("bad disturbance {d:?}"));
            }
        }
        Ok(())
    }

    /// Physics steps per control tick (≥ 1).
    pub fn substeps(&self) -> usize {
        ((1.0 / self.control_rate_hz) / self.physics_dt_s).round().max(1.0) as usize
    }
}

/// One control tick of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time at the start of the tick, s.
    pub t_s: f64,
    /// True state at that time.
    pub state: State,
    /// The observer's state the controller acted on (None for an open-loop
    /// run, before the first angle reading, and once stopped).
    pub estimate: Option<ObservedState>,
    /// The newest raw θ reading (camera fit or angle sensor) applied at
    /// this tick, rad, stamped with the time it describes.
    pub reading: Option<(f64, f64)>,
    /// Force commanded for this tick (held until the next), N. Excludes
    /// disturbances; 0 once the step has stopped.
    pub command: Command,
    /// The force the loop expects the cart to get, N, where a motor drive
    /// cannot deliver the command ([`crate::step::ControlOutput::delivered_n`]);
    /// None while it can, and without a drive.
    pub delivered_n: Option<f64>,
    /// With a motor drive, the velocity its back-EMF was compensated at,
    /// m/s ([`crate::step::ControlOutput::hold_velocity_m_s`]).
    pub hold_velocity_m_s: Option<f64>,
    /// The step has stopped the motors (a safety limit tripped).
    pub stopped: bool,
}

/// Receives every sample as the run produces it (for streaming sinks).
pub trait SampleSink {
    /// Called once per control tick, in order.
    fn push(&mut self, sample: &Sample) -> Result<()>;
    /// Called after each tick's readings with the observer's tests of them
    /// and the sensors it dropped or took back. Ignored by default.
    fn observed(&mut self, innovations: &[Innovation], faults: &[FaultEvent]) -> Result<()> {
        let _ = (innovations, faults);
        Ok(())
    }
}

impl SampleSink for Vec<Sample> {
    fn push(&mut self, sample: &Sample) -> Result<()> {
        Vec::push(self, *sample);
        Ok(())
    }
}

/// Runs the plant with an optional sensor and [`LoopSession`]. With `None`
/// the force is 0 (the uncontrolled plant). Each tick the sensor's readings
/// that have arrived go to the session, whose tick gives the command held until
/// the next tick (0 N once it stops). Returns the final state.
pub fn simulate<S: Sensor + ?Sized>(plant: &Plant, cfg: &SimConfig, mut loop_: Option<(&mut S, &mut LoopSession)>, sink: &mut dyn SampleSink) -> Result<State> {
    cfg.validate()?;
    let substeps = cfg.substeps();
    let dt = cfg.physics_dt_s;
    let control_dt = dt * substeps as f64;
    let ticks = (cfg.duration_s / control_dt).round() as usize;
    let mut state = cfg.initial;
    if let Some((sensor, session)) = loop_.as_mut() {
        sensor.observe(0.0, &state);
        // the driver knows its battery's voltage, not its resistance
        session.set_drive(cfg.drive.map(|d| crate::plant::MotorDrive::ideal(d.motor, d.battery.open_v)));
    }
    let mut readings: Vec<SensorReading> = Vec::new();
    // the commands on their way act in the physics when they arrive
    let mut physics = Physics::new(*plant, state, 0.0, cfg.actuator_gain);
    for k in 0..ticks {
        let t = k as f64 * control_dt;
        let mut sample = Sample { t_s: t, state, estimate: None, reading: None, command: Command { force_n: 0.0, gains: None }, delivered_n: None, hold_velocity_m_s: None, stopped: false };
        // the velocity a motor driver compensates the back-EMF at
        let mut hold_v = None;
        if let Some((sensor, session)) = loop_.as_mut() {
            readings.clear();
            sensor.poll(t, &state, &mut readings);
            for r in &readings {
                session.handle_reading(*r, t)?;
            }
            session.handle_timeout(t);
            let (mut innovations, mut faults) = (Vec::new(), Vec::new());
            while let Some(event) = session.poll_event() {
                match event {
                    LoopEvent::Reading { reading: r, .. } => match r.reading {
                        Reading::Camera { theta_rad, .. } | Reading::AngleSensor { theta_rad, .. } => sample.reading = Some((r.t_s, theta_rad)),
                        Reading::FullState(s) => sample.reading = Some((r.t_s, s.theta_rad)),
                        Reading::Encoder { .. } | Reading::Gyro { .. } => {}
                    },
                    LoopEvent::Innovation(i) => innovations.push(i),
                    LoopEvent::Fault(f) => faults.push(f),
                    LoopEvent::Command(out) => {
                        sample.estimate = out.estimate;
                        sample.command = out.command;
                        sample.delivered_n = out.delivered();
                        hold_v = out.hold_velocity_m_s;
                        sample.hold_velocity_m_s = hold_v.filter(|_| cfg.drive.is_some());
                    }
                    LoopEvent::CartReading { .. } | LoopEvent::Stopped { .. } => {}
                }
            }
            sample.stopped = matches!(session.poll_command(), Some(Tick::Stop(_)));
            if !innovations.is_empty() || !faults.is_empty() {
                sink.observed(&innovations, &faults)?;
            }
        }
        sink.push(&sample)?;
        let force = sample.command.force_n;
        // a driver's power for the tick (0 once stopped: the motors shorted, braking)
        let drive = match cfg.drive {
            Some(d) => {
                let (volts, source_ohm) = d.volts(force, hold_v.unwrap_or(0.0));
                Drive::Motors { model: d.motor, volts, source_ohm }
            }
            None => Drive::Force(force),
        };
        physics.set_drive_at(t + cfg.command_delay_s, drive);
        for j in 0..substeps {
            let ts = t + j as f64 * dt;
            let disturbance: f64 = cfg.disturbances.iter().map(|d| d.force_n(ts, dt)).sum();
            physics.step(ts, dt, disturbance, false, true);
            state = physics.state();
            if let Some((sensor, _)) = loop_.as_mut() {
                sensor.observe(ts + dt, &state);
            }
        }
    }
    Ok(state)
}

/// The paper's analysis: its transfer function Θ(s)/F(s) as the plant.
///
/// The linearised model is integrated (RK4, zero-order hold) with the
/// controller acting on θ and ω alone, exactly and at once (an ideal
/// sensor, no observer, no position loop: Θ(s)/F(s) has no x in it). The
/// cart's x is the integral of v, reported but never fed back.
pub fn simulate_linear(ss: &crate::linear::StateSpace, cfg: &SimConfig, controller: &mut dyn crate::controller::Controller, sink: &mut dyn SampleSink) -> Result<State> {
    cfg.validate()?;
    let substeps = cfg.substeps();
    let dt = cfg.physics_dt_s;
    let control_dt = dt * substeps as f64;
    let ticks = (cfg.duration_s / control_dt).round() as usize;
    let s0 = cfg.initial;
    let mut z = nalgebra::Vector4::new(s0.x_m, s0.v_m_s, s0.theta_rad, s0.omega_rad_s);
    let state = |z: &nalgebra::Vector4<f64>| State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] };
    for k in 0..ticks {
        let t = k as f64 * control_dt;
        let st = state(&z);
        let m = crate::controller::Measurement { t_s: t, theta_rad: st.theta_rad, omega_rad_s: Some(st.omega_rad_s), x_m: None, v_m_s: None };
        let command = controller.update(&m, control_dt);
        let estimate = ObservedState { t_s: t, state: st, bias_n: 0.0, actuator_gain: 1.0, theta_std_rad: 0.0, horizon_s: 0.0 };
        sink.push(&Sample { t_s: t, state: st, estimate: Some(estimate), reading: Some((t, st.theta_rad)), command, delivered_n: None, hold_velocity_m_s: None, stopped: false })?;
        for j in 0..substeps {
            let ts = t + j as f64 * dt;
            let f = command.force_n + cfg.disturbances.iter().map(|d| d.force_n(ts, dt)).sum::<f64>();
            let deriv = |z: &nalgebra::Vector4<f64>| ss.a * z + ss.b * f;
            let k1 = deriv(&z);
            let k2 = deriv(&(z + 0.5 * dt * k1));
            let k3 = deriv(&(z + 0.5 * dt * k2));
            let k4 = deriv(&(z + dt * k3));
            z += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
    }
    Ok(state(&z))
}

/// The safety limits of a simulated run: the fall criterion's 45° and the
/// track's half-length, and a 0.5 s watchdog. A stop zeroes the force for
/// the rest of the run, which then falls, as a real cart would.
pub fn sim_safety(track_half_length_m: f64) -> crate::safety::SafetyConfig {
    crate::safety::SafetyConfig { theta_limit_rad: FALLEN_THETA_RAD, track_limit_m: track_half_length_m, watchdog_s: 0.5 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
    use crate::step::StepConfig;
    use crate::linear::linearise;
    use crate::plant::Params;
    use crate::sensor::IdealSensor;
    use nalgebra::{Matrix4, Vector4};

    #[test]
    fn impulse_lands_on_one_step() {
        let d = Disturbance { kind: DisturbanceKind::Impulse { n_s: 0.5 }, at_s: 1.0 };
        let dt = 1e-3;
        let total: f64 = (0..2000).map(|k| d.force_n(k as f64 * dt, dt) * dt).sum();
        assert!((total - 0.5).abs() < 1e-12);
    }

    #[test]
    fn linear_and_nonlinear_agree_for_small_angles() {
        let p = Params::paper();
        let plant = Plant::new(p).unwrap();
        let ss = linearise(&p).unwrap();
        let theta0 = 0.5f64.to_radians();
        let cfg = SimConfig { duration_s: 0.5, initial: State::at_angle(theta0), ..SimConfig::default() };
        let mut traj = Vec::new();
        simulate::<IdealSensor>(&plant, &cfg, None, &mut traj).unwrap();
        // linear model integrated with the same RK4 step
        let mut z = Vector4::new(0.0, 0.0, theta0, 0.0);
        let a: Matrix4<f64> = ss.a;
        let dt = 1e-3;
        for (k, s) in traj.iter().enumerate() {
            if k % 10 == 0 {
                let rel = (s.state.theta_rad - z[2]).abs() / z[2].abs();
                // the nonlinearity at these angles is sin θ − θ ≈ θ³/6: θ grows to
                // ~4° in 0.5 s, so a relative gap of 1e-3 is the physics, not error.
                assert!(rel < 1e-3, "t={} nonlinear {} linear {}", s.t_s, s.state.theta_rad, z[2]);
            }
            for _ in 0..10 {
                let k1 = a * z;
                let k2 = a * (z + 0.5 * dt * k1);
                let k3 = a * (z + 0.5 * dt * k2);
                let k4 = a * (z + dt * k3);
                z += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
        }
    }

    #[test]
    fn pd_balances_paper_preset_from_five_degrees_and_recovers_from_impulse() {
        let plant = Plant::new(Params::paper()).unwrap();
        let cfg = SimConfig {
            duration_s: 10.0,
            initial: State::at_angle(5f64.to_radians()),
            disturbances: vec![Disturbance { kind: DisturbanceKind::Impulse { n_s: 0.5 }, at_s: 5.0 }],
            ..SimConfig::default()
        };
        let ctl = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let step_cfg = StepConfig { safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() };
        let mut step = LoopSession::new(plant, Box::new(ctl), &step_cfg, 0.0).unwrap();
        let mut sensor = IdealSensor;
        let mut traj = Vec::new();
        let end = simulate(&plant, &cfg, Some((&mut sensor, &mut step)), &mut traj).unwrap();
        let max_theta = traj.iter().map(|s| s.state.theta_rad.abs()).fold(0.0, f64::max);
        assert!(max_theta < 10f64.to_radians(), "{max_theta}");
        let after_impulse = traj.iter().filter(|s| s.t_s > 5.0).map(|s| s.state.theta_rad.abs()).fold(0.0, f64::max);
        assert!(after_impulse > 0.5f64.to_radians(), "the impulse must disturb the rod");
        assert!(end.theta_rad.abs() < 0.1f64.to_radians(), "recovered: {}", end.theta_rad.to_degrees());
        assert!(end.x_m.abs() < 0.2, "the position loop brings the cart back: {}", end.x_m);
    }

    #[test]
    fn on_the_papers_transfer_function_pd_drifts_and_pid_settles() {
        // Θ(s)/F(s)'s zero at s = 0: PD cannot move the closed loop's
        // negative constant term (a pole at ≈ +0.107 s⁻¹), the integral can
        use crate::controller::{Controller, PAPER_PID};
        let ss = linearise(&Params::paper()).unwrap();
        let cfg = SimConfig { duration_s: 40.0, initial: State::at_angle(5f64.to_radians()), ..SimConfig::default() };
        let run = |c: &mut dyn Controller| {
            let mut traj = Vec::new();
            simulate_linear(&ss, &cfg, c, &mut traj).unwrap();
            let at = |t: f64| traj.iter().find(|s| s.t_s >= t).unwrap().state;
            (at(20.0), at(39.9))
        };
        let mut pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, None).unwrap();
        let (mid, end) = run(&mut pd);
        // the drift grows by e^(0.107·19.9) ≈ 8.4 between 20 s and 40 s
        let growth = end.v_m_s / mid.v_m_s;
        assert!((growth - (0.107f64 * 19.9).exp()).abs() < 0.5, "growth {growth}");
        // the PID settles θ; its integral then holds the force that friction
        // takes at a constant cart speed (nothing in Θ(s)/F(s) sees x)
        let mut pid = PidBalancer::new(PAPER_PID, DEFAULT_FORCE_LIMIT_N, None).unwrap();
        let (mid, end) = run(&mut pid);
        assert!(end.theta_rad.abs() < 1e-6, "{end:?}");
        assert!((end.v_m_s - mid.v_m_s).abs() < 1e-4, "{mid:?} → {end:?}");
    }

    #[test]
    fn uncontrolled_plant_falls() {
        let plant = Plant::new(Params::paper()).unwrap();
        let cfg = SimConfig { duration_s: 3.0, initial: State::at_angle(0.05), ..SimConfig::default() };
        let mut traj = Vec::new();
        let end = simulate::<IdealSensor>(&plant, &cfg, None, &mut traj).unwrap();
        assert!(end.theta_rad.abs() > FALLEN_THETA_RAD);
        assert_eq!(traj.len(), 300);
        assert!(traj.iter().all(|s| s.command.force_n == 0.0));
    }

    #[test]
    fn a_command_delay_holds_each_force_back_and_the_told_loop_balances() {
        let plant = Plant::new(Params::paper()).unwrap();
        // the rod leaning 5°, a PD told of a 60 ms link delay (its observer
        // fed the whole state every tick): nothing moves the cart before the
        // first command arrives, and the loop balances
        let cfg = SimConfig { duration_s: 6.0, initial: State::at_angle(5f64.to_radians()), command_delay_s: 0.06, ..SimConfig::default() };
        let ctl = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let observer = crate::observer::ObserverConfig { actuator_delay_s: 0.06, ..crate::observer::ObserverConfig::default() };
        let mut step = LoopSession::new(plant, Box::new(ctl), &StepConfig { observer, safety: sim_safety(DEFAULT_TRACK_HALF_LENGTH_M), ..StepConfig::default() }, 0.0).unwrap();
        let mut traj = Vec::new();
        let end = simulate(&plant, &cfg, Some((&mut IdealSensor, &mut step)), &mut traj).unwrap();
        let free = {
            let mut t = Vec::new();
            simulate::<IdealSensor>(&plant, &SimConfig { duration_s: 0.06, ..cfg.clone() }, None, &mut t).unwrap()
        };
        let at_60ms = traj.iter().find(|s| s.t_s >= 0.06 - 1e-9).unwrap().state;
        assert!(traj[1].command.force_n.abs() > 1.0 && (at_60ms.v_m_s - free.v_m_s).abs() < 1e-12, "{at_60ms:?} against {free:?}");
        assert!(end.theta_rad.abs() < 0.2f64.to_radians(), "balanced: {end:?}");
        for d in [-0.01, f64::NAN, 1.0] {
            let cfg = SimConfig { command_delay_s: d, ..SimConfig::default() };
            assert!(simulate::<IdealSensor>(&plant, &cfg, None, &mut Vec::new()).is_err(), "{d}");
        }
    }

    #[test]
    fn bad_durations_are_rejected() {
        let plant = Plant::new(Params::paper()).unwrap();
        for d in [-1.0, 0.0, f64::NAN] {
            let cfg = SimConfig { duration_s: d, ..SimConfig::default() };
            assert!(simulate::<IdealSensor>(&plant, &cfg, None, &mut Vec::new()).is_err());
        }
        // a run shorter than one control tick would summarise nothing
        let cfg = SimConfig { duration_s: 1.0, control_rate_hz: 0.01, ..SimConfig::default() };
        assert!(simulate::<IdealSensor>(&plant, &cfg, None, &mut Vec::new()).is_err());
    }
}
