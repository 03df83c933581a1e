//! LEGO NXT over Bluetooth (rfcomm) or a USB-serial link: motors on two
//! output ports, the encoder on the first, the HiTechnic angle sensor on an
//! input port.
//!
//! Spec: `nxt:PATH[?motors=AB][&angle=1|none][&stop=brake|coast][&poll_ms=10]`.
//!
//! The control loop never waits on the link:
//! - `command()` writes one SETOUTPUTSTATE per motor with no reply requested
//!   (0x80), itself, in one `write(2)` through the [`Wire`]: no thread woken,
//!   no lock the sensor thread holds, nothing to wait for;
//! - the sensor thread polls ([`SensorPoll`]): one burst of telegrams, one
//!   round trip, one encoder and one angle reading, every `poll_ms` or as
//!   fast as the link turns around, whichever is slower. It writes a burst
//!   in one call too (the kernel keeps the two writers' calls whole) and
//!   reads the replies on its own handle of the port.
//!
//! A stop brakes at once (0x80, even while the sensor thread waits on a
//! reply) and closes the wire's motor gate, then, once the sensor thread is
//! done, brakes again asking for replies: the last telegrams of every run
//! are the confirmed brake.

use std::io::Read;
use std::os::fd::{FromRawFd, IntoRawFd};
use std::sync::atomic::{AtomicI32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use pendulum_control::cart::nxt::{self, OutputState, PollConfig, SensorPoll};
use pendulum_control::cart::{Cart, CartError, CartReading, CartSensor, ReadingKind};
use pendulum_control::plant::MotorModel;

use super::link::Link;
use super::wire::{Refused, Wire};
use super::{cart_err, force_to_percent, stop_mode, Spec, StopMode, BATTERY_EVERY, REPLY_TIMEOUT};

/// The read side of the link: a port, or a USB brick's in endpoint with
/// each reply framed as over Bluetooth.
type Port = Box<dyn Read + Send>;

/// Longest wait for the sensor port to settle after SETINPUTMODE (the
/// firmware takes about 20 ms).
const SETTLE_TIMEOUT: Duration = Duration::from_secs(1);
/// Default poll period: 100 Hz at most, the rate the angle-sensor model samples at.
const DEFAULT_POLL: Duration = Duration::from_millis(10);

/// Ports and behaviour.
#[derive(Debug, Clone)]
pub struct NxtOptions {
    /// Output ports driven (0 = A, 1 = B, 2 = C); the first one's rotation count is the encoder.
    pub motors: Vec<u8>,
    /// Input port of the HiTechnic angle sensor (0 = port 1), or none.
    pub sensor: Option<u8>,
    /// What a stop sends.
    pub stop: StopMode,
    /// Shortest time between two sensor polls.
    pub poll_period: Duration,
    /// Turns forces into motor power (two NXT motors unless the rig says).
    pub motor: MotorModel,
}

impl NxtOptions {
    pub(super) fn from_spec(spec: &mut Spec) -> Result<Self> {
        let letters = spec.take("motors").unwrap_or_else(|| "AB".into());
        let mut motors = Vec::new();
        for c in letters.chars() {
            let p = match c.to_ascii_uppercase() {
                'A' => 0,
                'B' => 1,
                'C' => 2,
                _ => bail!("--cart nxt: motors={letters}: ports are A, B and C"),
            };
            if motors.contains(&p) {
                bail!("--cart nxt: motors={letters}: port {c} given twice");
            }
            motors.push(p);
        }
        if motors.is_empty() {
            bail!("--cart nxt: motors= is empty");
        }
        let sensor = match spec.take("angle").as_deref() {
            None => Some(0),
            Some("none") => None,
            Some(n @ ("1" | "2" | "3" | "4")) => Some(n.as_bytes()[0] - b'1'),
            Some(o) => bail!("--cart nxt: angle={o}: expected 1, 2, 3, 4 or none"),
        };
        let poll_period = match spec.take("poll_ms") {
            None => DEFAULT_POLL,
            Some(ms) => match ms.parse::<u64>() {
                Ok(ms @ 1..=1000) => Duration::from_millis(ms),
                _ => bail!("--cart nxt: poll_ms={ms}: expected 1 to 1000"),
            },
        };
        let stop = stop_mode(spec)?;
        spec.finish()?;
        Ok(Self { motors, sensor, stop, poll_period, motor: MotorModel::nxt_pair() })
    }

    fn stop_state(&self) -> OutputState {
        match self.stop {
            StopMode::Brake => OutputState::brake(),
            StopMode::Coast => OutputState::coast(),
        }
    }

    /// The stop telegram for every motor.
    fn stop_bytes(&self, reply: bool) -> Vec<u8> {
        self.motors.iter().flat_map(|&m| nxt::set_output_state(m, &self.stop_state(), reply)).collect()
    }
}

fn port_letter(p: u8) -> char {
    (b'A' + p) as char
}

/// Reads one telegram (2-byte length, then the body).
fn read_telegram(port: &mut Port) -> std::io::Result<Vec<u8>> {
    let mut len = [0u8; 2];
    port.read_exact(&mut len)?;
    let mut body = vec![0u8; u16::from_le_bytes(len) as usize];
    port.read_exact(&mut body)?;
    Ok(body)
}

/// Why a reply did not come: a timeout says the link fell silent.
fn no_reply(op: u8, e: &std::io::Error) -> String {
    let why = if e.kind() == std::io::ErrorKind::TimedOut { format!("the link fell silent for {} ms", REPLY_TIMEOUT.as_millis()) } else { e.to_string() };
    format!("no reply to opcode 0x{op:02X} ({}): {why}", nxt::opcode_name(op))
}

fn lock(p: &Mutex<Port>) -> MutexGuard<'_, Port> {
    p.lock().unwrap_or_else(|e| e.into_inner())
}

