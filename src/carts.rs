//! Cart drivers behind `pendulum_control::cart::Cart`: `sim`, `nxt:PATH`,
//! `ev3:[SYSFS_DIR]`, `serial:PATH`. The wire formats are in the control
//! crate; this module moves the bytes.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use pendulum_control::cart::{nxt, serial_frame, serial_parse, Cart};
use pendulum_control::plant::{MotorModel, Params, Plant, State};
use pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT;
use pendulum_control::ControlError;

/// NXT battery voltage the power percentage refers to, V.
const BATTERY_V: f64 = 9.0;
/// Serial link timeout for a reply.
const REPLY_TIMEOUT: Duration = Duration::from_millis(300);

fn cart_err(e: impl std::fmt::Display) -> ControlError {
    ControlError::Cart(e.to_string())
}

/// Motor power (−100..100 %) for a force at a cart velocity, through the
/// NXT motor model (two motors, 28 mm wheels) and a 9 V battery.
pub fn force_to_percent(force_n: f64, v_m_s: f64) -> f64 {
    (MotorModel::nxt_pair().voltage_v(force_n, v_m_s) / BATTERY_V * 100.0).clamp(-100.0, 100.0)
}

/// Cart velocity from successive encoder positions (for the motor model's back-EMF).
#[derive(Default)]
struct VelocityFromPosition {
    last: Option<(Instant, f64)>,
    v_m_s: f64,
}

impl VelocityFromPosition {
    fn update(&mut self, x: f64) {
        let now = Instant::now();
        if let Some((t0, x0)) = self.last {
            let dt = (now - t0).as_secs_f64();
            if dt > 0.0 {
                self.v_m_s = (x - x0) / dt;
            }
        }
        self.last = Some((now, x));
    }
}

/// Opens a cart from its spec.
pub fn open(spec: &str) -> Result<Box<dyn Cart>> {
    let (kind, arg) = spec.split_once(':').unwrap_or((spec, ""));
    Ok(match kind {
        "sim" => Box::new(SimCart::new()),
        "serial" if !arg.is_empty() => Box::new(SerialCart::open(arg)?),
        "nxt" if !arg.is_empty() => Box::new(NxtCart::open(arg)?),
        "ev3" => Box::new(Ev3Cart::open(if arg.is_empty() { Path::new("/sys/class/tacho-motor") } else { Path::new(arg) })?),
        _ => bail!("unknown --cart `{spec}` (expected sim, nxt:/dev/rfcomm0, ev3:[SYSFS_DIR] or serial:/dev/ttyUSB0)"),
    })
}

fn open_port(path: &str) -> Result<Box<dyn serialport::SerialPort>> {
    serialport::new(path, 115_200).timeout(REPLY_TIMEOUT).open().with_context(|| format!("cannot open the cart's port {path}"))
}

/// The simulator, driven in real time: each command integrates the plant
/// from the previous command's wall-clock time to now.
pub struct SimCart {
    plant: Plant,
    state: State,
    force_n: f64,
    last: Option<Instant>,
}

impl SimCart {
    /// The `paper` plant, upright, at rest.
    pub fn new() -> Self {
        Self { plant: Plant { params: Params::paper() }, state: State::default(), force_n: 0.0, last: None }
    }
    fn advance(&mut self) {
        let now = Instant::now();
        if let Some(t0) = self.last {
            let mut left = (now - t0).as_secs_f64();
            while left > 0.0 {
                let dt = left.min(1e-3);
                self.state = self.plant.rk4_step(&self.state, self.force_n, dt);
                left -= dt;
            }
        }
        self.last = Some(now);
    }
}

impl Cart for SimCart {
    fn name(&self) -> &str {
        "sim"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        self.advance();
        self.force_n = force_n;
        Ok(())
    }
    fn encoder_m(&mut self) -> pendulum_control::Result<Option<f64>> {
        self.advance();
        Ok(Some(self.state.x_m))
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.advance();
        self.force_n = 0.0;
        Ok(())
    }
}

/// The documented `serial:` line protocol.
pub struct SerialCart {
    path: String,
    reader: BufReader<Box<dyn serialport::SerialPort>>,
    writer: Box<dyn serialport::SerialPort>,
    seq: u32,
    last_beat: Instant,
    m_per_count: f64,
}

impl SerialCart {
    /// Opens the port (the board is asked to identify itself in `connect`).
    pub fn open(path: &str) -> Result<Self> {
        let port = open_port(path)?;
        let writer = port.try_clone().with_context(|| format!("{path}: cannot share the port"))?;
        Ok(Self { path: path.to_string(), reader: BufReader::new(port), writer, seq: 0, last_beat: Instant::now(), m_per_count: NXT_ENCODER_M_PER_COUNT })
    }

