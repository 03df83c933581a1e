//! Cart drivers behind `pendulum_control::cart::Cart`: `sim`, `nxt:PATH`,
//! `ev3:[SYSFS_DIR]`, `serial:PATH`, each optionally followed by
//! `?key=value&…` options. The wire formats are in the control crate; this
//! module moves the bytes. The NXT and serial drivers read on their own
//! thread and never make the control loop wait on the link.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use pendulum_control::cart::{Cart, CartError};
use pendulum_control::plant::{MotorModel, Plant, State};
use pendulum_control::ControlError;

mod ev3;
mod ev3_sim;
#[cfg(test)]
mod fidelity;
mod link;
mod nxt;
pub mod nxt_sim;
mod nxt_usb;
mod serial;
mod wire;

pub use ev3::Ev3Cart;
pub use nxt::NxtCart;
pub use serial::SerialCart;

/// A fresh NXT battery, V: the simulated devices' default.
const BATTERY_V: f64 = 9.0;
/// How often a motor driver reads its battery again.
const BATTERY_EVERY: Duration = Duration::from_secs(1);
/// Serial link timeout for a reply.
const REPLY_TIMEOUT: Duration = Duration::from_millis(300);

/// A link's failure, as the control crate's error.
fn cart_err(e: impl std::fmt::Display) -> ControlError {
    ControlError::Cart(CartError::Link(e.to_string()))
}

/// Motor power (−100..100 %) for a force at a cart velocity, through the
/// cart's motor model (the rig's `[plant]` drive; two NXT motors on 28 mm
/// wheels by default) and the battery's voltage (the power is a PWM share
/// of it).
pub fn force_to_percent(motor: &MotorModel, force_n: f64, v_m_s: f64, battery_v: f64) -> f64 {
    pendulum_control::plant::MotorDrive { motor: *motor, battery_v }.percent(force_n, v_m_s)
}

/// `PATH?key=value&key=value`: the path and its options, each taken once.
struct Spec {
    kind: String,
    path: String,
    opts: Vec<(String, String)>,
}

impl Spec {
    fn parse(kind: &str, arg: &str) -> Result<Self> {
        let (path, query) = arg.split_once('?').unwrap_or((arg, ""));
        let mut opts = Vec::new();
        for kv in query.split('&').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').with_context(|| format!("--cart {kind}: option `{kv}` is not key=value"))?;
            opts.push((k.to_string(), v.to_string()));
        }
        Ok(Self { kind: kind.to_string(), path: path.to_string(), opts })
    }

    /// Removes and returns an option.
    fn take(&mut self, key: &str) -> Option<String> {
        let i = self.opts.iter().position(|(k, _)| k == key)?;
        Some(self.opts.remove(i).1)
    }

    /// Fails on options nobody took.
    fn finish(&self, known: &str) -> Result<()> {
        if let Some((k, _)) = self.opts.first() {
            bail!("--cart {}: unknown option `{k}` (known: {known})", self.kind);
        }
        Ok(())
    }
}

/// What a stop leaves the motors doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopMode {
    /// Actively held (the default; every safety stop relies on it).
    Brake,
    /// Left floating: the cart rolls on. Only when asked for.
    Coast,
}

fn stop_mode(spec: &mut Spec) -> Result<StopMode> {
    match spec.take("stop").as_deref() {
        None | Some("brake") => Ok(StopMode::Brake),
        Some("coast") => Ok(StopMode::Coast),
        Some(o) => bail!("--cart {}: stop={o}: expected brake or coast", spec.kind),
    }
}

