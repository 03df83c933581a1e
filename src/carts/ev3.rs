//! ev3dev tacho motors through sysfs (`/sys/class/tacho-motor/motorN`),
//! chosen by port address and driver name as ev3dev2 does.
//!
//! Spec: `ev3:[DIR][?ports=outA,outB][&driver=lego-ev3-l-motor][&stop=brake|coast][&battery=FILE]`.
//! The first port's motor is the encoder. The battery's `voltage_now`
//! (µV) is read at connect and about once a second, from
//! `DIR/../power_supply/lego-ev3-battery/voltage_now` unless `battery=`
//! names the file. sysfs is local to the brick, so
//! the calls write and read attributes directly: a `duty_cycle_sp` write
//! per motor per command, a `position` read per `readings()` call.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use pendulum_control::cart::{Cart, CartReading, ReadingKind};

use super::{cart_err, force_to_percent, stop_mode, Spec, StopMode, BATTERY_EVERY};

/// The driver name of the EV3 large motor.
pub const LARGE_MOTOR: &str = "lego-ev3-l-motor";

/// Which motors, and how they stop.
#[derive(Debug, Clone)]
pub struct Ev3Options {
    /// The tacho-motor class directory.
    pub root: PathBuf,
    /// Output ports, as in `address` (`outA`, or `ev3-ports:outA`).
    pub ports: Vec<String>,
    /// The `driver_name` every chosen motor must have.
    pub driver: String,
    /// What `stop` sets `stop_action` to.
    pub stop: StopMode,
    /// The battery's `voltage_now` file (µV).
    pub battery: PathBuf,
    /// Turns forces into motor duty (two NXT-like motors unless the rig says).
    pub motor: pendulum_control::plant::MotorModel,
}

impl Ev3Options {
    pub(super) fn from_spec(spec: &mut Spec) -> Result<Self> {
        let root = PathBuf::from(if spec.path.is_empty() { "/sys/class/tacho-motor" } else { spec.path.as_str() });
        let ports: Vec<String> = spec.take("ports").unwrap_or_else(|| "outA,outB".into()).split(',').map(|p| p.trim().to_string()).collect();
        if ports.iter().any(|p| p.is_empty()) {
            bail!("--cart ev3: ports= needs a comma-separated list such as outA,outB");
        }
        let driver = spec.take("driver").unwrap_or_else(|| LARGE_MOTOR.into());
        let stop = stop_mode(spec)?;
        // ev3dev's classes sit side by side: /sys/class/{tacho-motor,power_supply}
        let battery = spec.take("battery").map(PathBuf::from).unwrap_or_else(|| root.parent().unwrap_or(Path::new("/")).join("power_supply/lego-ev3-battery/voltage_now"));
        spec.finish()?;
        Ok(Self { root, ports, driver, stop, battery, motor: pendulum_control::plant::MotorModel::nxt_pair() })
    }
}

/// The chosen tacho motors.
pub struct Ev3Cart {
    motors: Vec<(String, PathBuf)>,
    stop: StopMode,
    counts_per_rot: f64,
    origin: f64,
    running: bool,
    /// The duty cycle last written, %.
    duty: i32,
    v_m_s: f64,
    last_x: Option<(Instant, f64)>,
    write_ms: Vec<f64>,
    reads: usize,
    battery: PathBuf,
    /// The battery's last reading, V, and when it was taken.
    battery_v: f64,
    battery_read: Option<Instant>,
    /// Turns forces into duty.
    motor: pendulum_control::plant::MotorModel,
}

fn read_attr(dir: &Path, attr: &str) -> std::io::Result<String> {
    std::fs::read_to_string(dir.join(attr)).map(|s| s.trim().to_string())
}

fn port_matches(address: &str, port: &str) -> bool {
    address == port || address.rsplit_once(':').is_some_and(|(_, p)| p == port)
}

