//! `--cart ev3:sim[?battery=VOLTS&battery_ohm=OHMS&…]` with `--camera sim`: the real EV3
//! driver on a fake ev3dev sysfs tree whose motors drive the simulated
//! rig's cart-pole.
//!
//! The tree is a temporary folder laid out as ev3dev's classes are:
//! `tacho-motor/motor0` on outA and `motor1` on outB (large motors, 360
//! counts a turn) and `power_supply/lego-ev3-battery/voltage_now` (µV). A
//! thread polls the first motor's `command`, `duty_cycle_sp` and
//! `stop_action` every half millisecond and sets the rig's motors from them:
//! `run-direct` is a PWM share of the battery (through its internal
//! resistance, which `voltage_now` then reads under), `stop` with `brake` or `hold`
//! shorts the motors (0 V), `coast` lets them float. It rewrites every
//! motor's `position` from the rig's true travel through the cart's wheel
//! and gearing, whole (written aside, then renamed), as a sysfs read is.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use pendulum_control::cart::{Cart, CartReading};
use pendulum_control::plant::{Battery, MotorModel};
use pendulum_sim::live_rig::RigMotors;

use super::ev3::{Ev3Cart, Ev3Options, LARGE_MOTOR};

/// How often the fake tree looks at the driver's writes.
const POLL: Duration = Duration::from_micros(500);

/// The fake tree and its thread.
struct Tree {
    dir: tempfile::TempDir,
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Tree {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_whole(path: &Path, text: &str) -> std::io::Result<()> {
    let aside = path.with_extension("new");
    std::fs::write(&aside, text)?;
    std::fs::rename(&aside, path)
}

impl Tree {
    /// The tree, its battery `battery`, driving `rig` through `model`
    /// (the rig's own drive: its wheel turns the shafts).
    fn start(rig: RigMotors, model: MotorModel, battery: Battery) -> Result<Self> {
        let dir = tempfile::tempdir().context("--cart ev3:sim: cannot make the fake sysfs tree")?;
        let supply = dir.path().join("power_supply/lego-ev3-battery");
        std::fs::create_dir_all(&supply)?;
        let microvolts = |v: f64| format!("{}\n", (v * 1e6).round() as i64);
        let voltage_now = supply.join("voltage_now");
        std::fs::write(&voltage_now, microvolts(battery.open_v))?;
        let mut motors = Vec::new();
        for (name, port) in [("motor0", "ev3-ports:outA"), ("motor1", "ev3-ports:outB")] {
            let d = dir.path().join("tacho-motor").join(name);
            std::fs::create_dir_all(&d)?;
            for (f, v) in [("address", port), ("driver_name", LARGE_MOTOR), ("count_per_rot", "360"), ("position", "0"), ("duty_cycle_sp", "0"), ("command", ""), ("stop_action", "coast")] {
                std::fs::write(d.join(f), format!("{v}\n"))?;
            }
            motors.push(d);
        }
        let done = Arc::new(AtomicBool::new(false));
        let stop = done.clone();
        let thread = std::thread::Builder::new()
            .name("ev3-sim".into())
            .spawn(move || {
                let read = |f: &str| std::fs::read_to_string(motors[0].join(f)).map(|s| s.trim().to_string()).unwrap_or_default();
                let mut set = (String::new(), String::new(), String::new());
                // the PWM duty the motors run at (0 braked or floating) and the mV voltage_now says
                let (mut duty_now, mut read_mv) = (0.0, (battery.open_v * 1e3).round());
                while !stop.load(Ordering::Relaxed) {
                    let now = (read("command"), read("duty_cycle_sp"), read("stop_action"));
                    // a half-written file keeps the last drive
                    if now != set {
                        match (now.0.as_str(), now.1.parse::<f64>(), now.2.as_str()) {
                            ("run-direct", Ok(duty), _) => {
                                duty_now = duty.clamp(-100.0, 100.0) / 100.0;
                                rig.set_pwm(&model, &battery, duty_now);
                            }
                            ("stop", _, "brake" | "hold") => {
                                duty_now = 0.0;
                                rig.brake(&model);
                            }
                            ("stop", _, _) => {
                                duty_now = 0.0;
                                rig.float();
                            }
                            _ => {}
                        }
                        set = now;
                    }
                    // the battery under the motors' load of the moment, to the millivolt
                    let mv = (battery.terminal_v(&model, duty_now, rig.state().v_m_s) * 1e3).round();
                    if mv != read_mv {
                        read_mv = mv;
                        let _ = write_whole(&voltage_now, &microvolts(mv * 1e-3));
                    }
                    let counts = (rig.state().x_m / model.m_per_motor_degree()).round() as i64;
                    for m in &motors {
                        let _ = write_whole(&m.join("position"), &format!("{counts}\n"));
                    }
                    std::thread::sleep(POLL);
                }
            })
            .context("--cart ev3:sim: cannot start the fake tree's thread")?;
        Ok(Self { dir, done, thread: Some(thread) })
    }

    fn root(&self) -> PathBuf {
        self.dir.path().join("tacho-motor")
    }
}

/// The EV3 driver on the fake tree: the tree lives as long as the cart.
pub struct SimEv3 {
    cart: Ev3Cart,
    _tree: Tree,
}

impl SimEv3 {
    /// The driver (`opts`: its ports, stop and drive; the root and the
    /// battery are the tree's) on a tree driving `rig` through `truth`.
    pub fn open(rig: RigMotors, truth: MotorModel, battery: Battery, opts: Ev3Options) -> Result<Self> {
        let tree = Tree::start(rig, truth, battery)?;
        let battery = tree.dir.path().join("power_supply/lego-ev3-battery/voltage_now");
        let cart = Ev3Cart::open(&Ev3Options { root: tree.root(), battery, ..opts })?;
        Ok(Self { cart, _tree: tree })
    }
}

impl Cart for SimEv3 {
    fn name(&self) -> &str {
        "ev3 (simulated tree)"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        self.cart.connect()
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        self.cart.command(force_n)
    }
    fn command_at_velocity(&mut self, force_n: f64, v_m_s: f64) -> pendulum_control::Result<()> {
        self.cart.command_at_velocity(force_n, v_m_s)
    }
    fn compensates_back_emf(&self) -> bool {
        self.cart.compensates_back_emf()
    }
    fn drive(&self) -> Option<pendulum_control::plant::MotorDrive> {
        self.cart.drive()
    }
    fn encoder_step_m(&self) -> f64 {
        self.cart.encoder_step_m()
    }
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        self.cart.readings()
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.cart.stop()
    }
    fn heartbeat(&mut self) -> pendulum_control::Result<()> {
        self.cart.heartbeat()
    }
    fn link_summary(&self) -> Option<String> {
        self.cart.link_summary()
    }
    fn link_model(&self) -> pendulum_control::cart::LinkModel {
        self.cart.link_model()
    }
}
