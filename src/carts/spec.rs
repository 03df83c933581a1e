//! `--cart`'s value, parsed and checked when the command line is: a typo
//! in an option is refused before any camera opens, in one line.

use std::time::Duration;

use anyhow::{bail, Context, Result};

use super::{ev3, nxt, BATTERY_V};

/// A `--cart` value: which driver, on which link, with which options.
#[derive(Debug, Clone)]
pub struct CartSpec {
    /// The value as given, for messages and the next command line.
    text: String,
    pub kind: CartKind,
}

/// The drivers. Each motor model in the options is the default until the
/// cart is opened for a plant.
#[derive(Debug, Clone)]
pub enum CartKind {
    /// The real-time simulated rig, driven directly.
    Sim,
    /// The serial board protocol.
    Serial { path: String },
    /// An NXT over Bluetooth (a serial port such as /dev/rfcomm0).
    Nxt { path: String, opts: nxt::NxtOptions },
    /// An NXT over USB, the brick with this serial number or the first.
    NxtUsb { serial: Option<String>, opts: nxt::NxtOptions },
    /// The NXT driver on a pseudo-terminal to a simulated brick (with `--camera sim`).
    NxtSim { link: SimLink, battery_v: f64, battery_ohm: f64, inbound_delay: Duration, stalls: Option<pendulum_sim::nxt_brick::Stalls>, opts: nxt::NxtOptions },
    /// An EV3 under ev3dev, through sysfs.
    Ev3 { opts: ev3::Ev3Options },
    /// The EV3 driver on a simulated sysfs tree (with `--camera sim`).
    Ev3Sim { battery_v: f64, battery_ohm: f64, opts: ev3::Ev3Options },
}

/// A simulated brick's reply timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimLink {
    /// From a request's arrival to its reply.
    pub turnaround: Duration,
    /// Replies held to this grid (bursts), if any.
    pub reply_every: Option<Duration>,
}

/// The links a simulated brick can have. Bluetooth: LEGO's ~30 ms from
/// receive to transmit; bursts: that, then replies held to a 50 ms grid.
const SIM_LINKS: [(&str, SimLink); 3] = [
    ("instant", SimLink { turnaround: Duration::ZERO, reply_every: None }),
    ("bluetooth", SimLink { turnaround: Duration::from_millis(30), reply_every: None }),
    ("bursts", SimLink { turnaround: Duration::from_millis(30), reply_every: Some(Duration::from_millis(50)) }),
];

/// `PATH?key=value&key=value`: the path and its options, each taken once.
pub(super) struct Spec {
    pub kind: String,
    pub path: String,
    opts: Vec<(String, String)>,
    /// Every option asked for so far, given or not: what an unknown one is told.
    known: Vec<String>,
}

impl Spec {
    pub(super) fn parse(kind: &str, arg: &str) -> Result<Self> {
        let (path, query) = arg.split_once('?').unwrap_or((arg, ""));
        let mut opts = Vec::new();
        for kv in query.split('&').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').with_context(|| format!("--cart {kind}: option `{kv}` is not key=value"))?;
            opts.push((k.to_string(), v.to_string()));
        }
        Ok(Self { kind: kind.to_string(), path: path.to_string(), opts, known: Vec::new() })
    }

    /// Removes and returns an option.
    pub fn take(&mut self, key: &str) -> Option<String> {
        if !self.known.iter().any(|k| k == key) {
            self.known.push(key.to_string());
        }
        let i = self.opts.iter().position(|(k, _)| k == key)?;
        Some(self.opts.remove(i).1)
    }

    /// Fails on options nobody took, naming those the cart takes (every
    /// one asked for).
    pub fn finish(&self) -> Result<()> {
        if let Some((k, _)) = self.opts.first() {
            let known = if self.known.is_empty() { "none".to_string() } else { self.known.join(", ") };
            bail!("--cart {}: unknown option `{k}` (known: {known})", self.kind);
        }
        Ok(())
    }

    /// A simulated cart's `battery=VOLTS`, 0 to 12 (a fresh NXT's 9 V by default).
    fn battery(&mut self, cart: &str) -> Result<f64> {
        match self.take("battery") {
            None => Ok(BATTERY_V),
            Some(v) => match v.parse::<f64>() {
                Ok(v) if (0.0..=12.0).contains(&v) => Ok(v),
                _ => bail!("--cart {cart}: battery={v}: expected a voltage from 0 to 12"),
            },
        }
    }

    /// A simulated cart's `battery_ohm`: a tired battery's internal
    /// resistance, Ω (default 0), through which it sags as the motors pull.
    fn battery_ohm(&mut self, cart: &str) -> Result<f64> {
        match self.take("battery_ohm") {
            None => Ok(0.0),
            Some(v) => match v.parse::<f64>() {
                Ok(r) if (0.0..=pendulum_control::cart::MAX_BATTERY_OHM).contains(&r) => Ok(r),
                _ => bail!("--cart {cart}: battery_ohm={v}: expected an internal resistance from 0 to {} Ω", pendulum_control::cart::MAX_BATTERY_OHM),
            },
        }
    }
}