impl Ev3Cart {
    /// Finds the motor on each port under `opts.root` and checks its driver;
    /// nothing is written.
    pub fn open(opts: &Ev3Options) -> Result<Self> {
        let root = &opts.root;
        let mut found = Vec::new();
        for e in std::fs::read_dir(root).with_context(|| format!("cannot read {} (is this an ev3dev brick?)", root.display()))? {
            let dir = e.with_context(|| format!("cannot list {}", root.display()))?.path();
            if !dir.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("motor")) {
                continue;
            }
            let address = read_attr(&dir, "address").with_context(|| format!("{}: no address", dir.display()))?;
            let driver = read_attr(&dir, "driver_name").with_context(|| format!("{}: no driver_name", dir.display()))?;
            found.push((address, driver, dir));
        }
        found.sort();
        let listing = if found.is_empty() { "none".to_string() } else { found.iter().map(|(a, d, _)| format!("{a} {d}")).collect::<Vec<_>>().join(", ") };
        let mut motors: Vec<(String, PathBuf)> = Vec::new();
        for port in &opts.ports {
            if motors.iter().any(|(p, _)| p == port) {
                bail!("ev3 {}: port {port} given twice", root.display());
            }
            let Some((_, driver, dir)) = found.iter().find(|(a, _, _)| port_matches(a, port)) else {
                bail!("ev3 {}: no motor on {port} (found: {listing})", root.display());
            };
            if *driver != opts.driver {
                bail!("ev3 {}: the motor on {port} is a {driver}, expected {}", root.display(), opts.driver);
            }
            motors.push((port.clone(), dir.clone()));
        }
        if motors.is_empty() {
            bail!("ev3 {}: no port given", root.display());
        }
        Ok(Self { motors, stop: opts.stop, counts_per_rot: 360.0, origin: 0.0, running: false, duty: 0, v_m_s: 0.0, last_x: None, write_ms: Vec::new(), reads: 0, battery: opts.battery.clone(), battery_v: f64::NAN, battery_read: None, motor: opts.motor })
    }

    fn write(&self, motor: &Path, attr: &str, value: &str) -> pendulum_control::Result<()> {
        std::fs::write(motor.join(attr), value).map_err(|e| cart_err(format!("{}: {e}", motor.join(attr).display())))
    }

    /// `voltage_now` (µV), kept as the motor model's supply when usable and
    /// read at a light load (`supply_reading`, at the duty last written and
    /// the encoder's velocity); the reading is returned either way.
    fn read_battery(&mut self) -> pendulum_control::Result<f64> {
        let text = std::fs::read_to_string(&self.battery).map_err(|e| cart_err(format!("ev3: cannot read the battery's {}: {e}", self.battery.display())))?;
        let micro: f64 = text.trim().parse().map_err(|_| cart_err(format!("ev3: {}: not a voltage in µV: `{}`", self.battery.display(), text.trim())))?;
        let volts = micro / 1e6;
        let duty = if self.running { f64::from(self.duty) } else { 0.0 };
        if pendulum_control::cart::supply_reading(&self.motor, volts, duty, self.v_m_s) {
            self.battery_v = volts;
        }
        self.battery_read = Some(Instant::now());
        Ok(volts)
    }
    fn read(&self, motor: &Path, attr: &str) -> pendulum_control::Result<String> {
        read_attr(motor, attr).map_err(|e| cart_err(format!("{}: {e}", motor.join(attr).display())))
    }

    fn position_counts(&self) -> pendulum_control::Result<f64> {
        let pos = self.read(&self.motors[0].1, "position")?;
        pos.parse().map_err(|_| cart_err(format!("{}: bad position `{pos}`", self.motors[0].1.display())))
    }
}

