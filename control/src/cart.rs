//! Carts: the [`Cart`] trait, the wire protocols of the supported carts as
//! pure encoders and decoders, and the safety [`Supervisor`].
//!
//! The drivers that move bytes (serial ports, sysfs, the real-time
//! simulator) live in the binary; everything here is testable without I/O.
//!
//! # The `serial:` line protocol (Arduino/ESP32-class boards)
//!
//! ASCII lines `$BODY*CC\n`, where `CC` is the CRC-8 (polynomial 0x07,
//! init 0, no reflection: CRC-8/SMBUS) of `BODY` in two upper-case hex
//! digits. Host → board:
//!
//! | body | meaning | reply |
//! |---|---|---|
//! | `V` | hello | `V <name> <version>` |
//! | `F <mN>` | set force, integer millinewtons | `OK F` |
//! | `E` | read encoder | `E <counts> <m_per_count_um>` |
//! | `H <seq>` | heartbeat (every 100 ms) | `H <seq>` |
//! | `S` | stop, brake | `OK S` |
//!
//! A board stops its motors when 300 ms pass without a heartbeat or a
//! command, and answers a line with a bad CRC with `ERR CRC`.

use crate::error::{ControlError, Result};

/// A cart that can be commanded.
pub trait Cart {
    /// Short name (`sim`, `nxt`, `ev3`, `serial`).
    fn name(&self) -> &str;
    /// Checks that the cart answers; motors stay off.
    fn connect(&mut self) -> Result<()>;
    /// Commands a force, N (converted to power or duty by the driver).
    fn command(&mut self, force_n: f64) -> Result<()>;
    /// The cart position from its encoder, m, when it has one.
    fn encoder_m(&mut self) -> Result<Option<f64>>;
    /// An angle-sensor reading, rad, when the cart carries one (NXT + HiTechnic).
    fn angle_sensor_rad(&mut self) -> Result<Option<f64>> {
        Ok(None)
    }
    /// Stops and brakes the motors. Must be safe to call repeatedly.
    fn stop(&mut self) -> Result<()>;
    /// Keeps the link alive between commands (serial heartbeat).
    fn heartbeat(&mut self) -> Result<()> {
        Ok(())
    }
}

/// CRC-8/SMBUS (poly 0x07, init 0).
pub fn crc8(data: &[u8]) -> u8 {
    let mut crc = 0u8;
    for &b in data {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x07 } else { crc << 1 };
        }
    }
    crc
}

/// Frames a body as `$BODY*CC\n`.
pub fn serial_frame(body: &str) -> String {
    format!("${body}*{:02X}\n", crc8(body.as_bytes()))
}

/// Parses a `$BODY*CC` line (without the newline) and checks its CRC.
pub fn serial_parse(line: &str) -> Result<String> {
    let line = line.trim_end_matches(['\r', '\n']);
    let bad = |m: &str| ControlError::Cart(format!("serial: {m}: `{line}`"));
    let inner = line.strip_prefix('$').ok_or_else(|| bad("line does not start with $"))?;
    let (body, crc) = inner.rsplit_once('*').ok_or_else(|| bad("no *CRC"))?;
    let want = u8::from_str_radix(crc, 16).map_err(|_| bad("bad CRC digits"))?;
    let got = crc8(body.as_bytes());
    if want != got {
        return Err(ControlError::Cart(format!("serial: CRC mismatch on `{line}`: sent {want:02X}, computed {got:02X}")));
    }
    Ok(body.to_string())
}

/// LEGO NXT direct commands (Bluetooth Developer Kit framing: a 2-byte
/// little-endian length, then the telegram).
pub mod nxt {
    /// Direct command, reply required.
    pub const DIRECT_REPLY: u8 = 0x00;
    /// Reply telegram type.
    pub const REPLY: u8 = 0x02;
    /// SETOUTPUTSTATE.
    pub const SET_OUTPUT_STATE: u8 = 0x04;
    /// SETINPUTMODE.
    pub const SET_INPUT_MODE: u8 = 0x05;
    /// GETOUTPUTSTATE.
    pub const GET_OUTPUT_STATE: u8 = 0x06;
    /// LSGETSTATUS.
    pub const LS_GET_STATUS: u8 = 0x0E;
    /// LSWRITE.
    pub const LS_WRITE: u8 = 0x0F;
    /// LSREAD.
    pub const LS_READ: u8 = 0x10;
    /// Motor mode bits: MOTORON | BRAKE | REGULATED.
    pub const MODE_ON_BRAKE_REGULATED: u8 = 0x07;
    /// Motor mode bits: BRAKE only (stop).
    pub const MODE_BRAKE: u8 = 0x02;
    /// Run state RUNNING.
    pub const RUN_STATE_RUNNING: u8 = 0x20;
    /// Sensor type LOWSPEED_9V (I²C with 9 V supply).
    pub const LOWSPEED_9V: u8 = 0x0B;
    /// HiTechnic angle sensor's I²C address.
    pub const HITECHNIC_ADDRESS: u8 = 0x02;
    /// Register of the angle / 2 (then the low bit).
    pub const HITECHNIC_ANGLE_REGISTER: u8 = 0x42;

