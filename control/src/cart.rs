//! Carts: the [`Cart`] trait, the wire protocols of the supported carts as
//! pure encoders and decoders. The safety supervisor is in [`crate::safety`].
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
}