impl std::str::FromStr for CartSpec {
    type Err = anyhow::Error;

    fn from_str(text: &str) -> Result<Self> {
        let (name, arg) = text.split_once(':').unwrap_or((text, ""));
        let sim_arg = |a: &str| a == "sim" || a.starts_with("sim?");
        let mut s = Spec::parse(name, arg)?;
        let kind = match name {
            "sim" if arg.is_empty() => CartKind::Sim,
            "serial" if !s.path.is_empty() => {
                s.finish()?;
                CartKind::Serial { path: s.path.clone() }
            }
            "nxt" if sim_arg(arg) => {
                let link = s.take("link").unwrap_or_else(|| "bluetooth".into());
                let Some(&(_, link)) = SIM_LINKS.iter().find(|l| l.0 == link) else {
                    bail!("--cart nxt:sim: link={link}: expected instant, bluetooth or bursts");
                };
                let battery_v = s.battery("nxt:sim")?;
                let battery_ohm = s.battery_ohm("nxt:sim")?;
                // a one-way delay on the link: each telegram reaches the brick this late
                let inbound_delay = match s.take("delay_ms") {
                    None => Duration::ZERO,
                    Some(v) => match v.parse::<f64>() {
                        Ok(ms) if (0.0..=500.0).contains(&ms) => Duration::from_secs_f64(ms * 1e-3),
                        _ => bail!("--cart nxt:sim: delay_ms={v}: expected a one-way delay from 0 to 500 ms"),
                    },
                };
                // spells of radio silence: `stall_ms` long, every `stall_every_ms`
                let stalls = match (s.take("stall_ms"), s.take("stall_every_ms")) {
                    (None, None) => None,
                    (None, Some(_)) => bail!("--cart nxt:sim: stall_every_ms needs stall_ms, the silence's length"),
                    (Some(len), every) => {
                        let length = match len.parse::<f64>() {
                            Ok(ms) if ms > 0.0 && ms <= 1000.0 => Duration::from_secs_f64(ms * 1e-3),
                            _ => bail!("--cart nxt:sim: stall_ms={len}: expected a silence from 0 to 1000 ms"),
                        };
                        let every = match every.as_deref().map(str::parse::<f64>) {
                            None => Duration::from_secs(5),
                            Some(Ok(ms)) if ms * 1e-3 >= 2.0 * length.as_secs_f64() && ms <= 600_000.0 => Duration::from_secs_f64(ms * 1e-3),
                            Some(_) => bail!("--cart nxt:sim: stall_every_ms={}: expected a period from twice stall_ms to 600000 ms", every.unwrap_or_default()),
                        };
                        Some(pendulum_sim::nxt_brick::Stalls { every, length })
                    }
                };
                CartKind::NxtSim { link, battery_v, battery_ohm, inbound_delay, stalls, opts: nxt::NxtOptions::from_spec(&mut s)? }
            }
            "nxt" if s.path == "usb" => {
                let serial = s.take("serial");
                if serial.as_deref() == Some("") {
                    bail!("--cart nxt:usb: serial= is empty (give the brick's USB serial number, or leave the option out)");
                }
                CartKind::NxtUsb { serial, opts: nxt::NxtOptions::from_spec(&mut s)? }
            }
            "nxt" if !s.path.is_empty() => CartKind::Nxt { path: s.path.clone(), opts: nxt::NxtOptions::from_spec(&mut s)? },
            "ev3" if sim_arg(arg) => {
                let battery_v = s.battery("ev3:sim")?;
                let battery_ohm = s.battery_ohm("ev3:sim")?;
                CartKind::Ev3Sim { battery_v, battery_ohm, opts: ev3::Ev3Options::from_spec(&mut s)? }
            }
            "ev3" => CartKind::Ev3 { opts: ev3::Ev3Options::from_spec(&mut s)? },
            _ => bail!("unknown --cart `{text}` (expected sim, nxt:/dev/rfcomm0[?…], nxt:usb[?serial=…], nxt:sim[?…] with --camera sim, ev3:[SYSFS_DIR][?…] or serial:/dev/ttyUSB0)"),
        };
        Ok(Self { text: text.to_string(), kind })
    }
}