/// The NXT driver.
pub struct NxtCart {
    path: String,
    opts: NxtOptions,
    wire: Arc<Wire>,
    reader: Arc<Mutex<Port>>,
    link: Arc<Link>,
    /// The cart's velocity from the encoder, m/s (f64 bits), for the motor
    /// model: read by `command()` without the link's lock.
    v_m_s: Arc<AtomicU64>,
    /// The battery's last reading taken at a light load, V (f64 bits): the
    /// motor model's supply.
    battery_v: Arc<AtomicU64>,
    /// The power last commanded, %: whether a battery reading was taken
    /// at a light load.
    power: Arc<AtomicI32>,
    /// Motor commands written at real-time priority.
    realtime_writes: AtomicUsize,
    threads: Vec<JoinHandle<()>>,
}

impl NxtCart {
    /// Opens the link; nothing is sent until `connect`.
    pub fn open(path: &str, opts: NxtOptions) -> Result<Self> {
        let reader = serialport::new(path, 115_200).timeout(REPLY_TIMEOUT).open_native().with_context(|| format!("cannot open the cart's port {path}"))?;
        let writer = reader.try_clone_native().with_context(|| format!("{path}: cannot share the port"))?;
        // SAFETY: the descriptor was just duplicated for us and is owned by nothing else
        let out = unsafe { std::fs::File::from_raw_fd(writer.into_raw_fd()) };
        Ok(Self::over(path, Wire::new(out), Box::new(reader), opts))
    }

    /// The brick over USB bulk transfers ([`super::nxt_usb`]); `name`
    /// stands for it in messages.
    pub fn over_usb(name: &str, bulk: Arc<dyn super::nxt_usb::Bulk>, opts: NxtOptions) -> Self {
        Self::over(name, Wire::new(super::nxt_usb::UsbOut(bulk.clone())), Box::new(super::nxt_usb::UsbIn::new(bulk)), opts)
    }

    fn over(path: &str, wire: Wire, reader: Port, opts: NxtOptions) -> Self {
        Self {
            path: path.to_string(),
            opts,
            wire: Arc::new(wire),
            reader: Arc::new(Mutex::new(reader)),
            link: Arc::new(Link::default()),
            v_m_s: Arc::new(AtomicU64::new(0f64.to_bits())),
            battery_v: Arc::new(AtomicU64::new(f64::NAN.to_bits())),
            power: Arc::new(AtomicI32::new(0)),
            realtime_writes: AtomicUsize::new(0),
            threads: Vec::new(),
        }
    }

    fn err(&self, e: impl std::fmt::Display) -> pendulum_control::ControlError {
        cart_err(format!("nxt {}: {e}", self.path))
    }