    fn request(&mut self, body: &str, expect: &str) -> pendulum_control::Result<String> {
        self.writer.write_all(serial_frame(body).as_bytes()).map_err(|e| cart_err(format!("{}: write failed: {e}", self.path)))?;
        self.writer.flush().map_err(|e| cart_err(format!("{}: {e}", self.path)))?;
        let mut line = String::new();
        loop {
            line.clear();
            match self.reader.read_line(&mut line) {
                Ok(0) => return Err(cart_err(format!("{}: the link closed", self.path))),
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Err(cart_err(format!("{}: no answer to `{body}` within {} ms", self.path, REPLY_TIMEOUT.as_millis()))),
                Err(e) => return Err(cart_err(format!("{}: read failed: {e}", self.path))),
            }
            if line.trim().is_empty() {
                continue;
            }
            let reply = serial_parse(line.trim())?;
            if reply.starts_with("ERR") {
                return Err(cart_err(format!("{}: the board answered `{reply}` to `{body}`", self.path)));
            }
            if reply.starts_with(expect) {
                self.last_beat = Instant::now();
                return Ok(reply);
            }
        }
    }
}

impl Cart for SerialCart {
    fn name(&self) -> &str {
        "serial"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        self.request("V", "V ").map(|_| ())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        let mn = (force_n * 1000.0).round() as i64;
        self.request(&format!("F {mn}"), "OK F").map(|_| ())
    }
    fn encoder_m(&mut self) -> pendulum_control::Result<Option<f64>> {
        let r = self.request("E", "E ")?;
        let mut it = r.split_whitespace().skip(1);
        let counts: i64 = it.next().and_then(|c| c.parse().ok()).ok_or_else(|| cart_err(format!("bad encoder reply `{r}`")))?;
        if let Some(um) = it.next().and_then(|c| c.parse::<f64>().ok()) {
            self.m_per_count = um * 1e-6;
        }
        Ok(Some(counts as f64 * self.m_per_count))
    }
    fn heartbeat(&mut self) -> pendulum_control::Result<()> {
        if self.last_beat.elapsed() >= Duration::from_millis(100) {
            self.seq += 1;
            let seq = self.seq;
            self.request(&format!("H {seq}"), "H ")?;
        }
        Ok(())
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.request("S", "OK S").map(|_| ())
    }
}

/// LEGO NXT over Bluetooth (rfcomm) or USB serial: motors on ports A and B,
/// the HiTechnic angle sensor on port 1.
pub struct NxtCart {
    path: String,
    port: Box<dyn serialport::SerialPort>,
    velocity: VelocityFromPosition,
}

impl NxtCart {
    /// Opens the link.
    pub fn open(path: &str) -> Result<Self> {
        Ok(Self { path: path.to_string(), port: open_port(path)?, velocity: VelocityFromPosition::default() })
    }

    fn transact(&mut self, telegram: &[u8], opcode: u8) -> pendulum_control::Result<Vec<u8>> {
        self.port.write_all(telegram).map_err(|e| cart_err(format!("{}: write failed: {e}", self.path)))?;
        let mut len = [0u8; 2];
        self.port.read_exact(&mut len).map_err(|e| cart_err(format!("{}: no reply to opcode 0x{opcode:02X}: {e}", self.path)))?;
        let mut body = vec![0u8; u16::from_le_bytes(len) as usize];
        self.port.read_exact(&mut body).map_err(|e| cart_err(format!("{}: short reply: {e}", self.path)))?;
        nxt::check_reply(&body, opcode).map(|p| p.to_vec()).map_err(cart_err)
    }
}

