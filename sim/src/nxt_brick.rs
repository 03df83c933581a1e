//! A simulated LEGO NXT brick on the master side of a pseudo-terminal, with
//! the firmware's timing as LEGO's Direct Commands document and nxt-python
//! describe it. `live --camera sim --cart nxt:sim[?…]` drives the simulated
//! rig through it (the real driver on the real serial I/O); the driver's
//! unit tests and the end-to-end tests use it too:
//! - every telegram is executed when it arrives, or `inbound_delay` after (a
//!   Bluetooth link's one-way delay); the reply to one asking for
//!   it (type 0x00) is written `turnaround` later (a Bluetooth link's
//!   turnaround; replies to a burst come back together), none for 0x80;
//!   with `reply_every`, replies are held and leave only on that period's
//!   grid, several at once (a Bluetooth link that delivers in bursts);
//! - with `stalls`, the radio goes silent for a spell now and then (a
//!   Bluetooth link retransmitting through interference): what arrives
//!   meanwhile is received at the spell's end, and replies due meanwhile
//!   leave then;
//! - SETINPUTMODE marks the port invalid for `settle`: GETINPUTVALUES
//!   answers valid = 0 and LSWRITE status 0xE0 meanwhile;
//! - LSWRITE starts an I²C transaction of `i2c_transaction`; LSGETSTATUS and
//!   LSREAD answer 0x20 until it is done; LSWRITE during it answers 0x20;
//! - the I²C transactions numbered in `glitches` end in a bus error (0xDD);
//!   `always` = (opcode, status) answers every telegram of that opcode with it;
//! - GETBATTERYLEVEL answers `battery_mv`, less the sag the motors' pull
//!   causes through `battery_ohm` (with `physics` or `rig`);
//! - a motor turns at `deg_per_s_per_percent` × power while running, and
//!   stands still when braked or idle;
//! - or, with `physics`, the motors drive a cart-pole: each running motor's
//!   power is a PWM voltage (power % of `battery_mv`, the battery's
//!   internal resistance in series), the pair's force is the DC motor's at
//!   that voltage and the cart's true velocity (back-EMF included),
//!   integrated by RK4 in 1 ms steps between telegrams; braked,
//!   the motors are shorted (0 V); idle, they float (no force). The
//!   tachometers count the cart's travel, the HiTechnic sensor reads its
//!   rod, and every step's delivered force is logged;
//! - or, with `rig`, the motors drive the simulated rig's cart-pole (the one
//!   its camera renders) in the same way, the rig's physics thread
//!   integrating it.
use std::io::{Read, Write};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pendulum_control::cart::nxt;
use pendulum_control::plant::{Battery, MotorModel, Plant, State};

/// How the simulated brick behaves.
#[derive(Debug, Clone)]
pub struct BrickConfig {
    /// From a telegram's arrival at the brick's radio to its execution: a
    /// Bluetooth link's one-way delay (0: executed at once).
    pub inbound_delay: Duration,
    /// From a request's execution to its reply leaving: a Bluetooth link's
    /// turnaround (0: at once).
    pub turnaround: Duration,
    /// Replies leave only at multiples of this period after the brick
    /// started (bursts); None sends each when it is due.
    pub reply_every: Option<Duration>,
    /// Spells of radio silence, if any.
    pub stalls: Option<Stalls>,
    /// How long an I²C transaction (LSWRITE) takes.
    pub i2c_transaction: Duration,
    /// How long a port stays invalid after SETINPUTMODE.
    pub settle: Duration,
    /// The I²C transactions (numbered from 0) that end in a bus error.
    pub glitches: Vec<usize>,
    /// (opcode, status): every telegram of that opcode answers that status.
    pub always: Option<(u8, u8)>,
    /// What the HiTechnic angle sensor reads, degrees (without physics).
    pub angle_deg: u16,
    /// A running motor's speed per percent of power, °/s (without physics).
    pub deg_per_s_per_percent: f64,
    /// The battery's open-circuit voltage, mV: what GETBATTERYLEVEL
    /// answers with the motors idle, and the motors' supply with `physics`
    /// or `rig`.
    pub battery_mv: u16,
    /// The battery's internal resistance, Ω: with `physics` or `rig`, the
    /// supply sags as the motors pull (see [`Battery`]), and
    /// GETBATTERYLEVEL reads it under the load of the moment.
    pub battery_ohm: f64,
    /// Motors driving a cart-pole instead of turning at a fixed rate.
    pub physics: Option<Physics>,
    /// Motors driving the simulated rig's cart-pole (the motors of all
    /// driven ports together), instead of either.
    pub rig: Option<(Arc<crate::live_rig::RigMotors>, MotorModel)>,
}