    /// Sends a telegram and waits for its reply (connect and stop only, when
    /// no sensor thread reads); replies to other opcodes, left over from a
    /// poll cut short, are skipped.
    fn transact(&self, telegram: &[u8], opcode: u8) -> pendulum_control::Result<Vec<u8>> {
        self.wire.send(telegram).map_err(|e| self.err(format!("write failed: {e}")))?;
        let mut reader = lock(&self.reader);
        for _ in 0..16 {
            let body = read_telegram(&mut reader).map_err(|e| self.err(format!("no reply to opcode 0x{opcode:02X} ({}): {e}", nxt::opcode_name(opcode))))?;
            if body.get(1) == Some(&opcode) {
                return nxt::check_reply(&body, opcode).map(|p| p.to_vec()).map_err(|e| self.err(e));
            }
        }
        Err(self.err(format!("no reply to opcode 0x{opcode:02X} among 16 telegrams")))
    }
}

/// What the sensor thread needs.
struct Poller {
    path: String,
    opts: NxtOptions,
    wire: Arc<Wire>,
    reader: Arc<Mutex<Port>>,
    link: Arc<Link>,
    v_m_s: Arc<AtomicU64>,
    battery_v: Arc<AtomicU64>,
    power: Arc<AtomicI32>,
    origin_deg: i32,
}

impl Poller {
    /// Brakes at once (no reply), closing the motor gate, and records the fault.
    fn fail(&self, msg: String, lost: Option<CartSensor>) {
        let _ = self.wire.close(&self.opts.stop_bytes(false));
        let message = format!("nxt {}: {msg}; motors braked", self.path);
        self.link.fail(match lost {
            Some(sensor) => CartError::SensorLost { sensor, message },
            None => CartError::Link(message),
        });
    }

    /// GETBATTERYLEVEL between two polls: the motor model's supply (when
    /// usable and read at a light load, at the power commanded and the
    /// encoder's velocity as it went out and as it came back: see
    /// `supply_reading`), and a `Battery` reading either way.
    fn read_battery(&self) -> Result<(), String> {
        let sent = Instant::now();
        let load = || (f64::from(self.power.load(Ordering::Relaxed)), f64::from_bits(self.v_m_s.load(Ordering::Relaxed)));
        let before = load();
        self.wire.send(&nxt::get_battery_level()).map_err(|e| format!("write failed: {e}"))?;
        let reply = read_telegram(&mut lock(&self.reader)).map_err(|e| no_reply(nxt::GET_BATTERY_LEVEL, &e))?;
        let volts = nxt::check_reply(&reply, nxt::GET_BATTERY_LEVEL).and_then(nxt::battery_volts).map_err(|e| e.to_string())?;
        let light = |(power, v): (f64, f64)| pendulum_control::cart::supply_reading(&self.opts.motor, volts, power, v);
        if light(before) && light(load()) {
            self.battery_v.store(volts.to_bits(), Ordering::Relaxed);
        }
        self.link.lock().push(ReadingKind::Battery { volts }, sent, sent.elapsed());
        Ok(())
    }

