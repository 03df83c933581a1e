//! The documented `serial:` line protocol (see `pendulum_control::cart`),
//! on a thread of its own: `F` when a command is waiting (newest wins), `E`
//! every [`ENCODER_PERIOD`], `H` when neither `F` nor `H` went out for
//! [`HEARTBEAT_PERIOD`]. Each line waits for its reply on that thread.

use std::io::{BufRead, BufReader, Write};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use pendulum_control::cart::{serial_frame, serial_parse, Cart, CartError, CartReading, ReadingKind};
use pendulum_control::sensor::NXT_ENCODER_M_PER_COUNT;

use super::link::Link;
use super::{cart_err, open_port, REPLY_TIMEOUT};

/// How often the encoder is read (25 Hz: leaves most of a 115 200 baud
/// board's turnarounds to the force commands of a 60 fps loop).
pub const ENCODER_PERIOD: Duration = Duration::from_millis(40);
/// A heartbeat goes out when no `F` or `H` did for this long (the board stops after 300 ms).
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

struct SerialIo {
    path: String,
    reader: BufReader<Box<dyn serialport::SerialPort>>,
    writer: Box<dyn serialport::SerialPort>,
    m_per_count: f64,
}

impl SerialIo {
    fn send(&mut self, body: &str) -> pendulum_control::Result<()> {
        self.writer.write_all(serial_frame(body).as_bytes()).map_err(|e| cart_err(format!("{}: write failed: {e}", self.path)))?;
        self.writer.flush().map_err(|e| cart_err(format!("{}: {e}", self.path)))
    }

    fn wait(&mut self, body: &str, expect: &str) -> pendulum_control::Result<String> {
        let mut line = String::new();
        loop {
            line.clear();
            match self.reader.read_line(&mut line) {
                Ok(0) => return Err(cart_err(format!("{}: the link closed", self.path))),
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Err(cart_err(format!("{}: no answer to `{body}` within {} ms", self.path, REPLY_TIMEOUT.as_millis()))),
                Err(e) => return Err(cart_err(format!("{}: read failed: {e}", self.path))),
            }
            if line.trim().is_empty() {
                continue;
            }
            let reply = serial_parse(line.trim())?;
            if reply.starts_with("ERR") {
                return Err(cart_err(format!("{}: the board answered `{reply}` to `{body}`", self.path)));
            }
            if reply.starts_with(expect) {
                return Ok(reply);
            }
        }
    }

    fn request(&mut self, body: &str, expect: &str) -> pendulum_control::Result<String> {
        self.send(body)?;
        self.wait(body, expect)
    }

    fn encoder_m(&mut self) -> pendulum_control::Result<f64> {
        let r = self.request("E", "E ")?;
        let mut it = r.split_whitespace().skip(1);
        let counts: i64 = it.next().and_then(|c| c.parse().ok()).ok_or_else(|| cart_err(format!("{}: bad encoder reply `{r}`", self.path)))?;
        if let Some(um) = it.next().and_then(|c| c.parse::<f64>().ok()).filter(|um| *um > 0.0) {
            self.m_per_count = um * 1e-6;
        }
        Ok(counts as f64 * self.m_per_count)
    }
}

/// A board speaking the `serial:` protocol.
pub struct SerialCart {
    io: Arc<Mutex<SerialIo>>,
    link: Arc<Link>,
    thread: Option<JoinHandle<()>>,
}

fn lock(io: &Mutex<SerialIo>) -> MutexGuard<'_, SerialIo> {
    io.lock().unwrap_or_else(|p| p.into_inner())
}

impl SerialCart {
    /// Opens the port (the board is asked to identify itself in `connect`).
    pub fn open(path: &str) -> Result<Self> {
        let port = open_port(path)?;
        let writer = port.try_clone().with_context(|| format!("{path}: cannot share the port"))?;
        let io = SerialIo { path: path.to_string(), reader: BufReader::new(port), writer, m_per_count: NXT_ENCODER_M_PER_COUNT };
        Ok(Self { io: Arc::new(Mutex::new(io)), link: Arc::new(Link::default()), thread: None })
    }
}

fn run(io: Arc<Mutex<SerialIo>>, link: Arc<Link>, origin_m: f64) {
    let mut next_e = Instant::now() + ENCODER_PERIOD;
    let mut last_beat = Instant::now();
    let mut seq = 0u32;
    loop {
        let mut g = link.lock();
        let now = loop {
            if g.stopping || g.fault.is_some() {
                return;
            }
            let now = Instant::now();
            let due = next_e.min(last_beat + HEARTBEAT_PERIOD);
            if g.command.is_some() || now >= due {
                break now;
            }
            g = link.wake.wait_timeout(g, due - now).map(|r| r.0).unwrap_or_else(|p| p.into_inner().0);
        };
        let cmd = g.take_command();
        drop(g);
        let mut port = lock(&io);
        let done = if let Some((force_n, handed)) = cmd {
            let mn = (force_n * 1000.0).round() as i64;
            let body = format!("F {mn}");
            last_beat = now;
            port.send(&body).and_then(|_| {
                link.lock().written(handed);
                port.wait(&body, "OK F").map(|_| ())
            })
        } else if now >= next_e {
            next_e = now + ENCODER_PERIOD;
            port.encoder_m().map(|x| {
                let half = now.elapsed() / 2;
                link.lock().push(ReadingKind::Encoder { x_m: x - origin_m }, now + half, half);
            })
        } else {
            seq += 1;
            last_beat = now;
            port.request(&format!("H {seq}"), "H ").map(|_| ())
        };
        if let Err(e) = done {
            // stop the board at once; `stop()` will ask again and wait for its answer
            let _ = port.send("S");
            // the error itself, not its text: a cart error once, not "cart: cart: …"
            link.fail(match e {
                pendulum_control::ControlError::Cart(c) => c,
                e => CartError::Link(e.to_string()),
            });
            return;
        }
    }
}

impl Cart for SerialCart {
    fn name(&self) -> &str {
        "serial"
    }
    fn connect(&mut self) -> pendulum_control::Result<()> {
        let origin = {
            let mut io = lock(&self.io);
            io.request("V", "V ")?;
            io.encoder_m()?
        };
        let (io, link) = (self.io.clone(), self.link.clone());
        self.thread = Some(std::thread::Builder::new().name("serial-cart".into()).spawn(move || run(io, link, origin)).map_err(cart_err)?);
        Ok(())
    }
    fn command(&mut self, force_n: f64) -> pendulum_control::Result<()> {
        self.link.hand(force_n)
    }
    fn readings(&mut self) -> pendulum_control::Result<Vec<CartReading>> {
        self.link.take_readings()
    }
    fn stop(&mut self) -> pendulum_control::Result<()> {
        self.link.lock().stopping = true;
        self.link.wake.notify_all();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        lock(&self.io).request("S", "OK S").map(|_| ())
    }
    fn link_summary(&self) -> Option<String> {
        Some(self.link.lock().summary("serial", "`F` lines"))
    }
    /// The encoder as polled so far; the board takes forces.
    fn link_model(&self) -> pendulum_control::cart::LinkModel {
        pendulum_control::cart::LinkModel { encoder: self.link.lock().encoder_link(), battery_v: None }
    }
}

/// A cart dropped while running still stops the board and ends its thread.
impl Drop for SerialCart {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.stop();
        }
    }
}
