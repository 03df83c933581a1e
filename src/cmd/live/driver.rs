//! The loop: each frame is tracked and handed to the step as a camera
//! reading, stamped at its mid-exposure (its arrival less the latency);
//! then the cart's own readings; then the tick, whose command goes to the
//! cart before the frame is recorded.

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use pendulum_control::cart::ReadingKind;
use pendulum_control::observer::{Reading, SensorReading};
use pendulum_control::safety::StopReason;
use pendulum_control::step::{ControlStep, Tick};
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
    pub fn run(&mut self, o: &mut Opened, step: &mut ControlStep, sinks: &mut Sinks, status: &mut Status) -> Result<StopReason> {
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
                Some(f) => Some(self.track(o, step, f)?),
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
                    step.on_measurement(SensorReading::within(t, reading.t_std_s(), Reading::Encoder { x_m: *x_m, step_m: o.cart.encoder_step_m() }), now)?;
                }
                sinks.cart_reading(t, &reading.kind)?;
            }
            sinks.observed(step)?;
            self.next_tick = now + self.tick_s;
            let out = match step.on_tick(now) {
                Tick::Stop(reason) => return Ok(reason),
                Tick::Command(out) => out,
            };
            let (force, hold_v) = (out.command.force_n, out.hold_velocity_m_s);
            // a motor's back-EMF compensated at the observer's velocity over the
            // tick, not the encoder's lagging difference (issue #27)
            match hold_v {
                _ if self.motors_off => {}
                Some(v) => o.cart.command_at_velocity(force, v)?,
                None => o.cart.command(force)?,
            }
            let command = msg::Command { hold_velocity: hold_v.filter(|_| o.cart.compensates_back_emf()), ..msg::Command::force(now, force, out.command.gains.map(msg::Gains::from)) };
            let estimate = out.estimate.map(|e| msg::Estimate::observed(&e, self.latency_s * 1e3));
            let sim = o.sim_rig.as_ref().map(|r| (r, self.clock));
            sinks.tick(now, estimate.as_ref(), (!self.motors_off).then_some(&command), sim)?;
            let Some((frame, captured, est, capture_s)) = row else { continue };
            let latency_ms = captured.elapsed().as_secs_f64() * 1e3;
            self.latencies.push(latency_ms);
            let sim = o.sim_rig.as_ref().map(|r| (capture_s, r, self.clock));
            sinks.frame(&frame, est.as_ref(), force, &command, latency_ms, sim)?;
            status.frame(now, est.as_ref(), force, out.estimate.map(|e| e.state));
        }
    }

    /// Tracks a frame and hands its fit to the step.
    fn track(&mut self, o: &mut Opened, step: &mut ControlStep, (frame, captured, stamped): Captured) -> Result<Tracked> {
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
                step.on_measurement(r, arrived)?;
            }
        }
        Ok((frame, captured, est, capture_s))
    }
}