/// Opens a cart from its spec for a plant: its drive turns forces into
/// motor power, and `sim` simulates it.
pub fn open(spec: &str, plant: &crate::io::PlantModel) -> Result<Box<dyn Cart>> {
    let motor = &plant.motor;
    let (kind, arg) = spec.split_once(':').unwrap_or((spec, ""));
    let mut s = Spec::parse(kind, arg)?;
    Ok(match kind {
        // the `paper` plant upright at rest, integrated in real time: the same
        // rig `--camera sim` renders, here without a camera
        "sim" => Box::new(pendulum_sim::live_rig::LiveRig::start(Plant::new(plant.params)?, State::default(), vec![], false).cart()),
        "serial" if !s.path.is_empty() => {
            s.finish("none")?;
            Box::new(SerialCart::open(&s.path)?)
        }
        "nxt" if s.path == "sim" => bail!("--cart nxt:sim is the simulated rig's brick: it needs --camera sim"),
        "nxt" if s.path == "usb" => {
            let serial = s.take("serial");
            if serial.as_deref() == Some("") {
                bail!("--cart nxt:usb: serial= is empty (give the brick's USB serial number, or leave the option out)");
            }
            let opts = nxt::NxtOptions { motor: *motor, ..nxt::NxtOptions::from_spec(&mut s)? };
            let bulk = nxt_usb::open(serial.as_deref())?;
            Box::new(NxtCart::over_usb(&serial.map_or("usb".to_string(), |s| format!("usb {s}")), bulk, opts))
        }
        "nxt" if !s.path.is_empty() => {
            let opts = nxt::NxtOptions { motor: *motor, ..nxt::NxtOptions::from_spec(&mut s)? };
            Box::new(NxtCart::open(&s.path, opts)?)
        }
        "ev3" => Box::new(Ev3Cart::open(&ev3::Ev3Options { motor: *motor, ..ev3::Ev3Options::from_spec(&mut s)? })?),
        _ => bail!("unknown --cart `{spec}` (expected sim, nxt:/dev/rfcomm0[?…], nxt:usb[?serial=…], nxt:sim[?…] with --camera sim, ev3:[SYSFS_DIR][?…] or serial:/dev/ttyUSB0)"),
    })
}

/// The links a simulated brick can have: (name, reply turnaround, reply
/// grid). Bluetooth: LEGO's ~30 ms from receive to transmit; bursts: that,
/// then replies held to a 50 ms grid.
const SIM_LINKS: [(&str, Duration, Option<Duration>); 3] =
    [("instant", Duration::ZERO, None), ("bluetooth", Duration::from_millis(30), None), ("bursts", Duration::from_millis(30), Some(Duration::from_millis(50)))];

