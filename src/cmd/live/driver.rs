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
use pendulum_vision::front_end::{Arrival, FrontEndOutput};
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
    /// How the frames come, to space the timer's ticks between them.
    frames: FramePace,
    /// When each of the rig's tags was last seen, s: a watchdog's stop names the missing.
    pub last_seen: BTreeMap<u32, f64>,
    /// Each frame's capture-to-command latency, ms.
    pub latencies: Vec<f64>,
}

impl Driver {
    pub fn new(clock: Clock, latency_s: f64, duration_s: Option<f64>, rate_hz: f64, motors_off: bool, fuse_encoder: bool, first: Captured) -> Self {
        Self { clock, latency_s, duration_s, tick_s: 1.0 / rate_hz, motors_off, fuse_encoder, pending: Some(first), next_tick: 0.0, frames: FramePace::default(), last_seen: BTreeMap::new(), latencies: Vec::new() }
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
            if let Some((f, ..)) = &row {
                self.frames.frame(f.t_s);
            }
            self.next_tick = now + self.frames.next(self.tick_s, row.is_some());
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

/// The command as recorded: the force sent, its gains, and the velocity
/// its back-EMF was compensated at when the cart's driver does that.
fn command_message(o: &Opened, out: &ControlOutput) -> msg::Command {
    let hold_velocity = out.hold_velocity_m_s.filter(|_| o.cart.compensates_back_emf());
    msg::Command { hold_velocity, ..msg::Command::force(out.t_s, out.command.force_n, out.command.gains.map(msg::Gains::from)) }
}

/// The timer's ticks spread evenly between frames: a tick at each frame,
/// and between two frames as few timer ticks as keep the rate, equally
/// spaced. At 60 fps and 100 Hz the ticks then come every 8.3 ms, where a
/// timer 10 ms after the last tick would alternate 10 and 6.7 ms. Each
/// hold is then as long as the last, which the step predicts a motor's
/// back-EMF over (the velocity halfway through it). When the next frame is
/// due, the timer waits half a spacing more for it, so that a frame a
/// little late does not tick just after a timer tick; a lost frame's hold
/// is thus 1.5 spacings once.
#[derive(Debug, Default)]
struct FramePace {
    /// The last frame's stamp, s.
    last_s: Option<f64>,
    /// The frames' period, s: a running mean of the intervals, a lost
    /// frame's long interval left out.
    period_s: Option<f64>,
    /// Timer ticks since the last frame's.
    timer_ticks: usize,
}

impl FramePace {
    /// Intervals longer than this many periods are a frame lost.
    const LOST: f64 = 1.5;
    /// The running mean's weight of a new interval.
    const WEIGHT: f64 = 0.05;
    /// How long the timer waits for a frame that is due, in spacings.
    const GRACE: f64 = 1.5;

    /// A frame stamped `t_s` (the camera's mid-exposure, on the run's
    /// clock) ticks now.
    fn frame(&mut self, t_s: f64) {
        if let Some(last) = self.last_s {
            let dt = t_s - last;
            self.period_s = match self.period_s {
                _ if !(dt > 0.0) => self.period_s,
                None => Some(dt),
                Some(p) if dt > Self::LOST * p => Some(p),
                Some(p) => Some(p + Self::WEIGHT * (dt - p)),
            };
        }
        self.last_s = Some(t_s);
        self.timer_ticks = 0;
    }

    /// The time from a tick to the next timer tick (`frame`: the tick was
    /// a frame's), with the rate's `tick_s` between ticks when frames come
    /// no faster.
    fn next(&mut self, tick_s: f64, frame: bool) -> f64 {
        if !frame {
            self.timer_ticks += 1;
        }
        match self.period_s {
            Some(p) if p > tick_s => {
                let n = (p / tick_s).ceil() as usize;
                let spacing = p / n as f64;
                if self.timer_ticks + 1 == n { Self::GRACE * spacing } else { spacing }
            }
            _ => tick_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::FramePace;

    const PERIOD: f64 = 1.0 / 60.0;

    fn paced() -> FramePace {
        let mut pace = FramePace::default();
        for k in 0..10 {
            pace.frame(k as f64 * PERIOD);
        }
        pace
    }

    #[test]
    fn the_timer_splits_the_frame_period_evenly_and_waits_for_a_frame_due() {
        let mut pace = FramePace::default();
        assert_eq!(pace.next(0.01, true), 0.01, "no period yet: the rate");
        // 100 Hz at 60 fps: one timer tick halfway, 8.3 ms after the frame's
        let mut pace = paced();
        assert!((pace.next(0.01, true) - PERIOD / 2.0).abs() < 1e-12);
        // then the frame is due: the timer waits 1.5 spacings for it
        assert!((pace.next(0.01, false) - 0.75 * PERIOD).abs() < 1e-12);
        // frames lost: the timer goes on at the spacing
        assert!((pace.next(0.01, false) - PERIOD / 2.0).abs() < 1e-12);
        // 250 Hz: five ticks a frame
        let mut pace = paced();
        let holds: Vec<f64> = (0..5).map(|k| pace.next(0.004, k == 0) / (PERIOD / 5.0)).collect();
        assert!(holds.iter().zip([1.0, 1.0, 1.0, 1.0, 1.5]).all(|(h, w)| (h - w).abs() < 1e-9), "{holds:?}");
        // 30 Hz: the frames tick, the timer only when they stop
        assert_eq!(paced().next(1.0 / 30.0, true), 1.0 / 30.0);
    }

    #[test]
    fn a_lost_frame_does_not_stretch_the_period() {
        let mut pace = paced();
        pace.frame(11.0 * PERIOD);
        assert!((pace.period_s.unwrap() - PERIOD).abs() < 1e-12);
        // a frame early by a fifth moves it by a hundredth of that
        pace.frame(11.8 * PERIOD);
        assert!((pace.period_s.unwrap() - PERIOD * 0.99).abs() < 1e-12);
    }
}
