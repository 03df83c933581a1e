//! A delay-aware state observer for the cart-pole.
//!
//! An extended Kalman filter on (x, v, θ, ω, b, k, e): the cart-pole's state
//! plus a slowly varying force bias b (friction the model lacks, a mounting
//! offset), the actuator gain k (held at 1 unless it is let learn) and the
//! encoder's error e (its offset to the world's x, refined against the
//! camera's x after the first reading sets it). It propagates with the
//! nonlinear plant of [`crate::plant`] (RK4 for the mean, the numerical
//! Jacobian for the covariance) and with the history of commanded forces,
//! and fuses [`SensorReading`]s stamped with the time they describe:
//! - the camera's θ and x at mid-exposure, with the fit's covariance;
//! - the cart encoder's x and the angle sensor's θ, both quantised (the
//!   rounding error enters as uniform noise, step²/12);
//! - a gyro's ω;
//! - the full state (the ideal sensor of the simulator).
//!
//! A reading that is older than the newest one is not dropped: the filter
//! rewinds to the last state before it, applies it, and replays every later
//! reading through the stored commands (a ring buffer of
//! [`ObserverConfig::history_s`]). Late, out-of-order and missing frames are
//! therefore the normal case, and the estimate at a control tick is the
//! filtered state predicted to that tick through every force applied since.
//!
//! Sans-io: no clock, no device. Times are seconds on the caller's base.

use std::collections::VecDeque;

use nalgebra::{SMatrix, SVector};

use crate::error::{ControlError, Result};
pub use crate::faults::{Channel, FaultEvent, Innovation, SensorId};
use crate::faults::{Watch, READMIT_S};
use crate::plant::{Plant, State};

/// One reading of one sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    /// The camera's fit: θ and, when the rig sees the cart, x.
    Camera {
        /// θ, rad.
        theta_rad: f64,
        /// x, m, when observable.
        x_m: Option<f64>,
        /// Variance of θ, rad².
        theta_var_rad2: f64,
        /// Variance of x, m² (ignored without `x_m`).
        x_var_m2: f64,
        /// Covariance of θ and x, rad·m.
        theta_x_cov: f64,
    },
    /// A cart encoder's position, quantised to `step_m`. An encoder counts
    /// from wherever it was zeroed: the observer learns that offset to the
    /// world's x from its estimate at the first encoder reading.
    Encoder {
        /// x since the encoder was zeroed, m.
        x_m: f64,
        /// One count, m.
        step_m: f64,
    },
    /// A gyro's angular velocity.
    Gyro {
        /// ω, rad/s.
        omega_rad_s: f64,
        /// Noise standard deviation, rad/s.
        std_rad_s: f64,
    },
    /// An absolute angle sensor, quantised to `step_rad` (HiTechnic: 1°).
    AngleSensor {
        /// θ, rad.
        theta_rad: f64,
        /// One step, rad.
        step_rad: f64,
    },
    /// The whole state, exactly (the simulator's ideal sensor).
    FullState(State),
}

impl Reading {
    /// True when the reading measures θ (what the watchdog waits for).
    pub fn measures_angle(&self) -> bool {
        matches!(self, Reading::Camera { .. } | Reading::AngleSensor { .. } | Reading::FullState(_))
    }

    fn validate(&self) -> Result<()> {
        let ok = match *self {
            Reading::Camera { theta_rad, x_m, theta_var_rad2, x_var_m2, theta_x_cov } => {
                theta_rad.is_finite()
                    && theta_var_rad2 > 0.0
                    && theta_var_rad2.is_finite()
                    && x_m.is_none_or(|x| x.is_finite() && x_var_m2 > 0.0 && x_var_m2.is_finite() && theta_x_cov.is_finite())
            }
            Reading::Encoder { x_m, step_m } => x_m.is_finite() && step_m > 0.0 && step_m.is_finite(),
            Reading::Gyro { omega_rad_s, std_rad_s } => omega_rad_s.is_finite() && std_rad_s > 0.0 && std_rad_s.is_finite(),
            Reading::AngleSensor { theta_rad, step_rad } => theta_rad.is_finite() && step_rad > 0.0 && step_rad.is_finite(),
            Reading::FullState(s) => [s.x_m, s.v_m_s, s.theta_rad, s.omega_rad_s].iter().all(|v| v.is_finite()),
        };
        if ok {
            Ok(())
        } else {
            Err(ControlError::BadConfig { what: "sensor reading", reason: format!("{self:?} has a non-finite value or a non-positive noise") })
        }
    }
}

/// A reading and the time it describes (mid-exposure for a camera).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorReading {
    /// The time the reading describes, s: the best estimate of when it was
    /// sampled.
    pub t_s: f64,
    /// What was read.
    pub reading: Reading,
    /// How uncertain `t_s` is, s (a standard deviation; 0 when exact). A
    /// request/reply link knows only that the device sampled somewhere in
    /// the round trip: a sample anywhere in a window of width w around or
    /// from its stamp is off by w/√3 RMS. The observer adds the measured
    /// quantity's rate times this to the reading's noise, so a reading
    /// taken while the cart moves fast weighs less.
    pub t_std_s: f64,
}

impl SensorReading {
    /// A reading sampled exactly at `t_s`.
    pub fn at(t_s: f64, reading: Reading) -> Self {
        Self { t_s, reading, t_std_s: 0.0 }
    }

    /// A reading sampled at `t_s` within a standard deviation of `t_std_s`.
    pub fn within(t_s: f64, t_std_s: f64, reading: Reading) -> Self {
        Self { t_s, reading, t_std_s }
    }
}

/// A command as the observer is told it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    /// The force commanded, N.
    pub force_n: f64,
    /// The part of it that informs a learnt actuator gain, N; None: all of
    /// it. A force the loop does not shape (a dither) learns the gain from
    /// how the readings answer it, not from the closed loop's own force,
    /// which follows the estimate's errors. The mean is still predicted
    /// through the whole force.
    pub probe_n: Option<f64>,
}

impl Sent {
    /// A force, all of it informing the gain.
    pub fn force(force_n: f64) -> Self {
        Self { force_n, probe_n: None }
    }

    /// The force on the cart with actuator gain `gain` and force bias `bias_n`.
    fn delivered(&self, gain: f64, bias_n: f64) -> f64 {
        gain * self.force_n + bias_n
    }
}

/// The observer's knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct ObserverConfig {
    /// Unmodelled force on the cart, white, as a spectral density, N²·s.
    /// Larger follows pushes and model errors faster but passes more
    /// measurement noise into v and ω. Default [`DEFAULT_FORCE_NOISE_N2_S`].
    pub force_noise_n2_s: f64,
    /// Unmodelled angular acceleration of the rod, white, rad²/s³. Covers
    /// pivot friction and inertia errors the force noise cannot. Default
    /// [`DEFAULT_ROD_NOISE_RAD2_S3`].
    pub rod_noise_rad2_s3: f64,
    /// Random walk of the force bias, N²/s. Larger tracks a changing
    /// friction faster and lets pushes leak into the bias. Default
    /// [`DEFAULT_BIAS_WALK_N2_S`].
    pub bias_walk_n2_s: f64,
    /// How far back a late reading may be, s: the ring buffer of readings
    /// and commands spans this. It must exceed the largest latency.
    /// Default 0.5 s.
    pub history_s: f64,
    /// Longest integration step, s. Smaller is more exact and costs more per
    /// replay. Default 2 ms (the rod's time constant is 260 ms).
    pub max_step_s: f64,
    /// Delay from a command to the force acting on the cart, s (the link and
    /// the motor driver). Default 0: the simulator applies forces at once.
    pub actuator_delay_s: f64,
    /// Floor on the camera's θ standard deviation, rad: a fit's covariance
    /// from its residuals can be optimistic. Default 0.005° (the tracker's
    /// measured error on clean frames).
    pub camera_theta_floor_rad: f64,
    /// Floor on the camera's x standard deviation, m. Default 0.05 mm.
    pub camera_x_floor_m: f64,
    /// The innovation gate, in standard deviations: a channel whose residual
    /// is beyond this is not fused (see [`crate::faults`]). Default
    /// [`DEFAULT_GATE_SIGMA`]; infinity fuses everything.
    pub gate_sigma: f64,
    /// Random walk of the actuator gain k (the force delivered is k times
    /// the force commanded, plus the bias), 1/s; when > 0, k is learnt from
    /// a prior of 1 ± 0.2. 0 (the default) holds k at 1. Under an
    /// excitation the loop does not shape (an open-loop sine) k is learnt;
    /// in a balancing loop it is not (the force follows the estimate's own
    /// errors: closed-loop identification's bias, 1.14 for a true 0.82 in
    /// docs/results.md's run) unless only a dither informs it
    /// ([`Sent::probe_n`], [`crate::step::Dither`]), so no verb turns it on
    /// by default.
    pub gain_walk_per_s: f64,
    /// The least disagreement between the encoder and the camera's cart x
    /// that counts against the encoder, m: a camera's x can be off by its
    /// extrinsics' scale error, which is no slip. Default 1 cm.
    pub encoder_slip_m: f64,
    /// Random walk of the encoder's offset to the world's x, m²/s. The
    /// offset is learnt from the estimate at the first encoder reading and
    /// then refined as a state against the camera's x, so that the two
    /// sensors' standing disagreement is not read as motion (a camera frame
    /// older than the newest count, pulling x one way every frame, makes a
    /// velocity). The walk lets it follow a creeping wheel and the camera's
    /// scale error across the track; 0 makes it one constant, settled early
    /// and then fixed. Default [`DEFAULT_ENCODER_WALK_M2_S`].
    pub encoder_walk_m2_s: f64,
    /// A learnt actuator gain is held (not moved by the updates) for
    /// [`ObserverConfig::gain_quiet_s`] after any reading whose residual is
    /// beyond this many standard deviations: a push, or a fault, is a force
    /// the model lacks, and would be read as a gain. Infinity (the default)
    /// never holds it.
    pub gain_quiet_sigma: f64,
    /// How long the gain is held after such a reading, s. Default 1 s.
    pub gain_quiet_s: f64,
}