impl Cart for Ev3Cart {
    fn name(&self) -> &str {
        "ev3"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        // the battery first: under the minimum nothing else is asked
        let volts = self.read_battery()?;
        pendulum_control::cart::check_battery(&format!("ev3 {}", self.battery.display()), volts)?;
        // the first readings() reports it (read again)
        self.battery_read = None;
        let mut cprs = Vec::new();
        for (_, m) in &self.motors {
            let cpr = self.read(m, "count_per_rot")?;
            let cpr: f64 = cpr.parse().map_err(|_| cart_err(format!("{}: bad count_per_rot `{cpr}`", m.display())))?;
            if !(cpr > 0.0) {
                return Err(cart_err(format!("{}: count_per_rot must be positive", m.display())));
            }
            cprs.push(cpr);
        }
        // the first port's motor is the encoder
        self.counts_per_rot = cprs[0];
        self.origin = self.position_counts()?;
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        self.command_at_velocity(force_n, self.v_m_s)
    }
    fn compensates_back_emf(&self) -> bool {
        true
    }
    fn encoder_step_m(&self) -> f64 {
        360.0 * self.motor.m_per_motor_degree() / self.counts_per_rot
    }
    /// The duty cycle for `force_n` with the back-EMF at `v_m_s` (the
    /// loop's predicted velocity; [`Cart::command`] uses the encoder's).
    fn command_at_velocity(&mut self, force_n: f64, v_m_s: f64) -> pendulum_control::Result<()> {
        let t0 = Instant::now();
        if !self.battery_v.is_finite() {
            return Err(cart_err("ev3: commanded before connect read the battery"));
        }
        let duty = force_to_percent(&self.motor, force_n, if v_m_s.is_finite() { v_m_s } else { 0.0 }, self.battery_v).round() as i32;
        self.duty = duty;
        for (_, m) in &self.motors {
            self.write(m, "duty_cycle_sp", &duty.to_string())?;
            if !self.running {
                self.write(m, "command", "run-direct")?;
            }
        }
        self.running = true;
        self.write_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        Ok(())
    }
    /// Reads `position` now: one encoder reading.
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        let t0 = Instant::now();
        let counts = self.position_counts()?;
        let half = t0.elapsed() / 2;
        let t = t0 + half;
        // the tacho's turns through the rig's wheel and gearing
        let x_m = (counts - self.origin) / self.counts_per_rot * 360.0 * self.motor.m_per_motor_degree();
        if let Some((t_last, x_last)) = self.last_x {
            let dt = (t - t_last).as_secs_f64();
            if dt > 0.0 {
                self.v_m_s = (x_m - x_last) / dt;
            }
        }
        self.last_x = Some((t, x_m));
        self.reads += 1;
        let mut out = vec![CartReading { kind: ReadingKind::Encoder { x_m }, t, t_uncertainty: half }];
        if self.battery_read.is_none_or(|b| b.elapsed() >= BATTERY_EVERY) {
            let t0 = Instant::now();
            let volts = self.read_battery()?;
            out.push(CartReading { kind: ReadingKind::Battery { volts }, t: t0, t_uncertainty: t0.elapsed() });
        }
        Ok(out)
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        let action = match self.stop {
            StopMode::Brake => "brake",
            StopMode::Coast => "coast",
        };
        let mut first_err = None;
        // every motor is stopped even if one write fails
        for (_, m) in &self.motors {
            if let Err(e) = self.write(m, "stop_action", action).and_then(|_| self.write(m, "command", "stop")) {
                first_err.get_or_insert(e);
            }
        }
        self.running = false;
        first_err.map_or(Ok(()), Err)
    }
    /// The rig's motors at the battery read last at a light load.
    fn drive(&self) -> Option<pendulum_control::plant::MotorDrive> {
        self.battery_v.is_finite().then(|| pendulum_control::plant::MotorDrive::ideal(self.motor, self.battery_v))
    }
    /// `position` read at every tick; the motors at the battery read last.
    fn link_model(&self) -> pendulum_control::cart::LinkModel {
        pendulum_control::cart::LinkModel { encoder: pendulum_control::cart::EncoderLink::EachTick, battery_v: self.drive().map(|d| d.battery.open_v) }
    }
    fn link_summary(&self) -> Option<String> {
        let mut w = self.write_ms.clone();
        w.sort_by(f64::total_cmp);
        let p50 = w.get(w.len() / 2).copied().unwrap_or(f64::NAN);
        let ports: Vec<&str> = self.motors.iter().map(|(p, _)| p.as_str()).collect();
        Some(format!("ev3: {} commands to {} (duty_cycle_sp per motor), p50 {p50:.3} ms each; {} position reads", w.len(), ports.join(","), self.reads))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fake trees' wheel: the NXT pair's, as the driver's default motor model.
    const WHEEL_RADIUS_M: f64 = 0.028;

    /// A fake sysfs class directory: tacho-motor/ with (name, address,
    /// driver) per motor, and power_supply/lego-ev3-battery at 9 V.
    fn tree(motors: &[(&str, &str, &str)]) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let battery = dir.path().join("power_supply/lego-ev3-battery");
        std::fs::create_dir_all(&battery).unwrap();
        std::fs::write(battery.join("voltage_now"), format!("{}\n", (crate::carts::BATTERY_V * 1e6) as i64)).unwrap();
        std::fs::create_dir(dir.path().join("tacho-motor")).unwrap();
        for (name, address, driver) in motors {
            let d = root(&dir).join(name);
            std::fs::create_dir(&d).unwrap();
            for (f, v) in [("address", format!("{address}\n")), ("driver_name", format!("{driver}\n")), ("count_per_rot", "360\n".into()), ("position", "720\n".into()), ("duty_cycle_sp", "0".into()), ("stop_action", "coast".into())] {
                std::fs::write(d.join(f), v).unwrap();
            }
        }
        dir
    }

    /// The tree's tacho-motor class directory.
    fn root(dir: &tempfile::TempDir) -> PathBuf {
        dir.path().join("tacho-motor")
    }

    fn opts(root: &Path, query: &str) -> Result<Ev3Options> {
        let mut s = Spec::parse("ev3", &format!("{}{query}", root.display()))?;
        Ev3Options::from_spec(&mut s)
    }

    #[test]
    fn motors_are_chosen_by_port_and_driver() {
        // sysfs lists motor0 on outC (a medium motor): it must not be driven
        let dir = tree(&[("motor0", "ev3-ports:outC", "lego-ev3-m-motor"), ("motor1", "ev3-ports:outB", LARGE_MOTOR), ("motor2", "outA", LARGE_MOTOR)]);
        let mut cart = Ev3Cart::open(&opts(&root(&dir), "").unwrap()).unwrap();
        assert_eq!(cart.motors.iter().map(|(p, d)| (p.as_str(), d.file_name().unwrap().to_str().unwrap())).collect::<Vec<_>>(), [("outA", "motor2"), ("outB", "motor1")]);
        cart.connect().unwrap();
        cart.command(-3.0).unwrap();
        let a = root(&dir).join("motor2");
        assert_eq!(std::fs::read_to_string(a.join("command")).unwrap(), "run-direct");
        let duty: i32 = std::fs::read_to_string(a.join("duty_cycle_sp")).unwrap().parse().unwrap();
        assert_eq!(duty, force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), -3.0, 0.0, crate::carts::BATTERY_V).round() as i32);
        assert!(!root(&dir).join("motor0/command").exists(), "the medium motor on outC was left alone");
        std::fs::write(a.join("position"), "1080\n").unwrap();
        let r = cart.readings().unwrap();
        let ReadingKind::Encoder { x_m } = r[0].kind else { panic!() };
        assert!((x_m - 2.0 * std::f64::consts::PI * WHEEL_RADIUS_M).abs() < 1e-12, "one turn since connect: {x_m}");
        cart.stop().unwrap();
        for m in ["motor1", "motor2"] {
            assert_eq!(std::fs::read_to_string(root(&dir).join(m).join("command")).unwrap(), "stop");
            assert_eq!(std::fs::read_to_string(root(&dir).join(m).join("stop_action")).unwrap(), "brake");
        }
        // other ports, by option; coast only when asked
        let mut c = Ev3Cart::open(&opts(&root(&dir), "?ports=outC&driver=lego-ev3-m-motor&stop=coast").unwrap()).unwrap();
        c.stop().unwrap();
        assert_eq!(std::fs::read_to_string(root(&dir).join("motor0/stop_action")).unwrap(), "coast");
    }

    /// A battery under 6 V is refused at connect with one line, before any
    /// motor attribute is written; a good one scales the duty cycle.
    #[test]
    fn the_battery_scales_the_duty_and_a_flat_one_is_refused() {
        let dir = tree(&[("motor0", "ev3-ports:outA", LARGE_MOTOR), ("motor1", "ev3-ports:outB", LARGE_MOTOR)]);
        let voltage = dir.path().join("power_supply/lego-ev3-battery/voltage_now");
        std::fs::write(&voltage, "0\n").unwrap();
        let mut cart = Ev3Cart::open(&opts(&root(&dir), "").unwrap()).unwrap();
        let e = cart.connect().unwrap_err().to_string();
        assert!(e.contains("the battery reads 0.000 V, under the 6 V") && !e.contains('\n'), "{e}");
        assert!(!root(&dir).join("motor0/command").exists(), "nothing was written");
        std::fs::write(&voltage, "7400000\n").unwrap();
        let mut cart = Ev3Cart::open(&opts(&root(&dir), "").unwrap()).unwrap();
        cart.connect().unwrap();
        cart.command(5.9).unwrap();
        let duty: i32 = std::fs::read_to_string(root(&dir).join("motor0/duty_cycle_sp")).unwrap().parse().unwrap();
        assert_eq!(duty, force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, 7.4).round() as i32);
        let r = cart.readings().unwrap();
        assert!(r.iter().any(|r| r.kind == ReadingKind::Battery { volts: 7.4 }), "{r:?}");
        // a reading under the minimum mid-run is reported, not used: 0 V
        // would make every command full power
        std::fs::write(&voltage, "0\n").unwrap();
        cart.battery_read = None;
        let r = cart.readings().unwrap();
        assert!(r.iter().any(|r| r.kind == ReadingKind::Battery { volts: 0.0 }), "{r:?}");
        cart.command(5.9).unwrap();
        let duty: i32 = std::fs::read_to_string(root(&dir).join("motor0/duty_cycle_sp")).unwrap().parse().unwrap();
        assert_eq!(duty, force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 5.9, 0.0, 7.4).round() as i32, "still scaled by the last usable 7.4 V");
        // another file by option
        std::fs::write(dir.path().join("mine"), "8100000").unwrap();
        let mut cart = Ev3Cart::open(&opts(&root(&dir), &format!("?battery={}", dir.path().join("mine").display())).unwrap()).unwrap();
        cart.connect().unwrap();
        assert_eq!(cart.battery_v, 8.1);
    }

    #[test]
    fn a_missing_or_wrong_motor_is_an_error_before_anything_moves() {
        let dir = tree(&[("motor0", "ev3-ports:outA", LARGE_MOTOR), ("motor1", "ev3-ports:outC", "lego-ev3-m-motor")]);
        let e = Ev3Cart::open(&opts(&root(&dir), "").unwrap()).err().unwrap().to_string();
        assert!(e.contains("no motor on outB") && e.contains("ev3-ports:outC lego-ev3-m-motor"), "{e}");
        let e = Ev3Cart::open(&opts(&root(&dir), "?ports=outA,outC").unwrap()).err().unwrap().to_string();
        assert!(e.contains("the motor on outC is a lego-ev3-m-motor, expected lego-ev3-l-motor"), "{e}");
        assert!(Ev3Cart::open(&opts(&root(&dir), "?ports=outA,outA").unwrap()).is_err());
        assert!(Ev3Cart::open(&opts(&root(&dir).join("none"), "").unwrap()).is_err());
        assert!(opts(&root(&dir), "?ports=outA,").is_err());
        for m in ["motor0", "motor1"] {
            assert!(!root(&dir).join(m).join("command").exists(), "nothing was written");
        }
    }

    /// A tacho-motor tree whose motors drive the paper's cart-pole (the rod
    /// hanging): every 0.5 ms the first motor's `duty_cycle_sp` and
    /// `command` are read, the pair's force is the DC motor's at that share of 9 V and
    /// the cart's true velocity (shorted when stopped with `brake`, free
    /// with `coast`), the plant takes an RK4 step, and each motor's
    /// `position` is rewritten (atomically, as sysfs reads are whole).
    struct PhysicsTree {
        dir: tempfile::TempDir,
        done: std::sync::Arc<std::sync::atomic::AtomicBool>,
        delivered: std::sync::Arc<std::sync::Mutex<Vec<(Instant, f64)>>>,
        state: std::sync::Arc<std::sync::Mutex<(Instant, pendulum_control::plant::State)>>,
        thread: Option<std::thread::JoinHandle<()>>,
    }

    impl PhysicsTree {
        fn start() -> Self {
            use pendulum_control::plant::{MotorModel, Params, Plant, State};
            use std::sync::{atomic::Ordering, Arc, Mutex};
            let dir = tree(&[("motor0", "ev3-ports:outA", LARGE_MOTOR), ("motor1", "ev3-ports:outB", LARGE_MOTOR)]);
            let motors: Vec<PathBuf> = ["motor0", "motor1"].iter().map(|m| root(&dir).join(m)).collect();
            fn write_position(motors: &[PathBuf], x: f64) {
                let counts = (x / (2.0 * std::f64::consts::PI * WHEEL_RADIUS_M) * 360.0).round() as i64;
                for m in motors {
                    std::fs::write(m.join("position.new"), format!("{counts}\n")).unwrap();
                    std::fs::rename(m.join("position.new"), m.join("position")).unwrap();
                }
            }
            let initial = State::at_angle(std::f64::consts::PI);
            write_position(&motors, initial.x_m);
            let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
            let delivered = Arc::new(Mutex::new(Vec::new()));
            let state = Arc::new(Mutex::new((Instant::now(), initial)));
            let (d, l, st) = (done.clone(), delivered.clone(), state.clone());
            let thread = std::thread::spawn(move || {
                let plant = Plant::new(Params::paper()).unwrap();
                let motor = MotorModel::nxt_pair();
                let step = std::time::Duration::from_millis(1);
                let (mut t, mut s) = (Instant::now(), initial);
                let mut duty = 0.0;
                while !d.load(Ordering::Relaxed) {
                    std::thread::sleep(step / 2);
                    // a half-written file keeps the last value
                    if let Some(v) = std::fs::read_to_string(motors[0].join("duty_cycle_sp")).ok().and_then(|v| v.trim().parse::<f64>().ok()) {
                        duty = v;
                    }
                    let command = std::fs::read_to_string(motors[0].join("command")).unwrap_or_default();
                    let stop_action = std::fs::read_to_string(motors[0].join("stop_action")).unwrap_or_default();
                    while t + step <= Instant::now() {
                        let force = match (command.trim(), stop_action.trim()) {
                            ("run-direct", _) => motor.force_n(crate::carts::BATTERY_V * duty / 100.0, s.v_m_s),
                            ("stop", "brake" | "hold") => motor.force_n(0.0, s.v_m_s),
                            _ => 0.0,
                        };
                        s = plant.rk4_step(&s, force, step.as_secs_f64());
                        l.lock().unwrap().push((t + step / 2, force));
                        t += step;
                    }
                    *st.lock().unwrap() = (t, s);
                    write_position(&motors, s.x_m);
                }
            });
            Self { dir, done, delivered, state, thread: Some(thread) }
        }
    }

    impl Drop for PhysicsTree {
        fn drop(&mut self) {
            self.done.store(true, std::sync::atomic::Ordering::Relaxed);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    /// EV3's actuator fidelity (issue #27): [`crate::carts::fidelity`]
    /// through this driver's `duty_cycle_sp`, against [`PhysicsTree`].
    /// sysfs is local to the brick: the link is instant. The driver reads
    /// no angle sensor, so the rod's true angle stands for the camera's.
    /// The fake polls files and rewrites `position` at most every 0.5 ms
    /// (a real tacho count is read when asked), and under a loaded machine
    /// that jitter spreads the figures (0.5 Hz: gain 0.89–1.04, phase −28°
    /// to +3° over runs): only the observer's advantage is checked here,
    /// and issue #27's goals on the NXT.
    #[test]
    fn actuator_fidelity_ev3() {
        use crate::carts::fidelity::{check, run_all, Link, Rig, Strict};
        let results = run_all(&[Link::Instant], |_link| {
            let tree = PhysicsTree::start();
            let mut cart = Ev3Cart::open(&opts(&root(&tree.dir), "").unwrap()).unwrap();
            cart.connect().unwrap();
            let (delivered, state) = (tree.delivered.clone(), tree.state.clone());
            Rig {
                cart: Box::new(cart),
                delivered: Box::new(move || delivered.lock().unwrap().clone()),
                angle: Some(Box::new(move || {
                    let (t, s) = *state.lock().unwrap();
                    (t, s.theta_rad)
                })),
                keep: Box::new(tree),
            }
        });
        check("ev3", &results, &[Link::Instant], Strict::ObserverBeatsEncoder);
    }
}