    /// Prefixes a telegram with its 2-byte little-endian length.
    pub fn frame(telegram: &[u8]) -> Vec<u8> {
        let mut v = (telegram.len() as u16).to_le_bytes().to_vec();
        v.extend_from_slice(telegram);
        v
    }

    /// SETOUTPUTSTATE for a port (0–2, 0xFF = all) at `power` % (−100..100).
    pub fn set_output_state(port: u8, power: i8, running: bool) -> Vec<u8> {
        let (mode, run) = if running { (MODE_ON_BRAKE_REGULATED, RUN_STATE_RUNNING) } else { (MODE_BRAKE, 0x00) };
        // regulation 0 (idle), turn ratio 0, tacho limit 0 (run forever)
        frame(&[DIRECT_REPLY, SET_OUTPUT_STATE, port, power as u8, mode, 0x00, 0x00, run, 0, 0, 0, 0])
    }

    /// GETOUTPUTSTATE for a port.
    pub fn get_output_state(port: u8) -> Vec<u8> {
        frame(&[DIRECT_REPLY, GET_OUTPUT_STATE, port])
    }

    /// SETINPUTMODE: an I²C sensor on `port` (0–3), raw mode.
    pub fn set_input_lowspeed(port: u8) -> Vec<u8> {
        frame(&[DIRECT_REPLY, SET_INPUT_MODE, port, LOWSPEED_9V, 0x00])
    }

    /// LSWRITE: ask the HiTechnic angle sensor for its 2 angle bytes.
    pub fn ls_write_angle(port: u8) -> Vec<u8> {
        frame(&[DIRECT_REPLY, LS_WRITE, port, 2, 2, HITECHNIC_ADDRESS, HITECHNIC_ANGLE_REGISTER])
    }

    /// LSREAD.
    pub fn ls_read(port: u8) -> Vec<u8> {
        frame(&[DIRECT_REPLY, LS_READ, port])
    }

    /// Checks a reply telegram (without the length prefix) to `opcode` and
    /// returns its payload after the status byte.
    pub fn check_reply(telegram: &[u8], opcode: u8) -> Result<&[u8], String> {
        match telegram {
            [REPLY, op, 0, rest @ ..] if *op == opcode => Ok(rest),
            [REPLY, op, status, ..] if *op == opcode => Err(format!("NXT error status 0x{status:02X} for opcode 0x{opcode:02X}")),
            _ => Err(format!("unexpected NXT reply {telegram:02X?} to opcode 0x{opcode:02X}")),
        }
    }

    /// Rotation count (degrees) from a GETOUTPUTSTATE reply payload.
    pub fn rotation_count(payload: &[u8]) -> Result<i32, String> {
        // port, power, mode, regulation, turn, run state, tacho limit (4),
        // tacho count (4), block tacho count (4), rotation count (4)
        let b = payload.get(18..22).ok_or("GETOUTPUTSTATE reply too short")?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// Angle in degrees (0–359) from an LSREAD reply payload.
    pub fn hitechnic_angle_deg(payload: &[u8]) -> Result<u16, String> {
        match payload {
            [n, a, b, ..] if *n >= 2 => Ok(2 * *a as u16 + (*b & 1) as u16),
            _ => Err("LSREAD reply has fewer than 2 bytes".into()),
        }
    }
}

/// Why the motors were stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// |θ| beyond the limit.
    ThetaLimit {
        /// The angle, rad.
        theta_rad: f64,
        /// The limit, rad.
        limit_rad: f64,
    },
    /// The cart beyond its track.
    TrackLimit {
        /// Position, m.
        x_m: f64,
        /// Limit, m.
        limit_m: f64,
    },
    /// No valid estimate for too long.
    Watchdog {
        /// Time since the last valid estimate, s.
        silent_s: f64,
    },
    /// Ctrl-C or SIGTERM.
    Signal,
    /// An error anywhere in the loop.
    Error(String),
    /// The requested duration ended.
    Done,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::ThetaLimit { theta_rad, limit_rad } => write!(f, "|θ| = {:.1}° exceeds the {:.1}° limit", theta_rad.abs().to_degrees(), limit_rad.to_degrees()),
            StopReason::TrackLimit { x_m, limit_m } => write!(f, "cart at x = {x_m:.3} m is past the ±{limit_m:.3} m track limit"),
            StopReason::Watchdog { silent_s } => write!(f, "no valid estimate for {:.0} ms (watchdog)", silent_s * 1e3),
            StopReason::Signal => write!(f, "interrupted (Ctrl-C or SIGTERM)"),
            StopReason::Error(e) => write!(f, "error: {e}"),
            StopReason::Done => write!(f, "duration reached"),
        }
    }
}

