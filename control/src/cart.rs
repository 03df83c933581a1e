//! Carts: the [`Cart`] trait, the wire protocols of the supported carts as
//! pure encoders and decoders. The safety supervisor is in [`crate::safety`].
//!
//! The drivers that move bytes (serial ports, sysfs, the real-time
//! simulator) live in the binary; everything here is testable without I/O.
//! The NXT's direct commands and its sensor-polling state machine are in
//! [`nxt`].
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

/// What a cart's own sensor measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReadingKind {
    /// The cart position from the motor encoder, m.
    Encoder {
        /// Position along +X, m (0 where the driver connected).
        x_m: f64,
    },
    /// The rod angle from an angle sensor on the pivot (NXT + HiTechnic), rad.
    AngleSensor {
        /// θ, rad, wrapped to (−π, π], 0 upright.
        theta_rad: f64,
    },
    /// The battery's voltage (NXT GETBATTERYLEVEL, EV3 `voltage_now`),
    /// read at connect and about once a second; the driver scales its
    /// motor model by it.
    Battery {
        /// Volts.
        volts: f64,
    },
}

/// Lowest battery a motor driver starts on, V. The controllers' force
/// limit is 20 N; at 6 V an NXT pair stalls at 20 N, so below it the cart
/// cannot deliver what the controllers were designed to ask at rest. A
/// fresh set of six AA cells gives 9 V, LEGO's rechargeable pack 7.4 V.
pub const MIN_BATTERY_V: f64 = 6.0;

/// Whether a battery reading may scale the motor model: finite and at
/// least [`MIN_BATTERY_V`]. A driver keeps its last usable reading for a
/// later one that is not (0 V from a bad contact would otherwise turn every
/// command into full power); it still reports it.
pub fn usable_battery(volts: f64) -> bool {
    volts.is_finite() && volts >= MIN_BATTERY_V
}

/// The most current, A, the motors may draw from the battery (or give it,
/// braking the cart) for a reading of it to become the motor model's
/// supply: 0.1 A sags a tired battery's 2.5 Ω by 0.25 V, 3 % of 7.4 V.
pub const LIGHT_LOAD_A: f64 = 0.1;

/// Whether a battery reading taken with the motors at `percent` of it and
/// the cart at `v_m_s` may become `motor`'s supply: usable, and taken at a
/// light load ([`LIGHT_LOAD_A`], as the model gives the current at that
/// voltage and velocity). Under load a battery reads its sag through its
/// internal resistance, or its rise as back-driven motors charge it: a
/// live EV3 run through 2.5 Ω read 9.38 V of a 7.4 V battery in a push's
/// recovery, the driver took it as its supply for a second, every force
/// came out a fifth short, and the cart ran off the track. Such a reading
/// is still reported.
pub fn supply_reading(motor: &crate::plant::MotorModel, volts: f64, percent: f64, v_m_s: f64) -> bool {
    if !usable_battery(volts) {
        return false;
    }
    let duty = (percent / 100.0).clamp(-1.0, 1.0);
    let v = if v_m_s.is_finite() { v_m_s } else { 0.0 };
    (motor.motors * duty * motor.current_a(duty * volts, v, 0.0)).abs() <= LIGHT_LOAD_A
}

/// Checks a battery reading before any motor moves: one line naming the
/// cart, the voltage and the limit.
pub fn check_battery(cart: &str, volts: f64) -> Result<f64> {
    if !usable_battery(volts) {
        return Err(CartError::Battery { cart: cart.to_string(), volts }.into());
    }
    Ok(volts)
}

/// One timestamped measurement from a cart's sensors, for a state observer
/// that takes delayed measurements.
///
/// `t` is the driver's best estimate of when the quantity was sampled, and
/// the sample lies within `±t_uncertainty` of it. For a request/reply link
/// it is where the link says the device samples: the NXT executes a direct
/// command as it arrives and its Bluetooth module delays the reply, so its
/// readings are stamped when the request was written (for the angle sensor,
/// the LSWRITE that started the I²C transaction), with the round trip as
/// the uncertainty (the sample lies within it, after `t`); EV3's sysfs
/// reads are stamped at their midpoint. A reading
/// reaches the caller later still (it waits in the driver until
/// [`Cart::readings`] takes it). The instant is on the host's monotonic
/// clock; the caller converts it to its own time base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartReading {
    /// What was measured.
    pub kind: ReadingKind,
    /// When it was sampled (best estimate).
    pub t: std::time::Instant,
    /// How far the sample may lie from `t`: within ±this of it (a stamp at
    /// a read's midpoint, this being half its duration), or within this
    /// after it (a stamp at a request's write, this being the round trip).
    pub t_uncertainty: std::time::Duration,
}