/// Default force noise density, N²·s: large enough that a 0.5 N·s push
/// shows in the next frame's innovation and is followed within a few frames.
pub const DEFAULT_FORCE_NOISE_N2_S: f64 = 0.5;
/// Default rod noise density, rad²/s³.
pub const DEFAULT_ROD_NOISE_RAD2_S3: f64 = 0.05;
/// Default bias random walk, N²/s: 0.3 N of drift in 1 s is 1 σ.
pub const DEFAULT_BIAS_WALK_N2_S: f64 = 0.1;
/// A random walk to learn the actuator gain with, 1/s: a gain that drifts
/// by 0.03 in a second is 1 σ (a battery sags over minutes).
pub const DEFAULT_GAIN_WALK_PER_S: f64 = 1e-3;
/// Default random walk of the encoder's offset, m²/s: 1 mm in 1 s is 1 σ.
pub const DEFAULT_ENCODER_WALK_M2_S: f64 = 1e-6;
/// Default innovation gate, σ: a Gaussian residual passes it but for one
/// reading in 1.7 million, and a tag fit that jumps by a few tenths of a
/// degree does not.
pub const DEFAULT_GATE_SIGMA: f64 = 5.0;

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            force_noise_n2_s: DEFAULT_FORCE_NOISE_N2_S,
            rod_noise_rad2_s3: DEFAULT_ROD_NOISE_RAD2_S3,
            bias_walk_n2_s: DEFAULT_BIAS_WALK_N2_S,
            history_s: 0.5,
            max_step_s: 2e-3,
            actuator_delay_s: 0.0,
            camera_theta_floor_rad: 0.005f64.to_radians(),
            camera_x_floor_m: 5e-5,
            gate_sigma: DEFAULT_GATE_SIGMA,
            gain_walk_per_s: 0.0,
            encoder_slip_m: 0.01,
            encoder_walk_m2_s: DEFAULT_ENCODER_WALK_M2_S,
            gain_quiet_sigma: f64::INFINITY,
            gain_quiet_s: 1.0,
        }
    }
}

impl ObserverConfig {
    /// Checks every knob: finite, noises ≥ 0, steps and history > 0.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("force_noise_n2_s", self.force_noise_n2_s, false),
            ("rod_noise_rad2_s3", self.rod_noise_rad2_s3, false),
            ("bias_walk_n2_s", self.bias_walk_n2_s, false),
            ("history_s", self.history_s, true),
            ("max_step_s", self.max_step_s, true),
            ("actuator_delay_s", self.actuator_delay_s, false),
            ("camera_theta_floor_rad", self.camera_theta_floor_rad, false),
            ("camera_x_floor_m", self.camera_x_floor_m, false),
            ("encoder_slip_m", self.encoder_slip_m, false),
            ("gain_walk_per_s", self.gain_walk_per_s, false),
            ("encoder_walk_m2_s", self.encoder_walk_m2_s, false),
            ("gain_quiet_s", self.gain_quiet_s, false),
        ];
        for (name, v, strictly) in fields {
            let ok = v.is_finite() && if strictly { v > 0.0 } else { v >= 0.0 };
            pendulum_limits::check("observer", name, v, if strictly { "(0, ∞)" } else { "[0, ∞)" }, ok)?;
        }
        // infinity fuses everything
        pendulum_limits::check("observer", "gate_sigma", self.gate_sigma, "(0, ∞]", self.gate_sigma > 0.0)?;
        pendulum_limits::check("observer", "gain_quiet_sigma", self.gain_quiet_sigma, "(0, ∞]", self.gain_quiet_sigma > 0.0)?;
        if self.actuator_delay_s >= self.history_s {
            return Err(ControlError::BadConfig { what: "observer", reason: format!("actuator_delay_s = {} must be shorter than history_s = {}", self.actuator_delay_s, self.history_s) });
        }
        Ok(())
    }
}

/// The observer's answer at a tick: what the controller acts on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservedState {
    /// The time the state is predicted to, s.
    pub t_s: f64,
    /// x, v, θ, ω.
    pub state: State,
    /// The force bias, N.
    pub bias_n: f64,
    /// The actuator gain: the force delivered per force commanded (1 unless
    /// [`ObserverConfig::gain_walk_per_s`] lets it be learnt).
    pub actuator_gain: f64,
    /// Standard deviation of θ at the newest reading, rad.
    pub theta_std_rad: f64,
    /// How far the prediction reaches past the newest reading, s.
    pub horizon_s: f64,
}

/// Counts of what the observer was fed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ObserverStats {
    /// Readings applied.
    pub applied: usize,
    /// Readings that arrived older than a later one (replayed).
    pub replayed: usize,
    /// Readings older than the ring buffer (dropped).
    pub too_old: usize,
    /// Channels of readings that failed their gate and were never
    /// confirmed by the next one (outliers kept out).
    pub rejected: usize,
}

/// The state's length: x, v, θ, ω, the force bias, the actuator gain and
/// the encoder's error.
const N: usize = 7;
type Z = SVector<f64, N>;
type P = SMatrix<f64, N, N>;
type Row = SMatrix<f64, 1, N>;
/// The index in the state of the encoder's error: what the encoder reads,
/// with its offset learnt, minus x.
const ENCODER: usize = 6;
/// The actuator gain's index in the state.
const GAIN: usize = 5;

#[derive(Debug, Clone, Copy)]
struct Snapshot {
    t_s: f64,
    z: Z,
    p: P,
    /// The offset learnt (see [`Observer::encoder_epoch`]) that the
    /// encoder's error in this state is the error of; None before the first
    /// encoder reading (the error's row and column are 0 then).
    offset_epoch: Option<u32>,
    /// Until when the actuator gain is held out of the updates, s: a reading
    /// beyond [`ObserverConfig::gain_quiet_sigma`] (a push, a fault) moves
    /// the state, not the gain, for [`ObserverConfig::gain_quiet_s`].
    gain_quiet_until_s: f64,
}

/// A reading in the window, with what was decided about it on arrival.
#[derive(Debug, Clone, Copy)]
struct Entry {
    r: SensorReading,
    /// Its sensor was dropped: tested, never fused.
    excluded: bool,
    /// Fused whatever its gate says, per channel (θ then x for a camera):
    /// the next reading of that channel confirmed it.
    forced: [bool; 2],
    /// Kept out, per channel: it failed its gate and the next reading of
    /// that channel did not confirm it (a lone outlier).
    rejected: [bool; 2],
    /// Fused with its residual clipped to the gate while it fails its gate
    /// unconfirmed, per channel: a direct sensor's reading
    /// ([`Channel::clipped_while_unconfirmed`]) when none of that channel
    /// failed in the [`CLIP_QUIET_S`] before it, so that a push moves the
    /// estimate at once. Other failing readings wait unfused: a camera
    /// fit's (which can jump for a frame), and a direct sensor's that keeps
    /// failing (a slipping wheel must not pull the estimate along).
    clip: [bool; 2],
    /// The encoder's offset it was read with ([`Observer::encoder_epoch`]).
    epoch: u32,
}

impl Entry {
    fn new(r: SensorReading, epoch: u32) -> Self {
        Self { r, excluded: false, forced: [false; 2], rejected: [false; 2], clip: [false; 2], epoch }
    }

    /// The reading's `a`-th channel.
    fn channel(&self, a: usize) -> Option<Channel> {
        match (self.r.reading, a) {
            (Reading::Camera { .. }, 0) => Some(Channel::CameraTheta),
            (Reading::Camera { x_m: Some(_), .. }, 1) => Some(Channel::CameraX),
            (Reading::Encoder { .. }, 0) => Some(Channel::Encoder),
            (Reading::AngleSensor { .. }, 0) => Some(Channel::AngleSensor),
            (Reading::Gyro { .. }, 0) => Some(Channel::Gyro),
            _ => None,
        }
    }
}

/// How long, s, a direct sensor's channel must have passed its gate for its
/// next failing reading to be fused at once, clipped to the gate: a push
/// surprises after a quiet spell, a slipping wheel keeps failing.
pub const CLIP_QUIET_S: f64 = 0.25;

/// How much encoder history, s, the travel test keeps: camera frames come
/// up to this late against the encoder's readings.
pub const TRAVEL_HISTORY_S: f64 = 1.0;

/// The time constant, s, over which the travel test's baseline (encoder x
/// minus camera x) follows a slow drift: a slip moves it faster.
pub const TRAVEL_BASELINE_S: f64 = 2.0;

/// Most innovations kept for [`Observer::take_innovations`] between two calls.
const MAX_KEPT_INNOVATIONS: usize = 4096;

/// The observer. See the module documentation.
#[derive(Debug, Clone)]
pub struct Observer {
    plant: Plant,
    cfg: ObserverConfig,
    /// (when the force starts acting, what was sent), sorted by time.
    commands: VecDeque<(f64, Sent)>,
    /// Readings in the window, sorted by time; `post[i]` is the state after `log[i]`.
    log: VecDeque<Entry>,
    post: VecDeque<Snapshot>,
    /// The state before `log[0]`.
    base: Option<Snapshot>,
    /// World x minus encoder x, learnt at the first encoder reading.
    encoder_offset_m: Option<f64>,
    /// How many times the offset has been learnt: an encoder reading fused
    /// with a newer offset than a state's starts the state's encoder error
    /// afresh.
    encoder_epoch: u32,
    /// While the encoder is dropped: the offset its agreement is tested with.
    encoder_candidate_m: Option<f64>,
    /// When the encoder last read, s (it is judged by the camera's x only while it reads).
    encoder_last_s: f64,
    /// The cart sensors' fault state.
    encoder: Watch,
    /// The camera's tests of the encoder (its x against the estimate and
    /// against the encoder's travel), apart from the encoder's own: a
    /// wheel slipping under readings that pass their gate trips this.
    encoder_by_camera: Watch,
    angle_sensor: Watch,
    gyro: Watch,
    /// Per channel, the newest reading that failed its gate, unconfirmed:
    /// (its time, the residual's sign).
    pending: [Option<(f64, bool)>; Channel::COUNT],
    /// Per channel, the time of the newest reading that failed its gate on
    /// arrival, s.
    failed_s: [f64; Channel::COUNT],
    /// The encoder's readings of the last [`TRAVEL_HISTORY_S`], with their
    /// offset applied: (time, x, offset epoch), sorted by time.
    encoder_history: VecDeque<(f64, f64, u32)>,
    /// The slow baseline of encoder x minus camera x (what the offset's
    /// walk has made of it) and the epoch and time it is of.
    travel_baseline: Option<(f64, u32, f64)>,
    /// How far the newest camera frame's encoder-minus-camera x sits from
    /// [`Observer::travel_baseline`], m (0 when not tested).
    travel_gap_m: f64,
    events: Vec<FaultEvent>,
    innovations: VecDeque<Innovation>,
    stats: ObserverStats,
}