impl Cart for NxtCart {
    fn name(&self) -> &str {
        "nxt"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        self.transact(&nxt::get_output_state(0), nxt::GET_OUTPUT_STATE)?;
        self.transact(&nxt::set_input_lowspeed(0), nxt::SET_INPUT_MODE)?;
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        let p = force_to_percent(force_n, self.velocity.v_m_s).round() as i8;
        for port in [0u8, 1] {
            self.transact(&nxt::set_output_state(port, p, true), nxt::SET_OUTPUT_STATE)?;
        }
        Ok(())
    }
    fn encoder_m(&mut self) -> pendulum_control::Result<Option<f64>> {
        let payload = self.transact(&nxt::get_output_state(0), nxt::GET_OUTPUT_STATE)?;
        let x = nxt::rotation_count(&payload).map_err(cart_err)? as f64 * NXT_ENCODER_M_PER_COUNT;
        self.velocity.update(x);
        Ok(Some(x))
    }
    fn angle_sensor_rad(&mut self) -> pendulum_control::Result<Option<f64>> {
        self.transact(&nxt::ls_write_angle(0), nxt::LS_WRITE)?;
        let payload = self.transact(&nxt::ls_read(0), nxt::LS_READ)?;
        let deg = nxt::hitechnic_angle_deg(&payload).map_err(cart_err)? as f64;
        // 0–359° with 0 upright: wrap to (−180°, 180°]
        let wrapped = if deg > 180.0 { deg - 360.0 } else { deg };
        Ok(Some(wrapped.to_radians()))
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        for port in [0u8, 1] {
            self.transact(&nxt::set_output_state(port, 0, false), nxt::SET_OUTPUT_STATE)?;
        }
        Ok(())
    }
}

/// ev3dev tacho motors through sysfs (`/sys/class/tacho-motor/motorN`).
pub struct Ev3Cart {
    motors: Vec<PathBuf>,
    counts_per_rot: f64,
    running: bool,
    velocity: VelocityFromPosition,
}

impl Ev3Cart {
    /// Finds the motors under `root`.
    pub fn open(root: &Path) -> Result<Self> {
        let mut motors: Vec<PathBuf> = std::fs::read_dir(root)
            .with_context(|| format!("cannot read {} (is this an ev3dev brick?)", root.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("motor")))
            .collect();
        motors.sort();
        if motors.is_empty() {
            bail!("no tacho motor under {}", root.display());
        }
        Ok(Self { motors, counts_per_rot: 360.0, running: false, velocity: VelocityFromPosition::default() })
    }

    fn write(&self, motor: &Path, attr: &str, value: &str) -> pendulum_control::Result<()> {
        std::fs::write(motor.join(attr), value).map_err(|e| cart_err(format!("{}: {e}", motor.join(attr).display())))
    }

    fn read(&self, motor: &Path, attr: &str) -> pendulum_control::Result<String> {
        std::fs::read_to_string(motor.join(attr)).map(|s| s.trim().to_string()).map_err(|e| cart_err(format!("{}: {e}", motor.join(attr).display())))
    }
}