    fn run(self) {
        let mut poll = SensorPoll::<(Instant, Duration)>::new(PollConfig { sensor_port: self.opts.sensor, encoder_port: self.opts.motors[0], ..PollConfig::default() });
        let mut battery_read = Instant::now();
        loop {
            if self.link.stopping() || self.link.fault().is_some() {
                return;
            }
            if battery_read.elapsed() >= BATTERY_EVERY {
                battery_read = Instant::now();
                if let Err(e) = self.read_battery() {
                    return self.fail(e, None);
                }
            }
            let burst = poll.burst();
            let sent = Instant::now();
            if let Err(e) = self.wire.send(&burst.bytes) {
                return self.fail(format!("write failed: {e}"), None);
            }
            let mut replies = Vec::with_capacity(burst.expect.len());
            {
                let mut reader = lock(&self.reader);
                for &op in &burst.expect {
                    match read_telegram(&mut reader) {
                        Ok(t) => replies.push(t),
                        Err(e) => {
                            drop(reader);
                            return self.fail(no_reply(op, &e), None);
                        }
                    }
                }
            }
            // the brick executes a direct command as it arrives (LEGO's Direct
            // Commands document); over Bluetooth the reply then waits for the
            // module's ~30 ms switch from receive to transmit. So a reading
            // describes the moment its request reached the brick: stamped when
            // it was written, and the sample lies within the round trip after
            // that. The midpoint put every Bluetooth reading 15 ms late, and the
            // observer's velocity, which the back-EMF is compensated with, lagged.
            let round_trip = sent.elapsed();
            match poll.on_replies(&replies, (sent, round_trip)) {
                Ok(o) => {
                    let mut g = self.link.lock();
                    if let Some(deg) = o.rotation_deg {
                        // the tacho's degrees through the rig's wheel and gearing
                        let x_m = (deg - self.origin_deg) as f64 * self.opts.motor.m_per_motor_degree();
                        g.push(ReadingKind::Encoder { x_m }, sent, round_trip);
                        self.v_m_s.store(g.v_m_s.to_bits(), Ordering::Relaxed);
                    }
                    if let Some((deg, (t, unc))) = o.angle_deg {
                        // 0–359° with 0 upright: wrap to (−180°, 180°]
                        let deg = deg as f64;
                        let wrapped = if deg > 180.0 { deg - 360.0 } else { deg };
                        g.push(ReadingKind::AngleSensor { theta_rad: wrapped.to_radians() }, t, unc);
                    }
                    g.stats.retries += o.retrying.is_some() as usize;
                }
                Err(lost) => {
                    let (what, sensor) = match lost.sensor {
                        nxt::PolledSensor::Encoder => (format!("the encoder on port {}", port_letter(self.opts.motors[0])), CartSensor::Encoder),
                        nxt::PolledSensor::AngleSensor => (format!("the angle sensor on port {}", self.opts.sensor.map_or(0, |s| s + 1)), CartSensor::AngleSensor),
                    };
                    return self.fail(format!("{lost}: {what} is lost"), Some(sensor));
                }
            }
            if let Some(rest) = self.opts.poll_period.checked_sub(sent.elapsed()) {
                std::thread::sleep(rest);
            }
        }
    }
}

