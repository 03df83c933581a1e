//! The loop: each frame is tracked and handed to the session as a camera
//! reading, stamped at its mid-exposure (its arrival less the latency);
//! then the cart's own readings; then the tick, whose command goes to the
//! cart before the session's events and the frame are recorded.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use pendulum_control::safety::StopReason;
use pendulum_control::session::LoopSession;
use pendulum_control::step::Tick;
use pendulum_sim::vision_loop::camera_reading;
use pendulum_vision::front_end::{Arrival, FrontEndOutput};
use pendulum_vision::source::Frame;
use pendulum_vision::tracker::StateEstimate;

use super::capture::{wait_frame, Captured, Clock};
use super::events::command_message;
use super::open::Opened;
use super::sinks::Sinks;
use super::status::Status;
use super::TIME_LEAD_S;

/// A frame tracked this turn: the frame restamped, when it was captured,
/// its fit, and its stamp on the camera's own clock.
type Tracked = (Frame, Instant, Option<StateEstimate>, f64);

pub(super) struct Driver {
    pub clock: Clock,
    pub latency_s: f64,
    pub duration_s: Option<f64>,
    pub tick_s: f64,
    pub motors_off: bool,
    /// The next frame to handle (the first, at the start).
    pub pending: Option<Captured>,
    next_tick: f64,
    /// How the frames come, to space the timer's ticks between them.
    frames: super::pace::FramePace,
    /// When each of the rig's tags was last seen, s: a watchdog's stop names the missing.
    pub last_seen: BTreeMap<u32, f64>,
    /// Each frame's capture-to-command latency, ms.
    pub latencies: Vec<f64>,
}

impl Driver {
    pub fn new(clock: Clock, latency_s: f64, duration_s: Option<f64>, rate_hz: f64, motors_off: bool, first: Captured) -> Self {
        Self { clock, latency_s, duration_s, tick_s: 1.0 / rate_hz, motors_off, pending: Some(first), next_tick: 0.0, frames: Default::default(), last_seen: BTreeMap::new(), latencies: Vec::new() }
    }

    /// Runs until a stop: its reason, or the error that ended it.
    pub fn run(&mut self, o: &mut Opened, session: &mut LoopSession, sinks: &mut Sinks, status: &mut Status) -> Result<StopReason> {
        loop {
            if o.interrupted.load(Ordering::SeqCst) {
                return Ok(StopReason::Signal);
            }
            let now_s = self.clock.now();
            if self.duration_s.is_some_and(|d| now_s - TIME_LEAD_S >= d) {
                return Ok(StopReason::Done);
            }
            let wait = Duration::from_secs_f64((self.next_tick - now_s).clamp(0.0, self.tick_s));
            let next = match self.pending.take() {
                Some(f) => Some(f),
                None => match wait_frame(&mut o.cap, wait) {
                    Ok(f) => f,
                    Err(Some(e)) => bail!("the camera failed: {e}"),
                    Err(None) => return Ok(StopReason::EndOfStream),
                },
            };
            let row = match next {
                Some(f) => Some(self.track(o, session, f)?),
                None => None,
            };
            let now = self.clock.now();
            if row.is_none() && now < self.next_tick {
                continue;
            }
            // the cart's own sensors, stamped by its driver, through the
            // session (which fuses the encoder unless told not to)
            for r in o.cart.readings()? {
                session.handle_cart_reading(r.kind, self.clock.since(r.t), r.t_std_s(), now)?;
            }
            if let Some((f, ..)) = &row {
                self.frames.frame(f.t_s);
            }
            self.next_tick = now + self.frames.next(self.tick_s, row.is_some());
            // the most the motors deliver, at the battery the driver reads
            if !self.motors_off {
                session.set_drive(o.cart.drive());
            }
            session.handle_timeout(now);
            let out = match session.poll_command() {
                Some(Tick::Command(out)) => out,
                Some(Tick::Stop(reason)) => {
                    self.record(o, session, sinks, status)?;
                    return Ok(reason);
                }
                None => continue,
            };
            let (force, hold_v) = (out.command.force_n, out.hold_velocity_m_s);
            // a motor's back-EMF compensated at the observer's velocity over the
            // tick, not the encoder's lagging difference (issue #27)
            match hold_v {
                _ if self.motors_off => {}
                Some(v) => o.cart.command_at_velocity(force, v)?,
                None => o.cart.command(force)?,
            }
            // from the frame's capture to its command's write
            let latency_ms = row.as_ref().map(|r| r.1.elapsed().as_secs_f64() * 1e3);
            self.record(o, session, sinks, status)?;
            let (Some((frame, _, est, capture_s)), Some(latency_ms)) = (row, latency_ms) else { continue };
            let command = command_message(o, &out);
            self.latencies.push(latency_ms);
            let sim = o.sim_rig.as_ref().map(|r| (capture_s, r, self.clock));
            sinks.frame(&frame, est.as_ref(), force, &command, latency_ms, sim)?;
            status.frame(now, est.as_ref(), force, out.estimate.map(|e| e.state));
        }
    }

    /// Tracks a frame and hands its fit to the session.
    fn track(&mut self, o: &mut Opened, session: &mut LoopSession, (frame, captured, stamped): Captured) -> Result<Tracked> {
        let arrived = self.clock.since(captured);
        // the simulated camera's stamp is the true mid-exposure on its rig's clock
        let capture_s = frame.t_s;
        let out = o.front.frame(frame, Arrival::Live { arrived_s: arrived, capture_stamped: stamped })?;
        for e in &out.estimates {
            for d in &e.detections {
                self.last_seen.insert(d.id, arrived);
            }
        }
        // stamped at mid-exposure, or where a rolling shutter's fit sits
        for r in out.fits().filter_map(|(t, m)| camera_reading(t, &m)) {
            session.handle_reading(r, arrived)?;
        }
        let FrontEndOutput { frame, mut estimates } = out;
        Ok((frame, captured, estimates.pop(), capture_s))
    }
}