/// Spells of radio silence: `length` long, every `every` from the brick's
/// start (the first `every` after it, so that the driver connects).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stalls {
    /// From one spell's start to the next.
    pub every: Duration,
    /// How long each lasts.
    pub length: Duration,
}

impl Stalls {
    /// When something due at `t` gets through: `t`, or the end of the
    /// spell `t` falls in.
    pub fn through(&self, started: Instant, t: Instant) -> Instant {
        let since = t.saturating_duration_since(started);
        if since < self.every {
            return t;
        }
        let phase = Duration::from_nanos((since.as_nanos() % self.every.as_nanos()) as u64);
        if phase < self.length {
            t + (self.length - phase)
        } else {
            t
        }
    }
}

/// A cart-pole driven by the brick's motors.
#[derive(Debug, Clone)]
pub struct Physics {
    /// The cart-pole.
    pub plant: Plant,
    /// The motors of all driven ports together (an NXT pair).
    pub motor: MotorModel,
    /// Its state when the brick starts.
    pub initial: State,
}

/// One 1 ms physics step: when it ended, the force the motors delivered
/// over it, and the cart's state at its end.
#[derive(Debug, Clone, Copy)]
pub struct Delivered {
    /// When the step ended.
    pub at: Instant,
    /// The force the motors delivered over it, N.
    pub force_n: f64,
    /// The first motor's power, %.
    pub power: i8,
    /// The cart-pole's state at its end.
    pub state: State,
}

/// Every physics step's [`Delivered`], shared with the brick's thread.
pub type PhysicsLog = Arc<Mutex<Vec<Delivered>>>;

/// Physics step, s.
const PHYSICS_DT_S: f64 = 1e-3;

impl Default for BrickConfig {
    fn default() -> Self {
        Self { inbound_delay: Duration::ZERO, turnaround: Duration::ZERO, reply_every: None, stalls: None, i2c_transaction: Duration::from_millis(5), settle: Duration::from_millis(20), glitches: Vec::new(), always: None, angle_deg: 91, deg_per_s_per_percent: 10.0, battery_mv: 9000, battery_ohm: 0.0, physics: None, rig: None }
    }
}

/// One telegram the brick received (without the length prefix) and the status it answered, if asked.
#[derive(Debug, Clone)]
pub struct Received {
    /// When it was executed.
    pub at: Instant,
    /// The telegram, its length prefix left out.
    pub telegram: Vec<u8>,
    /// The status it answered, when a reply was asked for.
    pub status: Option<u8>,
}

impl Received {
    /// The telegram's command byte (0xFF when it has none).
    pub fn opcode(&self) -> u8 {
        self.telegram.get(1).copied().unwrap_or(0xFF)
    }
    /// Whether it asked for a reply.
    pub fn wants_reply(&self) -> bool {
        self.telegram.first() == Some(&nxt::DIRECT_REPLY)
    }
}

/// Every [`Received`], shared with the brick's thread.
pub type BrickLog = Arc<Mutex<Vec<Received>>>;

#[derive(Clone, Copy)]
enum I2c {
    Idle,
    Busy { done_at: Instant, ok: bool, rx: u8 },
}

#[derive(Clone, Copy, Default)]
struct Motor {
    power: i8,
    mode: u8,
    regulation: u8,
    run_state: u8,
    rotation: f64,
}

/// The firmware model: executes telegrams as they arrive.
pub struct Brick {
    cfg: BrickConfig,
    motors: [Motor; 3],
    last: Instant,
    sensor_type: [u8; 4],
    invalid_until: [Option<Instant>; 4],
    i2c: [I2c; 4],
    transactions: usize,
    /// The cart-pole's state and the time it is at, with `cfg.physics`.
    world: Option<(State, Instant)>,
    delivered: PhysicsLog,
}

impl Brick {
    /// A brick just switched on, with `cfg`'s behaviour.
    pub fn new(cfg: BrickConfig) -> Self {
        let world = cfg.physics.as_ref().map(|p| (p.initial, Instant::now()));
        Self { cfg, motors: [Motor::default(); 3], last: Instant::now(), sensor_type: [0; 4], invalid_until: [None; 4], i2c: [I2c::Idle; 4], transactions: 0, world, delivered: Arc::new(Mutex::new(Vec::new())) }
    }