/// `--cart nxt:sim[?link=instant|bluetooth|bursts&battery=VOLTS&delay_ms=MS&…]`
/// with `--camera sim`: the real NXT driver, on a pseudo-terminal, talking
/// to a simulated brick whose motors drive `rig`'s cart-pole through
/// `plant`'s drive (the driver's own options, such as `poll_ms`, apply as
/// well). `delay_ms` delays every telegram on its way to the brick (a
/// Bluetooth link's one-way delay, which `link` alone does not model).
/// `plant` is the loop's (the driver turns forces into power through its
/// drive), `truth` the rig's (the brick's motors are its drive).
pub fn open_on_rig(spec: &str, rig: &pendulum_sim::live_rig::LiveRig, plant: &crate::io::PlantModel, truth: &crate::io::PlantModel) -> Result<Box<dyn Cart>> {
    // a simulated cart's battery=VOLTS, 0 to 12
    let battery = |s: &mut Spec, cart: &str| -> Result<f64> {
        match s.take("battery") {
            None => Ok(BATTERY_V),
            Some(v) => match v.parse::<f64>() {
                Ok(v) if (0.0..=12.0).contains(&v) => Ok(v),
                _ => bail!("--cart {cart}: battery={v}: expected a voltage from 0 to 12"),
            },
        }
    };
    if let Some(arg) = spec.strip_prefix("ev3:sim").filter(|a| a.is_empty() || a.starts_with('?')) {
        // the EV3 driver on a fake sysfs tree whose motors drive the rig
        let mut s = Spec::parse("ev3", &format!("sim{arg}"))?;
        let battery_v = battery(&mut s, "ev3:sim")?;
        let opts = ev3::Ev3Options { motor: plant.motor, ..ev3::Ev3Options::from_spec(&mut s)? };
        return Ok(Box::new(ev3_sim::SimEv3::open(rig.motors(), truth.motor, battery_v, opts)?));
    }
    let Some(arg) = spec.strip_prefix("nxt:sim") else {
        bail!("--camera sim drives --cart sim, --cart nxt:sim[?link=…&battery=…] or --cart ev3:sim[?battery=…], not `{spec}`");
    };
    if !(arg.is_empty() || arg.starts_with('?')) {
        bail!("--camera sim drives --cart sim or --cart nxt:sim[?link=…&battery=…], not `{spec}`");
    }
    let mut s = Spec::parse("nxt", &format!("sim{arg}"))?;
    let link = s.take("link").unwrap_or_else(|| "bluetooth".into());
    let Some(&(_, turnaround, reply_every)) = SIM_LINKS.iter().find(|l| l.0 == link) else {
        bail!("--cart nxt:sim: link={link}: expected instant, bluetooth or bursts");
    };
    let battery_v = battery(&mut s, "nxt:sim")?;
    // a one-way delay on the link: each telegram reaches the brick this late
    let inbound_delay = match s.take("delay_ms") {
        None => Duration::ZERO,
        Some(v) => match v.parse::<f64>() {
            Ok(ms) if (0.0..=500.0).contains(&ms) => Duration::from_secs_f64(ms * 1e-3),
            _ => bail!("--cart nxt:sim: delay_ms={v}: expected a one-way delay from 0 to 500 ms"),
        },
    };
    let opts = nxt::NxtOptions { motor: plant.motor, ..nxt::NxtOptions::from_spec(&mut s)? };
    let (master, path, slave) = pty().context("--cart nxt:sim: cannot open a pseudo-terminal")?;
    let cfg = nxt_sim::BrickConfig {
        inbound_delay,
        turnaround,
        reply_every,
        battery_mv: (battery_v * 1e3).round() as u16,
        rig: Some((std::sync::Arc::new(rig.motors()), truth.motor)),
        ..nxt_sim::BrickConfig::default()
    };
    nxt_sim::spawn(master, cfg);
    let cart = NxtCart::open(&path, opts)?;
    // the driver holds the terminal now: ours may close
    drop(slave);
    Ok(Box::new(cart))
}

fn open_port(path: &str) -> Result<Box<dyn serialport::SerialPort>> {
    serialport::new(path, 115_200).timeout(REPLY_TIMEOUT).open().with_context(|| format!("cannot open the cart's port {path}"))
}

/// A pseudo-terminal pair, raw: (master, slave path, slave). The
/// simulated brick and the driver tests talk over it.
fn pty() -> std::io::Result<(std::fs::File, String, std::fs::File)> {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty writes two descriptors we then own
    if unsafe { libc::openpty(&mut master, &mut slave, std::ptr::null_mut(), std::ptr::null(), std::ptr::null()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both descriptors were just opened for us
    let (master_file, slave_file) = unsafe { (std::fs::File::from_raw_fd(master), std::fs::File::from_raw_fd(slave)) };
    // ttyname_r: ptys are opened from several threads at once
    let mut buf = [0 as libc::c_char; 128];
    // SAFETY: the buffer outlives the call and its length is given
    if unsafe { libc::ttyname_r(slave, buf.as_mut_ptr(), buf.len()) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: ttyname_r wrote a NUL-terminated name into buf
    let name = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }.to_string_lossy().to_string();
    Ok((master_file, name, slave_file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_and_their_options() {
        assert!(open("bogus", &crate::io::PlantModel::paper()).is_err());
        let e = open("nxt:/dev/null?motors=AB&frobnicate=1", &crate::io::PlantModel::paper()).err().unwrap().to_string();
        assert!(e.contains("unknown option `frobnicate`"), "{e}");
        let e = open("nxt:/dev/null?stop=float", &crate::io::PlantModel::paper()).err().unwrap().to_string();
        assert!(e.contains("brake or coast"), "{e}");
        assert!(open("ev3:/x?ports", &crate::io::PlantModel::paper()).err().unwrap().to_string().contains("key=value"));
    }
}
