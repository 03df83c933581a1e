//! What a driver's own thread shares with the control loop: the newest
//! command (newest wins), the readings taken, the first fault, and the
//! link's statistics.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use pendulum_control::cart::{CartReading, EncoderLink, ReadingKind};

use pendulum_control::cart::CartError;

/// Readings kept for a caller that does not drain them (about 10 s at 100 Hz).
const MAX_QUEUED_READINGS: usize = 1024;
/// Encoder readings whose timing is kept (the first ones), and how many
/// [`LinkState::encoder_link`] needs to tell.
const MAX_TIMED_READINGS: usize = 4096;
const MIN_TIMED_READINGS: usize = 8;

#[derive(Default)]
pub struct LinkState {
    /// The newest force not yet sent, N, and when `command()` handed it over.
    pub command: Option<(f64, Instant)>,
    pub readings: VecDeque<CartReading>,
    pub fault: Option<CartError>,
    pub stopping: bool,
    /// Cart velocity from the encoder, for the motor model's back-EMF.
    pub v_m_s: f64,
    last_x: Option<(Instant, f64)>,
    pub stats: LinkStats,
}

#[derive(Default)]
pub struct LinkStats {
    /// Commands written, and how long each waited from `command()` to written, ms.
    pub handed_to_written_ms: Vec<f64>,
    /// Commands overwritten by a newer one before they went out.
    pub replaced: usize,
    pub retries: usize,
    encoder: (usize, Option<Instant>, Option<Instant>),
    angle: (usize, Option<Instant>, Option<Instant>),
    battery: (usize, Option<Instant>, Option<Instant>),
    /// The last battery reading, V.
    pub battery_v: Option<f64>,
    /// Encoder readings' delay from stamp to arrival, and their stamp's
    /// uncertainty, s (the first [`MAX_TIMED_READINGS`]).
    encoder_delay_s: Vec<f64>,
    encoder_uncertainty_s: Vec<f64>,
    /// The longest time between two encoder readings' stamps: the link's
    /// longest silence, as the loop saw it.
    longest_encoder_gap: Duration,
}

