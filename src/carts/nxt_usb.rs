//! The NXT over USB: `--cart nxt:usb[?serial=…][&…]`.
//!
//! The same direct commands as over Bluetooth, through libusb (rusb): the
//! brick is vendor 0x0694, product 0x0002; interface 0 has bulk endpoints
//! 0x01 (out) and 0x82 (in), and each telegram is one bulk transfer
//! without Bluetooth's 2-byte length prefix, as nxt-python's USB backend
//! sends them. The driver above is the Bluetooth one, unchanged:
//! [`UsbOut`] splits its framed bursts into one transfer per telegram, and
//! [`UsbIn`] puts the prefix back on each reply. [`Bulk`] is the transport
//! boundary, where the tests put a fake brick.

use std::io::Read;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Result};

use super::wire::Sink;
use super::REPLY_TIMEOUT;

/// The LEGO NXT's USB ids.
pub const VENDOR: u16 = 0x0694;
pub const PRODUCT: u16 = 0x0002;
/// Its bulk endpoints and their interface.
pub const EP_OUT: u8 = 0x01;
pub const EP_IN: u8 = 0x82;
pub const INTERFACE: u8 = 0;
/// The largest telegram a transfer carries (a full-speed bulk packet).
pub const MAX_PACKET: usize = 64;

