//! Carts: the [`Cart`] trait, the wire protocols of the supported carts as
//! pure encoders and decoders, and the safety [`Supervisor`].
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
}

/// One timestamped measurement from a cart's sensors, for a state observer
/// that takes delayed measurements.
///
/// `t` is the driver's best estimate of when the quantity was sampled:
/// the midpoint between the request that sampled it leaving the host and
/// its reply arriving (for the NXT's angle sensor, the LSWRITE that started
/// the I²C transaction), so the sample lies within `±t_uncertainty` of it. A reading
/// reaches the caller later still (it waits in the driver until
/// [`Cart::readings`] takes it). The instant is on the host's monotonic
/// clock; the caller converts it to its own time base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartReading {
    /// What was measured.
    pub kind: ReadingKind,
    /// When it was sampled (best estimate).
    pub t: std::time::Instant,
    /// Half the round trip the reading took: the sample is within ±this of `t`.
    pub t_uncertainty: std::time::Duration,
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

pub mod nxt;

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