impl CartReading {
    /// The standard deviation of the sampling time about `t`, s, for
    /// [`crate::observer::SensorReading::t_std_s`]: a sample uniform
    /// within ±`t_uncertainty` of its stamp, or anywhere in the
    /// `t_uncertainty` after it, is off by `t_uncertainty`/√3 RMS.
    pub fn t_std_s(&self) -> f64 {
        self.t_uncertainty.as_secs_f64() / 3f64.sqrt()
    }
}

/// A sensor a cart driver polls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CartSensor {
    /// The drive motor's encoder (the cart's x).
    Encoder,
    /// An angle sensor on the pivot (the rod's θ).
    AngleSensor,
}

/// What went wrong with a cart, whichever driver it is. Each carries its
/// whole message, which names the cart; the variant says what failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CartError {
    /// The link: a write or a read failed, the port closed, no answer in
    /// time, a reply that breaks the protocol, a device file that could
    /// not be read.
    #[error("{0}")]
    Link(String),
    /// A sensor the driver polls stopped answering; the driver braked the
    /// motors.
    #[error("{message}")]
    SensorLost {
        /// Which one.
        sensor: CartSensor,
        /// What the driver saw, naming the cart and the sensor's port.
        message: String,
    },
    /// The battery reads under [`MIN_BATTERY_V`].
    #[error("{cart}: the battery reads {volts:.3} V, under the {MIN_BATTERY_V} V the motors need (a 20 N force limit at stall); charge or replace it")]
    Battery {
        /// The cart, as its driver names it.
        cart: String,
        /// The voltage read, V.
        volts: f64,
    },
    /// The cart was stopped (by the loop, a signal or an earlier error)
    /// before this call.
    #[error("the cart was stopped")]
    Stopped,
}

/// A cart that can be commanded.
///
/// Drivers never make the control loop wait on their link: `command` hands
/// the force to the driver (the newest command wins) and `readings` takes
/// what the driver's own thread has read so far.
pub trait Cart {
    /// Short name (`sim`, `nxt`, `ev3`, `serial`).
    fn name(&self) -> &str;
    /// Checks that the cart answers and starts its reading thread; motors stay off.
    fn connect(&mut self) -> Result<()>;
    /// Commands a force, N (converted to power or duty by the driver).
    /// Returns at once; an error the driver met since the last call is returned here.
    fn command(&mut self, force_n: f64) -> Result<()>;
    /// [`Cart::command`] with the cart's velocity where the force will act,
    /// m/s, as the loop's observer predicts it. A driver that turns a force
    /// into a motor voltage adds the motor's back-EMF at this velocity
    /// instead of at its own encoder's last difference, which lags the
    /// cart by half its read interval plus the link: a lag τ adds the
    /// back-EMF constant times τ (56.6 N·s/m × 30 ms = 1.7 kg for an NXT
    /// pair over Bluetooth) to the mass the force sees, and the cart got
    /// about half the force commanded (issue #27). Carts that take a force
    /// directly ignore it.
    fn command_at_velocity(&mut self, force_n: f64, v_m_s: f64) -> Result<()> {
        let _ = v_m_s;
        self.command(force_n)
    }
    /// One count of the cart's encoder, m (its quantisation, for the
    /// observer). Default: the NXT's on its 28 mm wheel.
    fn encoder_step_m(&self) -> f64 {
        crate::sensor::NXT_ENCODER_M_PER_COUNT
    }
    /// The motor drive a force becomes power through, with the battery as
    /// the driver last took it (for the loop to know the most the motors
    /// deliver, [`crate::step::ControlStep::set_drive`]); None for a cart
    /// that takes forces, or before the battery is read.
    fn drive(&self) -> Option<crate::plant::MotorDrive> {
        None
    }
    /// Whether [`Cart::command_at_velocity`] compensates a motor's back-EMF
    /// (the force delivered then depends on that velocity being right).
    fn compensates_back_emf(&self) -> bool {
        false
    }
    /// The readings taken since the last call, oldest first. Never blocks;
    /// an error the driver met (a sensor lost, the link gone) is returned here.
    fn readings(&mut self) -> Result<Vec<CartReading>>;
    /// Stops and brakes the motors and waits for the cart to confirm.
    /// Must be safe to call repeatedly, and after an error.
    fn stop(&mut self) -> Result<()>;
    /// Kept for loops written before the drivers had their own threads:
    /// drivers now keep their links alive themselves, so this does nothing.
    fn heartbeat(&mut self) -> Result<()> {
        Ok(())
    }
    /// One line on what the link did (commands sent, their cost, reading
    /// rates, retries), for the end of a run.
    fn link_summary(&self) -> Option<String> {
        None
    }
    /// How the link has behaved since [`Cart::connect`]: what `live`'s
    /// prediction simulates the cart's encoder and motors with.
    /// Default: read at every tick, the force delivered as commanded.
    fn link_model(&self) -> LinkModel {
        LinkModel { encoder: EncoderLink::EachTick, battery_v: None }
    }
}