/// Bulk transfers to and from the brick: one telegram each.
pub trait Bulk: Send + Sync {
    /// Writes one telegram to the out endpoint.
    fn write(&self, telegram: &[u8], timeout: Duration) -> std::io::Result<usize>;
    /// Reads one telegram from the in endpoint into `buf`.
    fn read(&self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize>;
}

/// A brick opened through libusb.
struct Libusb(rusb::DeviceHandle<rusb::GlobalContext>);

fn io_error(e: rusb::Error) -> std::io::Error {
    let kind = match e {
        rusb::Error::Timeout => std::io::ErrorKind::TimedOut,
        rusb::Error::NoDevice => std::io::ErrorKind::NotConnected,
        rusb::Error::Access => std::io::ErrorKind::PermissionDenied,
        _ => std::io::ErrorKind::Other,
    };
    std::io::Error::new(kind, e)
}

impl Bulk for Libusb {
    fn write(&self, telegram: &[u8], timeout: Duration) -> std::io::Result<usize> {
        self.0.write_bulk(EP_OUT, telegram, timeout).map_err(io_error)
    }
    fn read(&self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        self.0.read_bulk(EP_IN, buf, timeout).map_err(io_error)
    }
}

/// Finds the brick (the one with `serial`, when given) and claims its
/// interface; one line on what is missing when it cannot.
pub fn open(serial: Option<&str>) -> Result<Arc<dyn Bulk>> {
    let devices = rusb::devices().map_err(|e| anyhow::anyhow!("--cart nxt:usb: cannot list USB devices: {e}"))?;
    let mut seen = Vec::new();
    for d in devices.iter() {
        let Ok(desc) = d.device_descriptor() else { continue };
        if (desc.vendor_id(), desc.product_id()) != (VENDOR, PRODUCT) {
            continue;
        }
        let handle = match d.open() {
            Ok(h) => h,
            Err(rusb::Error::Access) => bail!(
                "--cart nxt:usb: the NXT on bus {} address {} is not ours to open (permission denied): add a udev rule for {VENDOR:04x}:{PRODUCT:04x}, or run as its group",
                d.bus_number(),
                d.address()
            ),
            Err(e) => bail!("--cart nxt:usb: cannot open the NXT on bus {} address {}: {e}", d.bus_number(), d.address()),
        };
        let number = handle.read_serial_number_string_ascii(&desc).unwrap_or_default();
        if serial.is_some_and(|s| !number.eq_ignore_ascii_case(s)) {
            seen.push(number);
            continue;
        }
        // the kernel has no driver for the NXT, but detach one if it does
        let _ = handle.set_auto_detach_kernel_driver(true);
        handle.claim_interface(INTERFACE).map_err(|e| anyhow::anyhow!("--cart nxt:usb: cannot claim the NXT's interface {INTERFACE}: {e}"))?;
        return Ok(Arc::new(Libusb(handle)));
    }
    match serial {
        Some(s) if !seen.is_empty() => bail!("--cart nxt:usb: no NXT with serial {s} on USB (found {})", seen.join(", ")),
        Some(s) => bail!("--cart nxt:usb: no NXT with serial {s} on USB (vendor {VENDOR:04x}, product {PRODUCT:04x}): is it on and plugged in?"),
        None => bail!("--cart nxt:usb: no NXT on USB (vendor {VENDOR:04x}, product {PRODUCT:04x}): is it on and plugged in?"),
    }
}

/// The write side: each framed telegram of a burst becomes one transfer.
pub struct UsbOut(pub Arc<dyn Bulk>);

impl Sink for UsbOut {
    fn write_all(&self, mut bytes: &[u8]) -> std::io::Result<()> {
        let bad = |m: &str| std::io::Error::new(std::io::ErrorKind::InvalidInput, m.to_string());
        while !bytes.is_empty() {
            let [lo, hi, rest @ ..] = bytes else { return Err(bad("a telegram without its length")) };
            let n = usize::from(u16::from_le_bytes([*lo, *hi]));
            if n > rest.len() || n > MAX_PACKET {
                return Err(bad("a telegram longer than its burst or a USB packet"));
            }
            let sent = self.0.write(&rest[..n], REPLY_TIMEOUT)?;
            if sent != n {
                return Err(std::io::Error::new(std::io::ErrorKind::WriteZero, format!("{sent} of a {n}-byte telegram written")));
            }
            bytes = &rest[n..];
        }
        Ok(())
    }
}

/// The read side: each reply transfer, with the 2-byte length put back.
pub struct UsbIn {
    bulk: Arc<dyn Bulk>,
    pending: Vec<u8>,
    at: usize,
}

impl UsbIn {
    pub fn new(bulk: Arc<dyn Bulk>) -> Self {
        Self { bulk, pending: Vec::new(), at: 0 }
    }
}

impl Read for UsbIn {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.pending.len() {
            let mut packet = [0u8; MAX_PACKET];
            let n = self.bulk.read(&mut packet, REPLY_TIMEOUT)?;
            self.pending.clear();
            self.pending.extend_from_slice(&(n as u16).to_le_bytes());
            self.pending.extend_from_slice(&packet[..n]);
            self.at = 0;
        }
        let n = buf.len().min(self.pending.len() - self.at);
        buf[..n].copy_from_slice(&self.pending[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// A simulated brick at the transport boundary: the firmware model of
/// [`pendulum_sim::nxt_brick`], executing each transfer as it arrives and answering
/// `turnaround` later, with a log of every transfer it received.
#[cfg(test)]
pub struct FakeUsbBrick {
    brick: std::sync::Mutex<pendulum_sim::nxt_brick::Brick>,
    replies: std::sync::Mutex<std::collections::VecDeque<(std::time::Instant, Vec<u8>)>>,
    ready: std::sync::Condvar,
    turnaround: Duration,
    pub transfers: std::sync::Mutex<Vec<Vec<u8>>>,
}

#[cfg(test)]
impl FakeUsbBrick {
    pub fn new(cfg: pendulum_sim::nxt_brick::BrickConfig, turnaround: Duration) -> Self {
        Self {
            brick: std::sync::Mutex::new(pendulum_sim::nxt_brick::Brick::new(cfg)),
            replies: Default::default(),
            ready: Default::default(),
            turnaround,
            transfers: Default::default(),
        }
    }
}

#[cfg(test)]
impl Bulk for FakeUsbBrick {
    fn write(&self, telegram: &[u8], _timeout: Duration) -> std::io::Result<usize> {
        use pendulum_control::cart::nxt;
        let now = std::time::Instant::now();
        self.transfers.lock().unwrap().push(telegram.to_vec());
        if telegram.len() < 2 {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, "a transfer shorter than a telegram"));
        }
        let (status, payload) = self.brick.lock().unwrap().execute(telegram, now);
        if telegram[0] == nxt::DIRECT_REPLY {
            let mut reply = vec![nxt::REPLY, telegram[1], status];
            reply.extend(payload);
            self.replies.lock().unwrap().push_back((now + self.turnaround, reply));
            self.ready.notify_all();
        }
        Ok(telegram.len())
    }

    fn read(&self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        let give_up = std::time::Instant::now() + timeout;
        let mut q = self.replies.lock().unwrap();
        loop {
            let now = std::time::Instant::now();
            match q.front() {
                Some((due, _)) if *due <= now => {
                    let (_, reply) = q.pop_front().unwrap();
                    let n = reply.len().min(buf.len());
                    buf[..n].copy_from_slice(&reply[..n]);
                    return Ok(n);
                }
                _ if now >= give_up => return Err(std::io::Error::new(std::io::ErrorKind::TimedOut, "no reply")),
                Some((due, _)) => {
                    let wait = (*due).min(give_up) - now;
                    q = self.ready.wait_timeout(q, wait).unwrap().0;
                }
                None => q = self.ready.wait_timeout(q, give_up - now).unwrap().0,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carts::nxt::{NxtCart, NxtOptions};
    use pendulum_control::cart::{nxt, Cart, ReadingKind};

    #[test]
    fn bursts_become_one_transfer_per_telegram_and_replies_get_their_length_back() {
        let fake = Arc::new(FakeUsbBrick::new(Default::default(), Duration::ZERO));
        let burst: Vec<u8> = [nxt::get_battery_level(), nxt::get_output_state(0)].concat();
        UsbOut(fake.clone()).write_all(&burst).unwrap();
        let sent = fake.transfers.lock().unwrap().clone();
        assert_eq!(sent.len(), 2);
        assert_eq!(sent[0], nxt::get_battery_level()[2..], "the length prefix is not sent");
        assert_eq!(sent[1][1], nxt::GET_OUTPUT_STATE);
        // each reply comes back framed, as the Bluetooth reader expects
        let mut r = UsbIn::new(fake.clone());
        for op in [nxt::GET_BATTERY_LEVEL, nxt::GET_OUTPUT_STATE] {
            let mut len = [0u8; 2];
            r.read_exact(&mut len).unwrap();
            let mut body = vec![0u8; u16::from_le_bytes(len) as usize];
            r.read_exact(&mut body).unwrap();
            assert_eq!(&body[..3], &[nxt::REPLY, op, 0]);
        }
        assert!(UsbOut(fake).write_all(&[5, 0, 1]).is_err(), "a burst cut short is refused");
    }

    #[test]
    fn the_nxt_driver_runs_over_usb_transfers() {
        // connect, command, read and stop through the transport boundary; a
        // USB round trip of 1 ms, the brick at 8.1 V
        let cfg = pendulum_sim::nxt_brick::BrickConfig { battery_mv: 8100, ..Default::default() };
        let fake = Arc::new(FakeUsbBrick::new(cfg, Duration::from_millis(1)));
        let opts = NxtOptions::from_spec(&mut super::super::Spec::parse("nxt", "usb").unwrap()).unwrap();
        let mut cart = NxtCart::over_usb("usb", fake.clone(), opts);
        cart.connect().unwrap();
        let start = std::time::Instant::now();
        while start.elapsed() < Duration::from_millis(500) {
            cart.command(3.0).unwrap();
            std::thread::sleep(Duration::from_millis(10));
        }
        let readings = cart.readings().unwrap();
        cart.stop().unwrap();
        let count = |f: fn(&ReadingKind) -> bool| readings.iter().filter(|r| f(&r.kind)).count();
        let encoder = count(|k| matches!(k, ReadingKind::Encoder { .. }));
        assert!(encoder > 25, "{encoder} encoder readings in 0.5 s: no Bluetooth turnaround to wait for");
        assert!(count(|k| matches!(k, ReadingKind::AngleSensor { .. })) > 10);
        assert!(readings.iter().any(|r| r.kind == ReadingKind::Battery { volts: 8.1 }));
        let sent = fake.transfers.lock().unwrap().clone();
        // every transfer is one whole telegram, without the length prefix
        for t in &sent {
            assert!(t[0] == nxt::DIRECT_REPLY || t[0] == nxt::DIRECT_NO_REPLY, "{t:02X?}");
            if t[1] == nxt::SET_OUTPUT_STATE {
                assert_eq!(t.len(), 12, "{t:02X?}");
            }
        }
        let powers: Vec<i8> = sent.iter().filter_map(|t| nxt::parse_set_output_state(t).map(|(_, s)| s.power)).filter(|p| *p != 0).collect();
        let want = crate::carts::force_to_percent(&pendulum_control::plant::MotorModel::nxt_pair(), 3.0, 0.0, 8.1).round() as i8;
        assert!(powers.contains(&want), "the power for 3 N at 8.1 V, {want} %, among {powers:?}");
        // the run ends with the confirmed brake of both motors
        let last: Vec<_> = sent.iter().rev().take(2).collect();
        for t in last {
            let (_, s) = nxt::parse_set_output_state(t).expect("a SETOUTPUTSTATE");
            assert!(s.is_brake() && t[0] == nxt::DIRECT_REPLY, "{t:02X?}");
        }
    }

    #[test]
    fn a_missing_brick_is_one_line() {
        // this machine has no NXT: the error says what to check
        let e = open(Some("00165309ABCD")).err().unwrap().to_string();
        assert!(e.contains("no NXT with serial 00165309ABCD on USB") && !e.contains('\n'), "{e}");
    }
}