impl Cart for NxtCart {
    fn name(&self) -> &str {
        "nxt"
    }
    /// GETOUTPUTSTATE (the brick answers; the encoder's origin), then
    /// SETINPUTMODE and GETINPUTVALUES until the port reads valid; then the
    /// threads start. Motors stay off.
    fn connect(&mut self) -> pendulum_control::Result<()> {
        // the battery first: under the minimum nothing else is asked
        let payload = self.transact(&nxt::get_battery_level(), nxt::GET_BATTERY_LEVEL)?;
        let volts = nxt::battery_volts(&payload).map_err(|e| self.err(e))?;
        pendulum_control::cart::check_battery(&format!("nxt {}", self.path), volts)?;
        self.battery_v.store(volts.to_bits(), Ordering::Relaxed);
        self.link.lock().push(ReadingKind::Battery { volts }, Instant::now(), Duration::ZERO);
        let enc = self.opts.motors[0];
        let payload = self.transact(&nxt::get_output_state(enc), nxt::GET_OUTPUT_STATE)?;
        let origin_deg = nxt::rotation_count(&payload).map_err(|e| self.err(e))?;
        if let Some(s) = self.opts.sensor {
            self.transact(&nxt::set_input_lowspeed(s), nxt::SET_INPUT_MODE)?;
            let start = Instant::now();
            loop {
                let p = self.transact(&nxt::get_input_values(s), nxt::GET_INPUT_VALUES)?;
                if nxt::input_valid(&p).map_err(|e| self.err(e))? {
                    break;
                }
                if start.elapsed() > SETTLE_TIMEOUT {
                    return Err(self.err(format!(
                        "sensor port {} still invalid {} ms after SETINPUTMODE: the driver reads a HiTechnic angle sensor there unless told (angle=none for a cart without one, angle=2…4 for another port)",
                        s + 1,
                        SETTLE_TIMEOUT.as_millis()
                    )));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        let poller = Poller { path: self.path.clone(), opts: self.opts.clone(), wire: self.wire.clone(), reader: self.reader.clone(), link: self.link.clone(), v_m_s: self.v_m_s.clone(), battery_v: self.battery_v.clone(), power: self.power.clone(), origin_deg };
        let sensors = std::thread::Builder::new().name("nxt-sensors".into()).spawn(move || poller.run()).map_err(cart_err)?;
        self.threads.push(sensors);
        Ok(())
    }
    /// Writes the command at once, from the caller's thread: one
    /// SETOUTPUTSTATE (0x80) per motor in one `write(2)`, at real-time
    /// priority where allowed ([`Wire::command`]).
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        let v = f64::from_bits(self.v_m_s.load(Ordering::Relaxed));
        self.command_at_velocity(force_n, v)
    }
    fn compensates_back_emf(&self) -> bool {
        true
    }
    fn encoder_step_m(&self) -> f64 {
        self.opts.motor.m_per_motor_degree()
    }
    /// The power for `force_n` with the back-EMF at `v_m_s` (the loop's
    /// predicted velocity; [`Cart::command`] uses the encoder's).
    fn command_at_velocity(&mut self, force_n: f64, v_m_s: f64) -> pendulum_control::Result<()> {
        let handed = Instant::now();
        let battery = f64::from_bits(self.battery_v.load(Ordering::Relaxed));
        if !battery.is_finite() {
            return Err(self.err("commanded before connect read the battery"));
        }
        let power = force_to_percent(&self.opts.motor, force_n, if v_m_s.is_finite() { v_m_s } else { 0.0 }, battery).round() as i8;
        self.power.store(i32::from(power), Ordering::Relaxed);
        let bytes: Vec<u8> = self.opts.motors.iter().flat_map(|&m| nxt::set_output_state(m, &OutputState::run(power), false)).collect();
        match self.wire.command(&bytes) {
            Ok(w) => {
                self.realtime_writes.fetch_add(w.realtime as usize, Ordering::Relaxed);
                self.link.lock().written_at(handed, w.at);
                Ok(())
            }
            Err(Refused::Closed) => Err(self.link.fault().unwrap_or(CartError::Stopped).into()),
            Err(Refused::Io(e)) => {
                let msg = format!("nxt {}: write failed: {e}", self.path);
                // a port that fails a write is gone; the brake is tried anyway
                let _ = self.wire.close(&self.opts.stop_bytes(false));
                self.link.fail(CartError::Link(msg.clone()));
                Err(cart_err(msg))
            }
        }
    }
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        self.link.take_readings()
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        // 1. brake now and close the motor gate: no command follows
        let immediate = self.wire.close(&self.opts.stop_bytes(false));
        self.link.lock().stopping = true;
        self.link.wake.notify_all();
        // 2. the sensor thread ends (after its poll's replies)
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        // 3. brake again, each motor confirming
        for &m in &self.opts.motors {
            self.transact(&nxt::set_output_state(m, &self.opts.stop_state(), true), nxt::SET_OUTPUT_STATE)?;
        }
        immediate.map_err(|e| self.err(format!("write failed: {e}")))
    }
    /// The rig's motors at the battery read last at a light load.
    fn drive(&self) -> Option<pendulum_control::plant::MotorDrive> {
        let battery = f64::from_bits(self.battery_v.load(Ordering::Relaxed));
        battery.is_finite().then(|| pendulum_control::plant::MotorDrive::ideal(self.opts.motor, battery))
    }
    /// The encoder as polled so far; the motors at the battery read last.
    fn link_model(&self) -> pendulum_control::cart::LinkModel {
        pendulum_control::cart::LinkModel { encoder: self.link.lock().encoder_link(), battery_v: self.drive().map(|d| d.battery.open_v) }
    }
    fn link_summary(&self) -> Option<String> {
        let g = self.link.lock();
        let n = g.stats.handed_to_written_ms.len();
        let rt = self.realtime_writes.load(Ordering::Relaxed);
        let hint = if rt == 0 && n > 0 { " (not permitted: CAP_SYS_NICE or an rtprio limit allows it)" } else { "" };
        Some(format!("{}; {rt} of {n} written at real-time priority (SCHED_FIFO {}){hint}", g.summary("nxt", "motor commands as 0x80 telegrams (no reply)"), super::wire::RT_PRIORITY))
    }
}

/// A cart dropped while running (an early return past the loop's stop)
/// still brakes and ends its threads.
impl Drop for NxtCart {
    fn drop(&mut self) {
        if !self.threads.is_empty() {
            let _ = self.stop();
        }
    }
}


#[cfg(test)]
#[path = "nxt_tests.rs"]
mod tests;