/// How a cart's encoder readings reach the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EncoderLink {
    /// Read at each of the loop's ticks, at once (EV3's sysfs, the
    /// simulated rig's own cart).
    EachTick,
    /// Polled on the driver's own thread, as measured.
    Polled {
        /// A reading every this, s.
        period_s: f64,
        /// Each arriving this long after its stamp, s.
        delay_s: f64,
        /// Its sample off the stamp by this RMS, s ([`CartReading::t_std_s`]).
        t_std_s: f64,
    },
    /// Too few readings yet to tell.
    Unmeasured,
}

/// What a driver's link does to the loop, measured once connected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkModel {
    /// How the encoder's readings come.
    pub encoder: EncoderLink,
    /// The battery, V, of a driver that turns forces into motor power
    /// through the rig's motor model ([`crate::plant::MotorDrive`]); None
    /// for a cart that takes forces.
    pub battery_v: Option<f64>,
}

impl LinkModel {
    /// The link in a few words: "encoder every 30.8 ms, 30.8 ms late; motors at 7.40 V".
    pub fn describe(&self) -> String {
        let encoder = match self.encoder {
            EncoderLink::EachTick => "encoder read at every tick".to_string(),
            EncoderLink::Polled { period_s, delay_s, .. } => format!("encoder every {:.1} ms, {:.1} ms late", period_s * 1e3, delay_s * 1e3),
            EncoderLink::Unmeasured => "encoder timing not measured, taken as read at every tick".to_string(),
        };
        match self.battery_v {
            Some(v) => format!("{encoder}; motors at {v:.2} V"),
            None => format!("{encoder}; forces as commanded"),
        }
    }
}

/// The largest internal resistance a battery is taken to have, Ω: six
/// alkaline cells near the end of their life (a fresh set's is about 1 Ω,
/// LEGO's rechargeable pack's a few tenths).
pub const MAX_BATTERY_OHM: f64 = 5.0;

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
    let bad = |m: &str| ControlError::Cart(CartError::Link(format!("serial: {m}: `{line}`")));
    let inner = line.strip_prefix('$').ok_or_else(|| bad("line does not start with $"))?;
    let (body, crc) = inner.rsplit_once('*').ok_or_else(|| bad("no *CRC"))?;
    let want = u8::from_str_radix(crc, 16).map_err(|_| bad("bad CRC digits"))?;
    let got = crc8(body.as_bytes());
    if want != got {
        return Err(CartError::Link(format!("serial: CRC mismatch on `{line}`: sent {want:02X}, computed {got:02X}")).into());
    }
    Ok(body.to_string())
}

pub mod nxt;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_battery_read_under_load_is_not_the_supply() {
        let m = crate::plant::MotorModel::nxt_pair();
        // at rest, and balancing (a few percent at a slow drift): the supply
        assert!(supply_reading(&m, 7.4, 0.0, 0.0));
        assert!(supply_reading(&m, 7.4, 5.0, 0.02));
        // pulling hard from rest, and braking a cart the push sent off at
        // 1 m/s (the motors back-driven, charging the battery): not
        let (pull, brake) = (m.motors * 0.6 * m.current_a(0.6 * 7.4, 0.0, 0.0), m.motors * 0.2 * m.current_a(0.2 * 7.4, 1.0, 0.0));
        assert!(pull > LIGHT_LOAD_A && brake < -LIGHT_LOAD_A, "{pull} A, {brake} A");
        assert!(!supply_reading(&m, 7.4, 60.0, 0.0));
        assert!(!supply_reading(&m, 9.38, 20.0, 1.0));
        // nor one that is not usable, whatever the load
        assert!(!supply_reading(&m, 5.9, 0.0, 0.0));
        assert!(!supply_reading(&m, f64::NAN, 0.0, 0.0));
    }

    #[test]
    fn crc8_smbus_check_value() {
        // the CRC-8/SMBUS check value of "123456789" is 0xF4
        assert_eq!(crc8(b"123456789"), 0xF4);
        let f = serial_frame("F 1500");
        assert_eq!(serial_parse(f.trim_end()).unwrap(), "F 1500");
        assert!(serial_parse("$F 1500*00").unwrap_err().to_string().contains("CRC mismatch"));
        assert!(serial_parse("F 1500").is_err());
    }

}
