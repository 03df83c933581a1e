//! The write side of a cart's port, shared by the control loop and a
//! driver's sensor thread with no user-space lock between them.
//!
//! - Every send is one `write(2)` of whole telegrams. The kernel's tty layer
//!   lets one writer into a tty at a time, for the whole call, so a motor
//!   telegram and a poll burst never interleave, and a command never waits
//!   for a thread that was descheduled while holding a lock of ours.
//! - Motor telegrams pass a gate that a stop (or a fault) closes as it writes
//!   the brake: no command can follow the brake.
//! - A motor command is written from the caller's thread, no thread woken on
//!   the way. The write wakes the tty's flush worker (and, over a
//!   pseudo-terminal, the reader at the far end); on a machine whose cores
//!   are all busy, the scheduler then often switches the writer out before
//!   the call returns, for a few ms. So the write runs at real-time priority
//!   (SCHED_FIFO, [`RT_PRIORITY`]) when the process may (root, CAP_SYS_NICE
//!   or an `rtprio` limit), and the thread drops back right after it; where
//!   it may not, the write runs at the thread's own priority.

use std::fs::File;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

/// SCHED_FIFO priority of a motor write: above every normal thread, below
/// the kernel's threaded interrupt handlers (50).
pub const RT_PRIORITY: i32 = 10;

const UNTRIED: u8 = 0;
const ALLOWED: u8 = 1;
const REFUSED: u8 = 2;

/// Why a motor telegram was not written.
#[derive(Debug)]
pub enum Refused {
    /// The gate is closed: the cart was stopped or failed.
    Closed,
    /// The write failed.
    Io(std::io::Error),
}

/// A motor telegram, written.
pub struct Written {
    /// When the write returned (the bytes are in the kernel's tty buffer).
    pub at: Instant,
    /// Whether it was written at real-time priority.
    pub realtime: bool,
}

/// Where a wire's bytes go: a port's file, or a USB brick's out endpoint.
pub trait Sink: Send + Sync {
    /// Writes all of `bytes` (whole telegrams) in one call.
    fn write_all(&self, bytes: &[u8]) -> std::io::Result<()>;
}

impl Sink for File {
    fn write_all(&self, bytes: &[u8]) -> std::io::Result<()> {
        let mut f: &File = self;
        std::io::Write::write_all(&mut f, bytes)
    }
}

/// The port's write side.
pub struct Wire {
    out: Box<dyn Sink>,
    /// Closed (true) once a stop or a fault wrote the brake.
    closed: Mutex<bool>,
    realtime: AtomicU8,
}

impl Wire {
    pub fn new(out: impl Sink + 'static) -> Self {
        Self { out: Box::new(out), closed: Mutex::new(false), realtime: AtomicU8::new(UNTRIED) }
    }

    fn gate(&self) -> MutexGuard<'_, bool> {
        self.closed.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Writes telegrams that move no motor (polls, the confirmed brake), in one call.
    pub fn send(&self, bytes: &[u8]) -> std::io::Result<()> {
        self.out.write_all(bytes)
    }

    /// Writes a motor command unless the gate is closed.
    pub fn command(&self, bytes: &[u8]) -> Result<Written, Refused> {
        let closed = self.gate();
        if *closed {
            return Err(Refused::Closed);
        }
        let (r, realtime) = self.raised(|| self.send(bytes).map(|_| Instant::now()));
        drop(closed);
        r.map(|at| Written { at, realtime }).map_err(Refused::Io)
    }

    /// Closes the gate and writes the brake (or coast) telegrams, once:
    /// nothing that moves a motor is written after them. Later calls write
    /// nothing and return Ok.
    pub fn close(&self, stop: &[u8]) -> std::io::Result<()> {
        let mut closed = self.gate();
        if std::mem::replace(&mut *closed, true) {
            return Ok(());
        }
        self.raised(|| self.send(stop)).0
    }

    /// Runs `f` with the calling thread at SCHED_FIFO [`RT_PRIORITY`] when
    /// the process may raise it (tried once; a refusal is remembered), then
    /// restores the thread's policy. A thread already real-time (started
    /// under `chrt`) is left as it is. Returns whether `f` ran real-time.
    fn raised<R>(&self, f: impl FnOnce() -> R) -> (R, bool) {
        if self.realtime.load(Ordering::Relaxed) == REFUSED {
            return (f(), false);
        }
        // SAFETY: plain calls on the calling thread's own handle, with
        // pointers to locals that outlive them
        let me = unsafe { libc::pthread_self() };
        let mut policy = 0;
        let mut old: libc::sched_param = unsafe { std::mem::zeroed() };
        if unsafe { libc::pthread_getschedparam(me, &mut policy, &mut old) } != 0 {
            return (f(), false);
        }
        if policy != libc::SCHED_OTHER {
            return (f(), policy == libc::SCHED_FIFO || policy == libc::SCHED_RR);
        }
        let mut rt: libc::sched_param = unsafe { std::mem::zeroed() };
        rt.sched_priority = RT_PRIORITY;
        if unsafe { libc::pthread_setschedparam(me, libc::SCHED_FIFO, &rt) } != 0 {
            self.realtime.store(REFUSED, Ordering::Relaxed);
            return (f(), false);
        }
        self.realtime.store(ALLOWED, Ordering::Relaxed);
        let r = f();
        unsafe { libc::pthread_setschedparam(me, policy, &old) };
        (r, true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    #[test]
    fn a_closed_gate_refuses_commands_and_the_stop_is_the_last_motor_telegram() {
        let (mut master, _name, slave) = super::super::pty().unwrap();
        let wire = Wire::new(slave);
        assert!(wire.command(b"run1").is_ok());
        wire.close(b"brake").unwrap();
        assert!(matches!(wire.command(b"run2"), Err(Refused::Closed)));
        wire.close(b"again").unwrap();
        wire.send(b"poll").unwrap();
        let mut got = vec![0u8; 13];
        master.read_exact(&mut got).unwrap();
        assert_eq!(got, b"run1brakepoll");
    }

    #[test]
    fn concurrent_writers_never_interleave_within_a_call() {
        // two threads write 20-byte records as fast as they can; the far end
        // must see whole records only
        let (mut master, _name, slave) = super::super::pty().unwrap();
        let wire = std::sync::Arc::new(Wire::new(slave));
        let n = 2000;
        let reader = std::thread::spawn(move || {
            let mut all = vec![0u8; 2 * n * 20];
            master.read_exact(&mut all).unwrap();
            all
        });
        let w = wire.clone();
        let a = std::thread::spawn(move || (0..n).for_each(|_| w.send(&[b'a'; 20]).unwrap()));
        for _ in 0..n {
            assert!(wire.command(&[b'b'; 20]).is_ok());
        }
        a.join().unwrap();
        let all = reader.join().unwrap();
        for rec in all.chunks(20) {
            assert!(rec.iter().all(|&c| c == rec[0]), "interleaved: {:?}", String::from_utf8_lossy(rec));
        }
        assert_eq!(all.iter().filter(|&&c| c == b'a').count(), n * 20);
    }
}
