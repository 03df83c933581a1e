//! The loop: each frame is tracked and handed to the session as a camera
//! reading, stamped at its mid-exposure (its arrival less the latency);
//! then the cart's own readings; then the tick, whose command goes to the
//! cart before the session's events and the frame are recorded.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use pendulum_control::cart::ReadingKind;
use pendulum_control::observer::{Reading, SensorReading};
use pendulum_control::safety::StopReason;
use pendulum_control::session::{LoopEvent, LoopSession};
use pendulum_control::step::{ControlOutput, Tick};
use pendulum_recordings::messages as msg;
use pendulum_sim::vision_loop::camera_reading;
use pendulum_vision::source::Frame;
use pendulum_vision::tracker::StateEstimate;

use super::capture::{wait_frame, Captured, Clock};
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
    pub fuse_encoder: bool,
    /// The next frame to handle (the first, at the start).
    pub pending: Option<Captured>,
    next_tick: f64,
    /// The least delivery delay of a capture-stamped frame, s.
    fastest: f64,
    /// When each of the rig's tags was last seen, s: a watchdog's stop names the missing.
    pub last_seen: BTreeMap<u32, f64>,
    /// Each frame's capture-to-command latency, ms.
    pub latencies: Vec<f64>,
}

impl Driver {
    pub fn new(clock: Clock, latency_s: f64, duration_s: Option<f64>, rate_hz: f64, motors_off: bool, fuse_encoder: bool, first: Captured) -> Self {
        Self { clock, latency_s, duration_s, tick_s: 1.0 / rate_hz, motors_off, fuse_encoder, pending: Some(first), next_tick: 0.0, fastest: f64::INFINITY, last_seen: BTreeMap::new(), latencies: Vec::new() }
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
            // the cart's own sensors, stamped by its driver. The encoder sees a
            // push at once, long before the camera's frame of it arrives; the
            // 1° angle sensor is recorded beside the camera, not fused with it.
            for reading in o.cart.readings()? {
                let t = self.clock.since(reading.t);
                status.reading(&reading.kind);
                if let (ReadingKind::Encoder { x_m }, true) = (&reading.kind, self.fuse_encoder) {
                    session.handle_reading(SensorReading::within(t, reading.t_std_s(), Reading::Encoder { x_m: *x_m, step_m: o.cart.encoder_step_m() }), now)?;
                }
                sinks.cart_reading(t, &reading.kind)?;
            }
            self.next_tick = now + self.tick_s;
            session.handle_timeout(now);
            let out = match session.poll_command() {
                Some(Tick::Command(out)) => out,
                Some(Tick::Stop(reason)) => {
                    self.record(o, session, sinks)?;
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
            self.record(o, session, sinks)?;
            let (Some((frame, _, est, capture_s)), Some(latency_ms)) = (row, latency_ms) else { continue };
            let command = command_message(o, &out);
            self.latencies.push(latency_ms);
            let sim = o.sim_rig.as_ref().map(|r| (capture_s, r, self.clock));
            sinks.frame(&frame, est.as_ref(), force, &command, latency_ms, sim)?;
            status.frame(now, est.as_ref(), force, out.estimate.map(|e| e.state));
        }
    }

    /// Records what the session did since the last turn: one line per
    /// sensor dropped or taken back, the observer's tests, and each tick's
    /// state, command and (simulated) truth.
    fn record(&self, o: &Opened, session: &mut LoopSession, sinks: &mut Sinks) -> Result<()> {
        let (mut faults, mut innovations, mut ticks) = (Vec::new(), Vec::new(), Vec::new());
        while let Some(event) = session.poll_event() {
            match event {
                LoopEvent::Fault(f) => faults.push(f),
                LoopEvent::Innovation(i) => innovations.push(i),
                LoopEvent::Command(out) => ticks.push(out),
                // the readings are recorded as they came: the frames with
                // their images, the cart's with its other readings
                LoopEvent::Reading { .. } | LoopEvent::Stopped { .. } => {}
            }
        }
        sinks.observed(&faults, &innovations)?;
        for out in &ticks {
            let estimate = out.estimate.map(|e| msg::Estimate::observed(&e, self.latency_s * 1e3));
            let sim = o.sim_rig.as_ref().map(|r| (r, self.clock));
            sinks.tick(out.t_s, estimate.as_ref(), (!self.motors_off).then_some(&command_message(o, out)), sim)?;
        }
        Ok(())
    }

    /// Tracks a frame and hands its fit to the session.
    fn track(&mut self, o: &mut Opened, session: &mut LoopSession, (frame, captured, stamped): Captured) -> Result<Tracked> {
        let arrived = self.clock.since(captured);
        // with capture stamps, the frame that came soonest after its stamp
        // fixes the clock offset, and every later one is put back by its
        // extra delivery delay
        let jitter = if stamped {
            let d = arrived - frame.t_s;
            self.fastest = self.fastest.min(d);
            d - self.fastest
        } else {
            0.0
        };
        let t_mid = arrived - jitter - self.latency_s;
        // the simulated camera's stamp is the true mid-exposure on its rig's clock
        let capture_s = frame.t_s;
        let frame = Frame { t_s: t_mid, ..frame };
        let est = o.tracker.process(&frame)?.pop();
        if let Some(e) = &est {
            for d in &e.detections {
                self.last_seen.insert(d.id, arrived);
            }
        }
        // stamped at mid-exposure, or where a rolling shutter's fit sits
        if let Some((t, m)) = est.as_ref().filter(|e| e.valid).and_then(|e| e.camera_measurement()) {
            if let Some(r) = camera_reading(t, &m) {
                session.handle_reading(r, arrived)?;
            }
        }
        Ok((frame, captured, est, capture_s))
    }
}

/// The command as recorded: the force sent, its gains, and the velocity
/// its back-EMF was compensated at when the cart's driver does that.
fn command_message(o: &Opened, out: &ControlOutput) -> msg::Command {
    let hold_velocity = out.hold_velocity_m_s.filter(|_| o.cart.compensates_back_emf());
    msg::Command { hold_velocity, ..msg::Command::force(out.t_s, out.command.force_n, out.command.gains.map(msg::Gains::from)) }
}