/// Safety limits.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// |θ| beyond which the motors stop, rad. Default 30°: past it no
    /// controller here recovers, and the rod would swing the cart hard.
    pub theta_limit_rad: f64,
    /// |x| beyond which the motors stop, m. Default 0.4.
    pub track_limit_m: f64,
    /// Longest time without a valid estimate, s. Default 0.25 (15 frames at 60 fps).
    pub watchdog_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self { theta_limit_rad: 30f64.to_radians(), track_limit_m: 0.4, watchdog_s: 0.25 }
    }
}

/// Latches the first reason to stop; once stopped it stays stopped.
#[derive(Debug, Clone)]
pub struct Supervisor {
    cfg: SafetyConfig,
    last_valid_s: Option<f64>,
    stopped: Option<StopReason>,
}

impl Supervisor {
    /// A supervisor armed at `t0_s` (the watchdog counts from there).
    pub fn new(cfg: SafetyConfig, t0_s: f64) -> Self {
        Self { cfg, last_valid_s: Some(t0_s), stopped: None }
    }

    /// Feeds an estimate (None = no valid estimate this frame); returns the
    /// stop reason once there is one.
    pub fn check(&mut self, t_s: f64, estimate: Option<(f64, Option<f64>)>) -> Option<&StopReason> {
        if self.stopped.is_none() {
            if let Some((theta, x)) = estimate.filter(|(t, _)| t.is_finite()) {
                self.last_valid_s = Some(t_s);
                if theta.abs() > self.cfg.theta_limit_rad {
                    self.stopped = Some(StopReason::ThetaLimit { theta_rad: theta, limit_rad: self.cfg.theta_limit_rad });
                } else if let Some(x) = x.filter(|x| x.abs() > self.cfg.track_limit_m) {
                    self.stopped = Some(StopReason::TrackLimit { x_m: x, limit_m: self.cfg.track_limit_m });
                }
            }
            if self.stopped.is_none() {
                let silent = t_s - self.last_valid_s.unwrap_or(t_s);
                if silent > self.cfg.watchdog_s {
                    self.stopped = Some(StopReason::Watchdog { silent_s: silent });
                }
            }
        }
        self.stopped.as_ref()
    }

    /// Stops for an outside reason (signal, error, end), unless already stopped.
    pub fn trip(&mut self, reason: StopReason) -> &StopReason {
        self.stopped.get_or_insert(reason)
    }

    /// The reason, if stopped.
    pub fn stopped(&self) -> Option<&StopReason> {
        self.stopped.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc8_smbus_check_value() {
        // the CRC-8/SMBUS check value of "123456789" is 0xF4
        assert_eq!(crc8(b"123456789"), 0xF4);
        let f = serial_frame("F 1500");
        assert_eq!(serial_parse(f.trim_end()).unwrap(), "F 1500");
        assert!(serial_parse("$F 1500*00").unwrap_err().to_string().contains("CRC mismatch"));
        assert!(serial_parse("F 1500").is_err());
    }

    #[test]
    fn nxt_telegrams() {
        let t = nxt::set_output_state(0, -40, true);
        assert_eq!(&t[..2], &[12, 0], "length prefix");
        assert_eq!(t[2..6], [0x00, 0x04, 0x00, (-40i8) as u8]);
        let reply = [0x02, 0x06, 0x00, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x68, 0x01, 0, 0];
        let payload = nxt::check_reply(&reply, nxt::GET_OUTPUT_STATE).unwrap();
        assert_eq!(nxt::rotation_count(payload).unwrap(), 360);
        assert!(nxt::check_reply(&[0x02, 0x06, 0x20], nxt::GET_OUTPUT_STATE).is_err());
        let ls = [0x02, 0x10, 0x00, 2, 45, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        assert_eq!(nxt::hitechnic_angle_deg(nxt::check_reply(&ls, nxt::LS_READ).unwrap()).unwrap(), 91);
    }

    #[test]
    fn supervisor_latches_each_reason() {
        let cfg = SafetyConfig::default();
        let mut s = Supervisor::new(cfg.clone(), 0.0);
        assert!(s.check(0.01, Some((0.1, Some(0.0)))).is_none());
        assert!(matches!(s.check(0.02, Some((0.6, Some(0.0)))), Some(StopReason::ThetaLimit { .. })));
        assert!(matches!(s.check(0.03, Some((0.0, Some(0.0)))), Some(StopReason::ThetaLimit { .. })), "latched");
        let mut s = Supervisor::new(cfg.clone(), 0.0);
        assert!(matches!(s.check(0.01, Some((0.0, Some(0.5)))), Some(StopReason::TrackLimit { .. })));
        let mut s = Supervisor::new(cfg.clone(), 0.0);
        assert!(s.check(0.2, None).is_none());
        assert!(matches!(s.check(0.3, None), Some(StopReason::Watchdog { .. })));
        let mut s = Supervisor::new(cfg, 0.0);
        assert_eq!(s.trip(StopReason::Signal), &StopReason::Signal);
        assert_eq!(s.trip(StopReason::Done), &StopReason::Signal, "the first reason wins");
    }
}