    /// The battery the motors run from.
    fn battery(&self) -> Battery {
        Battery { open_v: f64::from(self.cfg.battery_mv) * 1e-3, internal_ohm: self.cfg.battery_ohm }
    }

    /// The first driven motor's PWM duty (±1), which stands for the pair's:
    /// 0 unless it runs.
    fn duty(&self) -> f64 {
        let m = self.motors[0];
        if m.mode & nxt::MODE_ON != 0 && m.run_state == nxt::RUN_STATE_RUNNING { f64::from(m.power) / 100.0 } else { 0.0 }
    }

    /// What GETBATTERYLEVEL reads, mV: the battery's terminal voltage
    /// under the motors' load now (with neither physics nor a rig, none).
    fn battery_level_mv(&self) -> u16 {
        let (model, v_m_s) = match (&self.cfg.rig, &self.cfg.physics, self.world) {
            (Some((rig, model)), _, _) => (*model, rig.state().v_m_s),
            (None, Some(p), Some((s, _))) => (p.motor, s.v_m_s),
            _ => return self.cfg.battery_mv,
        };
        (self.battery().terminal_v(&model, self.duty(), v_m_s) * 1e3).round().clamp(0.0, f64::from(u16::MAX)) as u16
    }

    /// The first driven motor's command stands for the pair: on the rig,
    /// a running motor's power is a PWM share of the battery, a braked one
    /// is shorted (0 V), an idle one floats.
    fn drive_rig(&self) {
        let Some((rig, model)) = &self.cfg.rig else { return };
        let m = self.motors[0];
        if m.mode & nxt::MODE_ON != 0 && m.run_state == nxt::RUN_STATE_RUNNING {
            rig.set_pwm(model, &self.battery(), self.duty());
        } else if m.mode & nxt::MODE_BRAKE != 0 {
            rig.brake(model);
        } else {
            rig.float();
        }
    }

    fn advance(&mut self, now: Instant) {
        if let Some((rig, model)) = &self.cfg.rig {
            // the shaft turns with the cart's own wheel and gearing
            let s = rig.state();
            for m in &mut self.motors {
                m.rotation = s.x_m / model.m_per_motor_degree();
            }
            self.cfg.angle_deg = (s.theta_rad.to_degrees().round() as i64).rem_euclid(360) as u16;
            self.last = now;
            return;
        }
        if let (Some(p), Some((mut s, mut t))) = (self.cfg.physics.clone(), self.world) {
            // the first driven motor's command stands for the pair
            let m = self.motors[0];
            let on = m.mode & nxt::MODE_ON != 0 && m.run_state == nxt::RUN_STATE_RUNNING;
            let (battery, duty) = (self.battery(), self.duty());
            let (volts, source_ohm) = (battery.open_v * duty, battery.source_ohm(&p.motor, duty));
            let mut log = self.delivered.lock().unwrap();
            while t + Duration::from_secs_f64(PHYSICS_DT_S) <= now {
                let force = if on { p.motor.force_through_n(volts, s.v_m_s, source_ohm) } else { 0.0 };
                s = p.plant.rk4_step(&s, force, PHYSICS_DT_S);
                t += Duration::from_secs_f64(PHYSICS_DT_S);
                log.push(Delivered { at: t, force_n: force, power: m.power, state: s });
            }
            drop(log);
            self.world = Some((s, t));
            let deg = s.x_m / p.motor.m_per_motor_degree();
            for m in &mut self.motors {
                m.rotation = deg;
            }
            // HiTechnic: 0–359° with 0 upright
            self.cfg.angle_deg = (s.theta_rad.to_degrees().round() as i64).rem_euclid(360) as u16;
            self.last = now;
            return;
        }
        let dt = (now - self.last).as_secs_f64();
        self.last = now;
        for m in &mut self.motors {
            let driven = m.mode & nxt::MODE_ON != 0 && m.run_state == nxt::RUN_STATE_RUNNING;
            if driven {
                m.rotation += m.power as f64 * self.cfg.deg_per_s_per_percent * dt;
            }
        }
    }

    fn valid(&self, port: usize, now: Instant) -> bool {
        self.invalid_until[port].is_none_or(|t| now >= t)
    }

