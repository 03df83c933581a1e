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
use pendulum_sim::nxt_brick;

mod ev3;
mod ev3_sim;
#[cfg(test)]
mod fidelity;
mod link;
mod nxt;
mod nxt_usb;
mod serial;
mod spec;
mod wire;

pub use ev3::Ev3Cart;
pub use nxt::NxtCart;
pub use serial::SerialCart;
pub use spec::{CartKind, CartSpec};
use spec::Spec;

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
    pendulum_control::plant::MotorDrive::ideal(*motor, battery_v).percent(force_n, v_m_s)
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

/// Opens a cart for a plant: its drive turns forces into motor power, and
/// `sim` simulates it. The simulated rig's drivers open with [`open_on_rig`].
pub fn open(spec: &CartSpec, plant: &crate::io::PlantModel) -> Result<Box<dyn Cart>> {
    let motor = plant.motor;
    Ok(match &spec.kind {
        // the `paper` plant upright at rest, integrated in real time: the same
        // rig `--camera sim` renders, here without a camera
        CartKind::Sim => Box::new(pendulum_sim::live_rig::LiveRig::start(Plant::new(plant.params)?, State::default(), vec![], false).cart()),
        CartKind::Serial { path } => Box::new(SerialCart::open(path)?),
        CartKind::NxtUsb { serial, opts } => {
            let bulk = nxt_usb::open(serial.as_deref())?;
            Box::new(NxtCart::over_usb(&serial.as_ref().map_or("usb".to_string(), |s| format!("usb {s}")), bulk, nxt::NxtOptions { motor, ..opts.clone() }))
        }
        CartKind::Nxt { path, opts } => Box::new(NxtCart::open(path, nxt::NxtOptions { motor, ..opts.clone() })?),
        CartKind::Ev3 { opts } => Box::new(Ev3Cart::open(&ev3::Ev3Options { motor, ..opts.clone() })?),
        CartKind::NxtSim { .. } | CartKind::Ev3Sim { .. } => bail!("--cart {} is the simulated rig's cart: it needs --camera sim", spec.name()),
    })
}

/// `--cart nxt:sim[?link=instant|bluetooth|bursts&battery=VOLTS&battery_ohm=OHMS&delay_ms=MS&stall_ms=MS&stall_every_ms=MS&…]`
/// with `--camera sim`: the real NXT driver, on a pseudo-terminal, talking
/// to a simulated brick whose motors drive `rig`'s cart-pole through
/// `plant`'s drive (the driver's own options, such as `poll_ms`, apply as
/// well). `delay_ms` delays every telegram on its way to the brick (a
/// Bluetooth link's one-way delay, which `link` alone does not model).
/// `battery_ohm` is the battery's internal resistance: the supply sags as
/// the motors pull, and the brick reads its battery under that load (the
/// driver's motor model does not know the sag). `stall_ms` (and
/// `stall_every_ms`, 5000 by default) silences the link for that long that
/// often, in both directions.
/// `ev3:sim[?battery=VOLTS&battery_ohm=OHMS&…]`: the EV3 driver on a fake
/// sysfs tree whose motors drive the rig, its battery sagging the same way. `plant` is the loop's (the driver turns forces
/// into power through its drive), `truth` the rig's (the brick's motors are
/// its drive).
pub fn open_on_rig(spec: &CartSpec, rig: &pendulum_sim::live_rig::LiveRig, plant: &crate::io::PlantModel, truth: &crate::io::PlantModel) -> Result<Box<dyn Cart>> {
    let motor = plant.motor;
    match &spec.kind {
        CartKind::Sim => Ok(Box::new(rig.cart())),
        CartKind::Ev3Sim { battery_v, battery_ohm, opts } => {
            let battery = pendulum_control::plant::Battery { open_v: *battery_v, internal_ohm: *battery_ohm };
            Ok(Box::new(ev3_sim::SimEv3::open(rig.motors(), truth.motor, battery, ev3::Ev3Options { motor, ..opts.clone() })?))
        }
        CartKind::NxtSim { link, battery_v, battery_ohm, inbound_delay, stalls, opts } => {
            let (master, path, slave) = pty().context("--cart nxt:sim: cannot open a pseudo-terminal")?;
            let cfg = nxt_brick::BrickConfig {
                inbound_delay: *inbound_delay,
                turnaround: link.turnaround,
                reply_every: link.reply_every,
                stalls: *stalls,
                battery_mv: (battery_v * 1e3).round() as u16,
                battery_ohm: *battery_ohm,
                rig: Some((std::sync::Arc::new(rig.motors()), truth.motor)),
                ..nxt_brick::BrickConfig::default()
            };
            nxt_brick::spawn(master, cfg).context("--cart nxt:sim: cannot start the simulated brick")?;
            let cart = NxtCart::open(&path, nxt::NxtOptions { motor, ..opts.clone() })?;
            // the driver holds the terminal now: ours may close
            drop(slave);
            Ok(Box::new(cart))
        }
        _ => bail!("--camera sim drives --cart sim, --cart nxt:sim[?link=…&battery=…] or --cart ev3:sim[?battery=…], not `{spec}`"),
    }
}

fn open_port(path: &str) -> Result<Box<dyn serialport::SerialPort>> {
    serialport::new(path, 115_200).timeout(REPLY_TIMEOUT).open().with_context(|| format!("cannot open the cart's port {path}"))
}

/// A pseudo-terminal pair, raw: (master, slave path, slave). The
/// simulated brick and the driver tests talk over it.
fn pty() -> std::io::Result<(std::fs::File, String, std::fs::File)> {
    let p = pendulum_sim::pty::open(None)?;
    Ok((p.master, p.path, p.slave))
}