impl Cart for Ev3Cart {
    fn name(&self) -> &str {
        "ev3"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        for m in &self.motors {
            self.read(m, "address")?;
        }
        let cpr = self.read(&self.motors[0], "count_per_rot")?;
        self.counts_per_rot = cpr.parse().map_err(|_| cart_err(format!("bad count_per_rot `{cpr}`")))?;
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        let duty = force_to_percent(force_n, self.velocity.v_m_s).round() as i32;
        for m in &self.motors {
            self.write(m, "duty_cycle_sp", &duty.to_string())?;
            if !self.running {
                self.write(m, "command", "run-direct")?;
            }
        }
        self.running = true;
        Ok(())
    }
    fn encoder_m(&mut self) -> pendulum_control::Result<Option<f64>> {
        let pos = self.read(&self.motors[0], "position")?;
        let counts: f64 = pos.parse().map_err(|_| cart_err(format!("bad position `{pos}`")))?;
        let x = counts / self.counts_per_rot * 2.0 * std::f64::consts::PI * 0.028;
        self.velocity.update(x);
        Ok(Some(x))
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        for m in &self.motors {
            self.write(m, "stop_action", "brake")?;
            self.write(m, "command", "stop")?;
        }
        self.running = false;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::FromRawFd;

    fn pty() -> (std::fs::File, String, std::fs::File) {
        let (mut master, mut slave) = (0, 0);
        let rc = unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()) };
        assert_eq!(rc, 0);
        let name = unsafe { std::ffi::CStr::from_ptr(libc::ttyname(slave)) }.to_string_lossy().to_string();
        unsafe { (std::fs::File::from_raw_fd(master), name, std::fs::File::from_raw_fd(slave)) }
    }

    /// A simulated NXT brick: answers direct commands as the firmware does
    /// (Bluetooth framing), with a motor that turns by its power each
    /// SETOUTPUTSTATE and a HiTechnic sensor reading 91°.
    fn fake_nxt(master: std::fs::File) -> std::sync::Arc<std::sync::Mutex<Vec<Vec<u8>>>> {
        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let l = log.clone();
        std::thread::spawn(move || {
            let mut r = master.try_clone().unwrap();
            let mut w = master;
            let mut rotation: i32 = 0;
            let mut ls_pending = false;
            loop {
                let mut len = [0u8; 2];
                if r.read_exact(&mut len).is_err() {
                    return;
                }
                let mut t = vec![0u8; u16::from_le_bytes(len) as usize];
                if r.read_exact(&mut t).is_err() {
                    return;
                }
                l.lock().unwrap().push(t.clone());
                let op = t[1];
                let reply: Vec<u8> = match op {
                    nxt::SET_OUTPUT_STATE => {
                        rotation += t[3] as i8 as i32;
                        vec![0x02, op, 0]
                    }
                    nxt::GET_OUTPUT_STATE => {
                        let mut v = vec![0x02, op, 0, t[2], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
                        v.extend_from_slice(&rotation.to_le_bytes());
                        v
                    }
                    nxt::SET_INPUT_MODE => vec![0x02, op, 0],
                    nxt::LS_WRITE => {
                        ls_pending = t[5] == nxt::HITECHNIC_ADDRESS && t[6] == nxt::HITECHNIC_ANGLE_REGISTER;
                        vec![0x02, op, 0]
                    }
                    nxt::LS_READ if ls_pending => {
                        let mut v = vec![0x02, op, 0, 2, 45, 1];
                        v.resize(3 + 1 + 16, 0);
                        v
                    }
                    _ => vec![0x02, op, 0xDD],
                };
                let _ = w.write_all(&nxt::frame(&reply));
            }
        });
        log
    }

    #[test]
    fn nxt_driver_against_a_simulated_brick() {
        let (master, name, _slave) = pty();
        let log = fake_nxt(master);
        let mut cart = NxtCart::open(&name).unwrap();
        cart.connect().unwrap();
        cart.command(5.0).unwrap();
        let x = cart.encoder_m().unwrap().unwrap();
        let p = force_to_percent(5.0, 0.0).round();
        assert!((x - p * 2.0 * NXT_ENCODER_M_PER_COUNT).abs() < 1e-12, "both motors turned by {p}: x = {x}");
        let a = cart.angle_sensor_rad().unwrap().unwrap();
        assert!((a.to_degrees() - 91.0).abs() < 1e-9);
        cart.stop().unwrap();
        let sent = log.lock().unwrap().clone();
        let last = sent.last().unwrap();
        assert_eq!((last[1], last[3], last[4]), (nxt::SET_OUTPUT_STATE, 0, nxt::MODE_BRAKE), "stop brakes at power 0");
    }

    #[test]
    fn nxt_driver_reports_a_silent_brick() {
        let (_master, name, _slave) = pty();
        let mut cart = NxtCart::open(&name).unwrap();
        let e = cart.connect().unwrap_err().to_string();
        assert!(e.contains("no reply"), "{e}");
    }

    #[test]
    fn ev3_driver_against_a_fake_sysfs_tree() {
        let dir = tempfile::tempdir().unwrap();
        for m in ["motor0", "motor1"] {
            let d = dir.path().join(m);
            std::fs::create_dir(&d).unwrap();
            for (f, v) in [("address", "outA\n"), ("count_per_rot", "360\n"), ("position", "720\n"), ("command", ""), ("duty_cycle_sp", "0"), ("stop_action", "coast")] {
                std::fs::write(d.join(f), v).unwrap();
            }
        }
        let mut cart = Ev3Cart::open(dir.path()).unwrap();
        cart.connect().unwrap();
        cart.command(-3.0).unwrap();
        let m0 = dir.path().join("motor0");
        assert_eq!(std::fs::read_to_string(m0.join("command")).unwrap(), "run-direct");
        let duty: i32 = std::fs::read_to_string(m0.join("duty_cycle_sp")).unwrap().parse().unwrap();
        assert_eq!(duty, force_to_percent(-3.0, 0.0).round() as i32);
        let x = cart.encoder_m().unwrap().unwrap();
        assert!((x - 2.0 * 2.0 * std::f64::consts::PI * 0.028).abs() < 1e-12, "two turns of a 28 mm wheel");
        cart.stop().unwrap();
        assert_eq!(std::fs::read_to_string(m0.join("command")).unwrap(), "stop");
        assert_eq!(std::fs::read_to_string(m0.join("stop_action")).unwrap(), "brake");
        assert!(Ev3Cart::open(&dir.path().join("none")).is_err());
    }

    #[test]
    fn sim_cart_runs_in_real_time() {
        let mut c = SimCart::new();
        c.connect().unwrap();
        c.command(2.0).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let x = c.encoder_m().unwrap().unwrap();
        assert!(x > 0.0, "the force moved the cart: {x}");
        assert!(open("bogus").is_err());
    }
}