/// Prior standard deviations when the first angle reading starts the filter.
const PRIOR_STD: [f64; 5] = [0.05, 0.5, 0.05, 1.0, 0.5];
/// Prior standard deviation of the actuator gain when it is learnt.
const GAIN_PRIOR_STD: f64 = 0.2;
/// Variance left on the state after a full-state reading.
const EXACT_VAR: f64 = 1e-14;

impl Observer {
    /// An observer of `plant`. It has no estimate until its first angle reading.
    pub fn new(plant: Plant, cfg: ObserverConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            plant,
            cfg,
            commands: VecDeque::new(),
            log: VecDeque::new(),
            post: VecDeque::new(),
            base: None,
            encoder_offset_m: None,
            encoder_epoch: 0,
            encoder_candidate_m: None,
            encoder_last_s: f64::NEG_INFINITY,
            encoder: Watch::default(),
            encoder_by_camera: Watch::default(),
            angle_sensor: Watch::default(),
            gyro: Watch::default(),
            pending: [None; Channel::COUNT],
            failed_s: [f64::NEG_INFINITY; Channel::COUNT],
            encoder_history: VecDeque::new(),
            travel_baseline: None,
            travel_gap_m: 0.0,
            events: Vec::new(),
            innovations: VecDeque::new(),
            stats: ObserverStats::default(),
        })
    }

    /// The sensors dropped and taken back since the last call, in order.
    pub fn take_events(&mut self) -> Vec<FaultEvent> {
        std::mem::take(&mut self.events)
    }

    /// The innovations of the readings that arrived since the last call
    /// (the newest [`MAX_KEPT_INNOVATIONS`]), in arrival order.
    pub fn take_innovations(&mut self) -> Vec<Innovation> {
        self.innovations.drain(..).collect()
    }

    /// The sensors dropped now.
    pub fn dropped(&self) -> Vec<SensorId> {
        [(SensorId::Encoder, &self.encoder), (SensorId::AngleSensor, &self.angle_sensor), (SensorId::Gyro, &self.gyro)].into_iter().filter(|(_, w)| w.is_dropped()).map(|(s, _)| s).collect()
    }

    /// The knobs in force.
    pub fn config(&self) -> &ObserverConfig {
        &self.cfg
    }

    /// What the observer has been fed so far.
    pub fn stats(&self) -> ObserverStats {
        self.stats
    }

    /// Records a force commanded at `t_s`; it acts from `t_s +
    /// actuator_delay_s` until the next command. Commands must come in time
    /// order. A learnt actuator gain is informed by the whole force.
    pub fn on_command(&mut self, t_s: f64, force_n: f64) {
        self.on_sent(t_s, Sent::force(force_n));
    }

    /// [`Observer::on_command`] with the part of the force that informs a
    /// learnt gain. A non-finite value is ignored; one sent at the same
    /// time as the last replaces it.
    pub fn on_sent(&mut self, t_s: f64, sent: Sent) {
        let at = t_s + self.cfg.actuator_delay_s;
        let finite = sent.force_n.is_finite() && sent.probe_n.is_none_or(f64::is_finite);
        if self.commands.back().is_some_and(|&(t, _)| at < t) || !finite {
            return;
        }
        if self.commands.back().is_some_and(|&(t, _)| at == t) {
            self.commands.pop_back();
        }
        self.commands.push_back((at, sent));
    }

    /// Fuses a reading. Readings may come late and in any order.
    pub fn on_reading(&mut self, r: SensorReading) -> Result<()> {
        r.reading.validate()?;
        if !r.t_s.is_finite() {
            return Err(ControlError::BadConfig { what: "sensor reading", reason: format!("time {} is not finite", r.t_s) });
        }
        if !(r.t_std_s.is_finite() && r.t_std_s >= 0.0) {
            return Err(ControlError::BadConfig { what: "sensor reading", reason: format!("time spread {} is not finite and ≥ 0", r.t_std_s) });
        }
        let r = match r.reading {
            Reading::Encoder { x_m, step_m } if self.base.is_some() => {
                // a dropped encoder is tested with an offset learnt afresh;
                // the estimate is worked out only when an offset is learnt
                let here = || self.estimate(r.t_s).map_or(0.0, |e| e.state.x_m) - x_m;
                let known = if self.encoder.is_dropped() { self.encoder_candidate_m } else { self.encoder_offset_m };
                let offset = known.unwrap_or_else(here);
                if self.encoder.is_dropped() {
                    self.encoder_candidate_m = Some(offset);
                } else if known.is_none() {
                    self.encoder_offset_m = Some(offset);
                    self.encoder_epoch += 1;
                }
                SensorReading { reading: Reading::Encoder { x_m: x_m + offset, step_m }, ..r }
            }
            _ => r,
        };
        self.test_travel(&r);
        let mut entry = Entry::new(r, self.encoder_epoch);
        entry.excluded = match r.reading {
            Reading::Encoder { .. } => self.encoder.is_dropped(),
            Reading::AngleSensor { .. } => self.angle_sensor.is_dropped(),
            Reading::Gyro { .. } => self.gyro.is_dropped(),
            Reading::Camera { .. } | Reading::FullState(_) => false,
        };
        for a in 0..2 {
            entry.clip[a] = entry.channel(a).is_some_and(|c| c.clipped_while_unconfirmed() && r.t_s - self.failed_s[c.index()] > CLIP_QUIET_S);
        }
        let Some(base) = self.base else {
            if !r.reading.measures_angle() {
                return Ok(()); // nothing to anchor θ yet
            }
            let prior = self.prior(&r);
            self.base = Some(prior);
            // the prior comes from this reading: it is fused, not tested
            entry.forced = [true; 2];
            self.log.push_back(entry);
            let (s, _) = self.apply(prior, &entry);
            self.post.push_back(s);
            self.stats.applied += 1;
            return Ok(());
        };
        if r.t_s < base.t_s {
            self.stats.too_old += 1;
            return Ok(());
        }
        let k = self.log.partition_point(|q| q.r.t_s <= r.t_s);
        if k < self.log.len() {
            self.stats.replayed += 1;
        }
        self.log.insert(k, entry);
        let mut tested = self.replay_from(k, k);
        self.stats.applied += 1;
        self.confirm_across(k, &tested);
        // a reading that fails its gate waits for the next one of its
        // channel (a direct sensor's fused meanwhile, clipped to the gate):
        // a lone outlier is then kept out, two on the same side are believed
        // (both fused whole), and the window is replayed from the first
        let mut from: Option<usize> = None;
        // an unconfirmed reading is taken out, unless it went in clipped
        // (its influence, bounded by the gate, stays)
        let reject = |log: &mut VecDeque<Entry>, t0: f64, a: usize, ch: Channel| {
            let i = log.iter().position(|e| e.r.t_s == t0 && e.channel(a) == Some(ch)).filter(|&i| !log[i].clip[a])?;
            log[i].rejected[a] = true;
            Some(i)
        };
        for (a, c) in tested.iter().enumerate() {
            let Some(c) = c.filter(|_| !entry.excluded) else { continue };
            let ch = c.channel.index();
            if !c.fused {
                self.failed_s[ch] = self.failed_s[ch].max(c.t_s);
            }
            if c.fused {
                if let Some(i) = self.pending[ch].take().and_then(|(t0, _)| reject(&mut self.log, t0, a, c.channel)) {
                    from = Some(from.map_or(i, |g| g.min(i)));
                }
                continue;
            }
            let side = c.residual > 0.0;
            match self.pending[ch].take() {
                Some((t0, s0)) if s0 == side => {
                    self.log[k].forced[a] = true;
                    let earlier = self.log.iter().position(|e| e.r.t_s == t0 && e.channel(a) == Some(c.channel));
                    if let Some(i) = earlier {
                        self.log[i].forced[a] = true;
                        self.stats.rejected -= 1;
                    }
                    let f = earlier.unwrap_or(k).min(k);
                    from = Some(from.map_or(f, |g| g.min(f)));
                }
                other => {
                    if let Some(i) = other.and_then(|(t0, _)| reject(&mut self.log, t0, a, c.channel)) {
                        from = Some(from.map_or(i, |g| g.min(i)));
                    }
                    self.pending[ch] = Some((c.t_s, side));
                    self.stats.rejected += 1;
                }
            }
        }
        if let Some(from) = from {
            // the tests as made on arrival, with what was fused in the end
            let fused = self.replay_from(from, k).map(|c| c.is_some_and(|c| c.fused));
            for (c, f) in tested.iter_mut().zip(fused) {
                if let Some(c) = c.as_mut() {
                    c.fused = f;
                }
            }
        }
        let mut dropped = Vec::new();
        for c in tested.into_iter().flatten() {
            dropped.extend(self.judge(&entry, &c));
            if self.innovations.len() == MAX_KEPT_INNOVATIONS {
                self.innovations.pop_front();
            }
            self.innovations.push_back(c);
        }
        // a sensor dropped now was already wrong before: its readings in the
        // window are taken out and the window replayed without them
        let mut first = None;
        for sensor in dropped {
            for (i, e) in self.log.iter_mut().enumerate() {
                if e.channel(0).map(|c| c.sensor()) == Some(sensor) {
                    e.excluded = true;
                    first.get_or_insert(i);
                }
            }
        }
        if let Some(i) = first {
            self.replay_from(i, i);
        }
        if matches!(r.reading, Reading::Encoder { .. }) {
            self.encoder_last_s = self.encoder_last_s.max(r.t_s);
        }
        self.prune();
        Ok(())
    }

    /// A reading `log[k]` whose channel fails its gate on the other side
    /// from that channel's pending reading may still confirm it: the
    /// estimate can have moved between the two, pulled by another sensor's
    /// reading fused clipped, or by a push the force bias took up. Live, a
    /// 4 N·s push failed the camera's first frame at +3.8° of θ; the
    /// encoder's clipped reading then swung the estimate past the truth,
    /// the next frame failed at −6.6°, the first was kept out as a lone
    /// outlier, and the estimate ran away to 18° with the rod at 6°. So the
    /// pending reading is fused (every failing channel of it): if that
    /// brings this one inside its gate the pending channel's side is taken
    /// as this one's, and [`Observer::on_reading`] believes both; if not,
    /// the pending reading goes back to waiting, to be kept out.
    fn confirm_across(&mut self, k: usize, tested: &[Option<Innovation>; 2]) {
        let mut opposite = Vec::new();
        for (a, c) in tested.iter().enumerate() {
            let Some(c) = c.filter(|c| !c.fused && !self.log[k].excluded) else { continue };
            let ch = c.channel.index();
            let Some((t0, s0)) = self.pending[ch].filter(|&(_, s0)| s0 != (c.residual > 0.0)) else { continue };
            if let Some(i) = self.log.iter().position(|e| e.r.t_s == t0 && e.channel(a) == Some(c.channel)) {
                opposite.push((a, i, ch, t0, s0));
            }
        }
        let Some(from) = opposite.iter().map(|o| o.1).min() else { return };
        for &(a, i, ..) in &opposite {
            self.log[i].forced[a] = true;
        }
        let retest = self.replay_from(from, k);
        for &(a, i, ch, t0, s0) in &opposite {
            self.log[i].forced[a] = false;
            let confirmed = retest[a].is_some_and(|c| c.fused);
            self.pending[ch] = Some((t0, if confirmed { !s0 } else { s0 }));
        }
        // the window as it was; on_reading replays it again with what it decides
        self.replay_from(from, k);
    }

    /// Re-applies every reading from `log[from]` on; returns the tests of `log[want]`.
    fn replay_from(&mut self, from: usize, want: usize) -> [Option<Innovation>; 2] {
        self.post.truncate(from);
        let mut snap = match from {
            0 => self.base.expect("a window has a base"),
            i => self.post[i - 1],
        };
        let mut tested = [None; 2];
        for i in from..self.log.len() {
            let (next, checks) = self.apply(snap, &self.log[i]);
            if i == want {
                tested = checks;
            }
            snap = next;
            self.post.push_back(snap);
        }
        tested
    }

    /// The travel test of a slipping wheel, independent of the estimate: an
    /// encoder reading (offset applied) joins the history; a camera frame's
    /// x is compared with the encoder's x at its time, and
    /// [`Observer::travel_gap_m`] says how far their difference has moved
    /// from its slow baseline. A push moves both alike; a slipping wheel
    /// moves them apart, whether or not its readings pass their gate.
    fn test_travel(&mut self, r: &SensorReading) {
        self.travel_gap_m = 0.0;
        match r.reading {
            Reading::Encoder { x_m, .. } if !self.encoder.is_dropped() && self.base.is_some() => {
                let k = self.encoder_history.partition_point(|e| e.0 <= r.t_s);
                self.encoder_history.insert(k, (r.t_s, x_m, self.encoder_epoch));
                let newest = self.encoder_history.back().map_or(r.t_s, |e| e.0);
                while self.encoder_history.front().is_some_and(|e| e.0 < newest - TRAVEL_HISTORY_S) {
                    self.encoder_history.pop_front();
                }
            }
            Reading::Camera { x_m: Some(x_cam), .. } if !self.encoder.is_dropped() && self.cfg.gate_sigma.is_finite() => {
                let h = &self.encoder_history;
                let k = h.partition_point(|e| e.0 <= r.t_s);
                let (Some(a), Some(b)) = (k.checked_sub(1).and_then(|i| h.get(i)), h.get(k)) else { return };
                if a.2 != b.2 || a.2 != self.encoder_epoch || b.0 - a.0 > 0.2 {
                    return; // an offset learnt between them, or a gap
                }
                let x_enc = a.1 + (b.1 - a.1) * (r.t_s - a.0) / (b.0 - a.0).max(1e-9);
                let d = x_enc - x_cam;
                let (base, t0) = match self.travel_baseline {
                    Some((base, epoch, t0)) if epoch == self.encoder_epoch => (base, t0),
                    _ => (d, r.t_s),
                };
                let gap = d - base;
                // the baseline follows the camera–encoder difference slowly,
                // and not while the two are apart
                let base = if gap.abs() > self.cfg.encoder_slip_m { base } else { base + gap * ((r.t_s - t0).max(0.0) / TRAVEL_BASELINE_S).min(1.0) };
                self.travel_baseline = Some((base, self.encoder_epoch, r.t_s.max(t0)));
                self.travel_gap_m = gap;
            }
            _ => {}
        }
    }

    /// Updates the fault state from a newly arrived reading's test; returns
    /// the sensor it drops, if it drops one.
    fn judge(&mut self, entry: &Entry, c: &Innovation) -> Option<SensorId> {
        let gate = self.cfg.gate_sigma;
        let passes = c.residual.abs() <= gate * c.std;
        let t = c.t_s;
        match c.channel {
            Channel::CameraTheta | Channel::CameraX => {
                // the estimate follows a fused encoder: the camera's x moving
                // away from it is the encoder's fault
                let encoder_reads = t - self.encoder_last_s < 0.5;
                if c.channel == Channel::CameraX && encoder_reads && !self.encoder.is_dropped() {
                    // against the estimate, or against the encoder's own travel
                    let far = !passes && c.residual.abs() > self.cfg.encoder_slip_m;
                    let apart = self.travel_gap_m.abs() > self.cfg.encoder_slip_m;
                    if self.encoder_by_camera.test(far || apart) {
                        self.encoder_by_camera = Watch::default();
                        self.encoder.drop_now();
                        self.encoder_candidate_m = None;
                        let by = if apart { self.travel_gap_m.abs() } else { c.residual.abs() };
                        let reason = format!("disagrees with the camera's cart x by {:.1} mm (a slipping wheel?); dropped", by * 1e3);
                        self.events.push(FaultEvent { t_s: t, sensor: SensorId::Encoder, reason, active: true });
                        return Some(SensorId::Encoder);
                    }
                }
                None
            }
            Channel::Encoder | Channel::AngleSensor | Channel::Gyro => {
                let sensor = c.channel.sensor();
                let floor = if c.channel == Channel::Encoder { 0.5 * self.cfg.encoder_slip_m } else { 0.0 };
                let agrees = passes || c.residual.abs() <= floor;
                let watch = match sensor {
                    SensorId::Encoder => &mut self.encoder,
                    SensorId::AngleSensor => &mut self.angle_sensor,
                    _ => &mut self.gyro,
                };
                if entry.excluded {
                    // an encoder's residuals must hold still within a fifth of a slip
                    let spread = if sensor == SensorId::Encoder { 0.2 * self.cfg.encoder_slip_m } else { f64::INFINITY };
                    if let Some(mean) = watch.retest(t, agrees, c.residual, spread) {
                        let reason = format!("agrees with the estimate again for {READMIT_S} s; taken back");
                        self.events.push(FaultEvent { t_s: t, sensor, reason, active: false });
                        if sensor == SensorId::Encoder {
                            // the offset that makes the agreeing run's mean residual 0
                            self.encoder_offset_m = self.encoder_candidate_m.take().map(|o| o - mean);
                            self.encoder_by_camera = Watch::default();
                            self.encoder_epoch += 1;
                        }
                    } else if !agrees && sensor == SensorId::Encoder {
                        self.encoder_candidate_m = None; // learnt again at the next reading
                    }
                } else if watch.test(!agrees) {
                    if sensor == SensorId::Encoder {
                        self.encoder_candidate_m = None;
                    }
                    let how_far = match sensor {
                        SensorId::Encoder => format!("{:.1} mm", c.residual.abs() * 1e3),
                        SensorId::Gyro => format!("{:.1}°/s", c.residual.abs().to_degrees()),
                        _ => format!("{:.2}°", c.residual.abs().to_degrees()),
                    };
                    let reason = format!("its readings sit {how_far} ({:.0} σ) from the estimate; dropped", c.residual.abs() / c.std);
                    self.events.push(FaultEvent { t_s: t, sensor, reason, active: true });
                    return Some(sensor);
                }
                None
            }
        }
    }

    /// The state predicted to `t_s` through the commands, from the newest
    /// reading. None before the first angle reading.
    pub fn estimate(&self, t_s: f64) -> Option<ObservedState> {
        let last = self.post.back().copied().or(self.base)?;
        let z = self.propagate_mean(last.z, last.t_s, t_s);
        Some(ObservedState {
            t_s,
            state: State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] },
            bias_n: z[4],
            actuator_gain: z[5],
            theta_std_rad: last.p[(2, 2)].max(0.0).sqrt(),
            horizon_s: t_s - last.t_s,
        })
    }

    fn prior(&self, r: &SensorReading) -> Snapshot {
        let mut z = Z::zeros();
        z[5] = 1.0;
        match r.reading {
            Reading::Camera { theta_rad, x_m, .. } => {
                z[2] = theta_rad;
                z[0] = x_m.unwrap_or(0.0);
            }
            Reading::AngleSensor { theta_rad, .. } => z[2] = theta_rad,
            Reading::FullState(s) => {
                z[0] = s.x_m;
                z[1] = s.v_m_s;
                z[2] = s.theta_rad;
                z[3] = s.omega_rad_s;
            }
            Reading::Encoder { .. } | Reading::Gyro { .. } => {}
        }
        let gain_var = if self.cfg.gain_walk_per_s > 0.0 { GAIN_PRIOR_STD * GAIN_PRIOR_STD } else { 0.0 };
        // the encoder's error starts at the first encoder reading
        let p = P::from_diagonal(&Z::from_iterator(PRIOR_STD.iter().map(|s| s * s).chain([gain_var, 0.0])));
        Snapshot { t_s: r.t_s, z, p, offset_epoch: None, gain_quiet_until_s: f64::NEG_INFINITY }
    }

    /// Drops readings older than the window, keeping one state before them.
    fn prune(&mut self) {
        let newest = self.log.back().map_or(f64::NEG_INFINITY, |e| e.r.t_s);
        while self.log.len() > 1 && self.log[0].r.t_s < newest - self.cfg.history_s {
            self.log.pop_front();
            self.base = self.post.pop_front();
        }
        if let Some(b) = self.base {
            // keep the command in force at the base time
            while self.commands.len() > 1 && self.commands[1].0 <= b.t_s {
                self.commands.pop_front();
            }
        }
    }

    /// The command acting at `t` (none before the first: 0 N), and when
    /// the next one starts.
    fn force_at(&self, t: f64) -> (Sent, f64) {
        let k = self.commands.partition_point(|&(tc, _)| tc <= t);
        let sent = if k == 0 { Sent::force(0.0) } else { self.commands[k - 1].1 };
        let next = self.commands.get(k).map_or(f64::INFINITY, |c| c.0);
        (sent, next)
    }

    /// Steps of at most `max_step_s` from `t0` to `t1` that end where the force changes.
    fn steps(&self, t0: f64, t1: f64, mut each: impl FnMut(&Sent, f64)) {
        let mut t = t0;
        while t < t1 - 1e-12 {
            let (sent, next) = self.force_at(t);
            let end = t1.min(next).min(t + self.cfg.max_step_s);
            let end = if end <= t { t1.min(t + self.cfg.max_step_s) } else { end };
            each(&sent, end - t);
            t = end;
        }
    }

    fn rk4(&self, z: &Z, sent: &Sent, dt: f64) -> Z {
        let s = State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] };
        let n = self.plant.rk4_step(&s, sent.delivered(z[5], z[4]), dt);
        let mut out = *z;
        out[0] = n.x_m;
        out[1] = n.v_m_s;
        out[2] = n.theta_rad;
        out[3] = n.omega_rad_s;
        out
    }

    fn propagate_mean(&self, mut z: Z, t0: f64, t1: f64) -> Z {
        self.steps(t0, t1, |sent, dt| z = self.rk4(&z, sent, dt));
        z
    }

    /// d(ẋ, v̇, θ̇, ω̇, ḃ, k̇, ė)/d(x, v, θ, ω, b, k, e), and the response to
    /// a unit force. The bias, the gain and the encoder's error only walk:
    /// their rows are 0. The gain's column is the response to the probe
    /// part of the force only (the whole force unless told otherwise).
    fn jacobian(&self, z: &Z, sent: &Sent) -> (P, (f64, f64)) {
        let f = |z: &Z| {
            let s = State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] };
            self.plant.accelerations(&s, sent.delivered(z[5], z[4]))
        };
        let mut a = P::zeros();
        a[(0, 1)] = 1.0;
        a[(2, 3)] = 1.0;
        for j in [1usize, 2, 3] {
            let h = 1e-6 * (1.0 + z[j].abs());
            let (mut zp, mut zm) = (*z, *z);
            zp[j] += h;
            zm[j] -= h;
            let (p, m) = (f(&zp), f(&zm));
            a[(1, j)] = (p.0 - m.0) / (2.0 * h);
            a[(3, j)] = (p.1 - m.1) / (2.0 * h);
        }
        // the accelerations are linear in the force, and the bias is a force
        let s = State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] };
        let (x0, t0) = self.plant.accelerations(&s, 0.0);
        let (x1, t1) = self.plant.accelerations(&s, 1.0);
        let unit = (x1 - x0, t1 - t0);
        a[(1, 4)] = unit.0;
        a[(3, 4)] = unit.1;
        // the delivered force is k·F + b; only the probe tells k
        let informs = sent.probe_n.unwrap_or(sent.force_n);
        a[(1, 5)] = unit.0 * informs;
        a[(3, 5)] = unit.1 * informs;
        (a, unit)
    }

    fn propagate(&self, snap: Snapshot, t1: f64) -> Snapshot {
        let (mut z, mut p) = (snap.z, snap.p);
        let encoder_walk = if snap.offset_epoch.is_some() { self.cfg.encoder_walk_m2_s } else { 0.0 };
        self.steps(snap.t_s, t1, |sent, dt| {
            let (a, unit) = self.jacobian(&z, sent);
            let phi = P::identity() + a * dt + a * a * (0.5 * dt * dt);
            let mut g = Z::zeros();
            g[1] = unit.0;
            g[3] = unit.1;
            let mut q = g * g.transpose() * (self.cfg.force_noise_n2_s * dt);
            q[(3, 3)] += self.cfg.rod_noise_rad2_s3 * dt;
            q[(4, 4)] += self.cfg.bias_walk_n2_s * dt;
            q[(5, 5)] += self.cfg.gain_walk_per_s * dt;
            q[(ENCODER, ENCODER)] += encoder_walk * dt;
            p = phi * p * phi.transpose() + q;
            z = self.rk4(&z, sent, dt);
        });
        Snapshot { t_s: t1.max(snap.t_s), z, p: 0.5 * (p + p.transpose()), ..snap }
    }

    /// Propagates `snap` to the reading's time, tests each channel against
    /// the prediction and fuses those that pass (or are forced). Returns the
    /// state after it and each channel's test.
    fn apply(&self, snap: Snapshot, e: &Entry) -> (Snapshot, [Option<Innovation>; 2]) {
        let r = &e.r;
        if let Reading::FullState(s) = r.reading {
            let mut p = P::zeros();
            for i in 0..4 {
                p[(i, i)] = EXACT_VAR;
            }
            for i in 4..N {
                p[(i, i)] = snap.p[(i, i)];
            }
            let mut z = snap.z;
            z[0] = s.x_m;
            z[1] = s.v_m_s;
            z[2] = s.theta_rad;
            z[3] = s.omega_rad_s;
            return (Snapshot { t_s: r.t_s, z, p, ..snap }, [None; 2]);
        }
        let mut s = self.propagate(snap, r.t_s);
        if let Reading::Encoder { step_m, .. } = r.reading {
            if !e.excluded && s.offset_epoch != Some(e.epoch) {
                // an offset learnt from the estimate: the encoder's error is
                // the estimate's x error (and the count's rounding), so this
                // reading tells how x moves from here on, not where it is
                s.offset_epoch = Some(e.epoch);
                s.z[ENCODER] = 0.0;
                let x_row = s.p.row(0).into_owned();
                s.p.row_mut(ENCODER).copy_from(&(-x_row));
                s.p.column_mut(ENCODER).copy_from(&(-x_row.transpose()));
                s.p[(ENCODER, ENCODER)] = x_row[0] + step_m * step_m / 12.0;
            }
        }
        // (what it measures of the state, measured value, noise variance,
        // channel: a fixed pair, the first `n` used, as this runs for every
        // reading of every replay)
        let (ft, fx) = (self.cfg.camera_theta_floor_rad.powi(2), self.cfg.camera_x_floor_m.powi(2));
        let of = |i: usize| {
            let mut h = Row::zeros();
            h[i] = 1.0;
            h
        };
        let mut cov = 0.0;
        let unused = (Row::zeros(), 0.0, 0.0, Channel::CameraX);
        let (channels, n): ([(Row, f64, f64, Channel); 2], usize) = match r.reading {
            Reading::Camera { theta_rad, x_m, theta_var_rad2, x_var_m2, theta_x_cov } => {
                let theta = (of(2), theta_rad, theta_var_rad2.max(ft), Channel::CameraTheta);
                match x_m {
                    Some(x) => {
                        cov = theta_x_cov;
                        ([theta, (of(0), x, x_var_m2.max(fx), Channel::CameraX)], 2)
                    }
                    None => ([theta, unused], 1),
                }
            }
            Reading::Encoder { x_m, step_m } => {
                // x plus the encoder's error; a dropped encoder is tested
                // with an offset of its own, against x
                let mut h = of(0);
                h[ENCODER] = if e.excluded { 0.0 } else { 1.0 };
                ([(h, x_m, step_m * step_m / 12.0, Channel::Encoder), unused], 1)
            }
            Reading::Gyro { omega_rad_s, std_rad_s } => ([(of(3), omega_rad_s, std_rad_s * std_rad_s, Channel::Gyro), unused], 1),
            Reading::AngleSensor { theta_rad, step_rad } => ([(of(2), theta_rad, step_rad * step_rad / 12.0, Channel::AngleSensor), unused], 1),
            Reading::FullState(_) => unreachable!("handled above"),
        };
        let channels = &channels[..n];
        // an uncertain sampling time adds the quantity's rate times its spread
        let rate = if r.t_std_s > 0.0 { self.derivative(&s.z, r.t_s) } else { Z::zeros() };
        let var_t = r.t_std_s * r.t_std_s;
        let mut rm = SMatrix::<f64, 2, 2>::zeros();
        for (a, ca) in channels.iter().enumerate() {
            for (b, cb) in channels.iter().enumerate() {
                rm[(a, b)] = if a == b { ca.2 } else { cov } + (ca.0 * rate)[0] * (cb.0 * rate)[0] * var_t;
            }
        }
        let mut checks = [None; 2];
        // each channel's value as fused (a direct sensor's residual clipped
        // to the gate while it waits for the next reading), or None when
        // kept out
        let mut used = [None; 2];
        for (a, c) in channels.iter().enumerate() {
            let predicted = (c.0 * s.z)[0];
            let residual = c.1 - predicted;
            let std = ((c.0 * s.p * c.0.transpose())[0] + rm[(a, a)]).max(0.0).sqrt();
            let limit = self.cfg.gate_sigma * std;
            let pass = !e.excluded && (e.forced[a] || residual.abs() <= limit);
            used[a] = match () {
                _ if pass => Some(c.1),
                _ if e.excluded || e.rejected[a] => None,
                _ if e.clip[a] => Some(predicted + residual.clamp(-limit, limit)),
                _ => None,
            };
            checks[a] = Some(Innovation { t_s: r.t_s, channel: c.3, residual, std, fused: pass });
            if residual.abs() > self.cfg.gain_quiet_sigma * std {
                s.gain_quiet_until_s = r.t_s + self.cfg.gain_quiet_s;
            }
        }
        let one = |a: usize, y: f64| self.update(s, &channels[a].0, &SVector::<f64, 1>::new(y), &SMatrix::<f64, 1, 1>::new(rm[(a, a)]));
        let out = match (n, used) {
            (2, [Some(y0), Some(y1)]) => {
                let h = SMatrix::<f64, 2, N>::from_rows(&[channels[0].0, channels[1].0]);
                self.update(s, &h, &SVector::<f64, 2>::new(y0, y1), &rm)
            }
            (_, [Some(y), _]) => one(0, y),
            (2, [None, Some(y)]) => one(1, y),
            _ => s,
        };
        (out, checks)
    }

    /// The state's rate of change at `t`: ẋ, v̇, θ̇, ω̇ (and 0 for the bias,
    /// the gain and the count's error).
    fn derivative(&self, z: &Z, t: f64) -> Z {
        let st = State { x_m: z[0], v_m_s: z[1], theta_rad: z[2], omega_rad_s: z[3] };
        let (xdd, tdd) = self.plant.accelerations(&st, self.force_at(t).0.delivered(z[5], z[4]));
        let mut d = Z::zeros();
        d[0] = z[1];
        d[1] = xdd;
        d[2] = z[3];
        d[3] = tdd;
        d
    }

    /// The Kalman update (Joseph form).
    fn update<const M: usize>(&self, s: Snapshot, h: &SMatrix<f64, M, N>, y: &SVector<f64, M>, r: &SMatrix<f64, M, M>) -> Snapshot {
        let innovation = y - h * s.z;
        let Some(s_inv) = (h * s.p * h.transpose() + r).try_inverse() else { return s };
        let mut k = s.p * h.transpose() * s_inv;
        if s.t_s < s.gain_quiet_until_s {
            // a Schmidt update: the gain is not moved (the Joseph form keeps
            // the covariance right for any Kalman gain)
            k.row_mut(GAIN).fill(0.0);
        }
        let i_kh = P::identity() - k * h;
        let p = i_kh * s.p * i_kh.transpose() + k * r * k.transpose();
        Snapshot { z: s.z + k * innovation, p: 0.5 * (p + p.transpose()), ..s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::Params;

    /// The step's quiet gate under a dither.
    const DITHER_QUIET_SIGMA_FOR_TESTS: f64 = crate::step::DITHER_QUIET_SIGMA;

    fn plant() -> Plant {
        Plant::new(Params::paper()).unwrap()
    }

    /// The true trajectory under a force schedule, sampled every ms.
    fn truth(force: impl Fn(f64) -> f64, t_end: f64, s0: State) -> Vec<(f64, State)> {
        let p = plant();
        let mut s = s0;
        let mut out = vec![(0.0, s)];
        let dt = 1e-3;
        for k in 0..(t_end / dt).round() as usize {
            let t = k as f64 * dt;
            s = p.rk4_step(&s, force(t), dt);
            out.push((t + dt, s));
        }
        out
    }

    fn camera(t: f64, s: &State, noise_rad: f64) -> SensorReading {
        SensorReading::at(t, Reading::Camera { theta_rad: s.theta_rad + noise_rad, x_m: Some(s.x_m), theta_var_rad2: 1e-8, x_var_m2: 1e-8, theta_x_cov: 0.0 })
    }

    /// A command told again at the same time (the step's, once it knows
    /// what the drive delivers) replaces the first; an older one is ignored.
    #[test]
    fn a_command_at_the_same_time_replaces_the_last() {
        let plant = Plant::new(Params::paper()).unwrap();
        let mut o = Observer::new(plant, ObserverConfig::default()).unwrap();
        o.on_reading(SensorReading::at(0.0, Reading::FullState(State::default()))).unwrap();
        o.on_command(0.0, 10.0);
        o.on_command(0.0, 2.0);
        o.on_command(-0.01, 50.0);
        assert_eq!(o.commands.len(), 1);
        let mut once = Observer::new(plant, ObserverConfig::default()).unwrap();
        once.on_reading(SensorReading::at(0.0, Reading::FullState(State::default()))).unwrap();
        once.on_command(0.0, 2.0);
        assert_eq!(o.estimate(0.05).unwrap().state, once.estimate(0.05).unwrap().state);
    }

    #[test]
    fn late_camera_frames_are_predicted_through_the_commands_to_now() {
        // a swinging rod pushed by a known ±10 N square wave; frames at 60 fps
        // arrive 50 ms late. The estimate at "now" must follow the truth.
        let force = |t: f64| if (t * 4.0).floor() as i64 % 2 == 0 { 10.0 } else { -10.0 };
        let traj = truth(force, 2.0, State::at_angle(0.02));
        let mut obs = Observer::new(plant(), ObserverConfig::default()).unwrap();
        let latency = 0.05;
        let mut worst: f64 = 0.0;
        for (k, &(t, _)) in traj.iter().enumerate().step_by(10) {
            // commands at 100 Hz, as the loop sends them
            obs.on_command(t, force(t));
            // frames whose exposure mid-point + latency has passed
            for f in 0..=120 {
                let tf = f as f64 / 60.0;
                if tf + latency <= t && tf + latency > t - 0.01 {
                    let i = (tf * 1000.0).round() as usize;
                    obs.on_reading(camera(traj[i].0, &traj[i].1, 0.0)).unwrap();
                }
            }
            if t > 0.5 {
                let e = obs.estimate(t).unwrap();
                worst = worst.max((e.state.theta_rad - traj[k].1.theta_rad).abs());
            }
        }
        // a constant-velocity guess over 50 ms of a 10 N push is off by
        // ½·θ̈·t² ≈ 0.3° here; the model-based prediction must do far better
        assert!(worst.to_degrees() < 0.02, "worst θ error {}°", worst.to_degrees());
    }

    #[test]
    fn out_of_order_readings_give_the_same_answer_as_in_order_ones() {
        let force = |t: f64| 3.0 * (5.0 * t).sin();
        let traj = truth(force, 0.6, State::at_angle(0.01));
        let frames: Vec<SensorReading> = (0..36).map(|f| {
            let i = f * 1000 / 60;
            camera(traj[i].0, &traj[i].1, if f % 2 == 0 { 1e-4 } else { -1e-4 })
        }).collect();
        let feed = |order: &[usize]| {
            let mut obs = Observer::new(plant(), ObserverConfig::default()).unwrap();
            for k in 0..60 {
                obs.on_command(k as f64 * 0.01, force(k as f64 * 0.01));
            }
            for &i in order {
                obs.on_reading(frames[i]).unwrap();
            }
            (obs.estimate(0.6).unwrap(), obs.stats())
        };
        let in_order: Vec<usize> = (0..36).collect();
        // after the first frame, reverse runs of 5: frames up to 4 late
        let mut shuffled = in_order.clone();
        for c in shuffled[1..].chunks_mut(5) {
            c.reverse();
        }
        let (a, sa) = feed(&in_order);
        let (b, sb) = feed(&shuffled);
        assert_eq!(sa.replayed, 0);
        assert!(sb.replayed > 0);
        // the replay applies the same readings in the same order: equal to rounding
        assert!((a.state.theta_rad - b.state.theta_rad).abs() < 1e-12, "{} vs {}", a.state.theta_rad, b.state.theta_rad);
        assert!((a.state.omega_rad_s - b.state.omega_rad_s).abs() < 1e-10);
    }

    #[test]
    fn quantised_angle_and_encoder_estimate_omega_better_than_differences() {
        // the 1° sensor at 100 Hz and the 0.49 mm encoder on a swing
        let traj = truth(|_| 0.0, 1.5, State::at_angle(0.05));
        let mut obs = Observer::new(plant(), ObserverConfig::default()).unwrap();
        let step = 1f64.to_radians();
        let (mut err_obs, mut err_fd) = (Vec::new(), Vec::new());
        let mut prev: Option<(f64, f64)> = None;
        for k in (0..traj.len()).step_by(10) {
            let (t, s) = traj[k];
            let q = (s.theta_rad / step).round() * step;
            obs.on_reading(SensorReading::at(t, Reading::AngleSensor { theta_rad: q, step_rad: step })).unwrap();
            obs.on_reading(SensorReading::at(t, Reading::Encoder { x_m: s.x_m, step_m: 4.9e-4 })).unwrap();
            obs.on_command(t, 0.0);
            if t > 0.5 && s.theta_rad.abs() < 0.5 {
                err_obs.push(obs.estimate(t).unwrap().state.omega_rad_s - s.omega_rad_s);
                if let Some((t0, q0)) = prev {
                    err_fd.push((q - q0) / (t - t0) - s.omega_rad_s);
                }
            }
            prev = Some((t, q));
        }
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        assert!(rms(&err_obs) < 0.5 * rms(&err_fd), "observer {} vs differences {}", rms(&err_obs), rms(&err_fd));
    }

    #[test]
    fn a_constant_force_bias_is_learnt_in_the_loop() {
        // the cart feels 1.5 N more than commanded (a tilted rail, say); a PD
        // balances on the observer's estimate from 60 fps camera frames
        use crate::controller::{Controller, PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
        let p = plant();
        let mut pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let mut obs = Observer::new(p, ObserverConfig::default()).unwrap();
        let mut s = State::at_angle(0.02);
        let mut force = 0.0;
        for k in 0..6000 {
            let t = k as f64 * 1e-3;
            if k % 16 == 0 {
                obs.on_reading(camera(t, &s, 0.0)).unwrap();
            }
            if k % 10 == 0 {
                if let Some(e) = obs.estimate(t) {
                    let m = crate::controller::Measurement { t_s: t, theta_rad: e.state.theta_rad, omega_rad_s: Some(e.state.omega_rad_s), x_m: Some(e.state.x_m), v_m_s: Some(e.state.v_m_s) };
                    force = pd.update(&m, 0.01).force_n;
                }
                obs.on_command(t, force);
            }
            s = p.rk4_step(&s, force + 1.5, 1e-3);
        }
        assert!(s.theta_rad.abs() < 0.05, "balanced: θ = {}", s.theta_rad);
        let b = obs.estimate(6.0).unwrap().bias_n;
        assert!((b - 1.5).abs() < 0.15, "bias {b}");
    }

    #[test]
    fn too_old_readings_are_counted_not_applied_and_bad_ones_are_errors() {
        let mut obs = Observer::new(plant(), ObserverConfig { history_s: 0.1, ..ObserverConfig::default() }).unwrap();
        assert!(obs.estimate(0.0).is_none(), "no estimate before an angle reading");
        obs.on_reading(SensorReading::at(0.0, Reading::Encoder { x_m: 0.0, step_m: 1e-3 })).unwrap();
        assert!(obs.estimate(0.0).is_none(), "an encoder alone does not anchor θ");
        for k in 0..30 {
            obs.on_reading(camera(k as f64 * 0.01, &State::default(), 0.0)).unwrap();
        }
        obs.on_reading(camera(0.05, &State::at_angle(0.3), 0.0)).unwrap();
        assert_eq!(obs.stats().too_old, 1);
        assert!(obs.estimate(0.3).unwrap().state.theta_rad.abs() < 1e-3);
        assert!(obs.on_reading(camera(0.31, &State::at_angle(f64::NAN), 0.0)).is_err());
        let bad = SensorReading::at(0.32, Reading::AngleSensor { theta_rad: 0.0, step_rad: -1.0 });
        assert!(obs.on_reading(bad).is_err());
        for cfg in [
            ObserverConfig { force_noise_n2_s: f64::NAN, ..ObserverConfig::default() },
            ObserverConfig { history_s: 0.0, ..ObserverConfig::default() },
            ObserverConfig { actuator_delay_s: -0.01, ..ObserverConfig::default() },
            ObserverConfig { actuator_delay_s: 1.0, ..ObserverConfig::default() },
        ] {
            assert!(Observer::new(plant(), cfg).is_err());
        }
    }

    #[test]
    fn the_actuator_delay_shifts_when_a_command_acts() {
        let cfg = ObserverConfig { actuator_delay_s: 0.03, ..ObserverConfig::default() };
        let mut obs = Observer::new(plant(), cfg).unwrap();
        obs.on_reading(SensorReading::at(0.0, Reading::FullState(State::default()))).unwrap();
        obs.on_command(0.0, 10.0);
        assert!(obs.estimate(0.03).unwrap().state.v_m_s.abs() < 1e-12, "nothing acts before the delay");
        assert!(obs.estimate(0.05).unwrap().state.v_m_s > 0.1);
    }

    /// A PD balancing on the observer's estimate, 60 fps camera frames with
    /// x (σ 1 mm), the encoder every 10 ms. `camera` and `encoder` may spoil
    /// what they report. Returns the worst θ estimate error and the RMS x
    /// estimate error from `judged_s` on, the final true state and the fault
    /// events. A 1 N·s push (`push` N·s) hits the cart at 1.2 s.
    fn balance(
        cfg: ObserverConfig,
        judged_s: f64,
        push: f64,
        mut camera: impl FnMut(f64, &State) -> SensorReading,
        mut encoder: impl FnMut(f64, &State) -> Option<SensorReading>,
    ) -> (f64, f64, State, Vec<FaultEvent>) {
        use crate::controller::{Controller, PidBalancer, PositionLoop, DEFAULT_FORCE_LIMIT_N, PAPER_PD};
        let p = plant();
        let mut pd = PidBalancer::new(PAPER_PD, DEFAULT_FORCE_LIMIT_N, Some(PositionLoop::default())).unwrap();
        let mut obs = Observer::new(p, cfg).unwrap();
        let mut s = State::at_angle(0.02);
        let (mut force, mut worst_theta, mut x_sq, mut n) = (0.0, 0.0f64, 0.0, 0);
        let mut events = Vec::new();
        for k in 0..6000 {
            let t = k as f64 * 1e-3;
            if k % 16 == 0 {
                obs.on_reading(camera(t, &s)).unwrap();
            }
            if k % 10 == 0 {
                if let Some(r) = encoder(t, &s) {
                    obs.on_reading(r).unwrap();
                }
                if let Some(e) = obs.estimate(t) {
                    if t >= judged_s {
                        worst_theta = worst_theta.max((e.state.theta_rad - s.theta_rad).abs());
                        x_sq += (e.state.x_m - s.x_m).powi(2);
                        n += 1;
                    }
                    let m = crate::controller::Measurement { t_s: t, theta_rad: e.state.theta_rad, omega_rad_s: Some(e.state.omega_rad_s), x_m: Some(e.state.x_m), v_m_s: Some(e.state.v_m_s) };
                    force = pd.update(&m, 0.01).force_n;
                }
                obs.on_command(t, force);
                events.extend(obs.take_events());
            }
            let kick = if k == 1200 { push / 1e-3 } else { 0.0 };
            s = p.rk4_step(&s, force + kick, 1e-3);
        }
        (worst_theta, (x_sq / n as f64).sqrt(), s, events)
    }

    fn camera_x(t: f64, s: &State) -> SensorReading {
        SensorReading::at(t, Reading::Camera { theta_rad: s.theta_rad, x_m: Some(s.x_m), theta_var_rad2: 1e-8, x_var_m2: 1e-6, theta_x_cov: 0.0 })
    }

    #[test]
    fn a_slipping_wheel_is_dropped_and_taken_back_and_the_estimate_follows_the_camera() {
        // from 1 s to 3 s the encoder counts half the cart's travel; a push
        // at 1.2 s makes the cart travel
        let slipping = || {
            let mut enc = crate::sensor::CartEncoder::slipping(crate::sensor::Slip { start_s: 1.0, duration_s: 2.0, factor: 0.5 }).unwrap();
            move |t: f64, s: &State| {
                let mut out = Vec::new();
                crate::sensor::Sensor::poll(&mut enc, t, s, &mut out);
                out.pop()
            }
        };
        let (_, x_err, end, events) = balance(ObserverConfig::default(), 0.5, 1.0, camera_x, slipping());
        assert!(end.theta_rad.abs() < 0.02 && end.x_m.abs() < 0.2, "balanced: {end:?}");
        let drop = events.iter().find(|e| e.sensor == SensorId::Encoder && e.active).expect("the encoder is dropped");
        assert!(drop.t_s > 1.2 && drop.t_s < 3.0 && drop.reason.contains("mm"), "{drop:?}");
        let back = events.iter().find(|e| e.sensor == SensorId::Encoder && !e.active).expect("and taken back");
        assert!(back.t_s > 3.0, "{back:?}");
        // without the gate, and with the encoder's offset fixed (no walk),
        // the estimate follows the slipping wheel (22 mm against 2 mm); with
        // the offset let walk, the state takes some of the slip even ungated
        // (4.5 mm)
        let ungated = ObserverConfig { gate_sigma: f64::INFINITY, encoder_walk_m2_s: 0.0, ..ObserverConfig::default() };
        let (_, x_err_ungated, _, none) = balance(ungated, 0.5, 1.0, camera_x, slipping());
        assert!(none.is_empty(), "{none:?}");
        assert!(x_err < 0.4 * x_err_ungated, "x RMS error {x_err} m with the gate, {x_err_ungated} m without");
        let refined = ObserverConfig { gate_sigma: f64::INFINITY, ..ObserverConfig::default() };
        let (_, x_err_refined, ..) = balance(refined, 0.5, 1.0, camera_x, slipping());
        assert!(x_err_refined < 0.5 * x_err_ungated, "x RMS error {x_err_refined} m ungated with the offset's walk, {x_err_ungated} m without");
        // a wheel that does not slip is never dropped
        let mut enc = crate::sensor::CartEncoder::default();
        let (_, _, _, clean) = balance(ObserverConfig::default(), 0.5, 1.0, camera_x, |t, s| {
            let mut out = Vec::new();
            crate::sensor::Sensor::poll(&mut enc, t, s, &mut out);
            out.pop()
        });
        assert!(clean.is_empty(), "{clean:?}");
    }

    #[test]
    fn a_tag_fit_that_jumps_for_a_frame_is_kept_out_and_a_push_gets_in() {
        // one frame at 2 s puts θ 5° off
        let jumping = |t: f64, s: &State| {
            let mut r = camera_x(t, s);
            if let Reading::Camera { theta_rad, .. } = &mut r.reading {
                if (2.0..2.01).contains(&t) {
                    *theta_rad += 5f64.to_radians();
                }
            }
            r
        };
        let (theta_err, _, end, events) = balance(ObserverConfig::default(), 0.5, 0.0, jumping, |_, _| None);
        assert!(end.theta_rad.abs() < 0.02, "{end:?}");
        assert!(theta_err.to_degrees() < 0.05, "θ error {}°", theta_err.to_degrees());
        assert!(events.is_empty(), "an outlier is not a fault: {events:?}");
        let (ungated_err, ..) = balance(ObserverConfig { gate_sigma: f64::INFINITY, ..ObserverConfig::default() }, 0.5, 0.0, jumping, |_, _| None);
        assert!(ungated_err.to_degrees() > 1.0, "without the gate the jump reaches the estimate: {}°", ungated_err.to_degrees());
        // a 1 N·s push the model did not expect fails the gate for a frame
        // (the estimate lags by that frame: 3° here against 1°), is confirmed
        // by the next and replayed: from then on the estimate is as good as
        // without a gate, and the loop stays up
        let (pushed, _, end, events) = balance(ObserverConfig::default(), 1.25, 1.0, camera_x, |_, _| None);
        let (pushed_ungated, ..) = balance(ObserverConfig { gate_sigma: f64::INFINITY, ..ObserverConfig::default() }, 1.25, 1.0, camera_x, |_, _| None);
        assert!(end.theta_rad.abs() < 0.02 && events.is_empty(), "{end:?} {events:?}");
        assert!(pushed < 1.1 * pushed_ungated + 1e-4, "θ error after a push {}° gated, {}° not", pushed.to_degrees(), pushed_ungated.to_degrees());
    }

    #[test]
    fn a_push_reaches_the_estimate_through_the_encoder_at_once() {
        // the encoder sees the push first; its reading fails the gate and is
        // fused clipped to it while the next one is awaited, so the estimate
        // moves at once. Worst θ error after a 1 N·s push, measured: 0.68°
        // with the camera on time and 0.60° with its frames 48 ms late;
        // holding the encoder's reading out until the next one confirmed it
        // (before 1a8dbb3) gave 0.96° and 0.92°, and no gate 0.13° and 0.25°
        let encoder = || {
            let mut enc = crate::sensor::CartEncoder::default();
            move |t: f64, s: &State| {
                let mut out = Vec::new();
                crate::sensor::Sensor::poll(&mut enc, t, s, &mut out);
                out.pop()
            }
        };
        let late_camera = || {
            let mut past: VecDeque<(f64, State)> = VecDeque::new();
            move |t: f64, s: &State| {
                past.push_back((t, *s));
                let (t0, s0) = if past.len() > 3 { past.pop_front().unwrap() } else { past[0] };
                camera_x(t0, &s0)
            }
        };
        for (name, worst, bound) in [
            ("on time", balance(ObserverConfig::default(), 1.19, 1.0, camera_x, encoder()), 0.8),
            ("48 ms late", balance(ObserverConfig::default(), 1.19, 1.0, late_camera(), encoder()), 0.75),
        ] {
            let (err, _, end, events) = worst;
            assert!(end.theta_rad.abs() < 0.02 && events.is_empty(), "{name}: {end:?} {events:?}");
            assert!(err.to_degrees() < bound, "camera {name}: worst θ error after the push {}°", err.to_degrees());
        }
    }

    #[test]
    fn a_reading_with_an_uncertain_time_weighs_less_while_the_cart_moves() {
        // the cart is pushed to and fro; the encoder samples somewhere in the
        // 30 ms after its stamp (a Bluetooth round trip). Told the spread, the
        // observer leans on the camera's x while the cart moves.
        let p = plant();
        let force = |t: f64| 8.0 * (4.0 * t).sin();
        let traj = truth(force, 3.0, State::default());
        let run = |told: bool| {
            let cfg = ObserverConfig { gate_sigma: f64::INFINITY, ..ObserverConfig::default() };
            let mut obs = Observer::new(p, cfg).unwrap();
            let mut sq = Vec::new();
            for k in (0..traj.len() - 40).step_by(10) {
                let (t, s) = traj[k];
                obs.on_command(t, force(t));
                if k % 16 == 0 {
                    obs.on_reading(camera_x(t, &s)).unwrap();
                }
                // sampled 0–30 ms after the stamp, in a fixed pseudo-random order
                let lag = ((k / 10 * 7919) % 31) as usize;
                let x = traj[k + lag].1.x_m;
                let w = 0.030;
                let r = if told { SensorReading::within(t, w / 3f64.sqrt(), Reading::Encoder { x_m: x, step_m: 4.9e-4 }) } else { SensorReading::at(t, Reading::Encoder { x_m: x, step_m: 4.9e-4 }) };
                obs.on_reading(r).unwrap();
                if t > 0.5 {
                    sq.push((obs.estimate(t).unwrap().state.x_m - s.x_m).powi(2));
                }
            }
            (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
        };
        let (told, untold) = (run(true), run(false));
        assert!(told < 0.7 * untold, "x RMS {told} m told the spread, {untold} m not");
    }

    #[test]
    fn a_standing_disagreement_of_camera_and_encoder_is_learnt_as_the_offset_not_as_motion() {
        // the hanging rod's cart is pushed 8 cm along the track and left to
        // stand; the camera's x is 2 % long (an extrinsics' scale error) and
        // its frames arrive 9 ms after their exposure, behind the encoder's
        // counts of every 10 ms. Without a walk the offset settles in the
        // first second and stays: it leaves camera and encoder 1.6 mm apart
        // where the cart stands, and each
        // frame, older than the newest count, pulls x its way: a velocity
        // that is not there (0.33 mm/s on average). Let walk, the offset
        // takes most of the gap (0.07 mm/s).
        let p = plant();
        let run = |walk: f64| {
            let cfg = ObserverConfig { encoder_walk_m2_s: walk, ..ObserverConfig::default() };
            let mut obs = Observer::new(p, cfg).unwrap();
            let mut s = State::at_angle(std::f64::consts::PI);
            let mut frames = VecDeque::new();
            let (mut v_err, mut n) = (0.0, 0);
            for k in 0..8000 {
                let t = k as f64 * 1e-3;
                let f = if t < 2.0 { 0.03 } else { 0.0 };
                if k % 10 == 0 {
                    obs.on_command(t, f);
                    obs.on_reading(SensorReading::at(t, Reading::Encoder { x_m: crate::sensor::quantise(s.x_m, 4.9e-4), step_m: 4.9e-4 })).unwrap();
                }
                if k % 16 == 0 {
                    let mut r = camera_x(t, &s);
                    if let Reading::Camera { x_m: Some(x), .. } = &mut r.reading {
                        *x *= 1.02;
                    }
                    frames.push_back((t + 0.009, r));
                }
                while frames.front().is_some_and(|&(due, _)| due <= t + 1e-9) {
                    obs.on_reading(frames.pop_front().unwrap().1).unwrap();
                }
                if t >= 5.0 && k % 10 == 0 {
                    v_err += obs.estimate(t).unwrap().state.v_m_s - s.v_m_s;
                    n += 1;
                }
                s = p.rk4_step(&s, f, 1e-3);
            }
            assert!(s.x_m > 0.03 && s.v_m_s.abs() < 0.01, "the cart stands away from the start: {s:?}");
            (v_err / n as f64).abs()
        };
        let (fixed, walking) = (run(0.0), run(DEFAULT_ENCODER_WALK_M2_S));
        assert!(walking < 0.3 * fixed && walking < 2e-4, "mean velocity error {walking} m/s with the walk, {fixed} m/s without");
    }

    #[test]
    fn the_actuator_gain_is_learnt_from_an_open_loop_excitation() {
        // the hanging rod's cart pushed by a 1 Hz, 3 N sine (commands at
        // 100 Hz) that delivers only 0.82 of each force; 60 fps frames with x
        let p = plant();
        let run = |walk: f64| {
            let mut obs = Observer::new(p, ObserverConfig { gain_walk_per_s: walk, ..ObserverConfig::default() }).unwrap();
            let mut s = State::at_angle(std::f64::consts::PI);
            let mut f = 0.0;
            for k in 0..10_000 {
                let t = k as f64 * 1e-3;
                if k % 10 == 0 {
                    f = 3.0 * (std::f64::consts::TAU * t).sin();
                    obs.on_command(t, f);
                }
                if k % 16 == 0 {
                    obs.on_reading(camera_x(t, &s)).unwrap();
                }
                s = p.rk4_step(&s, 0.82 * f, 1e-3);
            }
            obs.estimate(10.0).unwrap().actuator_gain
        };
        assert_eq!(run(0.0), 1.0, "without a walk the gain is held at 1");
        let k = run(DEFAULT_GAIN_WALK_PER_S);
        assert!((k - 0.82).abs() < 0.05, "learnt {k}");
    }

    /// The open-loop run above, 20 s long, with a ±`dither` N square wave
    /// added (its sign from a fixed pattern, held 20 ms), the observer told
    /// only the dither informs the gain, and an unmodelled push of
    /// `push_n_s` at 6 s;
    /// the gain learnt at each 0.1 s, by an observer with the gain
    /// learner's force noise.
    fn probed_gains(dither: f64, quiet_sigma: f64, push_n_s: f64) -> Vec<f64> {
        let p = plant();
        // the force noise the step gives its gain learner under a dither
        let force_noise_n2_s = crate::step::DITHER_LEARNER_FORCE_NOISE_N2_S;
        let cfg = ObserverConfig { gain_walk_per_s: DEFAULT_GAIN_WALK_PER_S, gain_quiet_sigma: quiet_sigma, force_noise_n2_s, ..ObserverConfig::default() };
        let mut obs = Observer::new(p, cfg).unwrap();
        let mut s = State::at_angle(std::f64::consts::PI);
        let mut f = 0.0;
        let mut gains = Vec::new();
        for k in 0..20_000 {
            let t = k as f64 * 1e-3;
            if k % 10 == 0 {
                let d = if (k as u32 / 20).count_ones() % 2 == 0 { dither } else { -dither };
                f = 3.0 * (std::f64::consts::TAU * t).sin() + d;
                obs.on_sent(t, Sent { force_n: f, probe_n: Some(d) });
            }
            if k % 16 == 0 {
                obs.on_reading(camera_x(t, &s)).unwrap();
            }
            // the push: its force over 10 ms
            let push = if (6000..6010).contains(&k) { push_n_s / 0.01 } else { 0.0 };
            s = p.rk4_step(&s, 0.82 * f + push, 1e-3);
            if k % 100 == 99 {
                gains.push(obs.estimate(t).unwrap().actuator_gain);
            }
        }
        gains
    }

    #[test]
    fn only_the_probe_informs_the_gain() {
        // the sine alone would teach it 0.82 (above); told it is no probe,
        // nothing moves the gain from its prior
        assert!(probed_gains(0.0, f64::INFINITY, 0.0).iter().all(|&k| k == 1.0));
        // a 1 N dither does, unbiased by the sine
        let k = *probed_gains(1.0, f64::INFINITY, 0.0).last().unwrap();
        assert!((k - 0.82).abs() < 0.02, "learnt {k}");
    }

    #[test]
    fn a_push_holds_the_learnt_gain_instead_of_moving_it() {
        let at = |g: &[f64], t: f64| g[(t * 10.0) as usize - 1];
        let quiet = probed_gains(1.0, DITHER_QUIET_SIGMA_FOR_TESTS, 1.0);
        let loud = probed_gains(1.0, f64::INFINITY, 1.0);
        // from just before the push to 1 s after it
        let moved = |g: &[f64]| (at(g, 7.0) - at(g, 5.9)).abs();
        assert!(moved(&loud) > 0.02 && moved(&quiet) < 0.1 * moved(&loud), "held: moved {} against {}", moved(&quiet), moved(&loud));
        let k = *quiet.last().unwrap();
        assert!((k - 0.82).abs() < 0.02, "learnt {k}");
    }
}