impl std::fmt::Display for CartSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

impl CartSpec {
    /// A driver for the simulated rig's brick or sysfs tree: it needs `--camera sim`.
    pub fn needs_sim_camera(&self) -> bool {
        matches!(self.kind, CartKind::NxtSim { .. } | CartKind::Ev3Sim { .. })
    }

    /// The driver's name: `nxt:sim`, `ev3`, …
    pub fn name(&self) -> &str {
        self.text.split('?').next().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(spec: &str) -> String {
        spec.parse::<CartSpec>().err().map(|e| e.to_string()).unwrap_or_else(|| panic!("{spec} was accepted"))
    }

    #[test]
    fn specs_and_their_options() {
        assert!(err("bogus").contains("unknown --cart"));
        assert!(err("sim:x").contains("unknown --cart"));
        assert!(err("serial:").contains("unknown --cart"));
        assert!(err("nxt:/dev/null?motors=AB&frobnicate=1").contains("unknown option `frobnicate`"));
        assert!(err("nxt:/dev/null?stop=float").contains("brake or coast"));
        assert!(err("ev3:/x?ports").contains("key=value"));
        assert!(err("nxt:usb?serial=").contains("serial= is empty"));
        assert!(err("nxt:sim?link=warp").contains("instant, bluetooth or bursts"));
        assert!(err("nxt:sim?battery_ohm=-1").contains("battery_ohm=-1: expected an internal resistance from 0 to 5"));
        assert!(err("nxt:sim?battery_ohm=nan").contains("battery_ohm=nan"));
        // an option mistyped is told every option the cart takes
        assert!(err("nxt:sim?batery=7").contains("unknown option `batery` (known: link, battery, battery_ohm, delay_ms, stall_ms, stall_every_ms, motors, angle, poll_ms, stop)"), "{}", err("nxt:sim?batery=7"));
        assert!(err("serial:/dev/ttyUSB0?baud=9600").contains("(known: none)"), "{}", err("serial:/dev/ttyUSB0?baud=9600"));
        assert!(err("nxt:sim?battery=13").contains("from 0 to 12"));
        assert!(err("nxt:sim?delay_ms=-1").contains("from 0 to 500 ms"));
        assert!(err("ev3:sim?battery=nan").contains("from 0 to 12"));
        assert!(err("nxt:sim?poll_ms=0").contains("1 to 1000"));
    }

    #[test]
    fn each_driver_is_parsed_with_its_options() {
        let s: CartSpec = "nxt:sim?link=bursts&battery=7.4&battery_ohm=1.5&delay_ms=15&motors=BC".parse().unwrap();
        let CartKind::NxtSim { link, battery_v, battery_ohm, inbound_delay, opts, .. } = &s.kind else { panic!("{s:?}") };
        assert_eq!((*link, *battery_v, *battery_ohm, *inbound_delay, opts.motors.as_slice()), (SIM_LINKS[2].1, 7.4, 1.5, Duration::from_millis(15), &[1u8, 2][..]));
        assert!(s.needs_sim_camera() && s.name() == "nxt:sim" && s.to_string() == "nxt:sim?link=bursts&battery=7.4&battery_ohm=1.5&delay_ms=15&motors=BC");
        let s: CartSpec = "nxt:/dev/rfcomm0?angle=none".parse().unwrap();
        assert!(matches!(&s.kind, CartKind::Nxt { path, opts } if path == "/dev/rfcomm0" && opts.sensor.is_none()) && !s.needs_sim_camera());
        assert!(matches!("nxt:usb?serial=00165309ABCD".parse::<CartSpec>().unwrap().kind, CartKind::NxtUsb { serial: Some(ref s), .. } if s == "00165309ABCD"));
        assert!(matches!("ev3:sim".parse::<CartSpec>().unwrap().kind, CartKind::Ev3Sim { battery_v, .. } if battery_v == BATTERY_V));
        assert!(matches!("ev3:".parse::<CartSpec>().unwrap().kind, CartKind::Ev3 { ref opts } if opts.root == std::path::Path::new("/sys/class/tacho-motor")));
        assert!(matches!("sim".parse::<CartSpec>().unwrap().kind, CartKind::Sim));
        assert!(matches!("serial:/dev/ttyUSB0".parse::<CartSpec>().unwrap().kind, CartKind::Serial { ref path } if path == "/dev/ttyUSB0"));
    }
}