    /// Executes a telegram (without its length prefix) arriving at `now`;
    /// returns (status, payload).
    pub fn execute(&mut self, t: &[u8], now: Instant) -> (u8, Vec<u8>) {
        self.advance(now);
        let op = t[1];
        if let Some((o, s)) = self.cfg.always {
            if o == op {
                return (s, Vec::new());
            }
        }
        let port = t.get(2).copied().unwrap_or(0) as usize;
        match op {
            nxt::SET_OUTPUT_STATE if port < 3 && t.len() >= 12 => {
                let m = &mut self.motors[port];
                (m.power, m.mode, m.regulation, m.run_state) = (t[3] as i8, t[4], t[5], t[7]);
                if port == 0 {
                    self.drive_rig();
                }
                (0, Vec::new())
            }
            nxt::GET_OUTPUT_STATE if port < 3 => {
                let m = self.motors[port];
                let mut p = vec![port as u8, m.power as u8, m.mode, m.regulation, 0, m.run_state, 0, 0, 0, 0];
                let r = m.rotation.round() as i32;
                for v in [r, r, r] {
                    p.extend_from_slice(&v.to_le_bytes());
                }
                (0, p)
            }
            nxt::GET_BATTERY_LEVEL => (0, self.battery_level_mv().to_le_bytes().to_vec()),
            nxt::SET_INPUT_MODE if port < 4 && t.len() >= 5 => {
                self.sensor_type[port] = t[3];
                self.invalid_until[port] = Some(now + self.cfg.settle);
                self.i2c[port] = I2c::Idle;
                (0, Vec::new())
            }
            nxt::GET_INPUT_VALUES if port < 4 => {
                let mut p = vec![port as u8, self.valid(port, now) as u8, 0, self.sensor_type[port], 0];
                p.extend_from_slice(&[0; 8]);
                (0, p)
            }
            nxt::LS_WRITE if port < 4 && t.len() >= 5 => {
                if self.sensor_type[port] != nxt::LOWSPEED_9V || !self.valid(port, now) {
                    return (nxt::STATUS_NOT_READY, Vec::new());
                }
                if let I2c::Busy { done_at, .. } = self.i2c[port] {
                    if now < done_at {
                        return (nxt::STATUS_PENDING, Vec::new());
                    }
                }
                let addressed = t.get(5..7) == Some(&[nxt::HITECHNIC_ADDRESS, nxt::HITECHNIC_ANGLE_REGISTER][..]);
                let ok = addressed && !self.cfg.glitches.contains(&self.transactions);
                self.transactions += 1;
                self.i2c[port] = I2c::Busy { done_at: now + self.cfg.i2c_transaction, ok, rx: t[4] };
                (0, Vec::new())
            }
            nxt::LS_GET_STATUS if port < 4 => match self.i2c[port] {
                I2c::Idle => (0, vec![0]),
                I2c::Busy { done_at, .. } if now < done_at => (nxt::STATUS_PENDING, Vec::new()),
                I2c::Busy { ok: false, .. } => (nxt::STATUS_BUS_ERROR, Vec::new()),
                I2c::Busy { rx, .. } => (0, vec![rx]),
            },
            nxt::LS_READ if port < 4 => match self.i2c[port] {
                I2c::Busy { done_at, .. } if now < done_at => (nxt::STATUS_PENDING, Vec::new()),
                I2c::Busy { ok: true, rx, .. } => {
                    self.i2c[port] = I2c::Idle;
                    let a = self.cfg.angle_deg;
                    let mut p = vec![rx, (a / 2) as u8, (a % 2) as u8];
                    p.resize(17, 0);
                    (0, p)
                }
                _ => {
                    self.i2c[port] = I2c::Idle;
                    (nxt::STATUS_BUS_ERROR, Vec::new())
                }
            },
            _ => (0xBE, Vec::new()),
        }
    }
}

/// Starts the brick on `master`; returns the log of what it received.
pub fn spawn(master: std::fs::File, cfg: BrickConfig) -> std::io::Result<BrickLog> {
    Ok(spawn_with_physics(master, cfg)?.0)
}