fn rate_hz((n, first, last): (usize, Option<Instant>, Option<Instant>)) -> f64 {
    match (first, last) {
        (Some(a), Some(b)) if n > 1 && b > a => (n - 1) as f64 / (b - a).as_secs_f64(),
        _ => f64::NAN,
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted.get(((sorted.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN)
}

/// The shared state and the condition variable the driver thread waits on.
#[derive(Default)]
pub struct Link {
    state: Mutex<LinkState>,
    pub wake: Condvar,
}

impl Link {
    pub fn lock(&self) -> MutexGuard<'_, LinkState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Hands a force to the driver thread; returns the driver's fault, if any.
    pub fn hand(&self, force_n: f64) -> pendulum_control::Result<()> {
        let mut g = self.lock();
        if let Some(f) = &g.fault {
            return Err(f.clone().into());
        }
        if g.stopping {
            return Err(CartError::Stopped.into());
        }
        if g.command.replace((force_n, Instant::now())).is_some() {
            g.stats.replaced += 1;
        }
        drop(g);
        self.wake.notify_all();
        Ok(())
    }

    /// Takes the readings so far, or the driver's fault.
    pub fn take_readings(&self) -> pendulum_control::Result<Vec<CartReading>> {
        let mut g = self.lock();
        if let Some(f) = &g.fault {
            return Err(f.clone().into());
        }
        Ok(g.readings.drain(..).collect())
    }

    /// Records the first fault (later ones are consequences).
    pub fn fail(&self, fault: CartError) {
        let mut g = self.lock();
        g.fault.get_or_insert(fault);
        drop(g);
        self.wake.notify_all();
    }

    pub fn fault(&self) -> Option<CartError> {
        self.lock().fault.clone()
    }

    pub fn stopping(&self) -> bool {
        self.lock().stopping
    }
}

impl LinkState {
    pub fn push(&mut self, kind: ReadingKind, t: Instant, t_uncertainty: Duration) {
        let counter = match kind {
            ReadingKind::Encoder { x_m } => {
                if let Some((t0, x0)) = self.last_x {
                    let dt = t.saturating_duration_since(t0).as_secs_f64();
                    if dt > 0.0 {
                        self.v_m_s = (x_m - x0) / dt;
                    }
                }
                self.last_x = Some((t, x_m));
                if let Some(last) = self.stats.encoder.2 {
                    self.stats.longest_encoder_gap = self.stats.longest_encoder_gap.max(t.saturating_duration_since(last));
                }
                if self.stats.encoder_delay_s.len() < MAX_TIMED_READINGS {
                    // pushed as it arrives
                    self.stats.encoder_delay_s.push(Instant::now().saturating_duration_since(t).as_secs_f64());
                    self.stats.encoder_uncertainty_s.push(t_uncertainty.as_secs_f64());
                }
                &mut self.stats.encoder
            }
            ReadingKind::AngleSensor { .. } => &mut self.stats.angle,
            ReadingKind::Battery { volts } => {
                self.stats.battery_v = Some(volts);
                &mut self.stats.battery
            }
        };
        counter.0 += 1;
        counter.1.get_or_insert(t);
        counter.2 = Some(t);
        if self.readings.len() == MAX_QUEUED_READINGS {
            self.readings.pop_front();
        }
        self.readings.push_back(CartReading { kind, t, t_uncertainty });
    }

    /// The encoder's timing so far: its rate, and its readings' median
    /// delay and stamp uncertainty ([`CartReading::t_std_s`]).
    pub fn encoder_link(&self) -> EncoderLink {
        let period_s = 1.0 / rate_hz(self.stats.encoder);
        if self.stats.encoder_delay_s.len() < MIN_TIMED_READINGS || !period_s.is_finite() {
            return EncoderLink::Unmeasured;
        }
        let median = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            percentile(&v, 0.5)
        };
        EncoderLink::Polled { period_s, delay_s: median(&self.stats.encoder_delay_s), t_std_s: median(&self.stats.encoder_uncertainty_s) / 3f64.sqrt() }
    }

    /// Takes the newest command, if one is waiting.
    pub fn take_command(&mut self) -> Option<(f64, Instant)> {
        self.command.take()
    }

    /// Records that a command handed over at `handed` is now written.
    pub fn written(&mut self, handed: Instant) {
        self.written_at(handed, Instant::now());
    }

    /// Records that a command handed over at `handed` was written at `at`.
    pub fn written_at(&mut self, handed: Instant, at: Instant) {
        if self.stats.handed_to_written_ms.len() < 1_000_000 {
            self.stats.handed_to_written_ms.push(at.saturating_duration_since(handed).as_secs_f64() * 1e3);
        }
    }

    /// `what` (e.g. "motor commands as 0x80 telegrams"): counts, costs and rates.
    pub fn summary(&self, name: &str, what: &str) -> String {
        let mut w = self.stats.handed_to_written_ms.clone();
        w.sort_by(f64::total_cmp);
        format!(
            "{name}: {} {what}, command() to written p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms, {} replaced by a newer one; {} encoder readings ({:.1} Hz, at most {:.0} ms apart), {} angle readings ({:.1} Hz), {} retried reads; battery {}",
            w.len(),
            percentile(&w, 0.5),
            percentile(&w, 0.99),
            w.last().copied().unwrap_or(f64::NAN),
            self.stats.replaced,
            self.stats.encoder.0,
            rate_hz(self.stats.encoder),
            self.stats.longest_encoder_gap.as_secs_f64() * 1e3,
            self.stats.angle.0,
            rate_hz(self.stats.angle),
            self.stats.retries,
            self.stats.battery_v.map_or("not read".to_string(), |v| format!("{v:.3} V ({} readings)", self.stats.battery.0)),
        )
    }
}