/// [`spawn`], with the log of the force its motors delivered (empty
/// without `cfg.physics`).
pub fn spawn_with_physics(master: std::fs::File, cfg: BrickConfig) -> std::io::Result<(BrickLog, PhysicsLog)> {
    let log: BrickLog = Arc::new(Mutex::new(Vec::new()));
    let delivered: PhysicsLog = Arc::new(Mutex::new(Vec::new()));
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    let mut w = master.try_clone()?;
    // replies leave `turnaround` after their telegram arrived, in order (on
    // the next tick of `reply_every`'s grid, when set)
    let (grid, stalls, started) = (cfg.reply_every, cfg.stalls, Instant::now());
    std::thread::spawn(move || {
        for (due, bytes) in rx {
            let due = stalls.map_or(due, |s| s.through(started, due));
            let due = match grid {
                Some(g) => started + g * ((due - started).as_nanos().div_ceil(g.as_nanos()) as u32),
                None => due,
            };
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            if w.write_all(&bytes).is_err() {
                return;
            }
        }
    });
    let l = log.clone();
    let d = delivered.clone();
    // telegrams are stamped as they arrive and executed `inbound_delay`
    // later, in order
    let (arrived_tx, arrived) = mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut r = master;
        loop {
            let mut len = [0u8; 2];
            if r.read_exact(&mut len).is_err() {
                return;
            }
            let mut t = vec![0u8; u16::from_le_bytes(len) as usize];
            if t.len() < 2 || r.read_exact(&mut t).is_err() || arrived_tx.send((Instant::now(), t)).is_err() {
                return;
            }
        }
    });
    std::thread::spawn(move || {
        let (turnaround, inbound) = (cfg.turnaround, cfg.inbound_delay);
        let mut brick = Brick { delivered: d, ..Brick::new(cfg) };
        for (at, t) in arrived {
            let at = stalls.map_or(at, |s| s.through(started, at));
            if let Some(wait) = (at + inbound).checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let now = Instant::now();
            let (status, payload) = brick.execute(&t, now);
            let wants = t[0] == nxt::DIRECT_REPLY;
            l.lock().unwrap().push(Received { at: now, telegram: t.clone(), status: wants.then_some(status) });
            if wants {
                let mut reply = vec![nxt::REPLY, t[1], status];
                reply.extend(payload);
                if tx.send((now + turnaround, nxt::frame(&reply))).is_err() {
                    return;
                }
            }
        }
    });
    Ok((log, delivered))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_control::cart::nxt::OutputState;
    use pendulum_control::plant::Params;

    #[test]
    fn a_stall_holds_what_falls_in_it_to_its_end() {
        let s = Stalls { every: Duration::from_secs(3), length: Duration::from_millis(200) };
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        // none before the first period, so that a driver connects
        assert_eq!(s.through(t0, at(100)), at(100));
        assert_eq!(s.through(t0, at(3000)), at(3200));
        assert_eq!(s.through(t0, at(3150)), at(3200));
        assert_eq!(s.through(t0, at(3200)), at(3200));
        assert_eq!(s.through(t0, at(4000)), at(4000));
        assert_eq!(s.through(t0, at(6050)), at(6200));
    }

    fn level(b: &mut Brick, now: Instant) -> u16 {
        // the telegram as the brick gets it, without its length prefix
        let (status, p) = b.execute(&nxt::get_battery_level()[2..], now);
        assert_eq!(status, 0);
        u16::from_le_bytes([p[0], p[1]])
    }

    /// GETBATTERYLEVEL reads the battery under the motors' load, and the
    /// motors get less through its internal resistance.
    #[test]
    fn a_battery_with_internal_resistance_sags_under_the_motors_and_delivers_less() {
        let motor = MotorModel::nxt_pair();
        for ohm in [0.0, 2.5] {
            let physics = Physics { plant: Plant::new(Params::paper()).unwrap(), motor, initial: State::at_angle(std::f64::consts::PI) };
            let mut b = Brick::new(BrickConfig { battery_mv: 7400, battery_ohm: ohm, physics: Some(physics), ..BrickConfig::default() });
            let t0 = b.world.unwrap().1;
            assert_eq!(level(&mut b, t0), 7400, "idle, nothing is drawn");
            b.execute(&nxt::set_output_state(0, &OutputState::run(100), false)[2..], t0);
            // stalled at full power, each of the two motors draws 7.4 V / (6.69 Ω + 2·R)
            let i = 7.4 / (motor.resistance_ohm + 2.0 * ohm);
            assert_eq!(level(&mut b, t0), ((7.4 - ohm * 2.0 * i) * 1e3).round() as u16, "{ohm} Ω");
            level(&mut b, t0 + Duration::from_millis(5));
            let first = b.delivered.lock().unwrap()[0];
            assert!((first.force_n - motor.force_through_n(7.4, 0.0, 2.0 * ohm)).abs() < 1e-12, "{first:?}");
            let stall = 2.0 * motor.torque_constant_n_m_a * i / motor.wheel_radius_m;
            assert!((first.force_n - stall).abs() < 1e-9, "{ohm} Ω: {} N against {stall} N", first.force_n);
        }
    }
}
